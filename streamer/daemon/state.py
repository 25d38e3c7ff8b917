"""The daemon's state, and the operations that change it, each one journalled.

The state is the queue, the running job, whether the queue is held (and why), the last
finished jobs, the known axis positions and the next job id. Start-up recovery rebuilds it
from the journal (:mod:`~cfstream.streamer.daemon.recovery`); from then on the intake, the
control requests and the motion hand-off change what the journal records through the
operations here, which journal each change before they return, so a change is journalled the
same way whichever door it came through and the journal replays to the same state after a
restart. Everything runs on the supervisor's thread; the motion thread never touches it.
"""

from __future__ import annotations

import logging
import os
import threading
from collections import Counter, deque
from collections.abc import Mapping
from typing import Any

from cfstream.profiles.validate import finite_real
from cfstream.streamer.config import DaemonLimits
from cfstream.streamer.daemon.journal import Journal
from cfstream.streamer.daemon.spool import QueuedJob, Spool
from cfstream.streamer.loop.runner import Progress

log = logging.getLogger("cfstream.daemon")

#: finished jobs kept for ``status``
LAST_RESULTS = 10
#: submission keys remembered (the newest; a client retries within seconds)
SUBMISSION_KEYS_KEPT = 10_000


class DaemonState:
    """The state of one daemon, journalled into ``journal``, its job files in ``spool``.

    ``cancel`` is the motion thread's cancel event: setting it asks the running job for a
    controlled stop (:meth:`cancel_current`).
    """

    def __init__(self, journal: Journal, spool: Spool, cancel: threading.Event) -> None:
        self.journal = journal
        self.spool = spool
        self._cancel = cancel
        self.queue: list[QueuedJob] = []
        self.current: QueuedJob | None = None
        self.cancel_reason: str | None = None
        self.held: str | None = None
        self.positions: dict[str, float] = {}
        self.positions_restored = False
        self.last_results: deque[dict[str, Any]] = deque(maxlen=LAST_RESULTS)
        #: job ends by terminal state since the daemon started (for the metrics)
        self.ends: Counter[str] = Counter()
        self.next_id = 1
        self.stopping = False
        #: the config's bounds (the supervisor puts them in force, at start and on reload)
        self.limits = DaemonLimits()
        #: submission key -> (job id, name) of the submit it was first sent with, oldest first
        self.submissions: dict[str, tuple[str, str]] = {}

    # -- jobs arriving ------------------------------------------------------------------------

    def new_id(self) -> str:
        """The next job id, ``000001`` onward (continued from the journal after a restart)."""
        job_id, self.next_id = f"{self.next_id:06d}", self.next_id + 1
        return job_id

    def accept(self, item: QueuedJob, via: str, submission_key: str | None = None) -> QueuedJob:
        """Journal a validated job ``accepted`` and queue it; ``submission_key`` (a client's,
        see :meth:`remember_submission`) is journalled with it: it survives a crash exactly
        when the acceptance does."""
        keyed = {} if submission_key is None else {"submission_key": submission_key}
        self.journal.append("accepted", job=item.job_id, name=item.name,
                            file=self.relative(item.path), via=via, **keyed)
        self.queue.append(item)
        if submission_key is not None:
            self.remember_submission(submission_key, item.job_id, item.name)
        log.info("job %s accepted (%s), %d in queue", item.label(), via, len(self.queue))
        return item

    def remember_submission(self, key: str, job_id: str, name: str) -> None:
        """Remember that the submit sent with ``key`` queued job ``job_id``: a retry with the
        same key is answered with it instead of queueing again."""
        self.submissions[key] = (job_id, name)
        if len(self.submissions) > SUBMISSION_KEYS_KEPT:
            del self.submissions[next(iter(self.submissions))]

    def queue_full(self) -> bool:
        """Whether ``limits.queue_limit`` jobs are queued or running: no more are taken."""
        return len(self.queue) + (self.current is not None) >= self.limits.queue_limit

    def reject(self, job_id: str, name: str, path: str, reason: str) -> None:
        """File an invalid job into ``failed/`` with its reason and journal it ``rejected``
        (see :meth:`terminal`)."""
        self.terminal("rejected", job_id, name, path, reason)

    # -- the running job ----------------------------------------------------------------------

    def may_start_next(self) -> bool:
        """Whether the next job may start: one is queued, none runs, the queue is not held
        and the daemon is not stopping."""
        return (self.current is None and bool(self.queue) and self.held is None
                and not self.stopping)

    def start_next(self) -> QueuedJob:
        """Take the next queued job as the running one, journalled ``started`` at the known
        positions (read from the drives just before: from now on they are measured, not
        restored from the journal)."""
        item = self.current = self.queue.pop(0)
        self.cancel_reason = None
        self.positions_restored = False
        self.journal.append("started", job=item.job_id, name=item.name,
                            positions=self.positions)
        log.info("job %s started at %s", item.label(), format_positions(self.positions))
        return item

    def checkpoint(self, progress: Progress) -> None:
        """Journal the running job's ``progress`` and the positions it reports."""
        if self.current is None:
            return
        self.positions.update(progress_positions(progress))
        self.journal.append("progress", job=self.current.job_id,
                            fraction=round(progress.fraction, 4), positions=self.positions)

    def cancel_current(self, reason: str) -> None:
        """Ask the running job for a controlled stop; it ends ``cancelled`` with ``reason``."""
        self.cancel_reason = reason
        self._cancel.set()

    def end_current(self) -> QueuedJob | None:
        """The job that was running, no longer running (its end still to be recorded by
        :meth:`terminal`); None when none was."""
        item, self.current = self.current, None
        return item

    # -- jobs ending ----------------------------------------------------------------------------

    def terminal(self, status: str, job_id: str, name: str, path: str, reason: str,
                 summary: Mapping[str, Any] | None = None) -> None:
        """File a job into ``done/`` or ``failed/`` and record its one terminal state.

        Filing comes first, so that whoever sees the end (journal, status) finds the files;
        a restart after a crash between the two takes the end from the files (see
        :mod:`~cfstream.streamer.daemon.recovery`). A file that cannot be filed (an
        OSError) is left where it is and logged, and the end journalled all the same:
        crashing instead would meet the same job again at every restart, before the end
        that lets it go was ever recorded.
        """
        done = status == "done"
        self._file(path, job_id, done, None if done else f"{status}: {reason}", summary)
        fields: dict[str, Any] = {"job": job_id, "name": name,
                                  "positions": dict(self.positions)}
        if reason:
            fields["reason"] = reason
        for key in ("duration", "final_position_error", "max_deflection", "residual_vibration"):
            if summary is not None and key in summary:  # strict JSON: no NaN in the journal
                fields[key] = finite_real(summary[key])
        if summary is not None and summary.get("sway_exceeded"):  # done, the load not calm
            fields["sway_exceeded"] = True
        stop = summary.get("stop") if summary is not None else None
        if isinstance(stop, Mapping):  # how a stopped move was stopped (runner.StopReport)
            fields["stop"] = {"kind": stop.get("kind"), "reason": stop.get("reason"),
                              **{key: finite_real(stop.get(key))
                                 for key in ("requested_at", "at_rest_at")}}
        self.last_results.append(self.journal.append(status, **fields))
        if not done:  # once journalled: what is pruned is only ever a job ended before
            self.prune_failed()
        self.ends[status] += 1
        level = logging.INFO if done else logging.WARNING
        log.log(level, "job %s %s %s%s", job_id, name, status, f": {reason}" if reason else "")

    def _file(self, path: str, job_id: str, done: bool, note: str | None,
              summary: Mapping[str, Any] | None) -> None:
        """Spool.finish, an OSError logged instead of raised."""
        try:
            self.spool.finish(path, job_id=job_id, done=done, note=note, result=summary)
        except OSError as exc:
            log.error("job %s: cannot file %s into %s/ (%s); left where it is", job_id,
                      self.relative(path), "done" if done else "failed", exc)

    def prune_failed(self) -> None:
        """Keep the newest ``limits.failed_keep`` jobs in ``failed/``; an OSError is logged
        (the jobs are filed and journalled: only disk space is at stake)."""
        try:
            pruned = self.spool.prune_failed(self.limits.failed_keep)
        except OSError as exc:
            log.error("failed/: cannot delete the oldest jobs (%s)", exc)
            return
        if pruned:
            log.info("failed/: deleted the %d oldest job(s), past daemon.failed_keep (%d)",
                     pruned, self.limits.failed_keep)

    def drop(self, item: QueuedJob, status: str, reason: str) -> None:
        """Take a queued job off the queue, ending it ``status`` (see :meth:`terminal`)."""
        self.queue.remove(item)
        self.terminal(status, item.job_id, item.name, item.path, reason)

    # -- holding the queue ----------------------------------------------------------------------

    def hold(self, reason: str) -> None:
        """Hold the queue until ``cfstream resume`` (journalled: it survives a restart)."""
        self.held = reason
        self.journal.append("held", reason=reason)
        log.warning("queue held: %s (release with `cfstream resume`)", reason)

    def release(self) -> None:
        """Release the held queue."""
        self.held = None
        self.journal.append("released")
        log.info("queue released")

    # -- reading it -----------------------------------------------------------------------------

    def phase(self) -> str:
        """``stopping``, ``running``, ``held`` or ``idle``."""
        if self.stopping:
            return "stopping"
        if self.current is not None:
            return "running"
        return "held" if self.held is not None else "idle"

    def relative(self, path: str) -> str:
        """``path`` relative to the state directory, as the journal and the log name it."""
        return os.path.relpath(path, self.spool.root)


def result_positions(summary: Mapping[str, Any]) -> dict[str, float]:
    """The axes' final positions in a result; an axis that never reported one is left out,
    and so is anything not shaped as the runner writes it (a result read back from disk)."""
    axes = summary.get("axes")
    if not isinstance(axes, Mapping):
        return {}
    return {str(axis): position for axis, a in axes.items()
            if isinstance(a, Mapping) and (position := finite_real(a.get("position"))) is not None}


def progress_positions(progress: Progress) -> dict[str, float]:
    """The positions in a progress report; NaN (no feedback in that tick) is left out, so the
    journal and the status reply (strict JSON) keep the last known one."""
    return {axis: position for axis, state in progress.axes.items()
            if (position := finite_real(state.position)) is not None}


def format_positions(positions: Mapping[str, float]) -> str:
    """The positions as the log shows them: ``trolley 1.2000 m, ...`` (``no axes``)."""
    return ", ".join(f"{axis} {x:.4f} m" for axis, x in positions.items()) or "no axes"
