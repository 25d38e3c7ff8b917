"""The sane range of every physical quantity cfstream takes from outside: stated once, here.

A value outside its range is refused where it enters (a config or job key at load time, a
command-line number at parse time) with one line naming the key path or the option, exit code
2, before anything is planned, allocated or enabled. Without a range a number typed one digit
too long reaches the arithmetic: ``v_max: 1e7`` once sized a 19.8 GB stop buffer, a payload of
1e100 kg broke the eigensolver, a mode of 5e-324 rad/s overflowed the planner.

The ranges are wide (a crane an order of magnitude beyond any built still fits) and chosen so
that everything computed from values inside them stays finite and small. The schemas turn
them into their fields' bounds (:meth:`Bounds.field`), so that docs/reference lists them; the
CLI checks its numbers with :meth:`Bounds.reason`; the simulation models check theirs too
(:class:`cfstream.sim.crane.CraneParams`). This module imports nothing: every layer uses it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class Bounds:
    """``low`` .. ``high`` (inclusive; ``low`` excluded when ``low_open``), in ``unit``; with
    ``zero``, 0 itself as well (a degenerate case the models treat exactly: an empty hook is a
    single pendulum), but not the values between 0 and ``low``, where they are ill-conditioned
    (a payload of 1e-300 kg made the mass matrix singular to the eigensolver)."""

    low: float
    high: float
    unit: str = ""
    low_open: bool = False
    zero: bool = False

    def field(self) -> dict[str, Any]:
        """The bounds as pydantic ``Field`` constraints (``gt``/``ge`` and ``le``; ``ge=0``
        with ``zero``: the gap above 0 is the model's own check, :meth:`reason`)."""
        if self.zero:
            return {"ge": 0.0, "le": self.high}
        return {"gt" if self.low_open else "ge": self.low, "le": self.high}

    def reason(self, value: float) -> str | None:
        """Why ``value`` is out of range (finite, in the range), or None when it is in it."""
        inside = (self.low < value if self.low_open else self.low <= value) and value <= self.high
        if math.isfinite(value) and (inside or (self.zero and value == 0.0)):
            return None
        low = "(" if self.low_open else "["
        unit = f" {self.unit}" if self.unit else ""
        either = "0 or " if self.zero else ""
        return f"must be {either}in {low}{self.low:g}, {self.high:g}]{unit}, got {value!r}"


#: Tick and sampling periods (s): Python's loop takes tens of microseconds per cycle.
PERIOD = Bounds(1e-4, 1.0, "s")
#: Velocity limits, velocity caps (m/s): the fastest trolleys run about 4 m/s.
SPEED = Bounds(1e-6, 20.0, "m/s")
#: Acceleration levels and limits (m/s^2): a crane's are below 1 g.
ACCEL = Bounds(1e-4, 100.0, "m/s^2")
#: Move distances, targets and positions (m), either sign: 100 km.
POSITION = Bounds(-1e5, 1e5, "m")
#: The on-time of an on-off command (s).
FUEL = Bounds(1e-9, 1e5, "s")
#: Mode frequencies (rad/s): a 98 km pendulum .. far above any stream's Nyquist frequency.
MODE = Bounds(1e-3, 1e6, "rad/s")
#: Mode frequencies given in Hz.
MODE_HZ = Bounds(1e-4, 1e5, "Hz")
#: Cable and rigging lengths (m).
LENGTH = Bounds(1e-2, 1e3, "m")
#: The rigging under the hook (m): 0 hangs the load at the hook (a single pendulum).
RIGGING = Bounds(LENGTH.low, LENGTH.high, "m", zero=True)
#: Hook masses (kg): 1 g .. 10 000 t.
MASS = Bounds(1e-3, 1e7, "kg")
#: Payload masses (kg): 0 is an empty hook (a single pendulum, one mode), else as MASS.
PAYLOAD = Bounds(MASS.low, MASS.high, "kg", zero=True)
#: Gravitational acceleration (m/s^2): the Moon's is 1.6, Jupiter's 25.
GRAVITY = Bounds(0.1, 100.0, "m/s^2")
#: Following-error limits (m).
FOLLOWING_ERROR = Bounds(0.0, 100.0, "m", low_open=True)
#: Sway tolerances (m): how far a load may swing at the start and the end of a move.
SWAY = Bounds(0.0, 10.0, "m", low_open=True)
#: Dwells at rest between a job's steps (s): a day (the tick count is bounded too).
DWELL = Bounds(0.0, 86_400.0, "s", low_open=True)
#: How long ``identify --excite`` records (s): an hour holds 57 swings of the longest cable
#: in range (1 km, 63 s a swing); the record is allocated for it before the move.
RECORD = Bounds(0.0, 3_600.0, "s", low_open=True)
#: Time constants and delays of a drive model (s).
DELAY = Bounds(0.0, 10.0, "s")
#: Timeouts and waits of a drive's protocol (s).
TIMEOUT = Bounds(0.0, 60.0, "s", low_open=True)
#: Most ticks a controlled stop from v_max at a_max may take, ceil(v_max / (a_max period)):
#: the loop allocates its records for them before the move (58 min at 35 ms, 10 s at 0.1 ms).
MAX_STOP_TICKS = 100_000
