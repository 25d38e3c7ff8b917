"""Running a job as a sequence of steps on one set of drives, never starting a move into sway.

A plain job is a sequence of one step; a job of ``steps`` (:mod:`cfstream.streamer.jobs`)
runs its moves, groups and dwells one after the other on the same enabled drives, so the axes
carry their position and their sway from step to step: nothing is reset in between. Each step
is one run of the control loop (:func:`~cfstream.streamer.loop.runner.run_prepared`), all on
one clock. Every step is planned and checked before anything moves (:func:`prepare_sequence`:
a target from where the step before is planned to leave its axis); when a step starts it is
moved to where the axes are (:func:`~cfstream.streamer.loop.runner.started_at`). A step that
does not end ``done`` ends the job there; the later steps are ``not-run``.

Sway is state (:class:`~cfstream.streamer.loop.sway.SwayTracker`). Before a move, an axis that
sways more than its ``residual_tolerance`` is first brought to rest by a small cancelling
motion planned from its modal state (the step's ``sway_cancel``: the amplitude before and
after, the position change, the time it took). When none can be planned, or the drive still
measures sway above the tolerance after it, the move does not start: before anything moved
that is a :class:`~cfstream.errors.SwayError`, later the job ends ``tripped`` with the
amplitude as the reason. A run that leaves an axis swaying above its tolerance is
``sway_exceeded`` (its status stays ``done``: the move reached its target, the load is not
calm).
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from types import MappingProxyType
from typing import Any

import numpy as np

from cfstream.drivers.base import Drive
from cfstream.errors import PlanError, SwayError
from cfstream.streamer.config import Config
from cfstream.streamer.jobs import Job, Step
from cfstream.streamer.loop.clock import Clock, MonotonicClock, VirtualClock
from cfstream.streamer.loop.cycle_log import write_cycle_logs
from cfstream.streamer.loop.runner import (
    MAX_TICKS,
    SPEEDS,
    AxisResult,
    JobResult,
    PreparedJob,
    Progress,
    checked,
    max_or_none,
    prepare,
    run_prepared,
    start_positions,
    started_at,
    with_cycle_log,
)
from cfstream.streamer.loop.scheduler import timing_of
from cfstream.streamer.loop.sway import SwayTracker
from cfstream.yamlfile import join


@dataclass(frozen=True)
class PreparedSequence:
    """A job ready to run: one prepared run per step (a dwell: zeros on every job axis)."""

    job: Job
    steps: tuple[Step, ...]
    prepared: tuple[PreparedJob, ...]

    @property
    def planned_duration(self) -> float:
        """The steps' planned durations added up (s)."""
        return sum(p.planned_duration for p in self.prepared)


def job_steps(job: Job) -> tuple[Step, ...]:
    """The steps of ``job``: its own, or the one step of a plain job."""
    return job.steps or (Step(moves=job.moves, coordinate=job.coordinate),)


def prepare_sequence(job: Job, config: Config,
                     starts: Mapping[str, float] | None = None) -> PreparedSequence:
    """Plan and check every step of ``job``, the axes starting at ``starts`` (m, default 0)
    and each step from where the one before is planned to leave them. PlanError (nothing
    moved) when a step cannot be planned or breaks a limit."""
    positions = {axis: float((starts or {}).get(axis, 0.0)) for axis in job.axes}
    prepared = []
    for step in job_steps(job):
        p = _prepare_step(job, step, config, positions)
        positions.update((a.name, a.target) for a in p.axes)
        prepared.append(p)
    return PreparedSequence(job=job, steps=job_steps(job), prepared=tuple(prepared))


def _prepare_step(job: Job, step: Step, config: Config,
                  positions: Mapping[str, float]) -> PreparedJob:
    if step.dwell is None:
        return prepare(job.step_job(step), config, positions)
    ticks = max(1, round(step.dwell / config.period))
    if ticks > MAX_TICKS:
        raise PlanError(join(step.key, "dwell"), f"{step.dwell:g} s is more than {MAX_TICKS} "
                                                 f"ticks of {config.period:g} s; nothing moved")
    return checked(Job(name=job.name, moves=(), source=job.source), config,
                   [(axis, None, positions[axis], positions[axis], np.zeros(ticks + 1))
                    for axis in job.axes])


