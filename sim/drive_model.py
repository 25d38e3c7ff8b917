"""The drive between velocity setpoints and the trolley: a velocity loop with an acceleration
limit, optional first-order lag and optional dead time.

With ``lag = 0`` the loop is an ideal rate-limited follower: it accelerates at +-accel_limit
until the velocity equals the setpoint, then holds it. With ``lag > 0`` it asks for
(setpoint - v) / lag, clipped to the limit: saturated at +-accel_limit while
|setpoint - v| > accel_limit * lag, then an exponential approach. ``dead_time`` delays every
setpoint. Either way the trolley acceleration over one held setpoint is a short list of
segments a(tau) = accel + decay_accel * exp(-tau / lag), each closed form, split exactly where
the loop switches (saturation ends, the setpoint is reached, a delayed setpoint arrives).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple, overload

import numpy as np

from cfstream.errors import ModelError
from cfstream.sim.modal import Real

#: A switch closer than this (relative to the step) to the end of the step is at its end:
#: it keeps rounding from creating zero-length segments.
SWITCH_TOLERANCE = 1e-12
#: Shorter lags than this are numerically an ideal follower: say lag 0.
MIN_LAG = 1e-6


@dataclass(frozen=True)
class DriveModel:
    """The drive's velocity loop (SI units)."""

    accel_limit: float  # m/s^2: the velocity loop never accelerates harder
    lag: float = 0.0  # s, first-order velocity-loop time constant; 0 = ideal rate-limited follower
    dead_time: float = 0.0  # s, transport delay of the setpoint

    def __post_init__(self) -> None:
        if not (math.isfinite(self.accel_limit) and self.accel_limit > 0.0):
            raise ModelError("accel_limit", f"must be a positive finite number, "
                                            f"got {self.accel_limit!r}")
        for name in ("lag", "dead_time"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ModelError(name, f"must be a finite number >= 0, got {value!r}")
        if 0.0 < self.lag < MIN_LAG:
            raise ModelError("lag", f"must be 0 (an ideal follower) or at least {MIN_LAG:g} s, "
                                    f"got {self.lag!r}")

    @property
    def decay_rate(self) -> float:
        """r = 1 / lag (1/s), 0 for the ideal follower (no exponential segments)."""
        return 1.0 / self.lag if self.lag > 0.0 else 0.0


class Segment(NamedTuple):
    """A stretch of trolley acceleration a(tau) = accel + decay_accel * exp(-tau / lag),
    starting at time ``start`` from trolley ``position`` and ``velocity``. (A NamedTuple:
    the plant builds one or two every period, and a tuple is built three times faster than a
    frozen dataclass.)"""

    duration: float
    accel: float
    decay_accel: float
    start: float
    position: float
    velocity: float


@overload
def rigid_motion(x: float, v: float, h: float, accel: float, decay_accel: float, lag: float,
                 expm1: Callable[[float], float] = ...) -> tuple[float, float]: ...
@overload
def rigid_motion(x: np.ndarray, v: np.ndarray, h: Real, accel: Real, decay_accel: Real,
                 lag: float, expm1: Callable[[Real], Real] = ...
                 ) -> tuple[np.ndarray, np.ndarray]: ...
def rigid_motion(x: Real, v: Real, h: Real, accel: Real, decay_accel: Real, lag: float,
                 expm1: Callable[[Any], Real] = math.expm1) -> tuple[Real, Real]:
    """Trolley (x, v) after h s of a(tau) = accel + decay_accel exp(-tau/lag), closed form;
    elementwise on floats or (with ``expm1=np.expm1``) arrays."""
    x_new = x + v * h + 0.5 * accel * h * h
    v_new = v + accel * h
    if lag > 0.0:
        gained = -lag * expm1(-h / lag)  # integral of exp(-tau/lag) over [0, h]
        x_new = x_new + decay_accel * lag * (h - gained)
        v_new = v_new + decay_accel * gained
    return x_new, v_new


class DriveLoop:
    """The drive's state (trolley position and velocity, delayed setpoints), advanced one held
    setpoint at a time; each advance returns the acceleration segments it applied."""

    def __init__(self, model: DriveModel, *, position: float = 0.0) -> None:
        self.model = model
        self.position = float(position)
        self.velocity = 0.0
        self.time = 0.0
        self._clock = 0.0  # start of the next segment while following
        self._active = 0.0  # the setpoint the loop is following now (after the dead time)
        self._pending: deque[tuple[float, float]] = deque()  # (arrival time, setpoint)

    @property
    def acceleration(self) -> float:
        """The loop's acceleration right now (m/s^2): what it would apply next."""
        error = self._active - self.velocity
        limit = self.model.accel_limit
        if self.model.lag > 0.0:
            return max(-limit, min(limit, error / self.model.lag))
        return 0.0 if error == 0.0 else math.copysign(limit, error)

    @property
    def settled(self) -> bool:
        """Every delayed setpoint equal to the active one and the loop out of saturation: from
        now on, holding the setpoint, the acceleration is 0 (ideal follower) or a pure
        exponential decay."""
        error = abs(self._active - self.velocity)
        return (all(v == self._active for _, v in self._pending)
                and error <= self.model.accel_limit * self.model.lag)

    def advance(self, setpoint: float, dt: float) -> list[Segment]:
        """Hold ``setpoint`` for ``dt`` seconds; return the segments applied, in order."""
        if self.model.dead_time > 0.0:
            self._pending.append((self.time + self.model.dead_time, float(setpoint)))
        else:
            self._active = float(setpoint)
        start = self.time
        end = start + dt
        segments: list[Segment] = []
        while True:
            arrival = self._pending[0][0] if self._pending else math.inf
            stop = min(arrival, end)
            # A whole period with no arrival in it lasts dt exactly, not (t + dt) - t: the
            # stepper caches its per-period rotations by duration, and this keeps them hit.
            h = dt if stop == end and self.time == start else stop - self.time
            if h > SWITCH_TOLERANCE * dt:
                self._clock = self.time
                self._follow(h, segments)
            self.time = stop
            if arrival > end:
                self.time = end
                return segments
            self._active = self._pending.popleft()[1]

    def _follow(self, h: float, out: list[Segment]) -> None:
        """Follow the active setpoint for ``h`` seconds, appending the segments."""
        limit, lag = self.model.accel_limit, self.model.lag
        while h > 0.0:
            error = self._active - self.velocity
            if error == 0.0:
                self._apply(h, 0.0, 0.0, out)
                return
            # Saturated until |error| falls to limit * lag (to zero for the ideal follower).
            saturated_time = (abs(error) - limit * lag) / limit
            if saturated_time > SWITCH_TOLERANCE * h:
                accel = math.copysign(limit, error)
                if saturated_time >= h * (1.0 - SWITCH_TOLERANCE):
                    self._apply(h, accel, 0.0, out)
                    return
                self._apply(saturated_time, accel, 0.0, out)
                h -= saturated_time
                if lag == 0.0:
                    self.velocity = self._active  # reached exactly (no rounding residue)
                continue
            if lag == 0.0:
                self.velocity = self._active
                continue
            self._apply(h, 0.0, error / lag, out)
            return

    def _apply(self, h: float, accel: float, decay_accel: float, out: list[Segment]) -> None:
        out.append(Segment(h, accel, decay_accel, self._clock, self.position, self.velocity))
        self.position, self.velocity = rigid_motion(self.position, self.velocity, h, accel,
                                                    decay_accel, self.model.lag)
        self._clock += h
