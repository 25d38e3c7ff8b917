"""Running a job: plan, sample, check, then stream the setpoints on the tick schedule.

:func:`prepare` turns a validated job into setpoint sequences that passed the watchdog's
plan-time check (a PlanError there means nothing moved). :func:`run_job` streams them to
enabled drives, one loop on one clock: per cycle it waits for the tick, reads feedback, lets
the watchdog judge, and writes one setpoint per axis, recording everything into arrays
allocated before the move. Nothing in the loop logs or does file I/O; the CSV log
(:mod:`streamer.loop.cycle_log`) is written after the move. Every way the loop can end while an
axis moves (a trip, a cancel, a drive error, any exception, KeyboardInterrupt) ends in a
controlled stop. Which one is the config's ``stops`` section's choice per cause
(:mod:`streamer.loop.stopping`): by default a stop the operator asks for (a cancel, Ctrl-C,
SIGTERM, ``stop_at``) is shaped, planned in the tick it is asked for to leave no sway, and
every other (a trip, a drive error) ramps the setpoints to zero at a_max on the tick period;
a failure of the loop itself always ramps.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import threading
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from types import MappingProxyType
from typing import Any

import numpy as np

from cfstream.drivers.base import (
    Drive,
    SupportsHoist,
    SupportsHold,
    SupportsResidual,
    SupportsVirtualTime,
)
from cfstream.errors import ConfigError, DriveError, PlanError
from cfstream.profiles.observer import SwayObserver
from cfstream.profiles.planner import Plan, plan
from cfstream.profiles.sampler import align, setpoints
from cfstream.profiles.stop import StopModes, SwayState, longest_stop
from cfstream.streamer.config import Config
from cfstream.streamer.jobs import Job, Move
from cfstream.streamer.loop.clock import Clock, MonotonicClock, VirtualClock
from cfstream.streamer.loop.cycle_log import CycleRecord, write_cycle_log
from cfstream.streamer.loop.line import line_plans
from cfstream.streamer.loop.realtime import realtime_section
from cfstream.streamer.loop.scheduler import Schedule
from cfstream.streamer.loop.stopping import StopReport, Stops
from cfstream.streamer.loop.sway import SwayTracker
from cfstream.streamer.loop.watchdog import AxisLimits, Watchdog
from cfstream.yamlfile import join

log = logging.getLogger("cfstream.runner")

SPEEDS = ("realtime", "fast")
#: A target move this close to its target (m) needs no motion: the axis stays at rest.
AT_TARGET = 1e-6
#: After the last non-zero setpoint, how long zeros are sent until every axis reports rest
#: (|velocity| <= cycle_log.REST_VELOCITY); a drive with a velocity-loop lag needs a moment.
SETTLE_TIME = 2.0
#: Command time between two progress reports (s); the callback runs inside the loop (it
#: stores an immutable snapshot). 50 ms: a gateway polling the daemon shows values at 20 Hz,
#: and at a 35 ms tick that is every tick (100 ms was every third: 105 ms, under 10 Hz).
PROGRESS_INTERVAL = 0.05
#: Most ticks one move may take (9.7 h at 35 ms, 17 min at 1 ms). Bounds the memory of its
#: setpoints and cycle records to about 100 MB per axis, and refuses a command that would
#: run for days (a tiny fuel, accel or velocity limit) before anything is sampled.
MAX_TICKS = 1_000_000


@dataclass(frozen=True)
class PreparedAxis:
    """One axis of a prepared job: its plan and its checked setpoints."""

    name: str
    plan: Plan | None  # None: a target move already at its target (stays at rest)
    start: float
    target: float
    setpoints: np.ndarray


@dataclass(frozen=True)
class PreparedJob:
    """A job ready to stream: every axis's setpoints, padded to one tick count."""

    job: Job
    period: float
    axes: tuple[PreparedAxis, ...]
    #: Said with the result: e.g. a simulated plant carrying another crane than planned for.
    warnings: tuple[str, ...] = ()

    @property
    def ticks(self) -> int:
        """Setpoints per axis (the last is 0.0)."""
        return len(self.axes[0].setpoints)

    @property
    def planned_duration(self) -> float:
        """The longest command's duration (s); an axis without a plan (at its target, a
        dwell, a cancelling motion) takes as long as its setpoints."""
        return max(a.plan.command.duration if a.plan else (len(a.setpoints) - 1) * self.period
                   for a in self.axes)

    def starting_from(self, starts: Mapping[str, float]) -> PreparedJob:
        """The same relative moves from the axes' positions ``starts`` (m): their setpoints
        do not depend on where they start, only their start and target do. A target move
        must be prepared again instead (ValueError)."""
        if any(m.target is not None for m in self.job.moves):
            raise ValueError("a target move is planned from its start: prepare it again")
        axes = tuple(replace(a, start=(start := float(starts[a.name])),
                             target=move.target_from(start))
                     for a, move in zip(self.axes, self.job.moves, strict=True))
        return replace(self, axes=axes)