def run_job(job: Job, config: Config, drives: Mapping[str, Drive], *, speed: str = "realtime",
            progress: Callable[[Progress], None] | None = None,
            cancel: threading.Event | None = None, log_path: str | None = None,
            on_cycle: Callable[[], None] | None = None, clock: Clock | None = None,
            sway: SwayTracker | None = None, stop_at: float | None = None,
            hurry: threading.Event | None = None) -> JobResult:
    """Plan, check and run ``job`` (a plain job or a job of steps) on the enabled ``drives``
    from where they are; the arguments are :func:`run_sequence`'s."""
    return run_sequence(prepare_sequence(job, config, start_positions(job, drives)), config,
                        drives, speed=speed, progress=progress, cancel=cancel,
                        log_path=log_path, on_cycle=on_cycle, clock=clock, sway=sway,
                        stop_at=stop_at, hurry=hurry)


def run_sequence(sequence: PreparedSequence, config: Config, drives: Mapping[str, Drive], *,
                 speed: str = "realtime", progress: Callable[[Progress], None] | None = None,
                 cancel: threading.Event | None = None, log_path: str | None = None,
                 on_cycle: Callable[[], None] | None = None, clock: Clock | None = None,
                 sway: SwayTracker | None = None, stop_at: float | None = None,
                 hurry: threading.Event | None = None) -> JobResult:
    """Run the steps of ``sequence`` one after the other on ``drives``.

    The arguments are :func:`cfstream.streamer.loop.runner.run_job`'s, plus ``sway``: the
    tracker of the axes' sway, kept by whoever keeps the drives (a new one: the axes start
    calm, as a freshly started simulated plant does). ``stop_at`` counts the command time of
    the whole job (every step's run, cancelling motions included), and each run's shaped
    stop starts from the sway the tracker knows. A plain job's result is its run's; a
    job of steps' adds ``steps``, one result per step. SwayError when the first move would
    start into sway that cannot be cancelled (nothing moved).
    """
    if speed not in SPEEDS:
        raise ValueError(f"speed must be one of {SPEEDS}, got {speed!r}")
    runner = _Sequence(sequence, config, drives, speed, sway or SwayTracker(config),
                       clock or (MonotonicClock() if speed == "realtime" else VirtualClock()),
                       stop_at, hurry)
    runner.run(progress, cancel, on_cycle)
    runs = tuple((label, r.record) for label, r in runner.runs if r.record is not None)
    result = replace(runner.result(), runs=runs)
    if log_path is None:
        return result
    return with_cycle_log(result, log_path,
                          lambda: write_cycle_logs(log_path, runs, sequence.job.axes))


@dataclass(frozen=True)
class _StepEnd:
    """How one step ended: its run's result (None: refused before its move), its cancelling
    motion (None: none was needed), the fraction of its setpoints streamed as planned."""

    result: JobResult | None
    cancel: Mapping[str, Any] | None
    reached: float
    status: str
    reason: str | None


