"""Shapers designed numerically: the shortest positive-impulse shaper whose weighted residual
stays within a tolerance on a set of plants (specified insensitivity, and the box design).

For impulses A_i >= 0 (sum 1) on a time grid t_i = i dt, the condition

    sum_k c_sk |S(w_sk)| <= tol   for every plant s,   S(w) = sum_i A_i exp(j w t_i)

is convex in A. Each |S| is bounded by an auxiliary s_m >= Re(exp(-j theta) S) for some
directions theta, which makes it a linear program (HiGHS, through highspy). Only the
constraints that bind are ever in it (constraint generation, the cutting-plane method): the
program starts from a few plants with four directions each, and while its solution leaves a
plant of the design set above the tolerance, that plant joins with its modes' tangent
directions (theta = arg S(w), the cut that is exact at the current S). The program is a
relaxation of the exact one at every step, so a minimum above the tolerance proves that no
shaper of that length exists; a solution within it on every plant (evaluated exactly, in
closed form) is a shaper that works. The program stays at a few dozen rows, and one HiGHS
model serves every length, warm-started (a length is a bound change on the impulses).

The shortest shaper is found by a search on the number of impulses: the best reachable
residual falls as the grid grows (a shorter shaper is a longer one with zeros).

Used with c = 1 over a band of one mode it is the specified-insensitivity (SI) shaper of
Singhose et al.; with c the sway of each mode of each plant of an uncertainty box (alpha |g|
V_ref(w) / w^2, V_ref the trapezoid's own residual) it designs for the box's actual modes.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from cfstream.errors import PlanError
from cfstream.profiles.onoff import OnOffCommand
from cfstream.profiles.residual import residual
from cfstream.profiles.shapers import Shaper
from cfstream.profiles.uncertainty import DESIGN_POINTS, EXCHANGE_POINTS, Plants, Uncertainty

#: Impulses below this (after the LP) are dropped and the rest renormalized.
NEGLIGIBLE = 1e-9
#: Plants (the most violated) joining the program per round, and rounds per length at most.
CUTS = 8
ROUNDS = 40
#: The best reachable residual is taken once the program's bound is within this of it.
CONVERGED = 1e-3


@dataclass(frozen=True)
class Design:
    """A designed shaper and the residual it reaches on the plants it was designed on."""

    shaper: Shaper
    residual: float


class _Program:
    """The cutting-plane program of the module docstring for the plants ``w``, ``c`` (plants x
    modes) on impulses on a grid of ``dt``, up to ``longest`` s (its ``top`` count). The
    impulses' columns are added as far as a trial needs (a search that starts from a good
    guess never carries the longest's columns, which every solve would price).

    Variables: the impulses A, r, and s per plant and mode taken in; minimize r subject to
    sum A = 1, sum_k c_sk s_sk - r <= 0 per plant taken in, and the cuts
    cos(w t_i - theta) A_i - s <= 0."""

    def __init__(self, w: np.ndarray, c: np.ndarray, dt: float, longest: float) -> None:
        import highspy  # imported where used: only a robust or si design needs it

        self._highspy = highspy
        self.w, self.c, self.dt = w, c, dt
        self.top = max(2, math.ceil(longest / dt - 1e-9) + 1)
        self.count = 0
        self.times = np.zeros(0)
        self.phasors = np.zeros((*w.shape, 0), dtype=complex)  # (plants, modes, count)
        self.impulse_columns = np.zeros(0, dtype=np.int32)
        self.s_columns: dict[int, int] = {}  # plant -> its first s column
        self.cuts: list[tuple[int, int, float]] = []  # (plant, mode, theta) of each cut
        self.cut_rows: list[int] = []  # and its row
        self.highs = highspy.Highs()  # type: ignore[no-untyped-call]  # highspy's untyped
        self.highs.setOptionValue("output_flag", False)
        self.highs.setOptionValue("presolve", "off")  # warm solves: presolve costs more
        inf = highspy.kHighsInf
        # r (column 0) and sum A = 1 (row 0, its impulses come with them)
        self.highs.addCol(1.0, 0.0, inf, 0, np.zeros(0, dtype=np.int32), np.zeros(0))
        self.highs.addRow(1.0, 1.0, 0, np.zeros(0, dtype=np.int32), np.zeros(0))
        self.r_column = 0

    def impulses(self, duration: float) -> int:
        """The grid times a shaper of ``duration`` (s) spans, within the longest."""
        return min(self.top, max(2, math.ceil(duration / self.dt - 1e-9) + 1))

    def extend(self, w: np.ndarray, c: np.ndarray) -> None:
        """Add plants to the design set (they join the program when they bind)."""
        self.w, self.c = np.vstack((self.w, w)), np.vstack((self.c, c))
        self.phasors = np.concatenate(
            (self.phasors, np.exp(1j * np.multiply.outer(w, self.times))))

    def _grow(self, count: int) -> None:
        """Impulse columns up to ``count``: 1 in sum A = 1, cos(w t_i - theta) in each cut."""
        new = np.arange(self.count, count) * self.dt
        phasors = np.exp(1j * np.multiply.outer(self.w, new))
        self.times = np.concatenate((self.times, new))
        self.phasors = np.concatenate((self.phasors, phasors), axis=-1)
        first = self.highs.getNumCol()
        added = count - self.count
        if self.cuts:
            plant, mode, theta = (np.array(x) for x in zip(*self.cuts, strict=True))
            cut_values = (phasors[plant, mode] * np.exp(-1j * theta)[:, None]).real.T
        else:
            cut_values = np.zeros((added, 0))
        rows = 1 + len(self.cuts)
        index = np.broadcast_to(np.array([0, *self.cut_rows], dtype=np.int32), (added, rows))
        values = np.hstack((np.ones((added, 1)), cut_values))
        self.highs.addCols(added, np.zeros(added), np.zeros(added), np.zeros(added),
                           index.size, np.arange(0, index.size, rows, dtype=np.int32),
                           index.ravel(), values.ravel())
        self.impulse_columns = np.concatenate(
            (self.impulse_columns, first + np.arange(added, dtype=np.int32)))
        self.count = count

    def _take(self, plant: int) -> int:
        """The first s column of ``plant``, taking it into the program if it is not."""
        if plant in self.s_columns:
            return self.s_columns[plant]
        inf, modes = self._highspy.kHighsInf, self.w.shape[1]
        first = self.highs.getNumCol()
        self.highs.addCols(modes, np.zeros(modes), np.zeros(modes), np.full(modes, inf), 0,
                           np.zeros(modes, dtype=np.int32), np.zeros(0, dtype=np.int32),
                           np.zeros(0))
        self.highs.addRow(-inf, 0.0, modes + 1,
                          np.append(first + np.arange(modes), self.r_column).astype(np.int32),
                          np.append(self.c[plant], -1.0))
        self.s_columns[plant] = first
        return first

    def _cut(self, plant: int, theta: np.ndarray, directions: int = 1) -> None:
        """Rows Re(exp(-j (theta_k + 2 pi q / directions)) S(w_k)) <= s_k for each mode k."""
        first = self._take(plant)
        modes = self.w.shape[1]
        angles = (theta[:, None] + np.arange(directions) * (2.0 * math.pi / directions))
        rows = (self.phasors[plant][:, None, :] * np.exp(-1j * angles)[:, :, None]).real
        count, total = self.count, modes * directions
        self.cut_rows.extend(range(self.highs.getNumRow(), self.highs.getNumRow() + total))
        index = np.hstack((np.broadcast_to(self.impulse_columns, (total, count)),
                           np.repeat(first + np.arange(modes), directions)[:, None]))
        value = np.hstack((rows.reshape(total, count), -np.ones((total, 1))))
        self.highs.addRows(total, np.full(total, -self._highspy.kHighsInf), np.zeros(total),
                           index.size, np.arange(0, index.size, count + 1, dtype=np.int32),
                           index.ravel().astype(np.int32), value.ravel())
        self.cuts.extend((plant, k, float(angles[k, q])) for k in range(modes)
                         for q in range(directions))

    def _solve(self, count: int) -> tuple[np.ndarray, float]:
        """The program's minimum with impulses on the first ``count`` grid times only."""
        upper = np.where(np.arange(self.count) < count, self._highspy.kHighsInf, 0.0)
        self.highs.changeColsBounds(self.count, self.impulse_columns, np.zeros(self.count),
                                    upper)
        self.highs.run()
        status = self.highs.getModelStatus()
        if status != self._highspy.HighsModelStatus.kOptimal:
            # every such program has a solution (one impulse); never seen
            raise PlanError("robust", "the design's linear program failed: "
                                      f"{self.highs.modelStatusToString(status)}")
        x = np.asarray(self.highs.getSolution().col_value, dtype=float)
        a = x[self.impulse_columns[:count]]
        return np.where(a > NEGLIGIBLE, a, 0.0), float(x[self.r_column])

    def design(self, count: int, tolerance: float, name: str) -> tuple[Design | None, float]:
        """The best shaper of ``count`` impulses if it is within ``tolerance`` on every
        plant, with its residual; else None and a residual above the tolerance that some
        shaper of that length cannot avoid, or (``tolerance`` 0: the best reachable) the
        last shaper's, once the program's bound is within CONVERGED of it."""
        if count > self.count:
            self._grow(count)
            if not self.s_columns:  # the box's corners and centre (a band's ends and
                # middle), four directions each, to start from
                for plant in sorted({0, self.w.shape[0] // 2, self.w.shape[0] - 1}):
                    self._cut(plant, np.zeros(self.w.shape[1]), directions=4)
        worst = math.inf
        for _ in range(ROUNDS):
            a, bound = self._solve(count)
            if bound > tolerance > 0.0:
                return None, bound  # a relaxation: no shaper of this length does better
            transform = self.phasors[:, :, :count] @ a / a.sum()
            sway = np.sum(self.c * np.abs(transform), axis=-1)
            worst = float(np.max(sway))
            if worst <= tolerance or (tolerance == 0.0 and worst <= bound * (1 + CONVERGED)):
                return self._design(a, worst, name), worst
            for plant in np.argsort(sway)[::-1][:CUTS]:
                if sway[plant] > max(tolerance, bound):
                    self._cut(int(plant), np.angle(transform[plant]))
        return None, worst  # not decided within ROUNDS: taken as too short (never seen)

    def _design(self, a: np.ndarray, residual: float, name: str) -> Design:
        keep = np.flatnonzero(a)
        amplitudes = a[keep] / a[keep].sum()
        times = self.times[keep] - self.times[keep[0]]
        return Design(Shaper(name, tuple(float(v) for v in amplitudes),
                             tuple(float(v) for v in times)), residual)


def shortest(program: _Program, tolerance: float, name: str, guess: float | None = None,
             low: int = 1) -> Design | None:
    """The shortest shaper on ``program``'s grid with every plant's weighted residual
    sum_k c |S(w)| <= ``tolerance``, up to the program's longest; None if even that one
    exceeds it (the best reachable is then :func:`best_reachable`).

    ``guess`` (s) is a duration likely to be feasible (a classical shaper's that meets the
    tolerance, or a design's before plants joined): tried first, it brackets the search (a
    guess too short is followed by galloping up). Within the bracket the next count is
    interpolated on log r (r(N), the best residual of N impulses, falls steadily with N,
    flattening near the optimum) and drawn a quarter of the way toward the middle (pure
    interpolation creeps down one count at a time from the feasible side), so a search takes
    5-7 lengths where bisection takes 7-9. ``low`` is a count known to be too few (one
    impulse, the unshaped reference, always is)."""
    top = program.top
    high = top if guess is None else program.impulses(guess)
    # one impulse is the unshaped reference (r = sum c): never within a tolerance worth asking
    r_low = float(np.max(np.sum(program.c, axis=-1)))
    best, r_high = program.design(high, tolerance, name)
    step = 1
    while best is None:  # the guess was too short: gallop up (1, 2, 4, ... more)
        if high >= top:
            return None
        low, r_low = high, r_high
        high = min(top, high + step)
        step *= 2
        best, r_high = program.design(high, tolerance, name)
    while high - low > 1:
        middle = (low + high) / 2.0
        if r_low > tolerance > r_high > 0.0:
            fraction = math.log(r_low / tolerance) / math.log(r_low / r_high)
            middle = 0.75 * (low + fraction * (high - low)) + 0.25 * middle
        middle = min(high - 1, max(low + 1, round(middle)))
        trial, r = program.design(middle, tolerance, name)
        if trial is not None:
            high, best, r_high = middle, trial, r
        else:
            low, r_low = middle, r
    return best


def best_reachable(program: _Program) -> float:
    """The smallest worst weighted residual a shaper up to the program's longest reaches
    (within CONVERGED)."""
    return program.design(program.top, 0.0, "best")[1]


#: Frequencies per band a specified-insensitivity shaper is designed on.
SI_POINTS = 25
#: The SI design keeps V within the level times this: a margin for the band's frequencies
#: between the design points (the 12-sided polygon's cos(pi / 12) that bounded |S| in the
#: first design, kept so that the stored shaper is what the design gives).
SI_MARGIN = math.cos(math.pi / 12)
#: A box design aims this fraction below the tolerance: the worst residual between the points
#: of its finest grid is up to a few 0.1 % above theirs (the issue's box and the bench's
#: second: 0.15 % from 49 to 161 points).
MARGIN = 0.01
#: Finer-grid plants within this fraction of the tolerance join the design set with those above.
NEAR = 0.9
#: Rounds of the box design's exchange (finer-grid plants above the tolerance joining the
#: design set) before the whole finer grid joins.
EXCHANGES = 4


#: unit_specified_insensitivity(0.4, 0.05), the si profile's, as designed (its test designs
#: it again and compares): the profile then plans without a linear program, in microseconds.
SI_UNIT_BAND_04 = Shaper(
    "si",
    (0.2400043430563526, 0.20731448672425973, 0.06896112743268229, 0.2477299068519184,
     0.23599013593478696),
    (0.0, 2.617993877991494, 2.8797932657906435, 3.926990816987241, 6.544984694978735))


def specified_insensitivity(w: float, band: float, level: float = 0.05) -> Shaper:
    """The shortest positive shaper with V <= ``level`` over w (1 +- band / 2), on a grid of
    a 24th of the period in time. V depends on w t only, so the shaper of w is that of 1 rad/s
    with its times divided by w: one design per band and level (the si profile's is stored)."""
    unit = SI_UNIT_BAND_04 if (band, level) == (0.4, 0.05) else unit_specified_insensitivity(
        band, level)
    return Shaper("si", unit.amplitudes, tuple(t / w for t in unit.times))


@functools.lru_cache(maxsize=8)
def unit_specified_insensitivity(band: float, level: float) -> Shaper:
    """:func:`specified_insensitivity` of 1 rad/s, designed (a few linear programs)."""
    ws = np.linspace(1.0 - band / 2.0, 1.0 + band / 2.0, SI_POINTS)[:, None]
    period = 2.0 * math.pi
    # EI's 1 period is the guess: an SI as insensitive as EI is at most as long.
    program = _Program(ws, np.ones_like(ws), period / 24.0, 2.0 * period)
    design = shortest(program, level * SI_MARGIN, "si", guess=period)
    if design is None:  # two periods hold EI2, whose band is wider than any asked here
        raise PlanError("si", f"no shaper within two periods keeps V <= {level:g} over a "
                              f"band of {band:g}")
    return design.shaper


def _weights(reference: OnOffCommand, plants: Plants) -> np.ndarray:
    """c = |g| alpha V_ref(w) / w^2 per plant and mode: the sway per unit shaper residual."""
    w, g = plants
    weights: np.ndarray = (np.abs(g) * reference.alpha
                           * residual(reference, w.ravel()).reshape(w.shape) / (w * w))
    return weights


def design_for(reference: OnOffCommand, uncertainty: Uncertainty) -> tuple[Shaper | None,
                                                                           float]:
    """The shortest positive shaper on ``reference`` whose worst residual sway over
    ``uncertainty`` (checked on its finer grid) is within its tolerance; or None and the best
    worst residual reachable within the longest shaper tried (twice the sum of the slowest
    periods of every mode: longer than a two-hump EI on each).

    Designed on the coarse grid (the program takes in only the plants that bind), then checked
    on the finer one in closed form (the shaped residual is V_ref |S|: the convolution's
    transform is the product); where the check finds a plant above the tolerance, the finer
    grid's plants above it join the design set and the search goes on from the last design's
    length. The first guess of the search is ZVD's duration on the nominal modes."""
    assert uncertainty.tolerance is not None
    # the design keeps a margin for the plants between the grid points
    tolerance = uncertainty.tolerance * (1.0 - MARGIN)
    w, _ = plants = uncertainty.grid(DESIGN_POINTS)
    fine_w, _ = fine = uncertainty.grid(EXCHANGE_POINTS)
    fine_c = _weights(reference, fine)
    dt = 2.0 * math.pi / float(np.max(w)) / 24.0
    longest = 2.0 * float(np.sum(2.0 * math.pi / np.min(w, axis=0)))
    program = _Program(w, _weights(reference, plants), dt, longest)
    guess, low = float(np.sum(2.0 * math.pi / uncertainty.nominal[0])), 1
    for _ in range(EXCHANGES):
        design = shortest(program, tolerance, "robust", guess, low)
        if design is None:
            return None, best_reachable(program)
        sway = np.sum(fine_c * design.shaper.residual(fine_w), axis=-1)
        if float(np.max(sway)) <= tolerance:
            return design.shaper, float(np.max(sway))
        # the plants the coarse grid missed join the design set, and those close to the
        # tolerance (they join the program only if they bind); a shorter shaper than this
        # one's was too few before, so it still is: the search retries this length first
        program.extend(fine_w[sway > NEAR * tolerance], fine_c[sway > NEAR * tolerance])
        guess = design.shaper.duration
        low = program.impulses(guess) - 1
    program.extend(fine_w, fine_c)  # never seen: then the whole finer grid
    design = shortest(program, tolerance, "robust", guess, low)
    if design is None:
        return None, best_reachable(program)
    return design.shaper, design.residual
