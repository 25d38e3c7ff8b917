"""The watchdog: keeps every setpoint inside its axis's limits and stops a move that goes wrong.

A plain object the loop calls; it owns no thread and no clock, so it is tested alone.

- Before motion, :meth:`Watchdog.check_plan` checks the whole setpoint sequence of an axis,
  |v_k| <= v_max and |v_k - v_{k-1}| / Ts <= a_max (from rest and back to rest), and refuses
  the job with a PlanError naming the limit's key path (exit 2, nothing moves).
- Each cycle it checks the setpoint again before it leaves (a corrupted or non-finite value is
  never sent), the missed deadlines in a sliding window, the drive's fault flag, whether
  feedback arrived, and the following error. Each check returns a trip reason or None.
- After a trip :meth:`Watchdog.stop_setpoint` gives the controlled stop: the velocity ramps to
  zero at a_max, one step of a_max Ts per cycle, on the same tick schedule.

The limit checks allow ``LIMIT_TOLERANCE`` (relative) above a limit: the sampled setpoints are
differences of exactly evaluated positions, and a plateau at v_max comes out as v_max plus a
few ulps. 1e-9 of 0.339 m/s is 0.3 nm/s, far below anything a drive resolves.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from cfstream.drivers.base import Feedback
from cfstream.errors import PlanError
from cfstream.streamer.config import AxisConfig, WatchdogLimits

#: Relative slack on |v| <= v_max and |dv| <= a_max Ts (rounding of exact evaluation only).
LIMIT_TOLERANCE = 1e-9


@dataclass(frozen=True)
class AxisLimits:
    """The limits the watchdog enforces on one axis (SI units), from its config."""

    name: str
    v_max: float
    a_max: float
    following_error: float
    key: str  # key path of the axis in the config, named by refusals

    @classmethod
    def of(cls, axis: AxisConfig) -> AxisLimits:
        return cls(axis.name, axis.v_max, axis.a_max, axis.following_error,
                   axis.key or f"axes.{axis.name}")


class Watchdog:
    """Limit, timing and feedback supervision of one move (one entry per streamed axis)."""

    def __init__(self, axes: Sequence[AxisLimits], limits: WatchdogLimits,
                 period: float) -> None:
        self.axes = tuple(axes)
        self.limits = limits
        self.period = float(period)
        scale = 1.0 + LIMIT_TOLERANCE
        self._v_bound = [a.v_max * scale for a in self.axes]
        self._dv_bound = [a.a_max * self.period * scale for a in self.axes]
        self._stop_step = [a.a_max * self.period for a in self.axes]
        self._missed: deque[int] = deque(maxlen=limits.missed_limit + 1)
        self._no_feedback = [0] * len(self.axes)

    # -- before motion ------------------------------------------------------------------------

    def check_plan(self, index: int, setpoints: np.ndarray) -> None:
        """Refuse (PlanError naming the limit) a sequence that breaks axis ``index``'s limits."""
        axis = self.axes[index]
        v = np.asarray(setpoints, dtype=float)
        bad = np.flatnonzero(~np.isfinite(v))
        if bad.size:
            raise PlanError(f"{axis.key}.limits.v_max",
                            f"setpoint {bad[0]} is not finite; nothing moved")
        over = np.flatnonzero(np.abs(v) > self._v_bound[index])
        if over.size:
            k = int(over[0])
            raise PlanError(f"{axis.key}.limits.v_max",
                            f"setpoint {k} (t = {k * self.period:.3f} s) is {v[k]:.6g} m/s, "
                            f"beyond v_max = {axis.v_max:g} m/s; nothing moved")
        steps = np.abs(np.diff(v, prepend=0.0, append=0.0))
        over = np.flatnonzero(steps > self._dv_bound[index])
        if over.size:
            k = int(over[0])
            raise PlanError(f"{axis.key}.limits.a_max",
                            f"setpoint {k} (t = {k * self.period:.3f} s) changes by "
                            f"{steps[k] / self.period:.6g} m/s^2, beyond a_max = "
                            f"{axis.a_max:g} m/s^2; nothing moved")

    # -- every cycle --------------------------------------------------------------------------

    def check_setpoint(self, index: int, velocity: float, previous: float,
                       ticks: int) -> str | None:
        """The reason not to send ``velocity`` after ``previous`` sent ``ticks`` ticks ago."""
        if not math.isfinite(velocity):
            return f"axis {self.axes[index].name}: setpoint {velocity!r} is not finite"
        if abs(velocity) > self._v_bound[index]:
            return (f"axis {self.axes[index].name}: setpoint {velocity:.6g} m/s beyond "
                    f"v_max {self.axes[index].v_max:g}")
        if abs(velocity - previous) > self._dv_bound[index] * ticks:
            return (f"axis {self.axes[index].name}: setpoint step "
                    f"{abs(velocity - previous) / (self.period * ticks):.6g} m/s^2 beyond "
                    f"a_max {self.axes[index].a_max:g}")
        return None

    def check_ticks(self, k: int, skipped: int) -> str | None:
        """Record ``skipped`` (> 0) missed ticks before k; a reason once too many fall in the
        window. The loop calls it only for a cycle that skipped ticks."""
        limit = self.limits.missed_limit
        self._missed.extend(range(max(k - skipped, k - limit - 1), k))
        if len(self._missed) > limit and k - self._missed[0] <= self.limits.missed_window:
            return (f"{len(self._missed)} deadlines missed within "
                    f"{self.limits.missed_window} ticks (limit {limit})")
        return None

    def check_feedback(self, index: int, feedback: Feedback | None, fault: str | None,
                       commanded_position: float) -> str | None:
        """A reason to stop from the drive's fault, missing feedback or the following error."""
        axis = self.axes[index]
        if fault is not None:
            return f"axis {axis.name}: drive fault: {fault}"
        if feedback is None:
            self._no_feedback[index] += 1
            if self._no_feedback[index] >= self.limits.feedback_timeout:
                return f"axis {axis.name}: no feedback for {self._no_feedback[index]} ticks"
            return None
        self._no_feedback[index] = 0
        error = feedback.position - commanded_position
        if not abs(error) <= axis.following_error:  # also catches a NaN position
            return (f"axis {axis.name}: following error {error:+.4g} m beyond "
                    f"{axis.following_error:g} m")
        return None

    # -- controlled stop ----------------------------------------------------------------------

    def stop_setpoint(self, index: int, previous: float) -> float:
        """The next setpoint of the controlled stop: one a_max Ts step toward zero."""
        step = self._stop_step[index]
        if abs(previous) <= step:
            return 0.0
        return previous - math.copysign(step, previous)