class _Sequence:
    """The runs of one job's steps: the state of :func:`run_sequence`."""

    def __init__(self, sequence: PreparedSequence, config: Config, drives: Mapping[str, Drive],
                 speed: str, sway: SwayTracker, clock: Clock, stop_at: float | None = None,
                 hurry: threading.Event | None = None) -> None:
        self.sequence = sequence
        self.stop_at, self.hurry = stop_at, hurry
        self.elapsed = 0.0  # command time of the runs so far (s), for stop_at
        self.config = config
        self.drives = drives
        self.speed = speed
        self.sway = sway
        self.clock = clock
        self.runs: list[tuple[str, JobResult]] = []  # (label, result) of every loop run
        self.ends: list[_StepEnd] = []
        self._unplanned = ""  # why the last step could not be planned from where it starts

    def run(self, progress: Callable[[Progress], None] | None,
            cancel: threading.Event | None, on_cycle: Callable[[], None] | None) -> None:
        """Run the steps until one does not end ``done``."""
        total = sum(p.ticks for p in self.sequence.prepared)
        before = 0
        for i, (step, planned) in enumerate(zip(self.sequence.steps, self.sequence.prepared,
                                                strict=True)):
            # a cancelling motion before the step reports the job as at the step's start
            reports = [_offset(progress, before, ticks, total, self.sequence.planned_duration,
                               planned.period) for ticks in (planned.ticks, 0)]
            end = self._step(i, step, planned, reports, cancel, on_cycle)
            self.ends.append(end)
            before += planned.ticks
            if end.status != "done":
                return

    def _step(self, i: int, step: Step, planned: PreparedJob,
              reports: Sequence[Callable[[Progress], None] | None],
              cancel: threading.Event | None, on_cycle: Callable[[], None] | None) -> _StepEnd:
        """Run step ``i`` (``reports``: the progress callbacks of its move and of a cancelling
        motion before it)."""
        report, calming = reports
        label = str(i + 1)
        current = self._from_here(planned)
        if current is None:
            return _StepEnd(None, None, 0.0, "tripped", self._unplanned)
        cancelled: Mapping[str, Any] | None = None
        if step.moves:
            cancelled, refusal = self._calm(current, f"{label}:cancel", calming, cancel,
                                            on_cycle)
            if refusal is not None:
                if not self.runs:
                    raise SwayError(f"{refusal}; nothing moved")
                return _StepEnd(None, cancelled, 0.0, "tripped", f"not started: {refusal}")
            if cancelled is not None and cancelled["status"] != "done":
                return _StepEnd(None, cancelled, 0.0, str(cancelled["status"]),
                                f"while cancelling the sway: {cancelled['reason']}")
            if cancelled is not None:  # the cancel moved the axes: start from there
                current = self._from_here(current)
                if current is None:
                    return _StepEnd(None, cancelled, 0.0, "tripped", self._unplanned)
        result = self._run(label, current, report, cancel, on_cycle)
        return _StepEnd(result, cancelled, _reached(result, current), result.status,
                        result.reason)

    def _from_here(self, planned: PreparedJob) -> PreparedJob | None:
        """``planned`` from where the drives report its axes (a dwell: every job axis); None
        when it cannot be planned from there once something has moved (the reason is kept in
        ``_unplanned``); before that, the PlanError is raised: nothing moved."""
        job = planned.job if planned.job.moves else self.sequence.job
        try:
            return started_at(planned, self.config, start_positions(job, self.drives))
        except PlanError as exc:
            if not self.runs:
                raise
            self._unplanned = f"cannot be planned from where the axes are: {exc}"
            return None

    def _run(self, label: str, prepared: PreparedJob,
             report: Callable[[Progress], None] | None, cancel: threading.Event | None,
             on_cycle: Callable[[], None] | None) -> JobResult:
        """One run of the loop (it carries the tracker's sway state on); the tracker judges
        its end."""
        stop_at = None if self.stop_at is None else max(0.0, self.stop_at - self.elapsed)
        result = run_prepared(prepared, self.config, self.drives, speed=self.speed,
                              progress=report, cancel=cancel, on_cycle=on_cycle,
                              clock=self.clock, stop_at=stop_at, hurry=self.hurry,
                              sway=self.sway)
        if result.record is not None and (cycles := result.record.cycles) > 0:
            # to its final tick, as _whole counts
            self.elapsed += int(result.record.schedule.tick[cycles - 1]) * prepared.period
        result = self._judged(result)
        self.runs.append((label, result))
        return result

    def _judged(self, result: JobResult) -> JobResult:
        """``result`` with each axis's sway estimate and tolerance, and sway_exceeded."""
        axes = {}
        for name, axis in result.axes.items():
            state = self.sway.state(name, self.drives[name])
            axes[name] = replace(axis, residual_tolerance=state.tolerance,
                                 sway_estimate=state.estimate, sway_exceeded=state.exceeded)
        return replace(result, axes=MappingProxyType(axes),
                       sway_exceeded=any(a.sway_exceeded for a in axes.values()))

    def _calm(self, current: PreparedJob, label: str,
              report: Callable[[Progress], None] | None, cancel: threading.Event | None,
              on_cycle: Callable[[], None] | None) -> tuple[Mapping[str, Any] | None, str | None]:
        """Bring the step's swaying axes to rest first: ``(sway_cancel, refusal)``, the
        cancelling motion's report (None: no axis swayed) and why the move may not start
        (None: it may)."""
        before = {a.name: self.sway.state(a.name, self.drives[a.name]) for a in current.axes}
        motion, refusal = cancel_motion(current, self.config, self.sway, before)
        if motion is None:
            return None, refusal
        result = self._run(label, motion, report, cancel, on_cycle)
        after = {name: self.sway.state(name, self.drives[name]) for name in before}
        report_ = {
            "status": result.status, "reason": result.reason, "duration": result.duration,
            "axes": {name: {"amplitude_before": before[name].amplitude,
                            "amplitude_after": after[name].amplitude,
                            "position_change": _moved(result.axes[name])}
                     for name in before if before[name].exceeded},
        }
        still = [s for s in after.values() if s.exceeded]
        if result.status == "done" and still:
            return report_, (f"{still[0].describe()} after a cancelling motion "
                             f"(its modes or its phase are not the model's)")
        return report_, None

    def result(self) -> JobResult:
        """The job's result: a plain job's is its move's, a job of steps' the whole job's
        with one result per step."""
        if not self.sequence.job.steps:
            end = self.ends[0]
            if end.result is not None:
                return replace(end.result, sway_cancel=end.cancel)
            # the move never started after its cancelling motion, the only run (a plain
            # job's move refused before anything ran raised SwayError instead)
            return replace(self.runs[-1][1], status=end.status, reason=end.reason,
                           sway_cancel=end.cancel)
        return _whole(self.sequence, self.ends, self.runs, self.speed)


