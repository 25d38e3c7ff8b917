"""The paper's closed-form on-off commands: two modes (Eqs. (3)-(5), (8), (9), (13), (14)) and
the one-mode special case.

Two modes, w1 < w2, periods T1 > T2, fuel U (s of on-time), tau = U/8 the pulse width:

    t1 = 0        t2 = tau       t3 = (2m+1) T2/2   t4 = t3 + tau          # Eqs. (3), (8)
    t5 = (2n+1) T1/2             t6 = t5 + tau      t7 = t5 + t3  t8 = t7 + tau   # (4), (5)
    t9 = 2 x_d / (alpha U)       t(8+i) = t9 + t(i)                          # Eqs. (13), (14)

m and n are the smallest integers with no pulse overlap, Eq. (6) and t6 < t7, strictly:
tau < t3 and t3 + tau < t5. Solving those for U gives the admissible fuel of branch (m, n):

    max(4(2m-1) T2, 4(2n-1) T1 - 4(2m+1) T2)  <=  U  <  min(4(2m+1) T2, 4(2n+1) T1 - 4(2m+1) T2)

(the lower terms only for m >= 1, n >= 1: minimality). The paper prints this as Eq. (7),
U < 4(2n+1) T1 + 4(2m+1) T2, which does not follow from (6): it has the wrong sign on the T2
term and drops the bound from tau < t3. We use the derived range.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterator
from typing import NamedTuple

from cfstream.errors import PlanError
from cfstream.profiles.branches import (
    Branch,
    coast_start,
    fastest_within,
    fits,
    infeasible_fuel_error,
    largest_feasible,
    max_fuel,
)
from cfstream.profiles.onoff import MERGE_TOLERANCE, OnOffCommand
from cfstream.profiles.pulse_train import assemble, odd_multiple_delay
from cfstream.profiles.validate import (
    MIN_PULSE_FRACTION,
    half_periods,
    nonzero,
    positive,
    sorted_modes,
)

#: Pulse width per unit fuel: two modes use 8 pulses (4 accelerating), one mode 4 (2).
TWO_MODE_WIDTH = 1.0 / 8.0
ONE_MODE_WIDTH = 1.0 / 4.0


class ClosedFormCommand(NamedTuple):
    """A closed-form command with the choices behind it.

    ``multiples`` are the odd-multiple indices: (m, n) for two modes (t3 = (2m+1) T2/2,
    t5 = (2n+1) T1/2), (n,) for one mode. ``modes`` are the design modes (rad/s, ascending).

    A NamedTuple rather than a frozen dataclass, as cfstream.profiles.pulse_train.Factor is: as
    immutable, and a third of the cost to build (every closed-form plan builds one).
    """

    command: OnOffCommand
    fuel: float
    multiples: tuple[int, ...]
    modes: tuple[float, ...]
    delays: tuple[float, ...]


def _smallest_odd_multiple_above(half_period: float, bound: float) -> int:
    """Smallest k >= 0 with (2k+1) * half_period > bound (strictly)."""
    return max(0, math.floor(half_periods(bound, half_period) / 2.0 - 0.5) + 1)


def two_mode_multiples(w1: float, w2: float, fuel: float) -> tuple[int, int]:
    """(m, n) of Eqs. (3), (4): the smallest satisfying Eq. (6) and t6 < t7 strictly."""
    half1, half2 = math.pi / w1, math.pi / w2
    tau = fuel * TWO_MODE_WIDTH
    m = _smallest_odd_multiple_above(half2, tau)
    n = _smallest_odd_multiple_above(half1, (2 * m + 1) * half2 + tau)
    return m, n


def two_mode_fuel_range(w1: float, w2: float, m: int, n: int) -> tuple[float, float]:
    """Admissible fuel [low, high) of branch (m, n), derived from Eq. (6) (see module doc).

    The interval is empty (low >= high) when no fuel leads to this (m, n).
    """
    T1, T2 = 2.0 * math.pi / w1, 2.0 * math.pi / w2
    high = min(4 * (2 * m + 1) * T2, 4 * (2 * n + 1) * T1 - 4 * (2 * m + 1) * T2)
    low = 0.0
    if m >= 1:
        low = max(low, 4 * (2 * m - 1) * T2)
    if n >= 1:
        low = max(low, 4 * (2 * n - 1) * T1 - 4 * (2 * m + 1) * T2)
    return low, high


def _two_mode_delays(w1: float, w2: float, m: int, n: int) -> tuple[float, float]:
    return odd_multiple_delay(w2, m), odd_multiple_delay(w1, n)  # t3, t5: Eqs. (3), (4)


#: The levels after the 16 switches of Eqs. (8), (14) per direction of the move: four
#: accelerating pulses, then four decelerating ones.
_TWO_MODE_LEVELS = {1: (1, 0) * 4 + (-1, 0) * 4, -1: (-1, 0) * 4 + (1, 0) * 4}


def two_mode_command(
    delays: tuple[float, float], fuel: float, alpha: float, distance: float
) -> OnOffCommand:
    """The command of Eqs. (8), (13), (14) for ``delays`` (t3, t5), as
    profiles.pulse_train.assemble builds it for two delays, with the 16 switch times written
    out as the paper writes them (t1 .. t8, then t9 + t1 .. t9 + t8) when no two pulses come
    near the merge tolerance of each other: then each pulse is one switch on and one off, and
    nothing merges. Touching pulses, and moves assemble refuses, go to assemble.

    Written out because every two-mode plan builds one and the plan is benchmarked against a
    numerical optimizer (bench/bench_profiles.py): this takes under half of assemble's time
    (2 against 5.6 us here). The floats are assemble's own (each pulse ends at its start +
    tau), bit for bit (tests/test_profiles_two_mode.py).
    """
    t3, t5 = delays
    tau = fuel * TWO_MODE_WIDTH
    t7 = t3 + t5  # Eq. (5)
    t9 = coast_start(fuel, alpha, abs(distance))  # Eq. (13)
    s6, s7, s8 = t9 + t3, t9 + t5, t9 + t7  # Eq. (14): the other decelerating starts
    end = s8 + tau
    tol = MERGE_TOLERANCE * max(end, 1.0)
    # The gaps between pulses: t3 - tau (twice), t5 - t3 - tau, and t9 - t8 between the trains.
    # The decelerating train repeats the first three, off by a few ulp of t9: far below the
    # tolerance, so twice it covers them.
    if not (t3 - tau > 2.0 * tol and t5 - (t3 + tau) > 2.0 * tol and t9 - (t7 + tau) > tol
            and math.isfinite(end) and tau >= MIN_PULSE_FRACTION * end):
        return assemble(delays, TWO_MODE_WIDTH, fuel, alpha, distance)
    times = (0.0, tau, t3, t3 + tau, t5, t5 + tau, t7, t7 + tau,
             t9, t9 + tau, s6, s6 + tau, s7, s7 + tau, s8, end)
    return OnOffCommand(times, _TWO_MODE_LEVELS[1 if distance > 0 else -1], float(alpha))


def two_mode_branch(w1: float, w2: float, fuel: float) -> Branch:
    """The branch (m, n) holding ``fuel``, with its admissible fuel range."""
    m, n = two_mode_multiples(w1, w2, fuel)
    low, high = two_mode_fuel_range(w1, w2, m, n)
    return Branch(low, high, sum(_two_mode_delays(w1, w2, m, n)), TWO_MODE_WIDTH, (m, n))


def two_mode_branches(w1: float, w2: float) -> Iterator[Branch]:
    """The branches (m, n) in ascending fuel order, starting at U = 0 (unbounded iterator)."""
    fuel = 0.0
    while True:
        branch = two_mode_branch(w1, w2, fuel)
        if branch.high <= fuel:  # the range and the multiples round differently at a boundary
            fuel = math.nextafter(fuel, math.inf)
            continue
        # Built directly: dataclasses.replace costs three times as much, and a budget plan
        # walks one branch per choice of (m, n) below its cap.
        yield Branch(max(branch.low, fuel), branch.high, branch.c, branch.width, branch.key)
        fuel = branch.high


def closed_form_two_mode(
    w1: float, w2: float, fuel: float, alpha: float, distance: float
) -> ClosedFormCommand:
    """The seed's two-mode zero-vibration command using exactly ``fuel`` seconds of on-time.

    Modes are sorted; ``distance < 0`` gives the mirrored move.

    >>> cf = closed_form_two_mode(math.sqrt(2), 4.4 * math.sqrt(2), 5.0, 0.5, 20.0)
    >>> cf.multiples, round(cf.command.duration, 2)
    ((1, 0), 20.36)
    """
    w1, w2 = sorted_modes([w1, w2])
    fuel, alpha = positive("fuel", fuel), positive("alpha", alpha)
    distance = nonzero("distance", distance)
    # No rest-to-rest on-off command uses more than 2 sqrt(x_d / alpha) (bang-coast-bang's).
    too_much = fuel >= max_fuel(alpha, abs(distance))
    m, n = (0, 0) if too_much else two_mode_multiples(w1, w2, fuel)
    delays = _two_mode_delays(w1, w2, m, n)
    if too_much or not fits(sum(delays), TWO_MODE_WIDTH, fuel, alpha, abs(distance)):
        best = largest_feasible(lambda u: two_mode_branch(w1, w2, u), alpha, abs(distance))
        raise infeasible_fuel_error(fuel, distance, best)
    command = two_mode_command(delays, fuel, alpha, distance)
    return ClosedFormCommand(command, fuel, (m, n), (w1, w2), delays)


def fastest_two_mode(
    w1: float, w2: float, fuel_cap: float, alpha: float, distance: float
) -> ClosedFormCommand:
    """The fastest two-mode command with fuel U' <= ``fuel_cap`` (the ``budget`` policy).

    Within a branch the duration falls with U, so the optimum is the cap, a branch top below
    it, or a branch's feasibility limit (profiles.branches). At a branch top two pulses touch.
    """
    w1, w2 = sorted_modes([w1, w2])
    fuel_cap, alpha = positive("fuel", fuel_cap), positive("alpha", alpha)
    distance = nonzero("distance", distance)
    best = fastest_within(two_mode_branches(w1, w2), fuel_cap, alpha, abs(distance))
    if best is None:
        raise PlanError("fuel", f"no fuel up to {fuel_cap:g} s moves {abs(distance):g}")
    m, n = best.branch.key
    delays = _two_mode_delays(w1, w2, m, n)
    command = two_mode_command(delays, best.fuel, alpha, distance)
    return ClosedFormCommand(command, best.fuel, (m, n), (w1, w2), delays)


# -- one mode ---------------------------------------------------------------------------------


def _single_mode_branch(w: float, n: int) -> Branch:
    """Branch n of the one-mode command: (2n-1) T/2 <= U/4 < (2n+1) T/2."""
    period = 2.0 * math.pi / w
    low = 0.0 if n == 0 else 2 * (2 * n - 1) * period
    return Branch(low, 2 * (2 * n + 1) * period, (2 * n + 1) * period / 2, ONE_MODE_WIDTH, (n,))


def single_mode_branch(w: float, fuel: float) -> Branch:
    """The one-mode branch holding ``fuel``."""
    return _single_mode_branch(w, _smallest_odd_multiple_above(math.pi / w, fuel * ONE_MODE_WIDTH))


def single_mode_branches(w: float) -> Iterator[Branch]:
    """The one-mode branches n = 0, 1, 2, ... in ascending fuel order (unbounded iterator)."""
    return (_single_mode_branch(w, n) for n in itertools.count())


def closed_form_single_mode(
    w: float, fuel: float, alpha: float, distance: float, *, budget: bool = False
) -> ClosedFormCommand:
    """One mode: two accelerating pulses of width U/4, the second at (2n+1) T/2, n smallest
    with no overlap; the same mirrored for deceleration. ``budget`` picks the fastest U' <= U.
    """
    (w,) = sorted_modes([w])
    fuel, alpha = positive("fuel", fuel), positive("alpha", alpha)
    distance = nonzero("distance", distance)
    if budget:
        best = fastest_within(single_mode_branches(w), fuel, alpha, abs(distance))
        if best is None:
            raise PlanError("fuel", f"no fuel up to {fuel:g} s moves {abs(distance):g}")
        fuel, (n,) = best.fuel, best.branch.key
    else:
        n = _smallest_odd_multiple_above(math.pi / w, fuel * ONE_MODE_WIDTH)
    delays = (odd_multiple_delay(w, n),)
    if not budget and not fits(delays[0], ONE_MODE_WIDTH, fuel, alpha, abs(distance)):
        best = largest_feasible(lambda u: single_mode_branch(w, u), alpha, abs(distance))
        raise infeasible_fuel_error(fuel, distance, best)
    command = assemble(delays, ONE_MODE_WIDTH, fuel, alpha, distance)
    return ClosedFormCommand(command, fuel, (n,), (w,), delays)
