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
import io
import math
from collections.abc import Sequence
from typing import TextIO

import numpy as np

from cfstream.drivers.base import Feedback
from cfstream.outfile import open_output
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

    def state(self, c: int, i: int) -> tuple[float, float, float | None, float]:
        """(position, velocity, deflection or None, setpoint) of axis i in cycle c."""
        deflection = float(self.deflection[c, i])
        return (float(self.position[c, i]), float(self.velocity[c, i]),
                None if math.isnan(deflection) else deflection, float(self.v_cmd[c, i]))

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
    write_cycle_logs(path, [("", record)], record.axes)


def write_cycle_logs(path: str, runs: Sequence[tuple[str, CycleRecord]],
                     axes: Sequence[str], option: str = "log_path") -> None:
    """Write several runs of the loop on one clock (a job's steps, a cancelling motion) as
    one CSV file (see :func:`write_cycle_csv`).

    Opened by :func:`cfstream.outfile.open_output` (never blocks, never left half-written):
    ConfigError naming ``option`` when ``path`` is no file to write, OSError when writing
    fails."""
    with open_output(path, option) as raw:
        stream = io.TextIOWrapper(raw, newline="", encoding="utf-8")
        write_cycle_csv(stream, runs, axes)
        stream.flush()
        stream.detach()  # open_output closes the file, once it is in place


def cycle_log_text(runs: Sequence[tuple[str, CycleRecord]], axes: Sequence[str]) -> str:
    """The CSV of :func:`write_cycle_logs` as text (the daemon's ``cycle_log`` reply, the
    HMI's download)."""
    stream = io.StringIO(newline="")
    write_cycle_csv(stream, runs, axes)
    return stream.getvalue()


def write_cycle_csv(stream: TextIO, runs: Sequence[tuple[str, CycleRecord]],
                    axes: Sequence[str]) -> None:
    """Write ``runs`` to ``stream`` as :func:`write_cycle_log` does for one: columns for each
    of ``axes`` (empty in a run without the axis), k and t counted from the first run's
    start on the one clock (t = k period, each run's ticks from its own start), the times
    from its start, and with several runs a last column ``step``: each
    run's label."""
    names = [field if len(axes) == 1 else f"{axis}.{field}"
             for axis in axes for field in _FIELDS]
    labelled = len(runs) > 1
    t0_ns = runs[0][1].schedule.t0_ns if runs else 0
    writer = csv.writer(stream)
    writer.writerow(["k", "t", "planned_send", "actual_send", *names,
                     *(["step"] if labelled else [])])
    starts = [_start_tick(record, t0_ns) for _, record in runs]
    for n, (label, record) in enumerate(runs):
        schedule = record.schedule
        period_s = schedule.period_ns / 1e9
        columns = [getattr(record, field) for field in _FIELDS]
        where = [record.axes.index(axis) if axis in record.axes else None for axis in axes]
        k0 = starts[n]
        # A run's last cycle (its final feedback, nothing sent) falls on the next run's first
        # tick when that one starts at once: the next run observes the same instant again, with
        # its own setpoint, so the instant is written once and t stays the time of the sample.
        end = starts[n + 1] if n + 1 < len(runs) else None
        for c in range(record.cycles):
            k = int(schedule.tick[c])
            if end is not None and k0 + k >= end:
                break
            row: list[object] = [
                k0 + k, repr((k0 + k) * period_s),
                repr((schedule.deadline_ns(k) - t0_ns) / 1e9),
                repr((int(schedule.wake_ns[c]) - t0_ns) / 1e9)]
            for i in where:
                row += (["" for _ in columns] if i is None
                        else [_cell(column[c, i]) for column in columns])
            writer.writerow([*row, *([label] if labelled else [])])


def _start_tick(record: CycleRecord, t0_ns: int) -> int:
    """The tick, counted from ``t0_ns`` in the record's period, at which ``record`` starts."""
    schedule = record.schedule
    return round((schedule.t0_ns - t0_ns) / schedule.period_ns)


def _cell(value: float) -> str:
    return "" if math.isnan(value) else repr(float(value))
