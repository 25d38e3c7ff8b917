"""Shapers designed numerically: the shortest positive-impulse shaper whose weighted residual
stays within a tolerance on a set of plants (specified insensitivity, and the box design).

For impulses A_i >= 0 (sum 1) on a time grid t_i = i dt, the condition

    sum_k c_sk |S(w_sk)| <= tol   for every plant s,   S(w) = sum_i A_i exp(j w t_i)

is convex in A. Each |S| is bounded by an auxiliary s_m >= Re(exp(-j theta_q) S) over Q
directions theta_q (then |S| cos(pi / Q) <= s_m), which makes it a linear program (solved by
scipy's HiGHS). The shortest shaper is found by bisection on the number of impulses: the best
reachable residual falls as the grid grows (a shorter shaper is a longer one with zeros).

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
from cfstream.profiles.shapers import Shaper, shaped
from cfstream.profiles.uncertainty import (
    CHECK_POINTS,
    DESIGN_POINTS,
    Plants,
    Uncertainty,
    sway_residuals,
)

#: Directions of the polygon bounding each |S(w)| (conservative by 1 / cos(pi / Q) = 3.5 %).
DIRECTIONS = 12
#: Impulses below this (after the LP) are dropped and the rest renormalized.
NEGLIGIBLE = 1e-9


@dataclass(frozen=True)
class Design:
    """A designed shaper and the residual it reaches on the plants it was designed on."""

    shaper: Shaper
    residual: float


def _solve(w: np.ndarray, c: np.ndarray, count: int, dt: float, name: str) -> Design:
    """The impulses on ``count`` grid times minimizing the worst weighted residual."""
    from scipy.optimize import linprog  # half a second to import: only when designing

    plants, modes = w.shape
    m = plants * modes
    t = np.arange(count) * dt
    theta = np.arange(DIRECTIONS) * (2.0 * np.pi / DIRECTIONS)
    phase = np.multiply.outer(w.ravel(), t)[:, None, :] - theta[None, :, None]  # (m, Q, count)
    # variables: A (count), s (m), r (1); minimize r with Re(exp(-j theta) S_m) <= s_m and
    # sum_k c s <= r for every plant (dense: a few hundred rows of a few hundred columns)
    bounds_rows = np.hstack((np.cos(phase).reshape(m * DIRECTIONS, count),
                             -np.repeat(np.eye(m), DIRECTIONS, axis=0),
                             np.zeros((m * DIRECTIONS, 1))))
    weights = np.zeros((plants, m))
    weights[np.repeat(np.arange(plants), modes), np.arange(m)] = c.ravel()
    plant_rows = np.hstack((np.zeros((plants, count)), weights, -np.ones((plants, 1))))
    upper = np.vstack((bounds_rows, plant_rows))
    equal = np.concatenate((np.ones(count), np.zeros(m + 1)))[None, :]
    cost = np.zeros(count + m + 1)
    cost[-1] = 1.0
    result = linprog(cost, A_ub=upper, b_ub=np.zeros(upper.shape[0]), A_eq=equal, b_eq=[1.0],
                     bounds=(0, None), method="highs")
    if result.x is None:  # every such program has a solution (one impulse); never seen
        raise PlanError("robust", f"the design's linear program failed: {result.message}")
    a = np.where(result.x[:count] > NEGLIGIBLE, result.x[:count], 0.0)
    keep = np.flatnonzero(a)
    a = a[keep] / a[keep].sum()
    shaper = Shaper(name, tuple(float(x) for x in a), tuple(float(x) for x in t[keep] - t[keep[0]]))
    s = np.abs(np.exp(1j * np.multiply.outer(w, shaper.times)) @ a)
    return Design(shaper, float(np.max(np.sum(c * s, axis=-1))))


def shortest(w: np.ndarray, c: np.ndarray, tolerance: float, dt: float, longest: float,
             name: str, guess: float | None = None) -> Design | None:
    """The shortest shaper on the grid ``dt`` (s) with every plant's weighted residual
    sum_k c |S(w)| <= ``tolerance``, up to ``longest`` s; None if even that one exceeds it
    (the best reachable is then :func:`best_reachable`).

    ``guess`` (s) is a duration likely to be feasible (a classical shaper's that meets the
    tolerance): tried first, it brackets the search. Within the bracket the next count is
    interpolated on log r (r(N), the best residual of N impulses, falls steadily with N),
    every other step bisected, so a search takes 4-6 linear programs instead of 8-10."""
    top = max(2, math.ceil(longest / dt) + 1)
    high = top if guess is None else min(top, max(2, math.ceil(guess / dt) + 1))
    best = _solve(w, c, high, dt, name)
    if best.residual > tolerance and high < top:
        high, best = top, _solve(w, c, top, dt, name)
    if best.residual > tolerance:
        return None
    # one impulse is the unshaped reference (r = sum c): never within a tolerance worth asking
    low, r_low = 1, float(np.max(np.sum(c, axis=-1)))
    step = 0
    while high - low > 1:
        if step % 2 == 0 and r_low > tolerance > best.residual > 0.0:
            fraction = math.log(r_low / tolerance) / math.log(r_low / best.residual)
            middle = min(high - 1, max(low + 1, round(low + fraction * (high - low))))
        else:
            middle = (low + high) // 2
        step += 1
        trial = _solve(w, c, middle, dt, name)
        if trial.residual <= tolerance:
            high, best = middle, trial
        else:
            low, r_low = middle, trial.residual
    return best


def best_reachable(w: np.ndarray, c: np.ndarray, dt: float, longest: float) -> float:
    """The smallest worst weighted residual a shaper up to ``longest`` s reaches."""
    return _solve(w, c, max(2, math.ceil(longest / dt) + 1), dt, "best").residual


#: Frequencies per band a specified-insensitivity shaper is designed on.
SI_POINTS = 25
#: Redesigns at most, and plants of the finer grid added to the design set for each.
EXCHANGES = 5
EXCHANGED = 6


#: unit_specified_insensitivity(0.4, 0.05), the si profile's, as designed (its test designs
#: it again and compares): the profile then plans without a linear program, in microseconds.
SI_UNIT_BAND_04 = Shaper(
    "si", (0.24312869124536182, 0.0442238880049026, 0.18939214216117528, 0.1476924312956074,
           0.14136363502116012, 0.2341992122717927),
    (0.0, 2.356194490192345, 2.617993877991494, 3.665191429188092, 3.926990816987241,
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
    design = shortest(ws, np.ones_like(ws), level * math.cos(math.pi / DIRECTIONS),
                      period / 24.0, 2.0 * period, "si", guess=period)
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

    Designed on the coarse grid; where the finer check finds a plant above the tolerance, the
    worst such plants join the design set and it is designed again (an exchange method: the
    set grows only where the coarse grid missed a peak). The first guess of the search is
    ZVD's duration on the nominal modes; each redesign starts from the last design's."""
    tolerance = uncertainty.tolerance
    assert tolerance is not None
    w, _ = plants = uncertainty.grid(DESIGN_POINTS)
    c = _weights(reference, plants)
    fine_w, _ = fine = uncertainty.grid(CHECK_POINTS)
    fine_c = _weights(reference, fine)
    dt = 2.0 * math.pi / float(np.max(w)) / 24.0
    longest = 2.0 * float(np.sum(2.0 * math.pi / np.min(w, axis=0)))
    guess = float(np.sum(2.0 * math.pi / uncertainty.nominal[0]))
    worst = math.inf
    for _ in range(EXCHANGES):
        design = shortest(w, c, tolerance, dt, longest, "robust", guess)
        if design is None:
            return None, best_reachable(w, c, dt, longest)
        sway = sway_residuals(shaped(reference, design.shaper), fine)
        worst = float(np.max(sway))
        if worst <= tolerance:
            return design.shaper, worst
        added = np.argsort(sway)[::-1][:EXCHANGED]
        w, c = np.vstack((w, fine_w[added])), np.vstack((c, fine_c[added]))
        guess = design.shaper.duration + 2.0 * dt
    return None, worst