@dataclass(frozen=True)
class AxisState:
    """One axis in a progress report (m, m/s; deflection None without a sway sensor);
    ``command`` is the velocity setpoint (m/s) it was sent in that cycle."""

    position: float
    velocity: float
    deflection: float | None
    command: float = 0.0


@dataclass(frozen=True)
class Progress:
    """Where a running move is: ``fraction`` of the planned ticks, command time ``t`` (s);
    ``prepared`` is the move being streamed (its planned setpoints, for an operator's view of
    the plan beside what happens; a reference, nothing copied in the loop), which starts at
    command time ``plan_start`` (s; a later step of a job of steps starts after 0)."""

    fraction: float
    t: float
    duration: float
    axes: Mapping[str, AxisState]
    prepared: PreparedJob | None = None
    plan_start: float = 0.0


@dataclass(frozen=True)
class AxisResult:
    """How one axis ended (m). ``position`` is the last one the drive reported,
    ``position_time`` s after the move started; ``final_position_error`` is it minus the
    target, signed as in ``cfstream simulate`` (negative: short of the target), and None
    unless that report came in the final cycle (after lost feedback the axis went on moving
    through the stop)."""

    start: float
    target: float
    position: float | None
    position_time: float | None
    final_position_error: float | None
    max_deflection: float | None
    residual_vibration: float | None
    #: m, the sway the axis may end with (its config's); None where sway is not judged
    residual_tolerance: float | None = None
    #: m, the sway the streamed setpoints left in the axis's design modes (its modal model)
    sway_estimate: float | None = None
    #: it ended swaying more than residual_tolerance (measured where the drive can tell)
    sway_exceeded: bool = False