def sway_refusal(job: Job, config: Config, drives: Mapping[str, Drive],
                 sway: SwayTracker) -> str | None:
    """Why the first move of ``job`` may not start from where the axes are (the sway of one
    that no motion can cancel, naming its amplitude); None when it may (perhaps after a
    cancelling motion). The daemon asks before it starts a job, and holds the queue."""
    first = next((step for step in job_steps(job) if step.moves), None)
    if first is None:
        return None
    names = [m.axis for m in first.moves]
    before = {name: sway.state(name, drives[name]) for name in names}
    starts = start_positions(job.step_job(first), drives)
    idle = checked(job, config, [(name, None, starts[name], starts[name], np.zeros(1))
                                 for name in names])
    return cancel_motion(idle, config, sway, before)[1]


def cancel_motion(current: PreparedJob, config: Config, sway: SwayTracker,
                  states: Mapping[str, Any]) -> tuple[PreparedJob | None, str | None]:
    """The checked cancelling motion of the axes of ``current`` that sway above their
    tolerance (``states``: their AxisSway), the others held at rest; ``(None, None)`` when
    none sways, ``(None, why)`` when one sways and cannot be cancelled: its drive measures
    sway the model does not know (its phase is unknown), or no motion within its limits
    cancels it."""
    swaying = [s for s in states.values() if s.exceeded]
    if not swaying:
        return None, None
    planned = []
    for axis in current.axes:
        state = states[axis.name]
        setpoints = np.zeros(1)
        if state.exceeded:
            if state.estimate <= state.tolerance:
                return None, (f"{state.describe()}; the setpoints streamed do not explain it, "
                              "so no cancelling motion can be planned")
            found = sway.cancel(axis.name)
            if found is None:
                return None, (f"{state.describe()}; no motion within its limits cancels it")
            setpoints = np.array(found.setpoints)
        travel = float(setpoints.sum()) * config.period
        planned.append((axis.name, None, axis.start, axis.start + travel, setpoints))
    try:
        return checked(Job(name=current.job.name, moves=(), source=current.job.source), config,
                       planned), None
    except PlanError as exc:
        return None, f"{swaying[0].describe()}; its cancelling motion breaks a limit: {exc}"


def _moved(axis: AxisResult) -> float | None:
    """How far an axis moved in a run (m), None without feedback."""
    return None if axis.position is None else axis.position - axis.start


def _reached(result: JobResult, prepared: PreparedJob) -> float:
    """The fraction of ``prepared``'s ticks streamed as planned before the run ended or its
    stop began."""
    if result.status == "done" or result.record is None:
        return 1.0 if result.status == "done" else 0.0
    record, n = result.record, result.record.cycles
    ticks = record.schedule.tick[:n]
    planned = np.stack([a.setpoints for a in prepared.axes], axis=1)
    inside = ticks < len(planned)
    differs = np.flatnonzero(np.any(record.v_cmd[:n][inside] != planned[ticks[inside]], axis=1))
    first = int(ticks[inside][differs[0]]) if differs.size else prepared.ticks
    return first / prepared.ticks


