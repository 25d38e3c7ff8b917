"""What happened in every cycle of a move, recorded in place, and its CSV log.

The arrays are allocated before the move; the loop only stores numbers into them. Row c is
executed cycle c: its tick k, the deadline (planned send time) and the wake-up (actual send
time, the setpoint follows within microseconds), the feedback read at the start of the cycle
(the state after the previous setpoint was held) and the setpoint sent in it (empty in the
final cycle, which only reads the feedback at rest).
"""

from __future__ import annotations

import array
import csv
import math
from collections.abc import Sequence

import numpy as np

from cfstream.drivers.base import Feedback
from cfstream.streamer.loop.scheduler import Schedule

_FIELDS = ("v_cmd", "position", "velocity", "deflection")
#: |velocity| (m/s) at or below which an axis counts as at rest at the end of a move.
REST_VELOCITY = 1e-3


class CycleRecord:
    """Per-cycle setpoints and feedback of every axis of one move."""

    def __init__(self, axes: Sequence[str], capacity: int, schedule: Schedule) -> None:
        self.axes = tuple(axes)
        self.schedule = schedule
        width = len(self.axes)
        # Row-major (cycle, axis) float buffers that the loop stores into (a plain array.array
        # store, like the schedule's, see streamer.loop.scheduler); the attributes of the same
        # names are (capacity, axes) numpy views of them for the analysis afterwards.
        self._width = width
        buffers = [array.array("d", [math.nan]) * (capacity * width) for _ in _FIELDS]
        self._v_cmd, self._position, self._velocity, self._deflection = buffers
        views = [np.frombuffer(b, dtype=float).reshape(capacity, width) for b in buffers]
        self.v_cmd, self.position, self.velocity, self.deflection = views

    def feedback(self, c: int, i: int, feedback: Feedback | None) -> None:
        """Store axis i's feedback of cycle c (left NaN when none arrived)."""
        if feedback is not None:
            at = c * self._width + i
            self._position[at] = feedback.position
            self._velocity[at] = feedback.velocity
            if feedback.deflection is not None:
                self._deflection[at] = feedback.deflection

    def command(self, c: int, i: int, velocity: float) -> None:
        """Store the setpoint axis i was sent in cycle c."""
        self._v_cmd[c * self._width + i] = velocity

    def state(self, c: int, i: int) -> tuple[float, float, float | None]:
        """(position, velocity, deflection or None) of axis i in cycle c."""
        deflection = float(self.deflection[c, i])
        return (float(self.position[c, i]), float(self.velocity[c, i]),
                None if math.isnan(deflection) else deflection)

    def at_rest(self, c: int) -> bool:
        """Whether every axis reported |velocity| <= REST_VELOCITY in cycle c."""
        return bool(np.all(np.abs(self.velocity[c]) <= REST_VELOCITY))

    @property
    def cycles(self) -> int:
        return self.schedule.cycles

    def last_position(self, i: int) -> tuple[float, int] | None:
        """(position, cycle) of the last position axis i reported; None if it never did."""
        reported = np.flatnonzero(~np.isnan(self.position[: self.cycles, i]))
        if not reported.size:
            return None
        c = int(reported[-1])
        return float(self.position[c, i]), c

    def max_deflection(self, i: int) -> float | None:
        """The largest |deflection| axis i reported, None without a sway sensor."""
        values = self.deflection[: self.cycles, i]
        values = values[~np.isnan(values)]
        return float(np.abs(values).max()) if values.size else None


def write_cycle_log(path: str, record: CycleRecord) -> None:
    """Write ``record`` as CSV: k, t, planned_send, actual_send (s from the start) and per
    axis v_cmd, position, velocity, deflection (prefixed ``axis.`` when there are several)."""
    schedule = record.schedule
    n = record.cycles
    period_s = schedule.period_ns / 1e9
    names = [field if len(record.axes) == 1 else f"{axis}.{field}"
             for axis in record.axes for field in _FIELDS]
    columns = [getattr(record, field) for field in _FIELDS]
    with open(path, "w", newline="", encoding="utf-8") as stream:
        writer = csv.writer(stream)
        writer.writerow(["k", "t", "planned_send", "actual_send", *names])
        for c in range(n):
            k = int(schedule.tick[c])
            row = [k, repr(k * period_s), repr(k * schedule.period_ns / 1e9),
                   repr((int(schedule.wake_ns[c]) - schedule.t0_ns) / 1e9)]
            for i in range(len(record.axes)):
                row += [_cell(column[c, i]) for column in columns]
            writer.writerow(row)


def _cell(value: float) -> str:
    return "" if math.isnan(value) else repr(float(value))
