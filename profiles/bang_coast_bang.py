"""The bang-coast-bang baseline, Eq. (15) of the paper."""

from __future__ import annotations

from cfstream.errors import PlanError
from cfstream.profiles.branches import coast_start, max_fuel
from cfstream.profiles.onoff import MERGE_TOLERANCE, OnOffCommand
from cfstream.profiles.validate import nonzero, positive, resolvable


def bang_coast_bang(fuel: float, alpha: float, distance: float) -> OnOffCommand:
    """Accelerate for U/2, coast, decelerate for U/2: the fastest rest-to-rest on-off command
    using fuel U, blind to vibration.

    The deceleration starts at t3 = 2 x_d / (alpha U) (Eq. (15)); the move is infeasible when
    that is before U/2 (the fuel exceeds what the distance allows: U > 2 sqrt(x_d / alpha)).

    >>> c = bang_coast_bang(2.0, 0.5, 10.0)
    >>> c.switch_times, c.levels
    ((0.0, 1.0, 20.0, 21.0), (1, 0, -1, 0))
    """
    fuel, alpha = positive("fuel", fuel), positive("alpha", alpha)
    distance = nonzero("distance", distance)
    half = fuel / 2.0
    t3 = coast_start(fuel, alpha, abs(distance))  # Eq. (15): the same t = 2 x_d / (alpha U)
    if half - t3 <= MERGE_TOLERANCE * half:  # at the limit U = 2 sqrt(x_d/alpha): no coast
        t3 = max(t3, half)
    if t3 < half:
        u_max = max_fuel(alpha, abs(distance))
        raise PlanError(
            "fuel",
            f"{fuel:g} s is too much for a {abs(distance):g} move at alpha {alpha:g}: "
            f"the largest fuel that works is {u_max:.6g} s",
        )
    resolvable(half, t3 + half)
    command = OnOffCommand.from_pulses([0.0, t3], [half, half], [1, -1], alpha)
    return command if distance > 0 else command.mirrored()
