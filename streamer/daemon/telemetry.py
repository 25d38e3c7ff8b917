"""The daemon's telemetry: a compact picture of the machine for gateways, and running totals.

Gateways (``cfstream opcua``, ``cfstream metrics``) poll the control socket's ``telemetry``
request; it is answered by the supervisor's thread from what it already holds (the motion
thread's latest progress snapshot, the queue, the totals here), never by the control loop:
however many clients a gateway serves, the loop sees none of them.

:class:`Totals` keeps what the daemon measured and would otherwise throw away: the cycle
lateness of every move as a histogram, missed cycles, trips by cause, jobs by end state and
the last move's figures. It is fed once per job end from the runner's result, after the move.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from cfstream.profiles.validate import finite_real
from cfstream.streamer.config import Config
from cfstream.streamer.daemon.state import DaemonState
from cfstream.streamer.loop.runner import JobResult, Progress

#: upper bounds (s) of the lateness histogram's buckets (Prometheus' ``le``), +Inf implied
LATENESS_BOUNDS_S = (25e-6, 50e-6, 100e-6, 250e-6, 500e-6, 1e-3, 2.5e-3, 5e-3, 10e-3,
                     25e-3, 50e-3, 100e-3)

#: a trip's cause (a metric label: a small fixed set) from the words of the watchdog's or the
#: runner's reason, first match; the reasons are sentences for people, written in
#: streamer.loop.watchdog and streamer.loop.runner, and this table is tested against them
TRIP_CAUSES = (
    ("not finite", "setpoint_not_finite"),
    ("beyond v_max", "velocity_limit"),
    ("beyond a_max", "acceleration_limit"),
    ("deadlines missed", "missed_deadlines"),
    ("ticks skipped", "missed_deadlines"),
    ("drive fault", "drive_fault"),
    ("no feedback", "feedback_lost"),
    ("following error", "following_error"),
    ("drive error", "drive_error"),
)


def trip_cause(reason: str | None) -> str:
    """The label of a trip's ``reason`` (``other`` when none of TRIP_CAUSES matches)."""
    text = reason or ""
    return next((cause for words, cause in TRIP_CAUSES if words in text), "other")


class Totals:
    """What the daemon measured since it started (see the module's docstring)."""

    def __init__(self) -> None:
        self.lateness_counts = [0] * (len(LATENESS_BOUNDS_S) + 1)  # the last: beyond them
        self.lateness_sum_s = 0.0
        self.cycles = 0
        self.missed = 0
        self.trips: Counter[str] = Counter()
        self.last_move: dict[str, Any] | None = None
        #: the last move's job id and result, its cycle record included (the HMI's figures
        #: and cycle log download, :mod:`~cfstream.streamer.daemon.views`)
        self.last_result: tuple[str, JobResult] | None = None

    def move_ended(self, job_id: str, result: JobResult) -> None:
        """Add a finished move's cycles, missed ticks and trip, and keep its figures."""
        if result.record is not None:
            late_s = np.maximum(result.record.schedule.lateness_ns(), 0) / 1e9
            bucket = np.searchsorted(LATENESS_BOUNDS_S, late_s, side="left")
            for i, n in enumerate(np.bincount(bucket, minlength=len(self.lateness_counts))):
                self.lateness_counts[i] += int(n)
            self.lateness_sum_s += float(late_s.sum())
            self.cycles += int(late_s.size)
        self.missed += int(result.timing.get("missed", 0))
        if result.status == "tripped":
            self.trips[trip_cause(result.reason)] += 1
        self.last_result = (job_id, result)
        self.last_move = {
            "job": job_id, "status": result.status, "reason": result.reason,
            "duration": finite_real(result.duration),
            "residual_sway": finite_real(result.residual_vibration),
            "max_sway": finite_real(result.max_deflection)}

    def to_dict(self, jobs: Mapping[str, int]) -> dict[str, Any]:
        """The totals as the ``telemetry`` reply carries them (strict JSON), with ``jobs``,
        the count of job ends by state (:attr:`DaemonState.ends`)."""
        return {"lateness": {"bounds_s": list(LATENESS_BOUNDS_S),
                             "counts": list(self.lateness_counts),
                             "sum_s": self.lateness_sum_s, "count": self.cycles},
                "missed": self.missed, "trips": dict(self.trips), "jobs": dict(jobs)}


def axis_state(name: str, state: DaemonState, tripped: bool) -> str:
    """The axis's state in PLCopen's words: ``Disabled`` (no drive open), ``ErrorStop`` (the
    queue held after a trip), ``Stopping`` (its job asked to stop), ``DiscreteMotion`` (its
    job runs) or ``Standstill``."""
    current = state.current
    if current is not None and any(m.axis == name for m in current.job.moves):
        return "Stopping" if state.cancel_reason is not None else "DiscreteMotion"
    if tripped:
        return "ErrorStop"
    return "Standstill"


def telemetry(state: DaemonState, config: Config, drives_open: bool,
              progress: Progress | None, totals: Totals,
              rest_sway: Callable[[str], float | None]) -> dict[str, Any]:
    """The ``telemetry`` reply: the daemon's phase, the running job, the queue, every axis
    (position, velocity, velocity setpoint, sway, state, limits, modes), the recent job ends
    and the totals.

    ``progress`` is the running move's latest snapshot (None between moves: the axes are then
    at rest at their known positions, swaying as ``rest_sway`` tells: the sway tracker's
    amplitude, measured where the drive can tell)."""
    current = state.current
    moving = progress.axes if progress is not None and current is not None else {}
    last = totals.last_move or {}
    tripped = state.held is not None and last.get("status") == "tripped"
    axes: dict[str, Any] = {}
    for name, axis in config.axes.items():
        live = moving.get(name)
        axes[name] = {
            "position": finite_real(live.position if live else state.positions.get(name)),
            "velocity": finite_real(live.velocity) if live else 0.0,
            "command": finite_real(live.command) if live else 0.0,
            "sway": finite_real(live.deflection if live else rest_sway(name)),
            "state": ("Disabled" if not drives_open else axis_state(name, state, tripped)),
            "limits": {"v_max": axis.v_max, "a_max": axis.a_max,
                       "following_error": axis.following_error},
            "modes": list(axis.modes)}
    return {
        "ok": True, "state": state.phase(), "held": state.held,
        "current": None if current is None else {
            "job": current.job_id, "name": current.name,
            "progress": 0.0 if progress is None else round(progress.fraction, 4),
            "t": 0.0 if progress is None else progress.t,
            "duration": None if progress is None else progress.duration,
            "stopping": state.cancel_reason is not None},
        "queue": len(state.queue), "axes": axes,
        "ends": [_end(record) for record in state.last_results],
        "last_move": totals.last_move, "totals": totals.to_dict(state.ends)}


def _end(record: Mapping[str, Any]) -> dict[str, Any]:
    """A journalled job end as telemetry lists it (a job ends once: its id tells a gateway
    which ends it has already reported)."""
    return {key: record.get(key) for key in ("job", "name", "event", "reason", "ts")}
