"""Argument checks shared by the command builders: one place that words the errors."""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from typing import Any

from cfstream.bounds import Bounds
from cfstream.errors import PlanError


def finite_real(value: Any) -> float | None:
    """``value`` as a float when it is a finite real number (a bool is not one), else None;
    an integer too large for a float is not finite (float() of it would raise)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    try:
        number = float(value)
    except OverflowError:
        return None
    return number if math.isfinite(number) else None


def positive(name: str, value: float) -> float:
    """Return ``value`` as float if finite and > 0, else raise PlanError naming ``name``."""
    value = float(value)
    if not math.isfinite(value) or value <= 0.0:
        raise PlanError(name, f"must be a positive finite number, got {value!r}")
    return value


def within(name: str, value: float, bounds: Bounds) -> float:
    """``value`` if within its sane range (cfstream.bounds), as a config's or job's key must
    be; else the PlanError naming ``name`` (a command-line option)."""
    if (reason := bounds.reason(value)) is not None:
        raise PlanError(name, reason)
    return value


def nonzero(name: str, value: float) -> float:
    """Return ``value`` as float if finite and non-zero (a move distance, either sign)."""
    value = float(value)
    if not math.isfinite(value) or value == 0.0:
        raise PlanError(name, f"must be a finite non-zero number, got {value!r}")
    return value


def half_periods(span: float, half_period: float) -> float:
    """How many half periods ``span`` (s) holds: where an odd multiple is sought. A mode so
    fast that the count overflows is refused naming the modes (no delay can be placed)."""
    count = span / half_period
    if not math.isfinite(count):
        raise PlanError("modes", f"a mode with half period {half_period:.3g} s is too fast for "
                                 f"pulses of {span:.3g} s: the odd multiple overflows")
    return count


def sorted_modes(modes: Sequence[float], name: str = "modes") -> tuple[float, ...]:
    """Positive, distinct mode frequencies (rad/s), sorted ascending."""
    if len(modes) == 0:
        raise PlanError(name, "at least one mode is needed")
    values = sorted([positive(name, w) for w in modes])
    if not math.isfinite(values[-1] / values[0]):  # 5e-324 and 2.61 once overflowed the search
        raise PlanError(name, f"{values[0]:g} and {values[-1]:g} rad/s are too far apart: their "
                              "ratio overflows")
    for low, high in itertools.pairwise(values):
        if math.isclose(low, high, rel_tol=1e-9):
            raise PlanError(name, f"modes must be distinct, got {low:g} twice")
    return tuple(values)


#: The shortest pulse the builders place, relative to the command's duration. A switch time
#: carries 16 significant digits, so a pulse of width w in a command of duration D has its
#: width, and the velocity it adds, uncertain by about 1e-16 D / w: 1e-7 here, worse below.
MIN_PULSE_FRACTION = 1e-9


def finite_duration(end: float) -> float:
    """``end`` (s), a command's last switch or its deceleration start t9 = 2 x_d / (alpha U),
    if finite; else the PlanError naming the distance (what makes it overflow)."""
    if not math.isfinite(end):
        raise PlanError("distance", "too long for this fuel and acceleration: the deceleration "
                                    "start t9 = 2 x_d / (accel U) overflows")
    return end


def resolvable(width: float, end: float, delays: float = 0.0) -> None:
    """Refuse a command whose last switch ``end`` (s) overflows, or whose pulses of ``width``
    (s) are too short to place within it (MIN_PULSE_FRACTION), naming the parameter to
    change and the remedies that help. Where t9 = 2 x_d / (alpha U) makes the command long,
    more fuel, more acceleration or a shorter distance shorten it. Where the modes' delays
    (``delays``, s, the accelerating train's last start) make it long instead (t9 at its
    least, ``delays``: the decelerating train follows at once), the distance is too short:
    such a move uses at most 2 sqrt(x_d / alpha) of fuel, so a longer distance or less
    acceleration widens the pulses (more fuel cannot be used, and the remedies above made a
    1e-9 m move worse)."""
    if width >= MIN_PULSE_FRACTION * finite_duration(end):
        return
    t9 = end - delays - width  # the decelerating train starts right after the accelerating one
    remedy = ("give a longer distance or less acceleration (the modes' delays set its length)"
              if delays > 0.0 and t9 <= delays * (1.0 + 1e-6)
              else "give more fuel, more acceleration or a shorter distance")
    raise PlanError("fuel", f"pulses of {width:.3g} s cannot be placed in a {end:.3g} s "
                            f"command (shorter than {MIN_PULSE_FRACTION:g} of it); {remedy}")


#: A robust mode matches a design mode within this relative difference, 0.1 %: a mode is
#: named by the digits an engineer quotes (1.4515 for the crane's 1.45152761), not only by the
#: 6 the plan table prints; two design modes that close are refused as ambiguous unless exact.
ROBUST_MATCH = 1e-3


def design_mode(w: float, modes: Sequence[float]) -> int:
    """The index of the design mode the robust mode ``w`` names: the equal one, else the one
    within :data:`ROBUST_MATCH` (PlanError naming ``robust`` when none or several)."""
    w = positive("robust", w)
    matches = [i for i, m in enumerate(modes) if m == w] or [
        i for i, m in enumerate(modes) if math.isclose(w, m, rel_tol=ROBUST_MATCH)]
    if len(matches) > 1:
        raise PlanError("robust", f"{w:.10g} rad/s matches {len(matches)} design modes "
                                    f"({', '.join(f'{modes[i]:.10g}' for i in matches)}); "
                                    f"give it exactly")
    if not matches:
        raise PlanError("robust", f"{w:g} rad/s is not one of the design modes "
                                    f"({', '.join(f'{m:.6g}' for m in modes)})")
    return matches[0]


def robust_indices(modes: tuple[float, ...], robust: Sequence[float]) -> set[int]:
    """The indices in ``modes`` of the modes named in ``robust`` (:func:`design_mode`)."""
    return {design_mode(w, modes) for w in robust}
