"""Fuel branches: the closed-form structure shared by every pulse-train command.

Every command here accelerates with ``2**F`` equal pulses of width ``w * U`` whose start times
are the subset sums of F delays, then decelerates with the same train mirrored and shifted by
``t9 = 2 x_d / (alpha U)`` (Eq. (13): the trains are symmetric about their centroids, so the
distance is the peak velocity alpha U / 2 times the centroid spacing t9). With ``c`` the sum of
the delays, the acceleration phase ends at ``t8 = c + w U``, and

    duration(U) = t9 + t8 = 2 x_d / (alpha U) + c + w U
    feasible    <=> t9 >= t8 <=> w U^2 + c U - 2 x_d / alpha <= 0
    U_feasible  = (-c + sqrt(c^2 + 8 w x_d / alpha)) / (2 w)
                = (4 x_d / alpha) / (c + sqrt(c^2 + 8 w x_d / alpha))

Delays are chosen per fuel U (the odd multiples), so ``c`` is piecewise constant in U: a
*branch* is a fuel interval [low, high) with one choice of multiples. Within a branch
d duration / dU = w - 2 x_d / (alpha U^2) <= 0 wherever the move is feasible
(feasibility gives w U^2 <= 2 x_d / alpha - c U), so the fastest command with fuel at most a
cap lies at the top of some branch, at that branch's feasibility limit, or at the cap itself.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass

from cfstream.errors import PlanError


@dataclass(frozen=True)
class Branch:
    """One fuel interval [low, high) over which the delays (sum ``c``) stay the same.

    ``key`` identifies the choice of multiples (e.g. ``(m, n)``) for the builder.
    ``width`` is the pulse width per unit fuel (1/8 for the two-mode command).
    """

    low: float
    high: float
    c: float
    width: float
    key: tuple[int, ...]


def coast_start(fuel: float, alpha: float, distance: float) -> float:
    """t9 = 2 x_d / (alpha U), Eq. (13); ``distance`` is the magnitude of the move.

    Infinite when alpha U underflows to 0 (both tiny): the move never ends, and the builders
    refuse it as an overflowing t9 (cfstream.profiles.validate.finite_duration)."""
    impulse = alpha * fuel
    return 2.0 * distance / impulse if impulse > 0.0 else math.inf


def max_fuel(alpha: float, distance: float) -> float:
    """2 sqrt(x_d / alpha): no rest-to-rest on-off command uses more fuel than
    bang-coast-bang's with no coast (``distance`` is the magnitude of the move)."""
    return 2.0 * math.sqrt(distance / alpha)


def fits(c: float, width: float, fuel: float, alpha: float, distance: float) -> bool:
    """Whether the decelerating train starts no earlier than the accelerating one (delays
    summing to ``c``, pulses ``width * fuel`` wide) ends: t9 >= t8 = c + width U."""
    return coast_start(fuel, alpha, distance) >= c + width * fuel


def duration(branch: Branch, fuel: float, alpha: float, distance: float) -> float:
    """Move duration t9 + t8 for ``fuel`` on ``branch``."""
    return coast_start(fuel, alpha, distance) + branch.c + branch.width * fuel


def feasible_fuel_limit(branch: Branch, alpha: float, distance: float) -> float:
    """Largest U on this branch's structure with t9 >= t8 (closed form; see module doc).

    Written as (4 x_d / alpha) / (c + sqrt(c^2 + 8 w x_d / alpha)), the same root without the
    cancellation of -c + sqrt(...) when the delays are long: that one loses digits enough to
    leave t9 and t8 apart by more than the switch-merge tolerance.
    """
    c, w = branch.c, branch.width
    # hypot: c * c overflows for delays beyond 1e154 s (modes below 1e-154 rad/s).
    return 4.0 * distance / alpha / (c + math.hypot(c, math.sqrt(8.0 * w * distance / alpha)))


@dataclass(frozen=True)
class FuelChoice:
    """A fuel on a branch, and whether it sits exactly at the branch's open upper end
    (pulses touching; the limit of the branch rather than a point inside it)."""

    fuel: float
    branch: Branch
    at_branch_top: bool


#: The budget search walks the branches below the cap one by one (about 9 us each); beyond
#: this many (2 s) it stops with a PlanError rather than run for minutes: a fast mode's half
#: period far below the cap (w2 = 1e6 rad/s and a 5 s cap are 1e5 branches, 1 s).
MAX_BRANCHES = 200_000