def _offset(progress: Callable[[Progress], None] | None, before: int, ticks: int, total: int,
            duration: float, period: float) -> Callable[[Progress], None] | None:
    """The progress callback of one step, reporting on the whole job's scale."""
    if progress is None:
        return None

    def report(p: Progress) -> None:
        progress(replace(p, fraction=min(1.0, (before + p.fraction * ticks) / total),
                         t=before * period + p.t, duration=duration,
                         plan_start=before * period + p.plan_start))

    return report


def _step_dict(i: int, step: Step, end: _StepEnd | None) -> dict[str, Any]:
    """One step's entry in a job of steps' result."""
    kind = "dwell" if step.dwell is not None else ("move" if len(step.moves) == 1 else "moves")
    entry: dict[str, Any] = {"step": i + 1, "key": step.key, "kind": kind}
    if step.dwell is not None:
        entry["dwell"] = step.dwell
    if end is None:
        return {**entry, "status": "not-run", "reason": None, "reached": 0.0}
    entry.update(status=end.status, reason=end.reason, reached=end.reached,
                 sway_cancel=None if end.cancel is None else dict(end.cancel))
    if end.result is not None:
        figures = end.result.to_dict()
        for key in ("job", "status", "reason", "speed", "warnings", "sway_cancel", "timing"):
            figures.pop(key)
        entry.update(figures)
    return entry


def _whole(sequence: PreparedSequence, ends: Sequence[_StepEnd],
           runs: Sequence[tuple[str, JobResult]], speed: str) -> JobResult:
    """The result of a job of steps: the first step that did not end ``done`` gives the
    status (its reason says which step), each axis ends where its last run left it."""
    n = len(sequence.steps)
    failed = next(((i, end) for i, end in enumerate(ends) if end.status != "done"), None)
    status, reason = "done", None
    if failed is not None:
        i, end = failed
        status = end.status
        reason = f"step {i + 1} of {n} ({sequence.steps[i].key}): {end.reason}"
    offsets, elapsed = [], 0.0
    for _, run in runs:
        offsets.append(elapsed)
        elapsed += run.duration
    targets = {a.name: a.target for p in sequence.prepared for a in p.axes}
    axes = {}
    for name in sequence.job.axes:
        mine = [(offset, run.axes[name]) for offset, (_, run) in zip(offsets, runs, strict=True)
                if name in run.axes]
        if not mine:
            continue
        offset, last = mine[-1]
        target = targets[name]
        axes[name] = replace(
            last, start=mine[0][1].start, target=target,
            position_time=None if last.position_time is None else offset + last.position_time,
            final_position_error=(None if last.final_position_error is None
                                  or last.position is None else last.position - target),
            max_deflection=max_or_none(a.max_deflection for _, a in mine))
    results = [run for _, run in runs]
    last_record = results[-1].record if results else None
    stop = next(((offset, run.stop) for offset, (_, run) in zip(offsets, runs, strict=True)
                 if run.stop is not None), None)  # a stop ends the job: the first is the one
    return JobResult(
        job=sequence.job.name, status=status, reason=reason, speed=speed,
        planned_duration=sequence.planned_duration, duration=elapsed,
        final_position_error=max_or_none((a.final_position_error for a in axes.values()),
                                         key=abs),
        max_deflection=max_or_none(a.max_deflection for a in axes.values()),
        residual_vibration=max_or_none(a.residual_vibration for a in axes.values()),
        timing=MappingProxyType(timing_of([r.record.schedule for r in results
                                           if r.record is not None])),
        axes=MappingProxyType(axes),
        warnings=tuple(dict.fromkeys(w for r in results for w in r.warnings)),
        record=last_record, sway_exceeded=any(a.sway_exceeded for a in axes.values()),
        stop=None if stop is None else stop[1].shifted(stop[0]),
        steps=tuple(_step_dict(i, step, ends[i] if i < len(ends) else None)
                    for i, step in enumerate(sequence.steps)))