@dataclass(frozen=True)
class JobResult:
    """The outcome of a run: status ``done``, ``tripped`` or ``cancelled``, and the figures.

    The figures are the worst over the axes: ``final_position_error`` is the signed error of
    the axis furthest from its target, ``max_deflection`` and ``residual_vibration`` the
    largest."""

    job: str
    status: str
    reason: str | None
    speed: str
    planned_duration: float
    duration: float
    final_position_error: float | None
    max_deflection: float | None
    residual_vibration: float | None
    timing: Mapping[str, float | int]
    axes: Mapping[str, AxisResult]
    warnings: tuple[str, ...] = ()
    stop: StopReport | None = None  #: how the move was stopped; None: it ran to its end
    record: CycleRecord | None = field(default=None, repr=False, compare=False)
    #: every run of the loop the job took (its steps, cancelling motions) with its label, the
    #: last one's record included: the whole job's cycle log (empty: ``record`` alone)
    runs: tuple[tuple[str, CycleRecord], ...] = field(default=(), repr=False, compare=False)
    sway_exceeded: bool = False
    sway_cancel: Mapping[str, Any] | None = None
    steps: tuple[Mapping[str, Any], ...] = ()
    #: Why the cycle log asked for was not written after the move (also among ``warnings``).
    log_error: str | None = None

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary (keys fixed by DESIGN.md's run contract, plus per-axis detail)."""
        return {
            "job": self.job,
            "status": self.status,
            "reason": self.reason,
            "speed": self.speed,
            "planned_duration": self.planned_duration,
            "duration": self.duration,
            "final_position_error": self.final_position_error,
            "max_deflection": self.max_deflection,
            "residual_vibration": self.residual_vibration,
            "timing": dict(self.timing),
            "axes": {name: vars(a).copy() for name, a in self.axes.items()},
            "warnings": list(self.warnings),
            "sway_exceeded": self.sway_exceeded,
            "sway_cancel": None if self.sway_cancel is None else dict(self.sway_cancel),
            **({"steps": [dict(step) for step in self.steps]} if self.steps else {}),
            "stop": None if self.stop is None else self.stop.to_dict(),
        }

    def to_json(self) -> str:
        """:meth:`to_dict` as JSON text."""
        return json.dumps(self.to_dict(), indent=2)


def prepare(job: Job, config: Config, starts: Mapping[str, float] | None = None) -> PreparedJob:
    """Plan and sample every move of ``job`` and check it against the limits.

    ``starts`` gives each axis's position (m) for target moves (default 0). Raises PlanError
    (exit 2) when a move cannot be planned or its setpoints would break a limit. A job with
    ``coordinate: line`` has its moves planned together (:mod:`.line`).
    """
    starts_of = {m.axis: float((starts or {}).get(m.axis, 0.0)) for m in job.moves}
    moving = [(m, starts_of[m.axis]) for m in job.moves
              if m.target is None or abs(m.target - starts_of[m.axis]) > AT_TARGET]

    def plan_one(move: Move, start: float) -> Plan:
        return _plan_move(move, start, config)

    plans = (line_plans(moving, job.key, plan_one)
             if job.coordinate == "line" and len(moving) > 1
             else [plan_one(move, start) for move, start in moving])
    planned_of = {move.axis: p for (move, _), p in zip(moving, plans, strict=True)}
    planned: list[tuple[str, Plan | None, float, float, np.ndarray]] = []
    for move in job.moves:
        start, p = starts_of[move.axis], planned_of.get(move.axis)
        planned.append((move.axis, p, start, move.target_from(start),
                        np.zeros(1) if p is None else setpoints(p.command, config.period)))
    return checked(job, config, planned)


def _plan_move(move: Move, start: float, config: Config) -> Plan:
    """``move``'s plan from ``start`` (m), refused (PlanError at the move's key) when it
    cannot be planned or takes more than MAX_TICKS ticks."""
    try:
        p = plan(move.profile, move.request(start))
    except PlanError as exc:
        if not move.key:
            raise
        raise PlanError(join(move.key, exc.key), exc.reason) from None
    if p.command.duration > MAX_TICKS * config.period:
        given = "distance" if move.distance is not None else "target"
        raise PlanError(join(move.key, given) if move.key else given,
                        f"the command takes {p.command.duration:.6g} s, more than "
                        f"{MAX_TICKS} ticks of {config.period:g} s; nothing moved")
    return p


def checked(job: Job, config: Config,
            planned: Sequence[tuple[str, Plan | None, float, float, np.ndarray]]
            ) -> PreparedJob:
    """``(axis, plan, start, target, setpoints)`` per axis padded to one tick count and
    checked against the axes' limits (PlanError naming the axis when one breaks them)."""
    watchdog = Watchdog([AxisLimits.of(config.axes[entry[0]]) for entry in planned],
                        config.watchdog, config.period)
    padded = align([entry[4] for entry in planned])
    for i, sequence in enumerate(padded):
        watchdog.check_plan(i, sequence)
    axes = tuple(PreparedAxis(name, p, start, target, seq)
                 for (name, p, start, target, _), seq in zip(planned, padded, strict=True))
    warnings = tuple(w for m in job.moves if (w := config.axes[m.axis].mismatch(
        m.modes, m.cable_length, m.payload_mass)) is not None)
    return PreparedJob(job=job, period=config.period, axes=axes, warnings=warnings)


def run_job(job: Job, config: Config, drives: Mapping[str, Drive], *, speed: str = "realtime",
            progress: Callable[[Progress], None] | None = None,
            cancel: threading.Event | None = None, log_path: str | None = None,
            on_cycle: Callable[[], None] | None = None,
            clock: Clock | None = None, stop_at: float | None = None,
            hurry: threading.Event | None = None) -> JobResult:
    """Plan, check and stream ``job`` to the enabled ``drives`` (one per job axis).

    Parameters
    ----------
    speed : {"realtime", "fast"}
        ``fast`` runs the identical schedule on a virtual clock (no sleeping).
    progress : callable, optional
        Receives a :class:`Progress` about every PROGRESS_INTERVAL s of command time, from
        inside the loop: it must be cheap (store it; print from another thread).
    cancel : threading.Event, optional
        Once set, the move ends in a controlled stop and the status is ``cancelled``: the
        stop the config's ``stops.operator`` names (shaped by default).
    log_path : str, optional
        Write every cycle as CSV there after the move.
    on_cycle : callable, optional
        Called once per tick from the loop (e.g. a systemd watchdog ping); must be cheap.
    clock : Clock, optional
        Overrides the clock ``speed`` selects (tests inject a VirtualClock).
    stop_at : float, optional
        Command time (s from the start) at which the operator's stop is asked for, as if
        ``cancel`` were set then: at the first tick k with k Ts >= stop_at.
    hurry : threading.Event, optional
        Once set during a shaped stop, the stop ramps to zero at a_max from there (a second
        Ctrl-C).

    After a trip the drives are disabled; after ``done`` or ``cancelled`` they stay enabled.
    A failure of the loop itself ends in a controlled stop too: a DriveError from any drive
    call makes the result ``tripped``; any other exception (KeyboardInterrupt included) is
    raised again once every axis has been ramped to zero at a_max and disabled.
    """
    return run_prepared(prepare(job, config, start_positions(job, drives)), config, drives,
                        speed=speed, progress=progress, cancel=cancel, log_path=log_path,
                        on_cycle=on_cycle, clock=clock, stop_at=stop_at, hurry=hurry)


def started_at(prepared: PreparedJob, config: Config,
               starts: Mapping[str, float]) -> PreparedJob:
    """``prepared`` from the axes' positions ``starts`` (m): a relative job's setpoints moved
    there, a target job's kept if no axis is elsewhere than planned, else planned again
    (PlanError if it cannot be); a job without moves (a dwell) only takes the positions."""
    if not prepared.job.moves:
        return replace(prepared, axes=tuple(
            replace(a, start=(start := float(starts[a.name])), target=start)
            for a in prepared.axes))
    if all(m.target is None for m in prepared.job.moves):
        return prepared.starting_from(starts)
    if all(a.start == starts[a.name] for a in prepared.axes):
        return prepared
    return prepare(prepared.job, config, starts)


def start_positions(job: Job, drives: Mapping[str, Drive]) -> dict[str, float]:
    """Each job axis's position (m) from its drive's feedback before the move; DriveError
    when an axis has no drive or no feedback."""
    missing = [axis for axis in job.axes if axis not in drives]
    if missing:
        raise DriveError(f"no drive for axis {', '.join(missing)}")
    starts = {}
    for axis in job.axes:
        feedback = drives[axis].read()
        if feedback is None:
            raise DriveError(f"axis {axis}: no feedback before the move")
        starts[axis] = feedback.position
    return starts


def run_prepared(prepared: PreparedJob, config: Config, drives: Mapping[str, Drive], *,
                 speed: str = "realtime", progress: Callable[[Progress], None] | None = None,
                 cancel: threading.Event | None = None, log_path: str | None = None,
                 on_cycle: Callable[[], None] | None = None,
                 clock: Clock | None = None, stop_at: float | None = None,
                 hurry: threading.Event | None = None,
                 sway: SwayTracker | None = None) -> JobResult:
    """Stream an already prepared (and checked) job; the arguments are :func:`run_job`'s,
    and ``sway``: the axes' sway tracker (a new one: the axes start calm). The loop tracks
    each axis's sway from the tracker's state (what a shaped stop cancels with the rest),
    corrected by the drive's deflection readings where it has them, and hands the state
    at the end back to the tracker.

    The setpoints are trusted to have passed :func:`prepare`; the watchdog still checks each
    one before it leaves. A drive that waits for its feedback on the wall clock
    (SupportsVirtualTime) is told before the first tick whether the clock is virtual.
    """
    if speed not in SPEEDS:
        raise ValueError(f"speed must be one of {SPEEDS}, got {speed!r}")
    clock = clock or (MonotonicClock() if speed == "realtime" else VirtualClock())
    hoists = {m.axis: (m.cable_length, m.payload_mass) for m in prepared.job.moves}
    for axis in prepared.axes:
        drive = drives[axis.name]
        if isinstance(drive, SupportsVirtualTime):
            drive.use_virtual_time(clock.virtual)
        # A simulated crane carries the move's hoist; an axis resting (a dwell) keeps its own.
        if isinstance(drive, SupportsHoist) and axis.name in hoists:
            drive.hang(*hoists[axis.name])
    sway = sway or SwayTracker(config)
    axes = [(a.name, drives[a.name]) for a in prepared.axes]
    stream = _Stream(prepared, config, [drive for _, drive in axes], clock,
                     [sway.current(name) for name, _ in axes],
                     [sway.observer(name, drive) for name, drive in axes])
    section: contextlib.AbstractContextManager[list[str]] = (
        realtime_section(config.realtime) if speed == "realtime" else contextlib.nullcontext([]))
    with section as warnings:
        try:
            stream.run(progress, _Requests(cancel, stop_at, hurry), on_cycle)
        finally:  # even a failed run moved the load: the tracker knows what it was sent
            for (name, drive), state in zip(axes, stream.stops.carried(), strict=True):
                if state is not None:
                    sway.carry(name, state, drive, clock.virtual)
    result = stream.result(speed, (*prepared.warnings, *warnings))
    if result.stop is not None and result.stop.kind != result.stop.asked:
        log.warning("%s: the %s stop was a ramp instead: %s", prepared.job.name,
                    result.stop.asked, result.stop.reason)
    if log_path is None:
        return result
    return with_cycle_log(result, log_path, lambda: write_cycle_log(log_path, stream.record))


def with_cycle_log(result: JobResult, path: str, write: Callable[[], None]) -> JobResult:
    """``result`` once ``write`` has written its cycle log to ``path``; when that fails (a
    full disk, a FIFO swapped in for the file), the result saying why in ``log_error`` and a
    warning: the move has happened, its figures are not to be lost to a traceback."""
    try:
        write()
    except (OSError, ConfigError) as exc:
        reason = (exc.reason if isinstance(exc, ConfigError)
                  else f"cannot write {path}: {exc.strerror or exc}")
        return replace(result, log_error=reason,
                       warnings=(*result.warnings, f"the cycle log was not written: {reason}"))
    return result


@dataclass(frozen=True)
class _Requests:
    """What may ask the loop to stop: the cancel event, a command time, a hurry event."""

    cancel: threading.Event | None
    stop_at: float | None
    hurry: threading.Event | None

    def stop(self, t: float) -> bool:
        """Whether the operator's stop has been asked for by command time ``t``."""
        return ((self.cancel is not None and self.cancel.is_set())
                or (self.stop_at is not None and t >= self.stop_at))

    def hurried(self) -> bool:
        return self.hurry is not None and self.hurry.is_set()


def stop_modes(prepared: PreparedJob, config: Config) -> list[StopModes]:
    """Each axis's modes as the shaped stop sees them: the move's design modes (the axis's
    for an axis without a move: a dwell, a cancelling motion), damped as the axis's config
    says when they are the axis's."""
    moves = {move.axis: move for move in prepared.job.moves}
    modes = []
    for axis in prepared.axes:
        configured = config.axes[axis.name]
        move = moves.get(axis.name)
        design = configured.modes if move is None else move.modes
        modes.append(StopModes.of_design(design, configured.modes, configured.damping_ratio,
                                         prepared.period))
    return modes


def _feedback_cause(fault: str | None, feedback: object) -> str:
    """The stop cause (config.STOP_CAUSES) of a trip on a drive's feedback."""
    if fault is not None:
        return "drive_fault"
    return "feedback" if feedback is None else "watchdog"


class _Stream:
    """The loop's state for one move: schedule, watchdog, stops, records."""

    def __init__(self, prepared: PreparedJob, config: Config, drives: list[Drive],
                 clock: Clock, sway: Sequence[SwayState] | None = None,
                 observers: Sequence[SwayObserver | None] | None = None) -> None:
        self.prepared = prepared
        self.drives = drives
        self.period = prepared.period
        limits = [AxisLimits.of(config.axes[a.name]) for a in prepared.axes]
        self.watchdog = Watchdog(limits, config.watchdog, self.period)
        modes = stop_modes(prepared, config)
        self.policy = config.stops
        self.stops = Stops(modes, limits, self.watchdog, config.stops, sway, observers)
        ramp_ticks = max(math.ceil(a.v_max / (a.a_max * self.period)) for a in limits)
        # a shaped stop, cut short to the ramp, asked for in the settling after the move
        stop_ticks = ramp_ticks + max(longest_stop(m, a.v_max, a.a_max)
                                      for m, a in zip(modes, limits, strict=True))
        self.settle_ticks = math.ceil(SETTLE_TIME / self.period)
        capacity = prepared.ticks + stop_ticks + 2 * self.settle_ticks + 3
        self.schedule = Schedule(clock, self.period, capacity)
        self.record = CycleRecord([a.name for a in prepared.axes], capacity, self.schedule)
        self.status: str = "done"
        self.reason: str | None = None
        self.sent = [0.0] * len(drives)
        self.held = [drive for drive in drives if isinstance(drive, SupportsHold)]

    def run(self, progress: Callable[[Progress], None] | None, requests: _Requests,
            on_cycle: Callable[[], None] | None) -> None:
        """Stream the move; after a trip, disable the drives once the stop has reached zero.

        Whatever breaks the loop itself (a DriveError from any drive call, any other
        exception, KeyboardInterrupt) ends in a controlled stop too, :meth:`_stop_after_failure`:
        a DriveError makes the move ``tripped`` with the error as its reason; anything else
        is raised again once the axes have been ramped to zero and disabled.
        """
        try:
            self._loop(progress, requests, on_cycle)
        except DriveError as exc:
            self.status, self.reason = "tripped", f"drive error: {exc}"
            self._stop_after_failure()
            return
        except BaseException as exc:
            self.status, self.reason = "tripped", f"{type(exc).__name__} in the control loop"
            self._stop_after_failure()
            raise
        if self.status == "tripped":
            self._disable_all()

    def _loop(self, progress: Callable[[Progress], None] | None, requests: _Requests,
              on_cycle: Callable[[], None] | None) -> None:
        """Stream until the last setpoint has been sent, or a stop has reached zero, and the
        axes report rest (or SETTLE_TIME has passed since the last non-zero setpoint).

        The watchdog checks a shaped stop's setpoints, timing and feedback as it checks the
        move's: a setpoint it refuses, a trip whose cause gets the ramp, or
        ``requests.hurry`` turn it into the ramp from there. Ticks skipped during it plan it
        again from the sway they left."""
        sequences = [a.setpoints.tolist() for a in self.prepared.axes]
        ticks = self.prepared.ticks
        axes = range(len(self.drives))
        drives, watchdog, record, schedule = self.drives, self.watchdog, self.record, self.schedule
        stops = self.stops
        period = self.period
        commanded = [a.start for a in self.prepared.axes]
        at_rest = [0.0] * len(self.drives)
        deflections: list[float | None] = [None] * len(self.drives)
        sent = self.sent  # the last setpoint handed to each drive, for a stop after a failure
        last_v, last_k, moving_k = at_rest, -1, 0
        every = max(1, round(PROGRESS_INTERVAL / period))
        stopping = False
        pending: str | None = None  # a drive error while writing, acted on next cycle
        room = len(schedule.wake_ns) - self.settle_ticks - 3  # cycles a replanned stop may use
        schedule.start()
        while True:
            k, skipped = schedule.wait()
            c = schedule.cycles - 1
            t = k * period
            if on_cycle is not None:
                on_cycle()
            # the trip and its stop cause (config.STOP_CAUSES): a refused write is the drive's
            trip, cause = pending, "drive_fault"
            watching = not stopping or stops.shaped
            if skipped:
                self._hold(skipped, last_v, commanded)
                if trip is None and watching:
                    trip, cause = watchdog.check_ticks(k, skipped), "watchdog"
            for i in axes:
                feedback = drives[i].read()
                record.feedback(c, i, feedback)
                deflections[i] = None if feedback is None else feedback.deflection
                if trip is None and watching:
                    fault = drives[i].fault
                    trip = watchdog.check_feedback(i, feedback, fault, commanded[i])
                    cause = _feedback_cause(fault, feedback)
            stops.observe(deflections)
            resting = not any(last_v) and (not stopping or stops.done(last_v))
            if (resting and (stopping or k >= ticks)
                    and (record.at_rest(c) or k - moving_k > self.settle_ticks)):
                break
            if not stopping and trip is None:
                if requests.stop(t):
                    stopping, self.status, self.reason = True, "cancelled", "cancelled"
                    stops.begin("operator", last_v, t)
                elif k >= ticks and not resting:
                    trip, cause = "ticks skipped past the end of the move", "watchdog"
            values = at_rest if k >= ticks else [sequence[k] for sequence in sequences]
            if not stopping and trip is None:
                for i in axes:
                    trip = trip or watchdog.check_setpoint(i, values[i], last_v[i], k - last_k)
                cause = "watchdog" if trip is not None else cause
            if trip is not None and not stopping:
                stopping, self.status, self.reason = True, "tripped", trip
                stops.begin(cause, last_v, t)
            elif trip is not None and stops.shaped:
                self._tripped(trip)
                if self.policy.kind(cause) == "ramp":
                    stops.escalate(f"{trip}, during the shaped stop")
            elif stops.shaped and requests.hurried():
                stops.escalate("a second stop request, during the shaped stop")
            elif stops.shaped and skipped:
                stops.replan(last_v, room - schedule.cycles)
            if stopping:
                values = stops.setpoints(last_v, t)
                for i in axes if stops.shaped else ():
                    if (problem := watchdog.check_setpoint(i, values[i], last_v[i],
                                                           k - last_k)) is not None:
                        self._tripped(problem)
                        stops.escalate(f"{problem}, during the shaped stop")
                        values = stops.setpoints(last_v, t)
                        break
            pending = None
            for i in axes:
                sent[i] = values[i]
                try:
                    drives[i].write(values[i])
                except DriveError as exc:
                    pending = pending or f"axis {self.prepared.axes[i].name}: {exc}"
                    # refused: the drive holds the previous setpoint, the stop starts there
                    values = [*values[:i], last_v[i], *values[i + 1:]]
                    sent[i] = values[i]
                commanded[i] += values[i] * period
                record.command(c, i, values[i])
            stops.sent(values)
            if stopping and not stops.shaped:
                pending = None
            if any(values):
                moving_k = k
            last_v, last_k = values, k
            if progress is not None and c % every == 0:
                progress(self._progress(k, c))

    def _tripped(self, reason: str) -> None:
        """A trip during a stop: the move is ``tripped`` (for the first such reason)."""
        if self.status != "tripped":
            self.status, self.reason = "tripped", reason

    def _stop_after_failure(self) -> None:
        """The controlled stop when the loop itself failed: from the last setpoint each drive
        was handed, one a_max Ts step toward zero per period on the same clock, then every
        drive disabled. Kept apart from the loop (no records, no feedback, no callbacks), so
        the part that broke is not needed. Best effort and not interruptible: a drive that
        refuses a setpoint is still ramped and disabled with the others, and a second
        Ctrl-C waits for the ramp (at most v_max / a_max s) instead of cutting it short."""
        clock, period_ns = self.schedule.clock, self.schedule.period_ns
        values = list(self.sent)
        problems: list[BaseException] = []
        deadline_ns = clock.now_ns()
        while any(values):
            values = [self.watchdog.stop_setpoint(i, v) for i, v in enumerate(values)]
            deadline_ns += period_ns
            while clock.now_ns() < deadline_ns:
                _go_on_after(problems, clock.sleep_until, deadline_ns)
            for drive, value in zip(self.drives, values, strict=True):
                _go_on_after(problems, drive.write, value)
        for drive in self.drives:
            _go_on_after(problems, drive.disable)
        if problems:
            log.warning("during the stop after a failure (completed): %s",
                        "; ".join(repr(p) for p in problems[:3]))

    def _disable_all(self) -> None:
        """Disable every drive, each one even if another refuses (DriveError logged)."""
        for drive in self.drives:
            try:
                drive.disable()
            except DriveError as exc:
                log.warning("disabling a drive failed: %s", exc)

    def _hold(self, skipped: int, last_v: list[float], commanded: list[float]) -> None:
        """Skipped ticks: every drive kept its last setpoint through them; so does the
        commanded position, and a simulated drive (SupportsHold) is told to do the same."""
        for i in range(len(self.drives)):
            commanded[i] += last_v[i] * self.period * skipped
        for drive in self.held:
            drive.hold(skipped)
        self.stops.held(skipped)

    def _progress(self, k: int, c: int) -> Progress:
        states = {name: AxisState(*self.record.state(c, i))
                  for i, name in enumerate(self.record.axes)}
        return Progress(fraction=min(1.0, k / self.prepared.ticks), t=k * self.period,
                        duration=self.prepared.planned_duration,
                        axes=MappingProxyType(states), prepared=self.prepared)

    def _elapsed(self, c: int) -> float:
        """Seconds from the start of the move to when executed cycle ``c`` woke."""
        elapsed: float = (self.schedule.wake_ns[c] - self.schedule.t0_ns) / 1e9
        return elapsed

    def result(self, speed: str, warnings: tuple[str, ...]) -> JobResult:
        """The figures of the finished move."""
        axes = {}
        for i, prepared in enumerate(self.prepared.axes):
            last = self.record.last_position(i)
            position, c = last if last is not None else (None, None)
            drive = self.drives[i]
            axes[prepared.name] = AxisResult(
                start=prepared.start, target=prepared.target, position=position,
                position_time=None if c is None else self._elapsed(c),
                final_position_error=(position - prepared.target
                                      if position is not None and c == self.schedule.cycles - 1
                                      else None),
                max_deflection=self.record.max_deflection(i),
                residual_vibration=(drive.residual_sway()
                                    if isinstance(drive, SupportsResidual) else None))
        schedule = self.schedule
        duration = self._elapsed(schedule.cycles - 1)
        return JobResult(
            job=self.prepared.job.name, status=self.status, reason=self.reason, speed=speed,
            planned_duration=self.prepared.planned_duration, duration=duration,
            final_position_error=max_or_none((a.final_position_error for a in axes.values()),
                                               key=abs),
            max_deflection=max_or_none(a.max_deflection for a in axes.values()),
            residual_vibration=max_or_none(a.residual_vibration for a in axes.values()),
            timing=MappingProxyType(schedule.timing()), axes=MappingProxyType(axes),
            warnings=warnings, record=self.record, stop=self.stops.report())


def _go_on_after(problems: list[BaseException], call: Callable[..., object],
                 *args: object) -> None:
    """``call(*args)``; whatever it raises (even KeyboardInterrupt) is kept in ``problems``
    instead: a stop in progress is finished, not abandoned halfway."""
    try:
        call(*args)
    except BaseException as exc:
        problems.append(exc)


def max_or_none(values: Iterable[float | None],
                 key: Callable[[float], float] | None = None) -> float | None:
    """The largest of the known ``values`` (by ``key``), None if none is known."""
    known = [v for v in values if v is not None]
    return max(known, key=key) if known else None