#: Bisection steps for the largest feasible fuel: enough to halve any double interval to
#: adjacent floats (the loop ends there, usually after about 60).
_BISECTION_STEPS = 2100


def largest_feasible(
    branch_at: Callable[[float], Branch], alpha: float, distance: float
) -> FuelChoice:
    """The largest fuel that moves ``distance``; ``branch_at(U)`` is the branch holding U.

    The acceleration phase ends at t8(U) = c(U) + w U, which never falls as U grows (the
    delays only lengthen with the pulses), while t9 = 2 x_d / (alpha U) falls: the fuels that
    work form one interval from 0. Its end is bracketed by bisection over the branches (so the
    cost does not grow with how many there are), then found in closed form on the last branch
    that works: its feasibility limit, or its top when the next branch is already too long.
    """
    last = branch_at(0.0)  # the last branch known to hold a fuel that works
    if feasible_fuel_limit(last, alpha, distance) >= last.high:
        # w U^2 + c U <= 2 x_d / alpha with c > 0 fails at U = sqrt(2 x_d / (alpha w)).
        works, fails = last.high, math.sqrt(2.0 * distance / (alpha * last.width))
        for _ in range(_BISECTION_STEPS):
            middle = 0.5 * (works + fails)
            if not works < middle < fails:
                break
            branch = branch_at(middle)
            if fits(branch.c, branch.width, middle, alpha, distance):
                works, last = middle, branch
            else:
                fails = middle
    limit = feasible_fuel_limit(last, alpha, distance)
    if limit < last.high:
        return FuelChoice(limit, last, at_branch_top=False)
    return FuelChoice(last.high, last, at_branch_top=True)


def fastest_within(
    branches: Iterator[Branch], cap: float, alpha: float, distance: float
) -> FuelChoice | None:
    """The fuel U <= cap giving the shortest feasible move, over branches in ascending order.

    Candidates per branch: min(cap, branch top, feasibility limit). A branch top is a valid
    command (two pulses touch and merge), the limit of the branch from below. Feasibility
    limits shrink as the delays grow, so the walk stops at the first branch whose low end is
    already infeasible, or that starts above the cap; after MAX_BRANCHES it gives up.
    """
    best: FuelChoice | None = None
    best_time = math.inf
    for count, branch in enumerate(branches):
        if branch.low > cap:
            break
        if count == MAX_BRANCHES:
            raise PlanError("fuel", f"a budget of {cap:g} s spans more than {MAX_BRANCHES} "
                                    f"fuel branches (choices of the odd multiples, here "
                                    f"{branch.high - branch.low:.3g} s of fuel wide); give "
                                    f"the fuel exactly (fuel policy exact)")
        limit = feasible_fuel_limit(branch, alpha, distance)
        if limit < branch.low:
            break
        fuel = min(cap, branch.high, limit)
        if fuel <= 0.0:
            continue
        choice = FuelChoice(fuel, branch, at_branch_top=fuel == branch.high and fuel < limit)
        t = duration(branch, fuel, alpha, distance)
        if t < best_time:
            best, best_time = choice, t
    return best


def round_down(value: float, digits: int = 6) -> float:
    """``value`` truncated (toward zero) to ``digits`` significant digits, so that a printed
    limit never exceeds the true one."""
    if value <= 0.0 or not math.isfinite(value):
        return value
    quantum = 10.0 ** (math.floor(math.log10(value)) - digits + 1)
    if quantum == 0.0:  # a subnormal value: its quantum underflows (found by the fuzzer)
        return value
    return math.floor(value / quantum) * quantum


def infeasible_fuel_error(fuel: float, distance: float, best: FuelChoice) -> PlanError:
    """The PlanError for a fuel too large for the distance, stating the largest that works
    (``best``, e.g. from :func:`largest_feasible`), rounded down so the stated fuel works."""
    stated = f"{round_down(best.fuel):.6g} s"
    limit = f"just under {stated}" if best.at_branch_top else stated
    return PlanError(
        "fuel",
        f"{fuel:g} s is too much for a move of {abs(distance):g} (t9 < t8: the deceleration "
        f"would start before the acceleration ends); the largest fuel that works is {limit}",
    )
