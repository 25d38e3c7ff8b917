"""One job on the drives its config names, as ``cfstream run`` and the public API run it:
nothing is powered until the job has passed its plan-time checks.

A CAN drive's enable powers the motor and releases its brake, so the order is: plan and check
(a relative job before any drive is opened; a target job from the positions the drives report
while still unpowered), enable, then start from the positions the enabled drives report (a
relative job's setpoints do not depend on its start; a target job is planned again only if an
axis has moved). The drives are disabled and closed on the way out, whatever happens.
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Callable, Iterator, Mapping

from cfstream.drivers.base import Drive, SupportsPositionAtRest
from cfstream.streamer.config import Config
from cfstream.streamer.jobs import Job
from cfstream.streamer.loop.axes import open_drives
from cfstream.streamer.loop.runner import (
    JobResult,
    PreparedJob,
    Progress,
    prepare,
    run_prepared,
    start_positions,
)


@contextlib.contextmanager
def ready_job(job: Job, config: Config, *, traffic_log: str | None = None,
              once_open: contextlib.AbstractContextManager[object] | None = None,
              ) -> Iterator[tuple[PreparedJob, dict[str, Drive]]]:
    """Yield ``(prepared, drives)``: ``job`` planned and checked from where its axes are, and
    their drives opened and enabled; on exit the drives are disabled and closed.

    A job that cannot be planned or breaks a limit raises PlanError with no drive enabled (a
    relative job, with none even opened). ``traffic_log`` is open_drives's. ``once_open`` is
    entered once the drives are open, before any is enabled, and left before they are closed
    (``cfstream run``'s signal handlers: a Ctrl-C while opening aborts, later it stops).
    """
    relative = all(move.target is None for move in job.moves)
    prepared = prepare(job, config) if relative else None
    with (open_drives(config, [m.axis for m in job.moves], traffic_log=traffic_log,
                      enable=False) as drives, once_open or contextlib.nullcontext()):
        if prepared is None:
            prepared = _plan_unpowered(job, config, drives)
        for drive in drives.values():
            drive.enable()
        yield _at_measured_start(prepared, relative, job, config, drives), drives


def run_configured(job: Job, config: Config, *, speed: str = "realtime",
                   progress: Callable[[Progress], None] | None = None,
                   cancel: threading.Event | None = None, log_path: str | None = None,
                   traffic_log: str | None = None) -> JobResult:
    """Run ``job`` on the drives ``config`` names: :func:`ready_job`, then
    :func:`~cfstream.streamer.loop.runner.run_prepared` with these arguments."""
    with ready_job(job, config, traffic_log=traffic_log) as (prepared, drives):
        return run_prepared(prepared, config, drives, speed=speed, progress=progress,
                            cancel=cancel, log_path=log_path)


def _plan_unpowered(job: Job, config: Config, drives: Mapping[str, Drive]) -> PreparedJob | None:
    """The job planned from the positions its drives report before they are enabled (a bad
    target is refused with nothing powered); None when a drive can tell its position only
    once enabled (no SupportsPositionAtRest): the job is planned then."""
    starts = {}
    for move in job.moves:
        drive = drives[move.axis]
        if not isinstance(drive, SupportsPositionAtRest):
            return None
        starts[move.axis] = drive.position_at_rest()
    return prepare(job, config, starts)


def _at_measured_start(prepared: PreparedJob | None, relative: bool, job: Job, config: Config,
                       drives: Mapping[str, Drive]) -> PreparedJob:
    """The job from where the enabled drives report their axes: a relative job's plan moved
    there, a target job's kept if no axis has moved since it was planned, else planned now."""
    starts = start_positions(job, drives)
    if relative:
        assert prepared is not None  # planned before any drive was opened
        return prepared.starting_from(starts)
    if prepared is not None and all(a.start == starts[a.name] for a in prepared.axes):
        return prepared
    return prepare(job, config, starts)
