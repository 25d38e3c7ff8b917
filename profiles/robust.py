"""Shapers designed numerically: the shortest positive-impulse shaper whose weighted residual
stays within a tolerance on a set of plants (specified insensitivity, and the box design).

For impulses A_i >= 0 (sum 1) at t_i = i dt, i < N, the condition

    sum_k c_sk |S(w_sk)| <= tol   for every plant s,   S(w) = sum_i A_i exp(j w t_i)

is convex in A, and reversing the shaper in time (A_i -> A_(N-1-i)) leaves every |S(w)| as it
is (S becomes exp(j w T) conj(S), T = (N - 1) dt). The average of a shaper and its reverse is
then at least as good, |S| being convex: the best shaper of N impulses may be taken symmetric,
A_i = A_(N-1-i), with no loss. A symmetric shaper's transform is S(w) = exp(j w T / 2) R(w),

    R(w) = sum_i A_i cos(w (t_i - T / 2)),

real and linear in A, so |S| <= s is exactly the two rows R <= s and -R <= s: the design is a
linear program in the ceil(N / 2) distinct impulses (HiGHS, through highspy), with no
polygon or tangent approximation of |S|. Only the plants that bind are ever in it (constraint
generation): the program starts from a few plants, and while its solution leaves a plant of
the design set above the tolerance, the most violated join. Each plant's rows being exact, the
program's minimum is that of the plants taken in, a lower bound of the whole set's: above the
tolerance it proves that no shaper of N impulses exists; a solution within it on every plant
(evaluated in closed form) is a shaper that works. A length moves the centre T / 2, so every
coefficient: each length is a fresh model, holding the plants taken in so far.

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
from cfstream.profiles.residual import residual_many
from cfstream.profiles.shapers import Shaper
from cfstream.profiles.uncertainty import (
    CHECK_POINTS,
    DESIGN_POINTS,
    EXCHANGE_POINTS,
    Plants,
    Uncertainty,
    grid_spread,
)

#: Impulses below this (after the LP) are dropped and the rest renormalized.
NEGLIGIBLE = 1e-9
#: Plants (the most violated) joining the program per round, and rounds per length at most.
JOINING = 8
ROUNDS = 40
#: The best reachable residual is taken once the program's bound is within this of it.
CONVERGED = 1e-3


@dataclass(frozen=True)
class Design:
    """A designed shaper and the residual it reaches on the plants it was designed on."""

    shaper: Shaper
    residual: float


class _Program:
    """The linear program of the module docstring for the plants ``w``, ``c`` (plants x
    modes) on impulses on a grid of ``dt``, up to ``longest`` s (its ``top`` count), for one
    length at a time.

    Variables: r, the distinct impulses B_p (p < ceil(N / 2): A_p = A_(N-1-p) = B_p), and
    s per plant and mode taken in; minimize r subject to sum A = 1, sum_k c_sk s_sk - r <= 0
    per plant taken in, and +-R(w_sk) - s_sk <= 0 per mode of it."""

    def __init__(self, w: np.ndarray, c: np.ndarray, dt: float, longest: float) -> None:
        import highspy  # imported where used: only a robust or si design needs it

        self._highspy = highspy
        self.w, self.c, self.dt = w, c, dt
        # The rows are written in units of the worst unshaped residual of the starting plants
        # (r of one impulse is then 1): HiGHS's feasibility tolerances are absolute (1e-7),
        # and in metres a tolerance of 1e-7 m was lost in them (two searches of the same box
        # found 1.07e-7 and 1.17e-7 m the best reachable on the same plants).
        self.scale = float(np.max(np.sum(c, axis=-1)))
        self.top = max(2, math.ceil(longest / dt - 1e-9) + 1)
        self.taken: list[int] = []  # the plants in the program, kept from length to length
        self.count = 0  # the length the model is built for (0: none yet)
        # the distinct impulses' offsets from the centre, their multiplicities, and R's
        # coefficients at every plant of the design set, for that length
        self.offsets, self.weights = np.zeros(0), np.zeros(0)
        self.cosines = np.zeros((*w.shape, 0))
        self.highs = highspy.Highs()  # type: ignore[no-untyped-call]  # highspy's untyped
        self.highs.setOptionValue("output_flag", False)
        self.highs.setOptionValue("presolve", "off")  # warm solves: presolve costs more

    def impulses(self, duration: float) -> int:
        """The grid times a shaper of ``duration`` (s) spans, within the longest."""
        return min(self.top, max(2, math.ceil(duration / self.dt - 1e-9) + 1))

    def extend(self, w: np.ndarray, c: np.ndarray) -> None:
        """Add plants to the design set (they join the program when they bind)."""
        self.w, self.c = np.vstack((self.w, w)), np.vstack((self.c, c))
        if self.count:
            self.cosines = np.vstack((self.cosines, self._cosines(w)))

    def _cosines(self, w: np.ndarray) -> np.ndarray:
        """R's coefficients at ``w`` (plants x modes x distinct impulses): each distinct
        impulse's cosine, twice for a pair (once for the middle of an odd count)."""
        # the offsets are evenly spaced (dt): the phasors by running products of one step's,
        # a complex product each where a cosine each costs several (rounding ~ pairs * 1e-16)
        phasors = np.empty((*w.shape, self.offsets.size), dtype=complex)
        phasors[..., 0] = np.exp(1j * w * self.offsets[0])
        phasors[..., 1:] = np.exp(1j * w * self.dt)[..., None]
        cosines: np.ndarray = self.weights * np.cumprod(phasors, axis=-1).real
        return cosines

    def _build(self, count: int) -> None:
        """A fresh model for ``count`` impulses, with the plants taken in so far (the box's
        corners and centre, or a band's ends and middle, to start from)."""
        pairs = (count + 1) // 2
        self.offsets = (np.arange(pairs) - (count - 1) / 2.0) * self.dt
        self.weights = np.where(2 * np.arange(pairs) == count - 1, 1.0, 2.0)
        self.cosines = self._cosines(self.w)
        self.count = count
        h, inf = self.highs, self._highspy.kHighsInf
        h.clearModel()
        h.addCol(1.0, 0.0, inf, 0, np.zeros(0, dtype=np.int32), np.zeros(0))  # r: column 0
        h.addCols(pairs, np.zeros(pairs), np.zeros(pairs), np.full(pairs, inf), 0,
                  np.zeros(pairs, dtype=np.int32), np.zeros(0, dtype=np.int32), np.zeros(0))
        h.addRow(1.0, 1.0, pairs, np.arange(1, pairs + 1, dtype=np.int32), self.weights)
        taken = self.taken or sorted({0, self.w.shape[0] // 2, self.w.shape[0] - 1})
        self.taken = []
        self._take(np.asarray(taken))

    def _take(self, plants: np.ndarray) -> None:
        """Take ``plants`` into the program: their s columns, plant rows and mode rows."""
        if not plants.size:
            return
        h, inf = self.highs, self._highspy.kHighsInf
        modes, pairs = self.w.shape[1], self.offsets.size
        n = plants.size * modes
        first = h.getNumCol()
        h.addCols(n, np.zeros(n), np.zeros(n), np.full(n, inf), 0, np.zeros(n, dtype=np.int32),
                  np.zeros(0, dtype=np.int32), np.zeros(0))
        s = (first + np.arange(n)).reshape(plants.size, modes)
        self._rows(np.hstack((s, np.zeros((plants.size, 1), dtype=int))),
                   np.hstack((self.c[plants] / self.scale, -np.ones((plants.size, 1)))))
        r = self.cosines[plants].reshape(n, pairs)
        impulses = np.broadcast_to(np.arange(1, pairs + 1), (2 * n, pairs))
        self._rows(np.hstack((impulses, np.tile(s.reshape(n, 1), (2, 1)))),
                   np.hstack((np.vstack((r, -r)), -np.ones((2 * n, 1)))))
        self.taken.extend(int(p) for p in plants)

    def _rows(self, index: np.ndarray, value: np.ndarray) -> None:
        """Rows ``value`` . x[``index``] <= 0, one per row of the (rows x entries) arrays."""
        rows, entries = index.shape
        self.highs.addRows(rows, np.full(rows, -self._highspy.kHighsInf), np.zeros(rows),
                           index.size, np.arange(0, index.size, entries, dtype=np.int32),
                           index.ravel().astype(np.int32), value.ravel())

    def _solve(self) -> tuple[np.ndarray, float]:
        """The distinct impulses and r (unscaled) at the program's minimum."""
        self.highs.run()
        status = self.highs.getModelStatus()
        if status != self._highspy.HighsModelStatus.kOptimal:
            # every such program has a solution (one impulse); never seen
            raise PlanError("robust", "the design's linear program failed: "
                                      f"{self.highs.modelStatusToString(status)}")
        x = np.asarray(self.highs.getSolution().col_value, dtype=float)
        b = x[1:self.offsets.size + 1]
        return np.where(b > NEGLIGIBLE, b, 0.0), float(x[0]) * self.scale

    def design(self, count: int, tolerance: float, name: str) -> tuple[Design | None, float]:
        """The best shaper of ``count`` impulses if it is within ``tolerance`` on every
        plant, with its residual; else None and a residual above the tolerance that some
        shaper of that length cannot avoid, or (``tolerance`` 0: the best reachable) the
        last shaper's, once the program's bound is within CONVERGED of it."""
        if count != self.count:
            self._build(count)
        worst = math.inf
        for _ in range(ROUNDS):
            b, bound = self._solve()
            if bound > tolerance > 0.0:
                return None, bound  # a relaxation: no shaper of this length does better
            sway = np.sum(self.c * np.abs(self.cosines @ b), axis=-1) / float(self.weights @ b)
            worst = float(np.max(sway))
            if worst <= tolerance or (tolerance == 0.0 and worst <= bound * (1 + CONVERGED)):
                return self._design(b, worst, name), worst
            most = np.argsort(sway)[::-1][:JOINING]
            self._take(most[sway[most] > max(tolerance, bound)])
        return None, worst  # not decided within ROUNDS: taken as too short (never seen)

    def _design(self, b: np.ndarray, residual: float, name: str) -> Design:
        a = np.concatenate((b, b[::-1][self.count % 2:]))  # the middle once in an odd count
        keep = np.flatnonzero(a)
        amplitudes = a[keep] / a[keep].sum()
        times = (keep - keep[0]) * self.dt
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
#: The SI design keeps V within the level times this, 3.4 % below it: a margin for the band's
#: frequencies between its design points (the value is the first design's, whose 12-sided
#: polygon bounded |S| by cos(pi / 12); the stored shaper's V is 4.72 % at most over the band).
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
    (0.2382363156498994, 0.22394646155041392, 0.037817222799686655, 0.037817222799686655,
     0.22394646155041392, 0.2382363156498994),
    (0.0, 2.617993877991494, 2.8797932657906435, 3.665191429188092, 3.926990816987241,
     6.544984694978735))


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


def _weights(reference: OnOffCommand, plants: Plants,
             spread: np.ndarray | None = None) -> np.ndarray:
    """c = |g| alpha V_ref(w) / w^2 per plant and mode: the sway per unit shaper residual
    (with ``spread``, V_ref at its largest around each plant: uncertainty.grid_spread)."""
    w, g = plants
    v = residual_many(reference, w.ravel(), None if spread is None else spread.ravel())
    weights: np.ndarray = np.abs(g) * reference.alpha * v.reshape(w.shape) / (w * w)
    return weights


def design_for(reference: OnOffCommand, uncertainty: Uncertainty) -> tuple[Shaper | None,
                                                                           float]:
    """The shortest positive shaper on ``reference`` whose worst residual sway over
    ``uncertainty`` (checked on its finer grid) is within its tolerance; or None and the best
    worst residual reachable within the longest shaper tried (twice the sum of the slowest
    periods of every mode: longer than a two-hump EI on each).

    Designed on the coarse grid (the program takes in only the plants that bind), then checked
    on the finer one and on the plan's check grid in closed form (the shaped residual is
    V_ref |S|: the convolution's transform is the product); where the check finds a plant
    above the tolerance, the checked grids' plants above it join the design set and the
    search goes on from the last design's length. The first guess of the search is ZVD's
    duration on the nominal modes."""
    assert uncertainty.tolerance is not None
    # the design keeps a margin for the plants between the grid points
    tolerance = uncertainty.tolerance * (1.0 - MARGIN)
    w, _ = plants = uncertainty.grid(DESIGN_POINTS)
    # checked on the finer grid and on the plan's check grid, each point standing for the
    # plants around it as the plan's check takes them (uncertainty.worst_residual): where a
    # long move's coast factor is not sampled, the coarser grid's points stand for more
    fine_w, _ = fine = uncertainty.grid(EXCHANGE_POINTS)
    fine_c = _weights(reference, fine, grid_spread(fine_w, EXCHANGE_POINTS))
    check = uncertainty.grid(CHECK_POINTS)  # its points are the finer grid's, but stand for
    check_c = _weights(reference, check, grid_spread(check[0], CHECK_POINTS))  # more plants
    wider = np.any(check_c > _weights(reference, check), axis=-1)  # (only where unsampled)
    fine_w, fine_c = np.vstack((fine_w, check[0][wider])), np.vstack((fine_c, check_c[wider]))
    dt = 2.0 * math.pi / float(np.max(w)) / 24.0
    longest = 2.0 * float(np.sum(2.0 * math.pi / np.min(w, axis=0)))
    program = _Program(w, _weights(reference, plants), dt, longest)
    guess, low = float(np.sum(2.0 * math.pi / uncertainty.nominal[0])), 1
    for _ in range(EXCHANGES):
        design = shortest(program, tolerance, "robust", guess, low)
        if design is None:
            break
        sway = np.sum(fine_c * design.shaper.residual(fine_w), axis=-1)
        if float(np.max(sway)) <= tolerance:
            return design.shaper, float(np.max(sway))
        # the plants the coarse grid missed join the design set, and those close to the
        # tolerance (they join the program only if they bind); a shorter shaper than this
        # one's was too few before, so it still is: the search retries this length first
        program.extend(fine_w[sway > NEAR * tolerance], fine_c[sway > NEAR * tolerance])
        guess = design.shaper.duration
        low = program.impulses(guess) - 1
    else:
        program.extend(fine_w, fine_c)  # never seen: then the whole finer grid
        design = shortest(program, tolerance, "robust", guess, low)
        if design is not None:
            return design.shaper, design.residual
        return None, best_reachable(program)
    # The best reachable over the finer grid as well: the design set's alone is lower (the
    # plants between its points ask more), and a tolerance just above it was refused again
    # (modes +-24.6 %: 1.07e-7 m named, 1.17e-7 m refused).
    program.extend(fine_w, fine_c)
    return None, best_reachable(program)
