"""One job on the drives its config names, as ``cfstream run`` and the public API run it:
nothing is powered until the job has passed its plan-time checks.

A CAN drive's enable powers the motor and releases its brake, so the order is: plan and check
(a relative job before any drive is opened; a target job from the positions the drives report
while still unpowered), enable, then run each step from the positions the enabled drives
report (:mod:`cfstream.streamer.loop.sequence`: a relative step's setpoints do not depend on
its start; a target step is planned again only if an axis is elsewhere). The drives are
disabled and closed on the way out, whatever happens.

A standalone run opens its drives afresh: a simulated plant starts at its configured
``position`` (0 m by default), at rest and calm, so a job that moves there and back is one job
of ``steps``; the daemon keeps its drives, their positions and their sway, from job to job.
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Callable, Iterator, Mapping

from cfstream.drivers.base import Drive, SupportsPositionAtRest
from cfstream.profiles.stop import check_stop_at
from cfstream.streamer.config import Config
from cfstream.streamer.jobs import Job
from cfstream.streamer.loop.axes import open_drives
from cfstream.streamer.loop.runner import JobResult, Progress, start_positions
from cfstream.streamer.loop.sequence import (
    PreparedSequence,
    job_steps,
    prepare_sequence,
    run_sequence,
)


@contextlib.contextmanager
def ready_job(job: Job, config: Config, *, traffic_log: str | None = None,
              once_open: contextlib.AbstractContextManager[object] | None = None,
              check: Callable[[PreparedSequence], None] | None = None,
              ) -> Iterator[tuple[PreparedSequence, dict[str, Drive]]]:
    """Yield ``(prepared, drives)``: ``job`` (every step) planned and checked from where its
    axes are, and their drives opened and enabled; on exit the drives are disabled and closed.

    A job that cannot be planned or breaks a limit raises PlanError with no drive enabled (a
    relative job, with none even opened). ``traffic_log`` is open_drives's. ``once_open`` is
    entered once the drives are open, before any is enabled, and left before they are closed
    (``cfstream run``'s signal handlers: a Ctrl-C while opening aborts, later it stops).
    ``check`` is called with each plan, as soon as it is made (before any drive is enabled
    when it can be), and may refuse it (an InputError: nothing moves; ``--stop-at`` beyond
    the planned duration).
    """
    def checked(prepared: PreparedSequence | None) -> PreparedSequence | None:
        if check is not None and prepared is not None:
            check(prepared)
        return prepared

    relative = all(m.target is None for step in job_steps(job) for m in step.moves)
    prepared = checked(prepare_sequence(job, config)) if relative else None
    with (open_drives(config, list(job.axes), traffic_log=traffic_log,
                      enable=False) as drives, once_open or contextlib.nullcontext()):
        if prepared is None:
            prepared = checked(_plan_unpowered(job, config, drives))
        for drive in drives.values():
            drive.enable()
        if prepared is None:  # a drive that tells its position only once enabled
            prepared = checked(prepare_sequence(job, config, start_positions(job, drives)))
        assert prepared is not None
        yield prepared, drives


def run_configured(job: Job, config: Config, *, speed: str = "realtime",
                   progress: Callable[[Progress], None] | None = None,
                   cancel: threading.Event | None = None, log_path: str | None = None,
                   traffic_log: str | None = None, stop_at: float | None = None) -> JobResult:
    """Run ``job`` on the drives ``config`` names: :func:`ready_job`, then
    :func:`~cfstream.streamer.loop.sequence.run_sequence` with these arguments (``stop_at``
    refused, InputError, beyond the planned duration before anything is enabled)."""
    def check(prepared: PreparedSequence) -> None:
        if stop_at is not None:
            check_stop_at(stop_at, prepared.planned_duration, "stop_at")

    with ready_job(job, config, traffic_log=traffic_log, check=check) as (prepared, drives):
        return run_sequence(prepared, config, drives, speed=speed, progress=progress,
                            cancel=cancel, log_path=log_path, stop_at=stop_at)


def _plan_unpowered(job: Job, config: Config,
                    drives: Mapping[str, Drive]) -> PreparedSequence | None:
    """The job planned from the positions its drives report before they are enabled (a bad
    target is refused with nothing powered); None when a drive can tell its position only
    once enabled (no SupportsPositionAtRest): the job is planned then."""
    starts = {}
    for axis in job.axes:
        drive = drives[axis]
        if not isinstance(drive, SupportsPositionAtRest):
            return None
        starts[axis] = drive.position_at_rest()
    return prepare_sequence(job, config, starts)
