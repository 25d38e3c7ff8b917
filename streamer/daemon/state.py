"""The daemon's state, and the operations that change it, each one journalled.

The state is the queue, the running job, whether the queue is held (and why), the last
finished jobs, the known axis positions and the next job id. Start-up recovery rebuilds it
from the journal (:mod:`~cfstream.streamer.daemon.recovery`); from then on the intake, the
control requests and the motion hand-off change what the journal records through the
operations here, which journal each change before they return, so a change is journalled the
same way whichever door it came through and the journal replays to the same state after a
restart. Everything runs on the supervisor's thread; the motion thread never touches it.

A state directory that cannot be written (a full disk, a quota, an I/O error) puts the state
in a *disk fault* (:attr:`DaemonState.disk_fault`), which holds the queue and refuses new work
until :meth:`DaemonState.retry_disk` finds the directory writable again. The changes asked
for (a job accepted, a move started, the queue released) are refused while the journal cannot
record them. What has already happened (a move's end, a hold) cannot be refused: its record
waits in memory, in order, and is written once the disk takes it; should the daemon die
meanwhile, the restart finds the move ``started`` and records it ``aborted``, holding the
queue. A job file that cannot be filed is journalled ``unfiled`` and filed again later, so
the journal never loses sight of it (it is not a new job).
"""

from __future__ import annotations

import contextlib
import errno
import logging
import os
import threading
from collections import Counter, deque
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from cfstream.profiles.validate import finite_real
from cfstream.streamer.config import DaemonLimits
from cfstream.streamer.daemon.journal import Journal, new_record
from cfstream.streamer.daemon.spool import QueuedJob, Spool
from cfstream.streamer.durable import probe_space
from cfstream.streamer.loop.runner import Progress

log = logging.getLogger("cfstream.daemon")

#: finished jobs kept for ``status``
LAST_RESULTS = 10
#: submission keys remembered (the newest; a client retries within seconds)
SUBMISSION_KEYS_KEPT = 10_000
#: bytes written (and removed) to find whether a faulty state directory takes writes again
PROBE_BYTES = 64 * 1024
#: errors filing a job that mean the filesystem, not that one file, is at fault
_DISK_ERRORS = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EIO, errno.EROFS})


@dataclass(frozen=True)
class _Filing:
    """A job file still to be filed into ``done/`` or ``failed/`` (see Spool.finish)."""

    path: str
    job_id: str
    done: bool
    note: str | None
    summary: Mapping[str, Any] | None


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
        #: why the state directory cannot be written now (the queue holds), or None
        self.disk_fault: str | None = None
        self._unwritten: list[dict[str, Any]] = []  # what happened, not yet journalled
        self._unfiled: list[_Filing] = []

    # -- jobs arriving ------------------------------------------------------------------------

    def new_id(self) -> str:
        """The next job id, ``000001`` onward (continued from the journal after a restart)."""
        job_id, self.next_id = f"{self.next_id:06d}", self.next_id + 1
        return job_id

    def accept(self, item: QueuedJob, via: str, submission_key: str | None = None,
               sha256: str | None = None) -> QueuedJob:
        """Journal a validated job ``accepted`` and queue it; OSError when the journal
        cannot record it (then it is not queued). ``submission_key`` (a client's, see
        :meth:`remember_submission`) is journalled with it: it survives a crash exactly when
        the acceptance does; so is ``sha256``, of the text validated, which a restart checks
        the job's file against."""
        extra = {key: value for key, value in (("submission_key", submission_key),
                                                ("sha256", sha256)) if value is not None}
        self._asked("accepted", job=item.job_id, name=item.name,
                    file=self.relative(item.path), via=via, **extra)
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
                and not self.stopping and self.disk_fault is None)

    def start_next(self) -> QueuedJob | None:
        """Take the next queued job as the running one, journalled ``started`` at the known
        positions (read from the drives just before: from now on they are measured, not
        restored from the journal); None, the job left queued, when the journal cannot
        record the start: no move starts unrecorded."""
        item = self.queue[0]
        try:
            self._asked("started", job=item.job_id, name=item.name, positions=self.positions)
        except OSError:
            return None
        self.current = self.queue.pop(0)
        self.cancel_reason = None
        self.positions_restored = False
        log.info("job %s started at %s", item.label(), format_positions(self.positions))
        return item

    def checkpoint(self, progress: Progress) -> None:
        """Journal the running job's ``progress`` and the positions it reports."""
        if self.current is None:
            return
        self.positions.update(progress_positions(progress))
        # a checkpoint is only a hint (a restart aborts the move either way): one the disk
        # refuses is left out, not kept for later
        with contextlib.suppress(OSError):
            self._asked("progress", job=self.current.job_id,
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

    def terminal(self, status: str, job_id: str, name: str, path: str | None, reason: str,
                 summary: Mapping[str, Any] | None = None) -> None:
        """File a job into ``done/`` or ``failed/`` and record its one terminal state.

        Filing comes first, so that whoever sees the end (journal, status) finds the files;
        a restart after a crash between the two takes the end from the files (see
        :mod:`~cfstream.streamer.daemon.recovery`). A file that cannot be filed (an
        OSError) is left where it is, logged, journalled ``unfiled`` and filed again later
        (see :meth:`retry_disk`); the end is journalled all the same: crashing instead would
        meet the same job again at every restart. ``path`` None: the job has no file.
        """
        done = status == "done"
        fields: dict[str, Any] = {"job": job_id, "name": name,
                                  "positions": dict(self.positions)}
        if path is not None and not self._file(
                _Filing(path, job_id, done, None if done else f"{status}: {reason}", summary)):
            fields["unfiled"] = True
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
        self.last_results.append(self._happened(status, **fields))
        if not done:  # once journalled: what is pruned is only ever a job ended before
            self.prune_failed()
        self.ends[status] += 1
        level = logging.INFO if done else logging.WARNING
        log.log(level, "job %s %s %s%s", job_id, name, status, f": {reason}" if reason else "")

    def _file(self, filing: _Filing) -> bool:
        """Spool.finish; whether it went through. A failure is logged and kept to be tried
        again; one of the filesystem's (ENOSPC, ...) is a disk fault."""
        try:
            self.spool.finish(filing.path, job_id=filing.job_id, done=filing.done,
                              note=filing.note, result=filing.summary)
        except OSError as exc:
            log.error("job %s: cannot file %s into %s/ (%s); left where it is", filing.job_id,
                      self.relative(filing.path), "done" if filing.done else "failed", exc)
            self._unfiled.append(filing)
            if exc.errno in _DISK_ERRORS:
                self.disk_failed(exc)
            return False
        return True

    def file_again(self, path: str, job_id: str, status: str, reason: str) -> None:
        """File the job that ended ``status`` and was left ``unfiled`` (see :meth:`terminal`),
        its end already journalled."""
        self._file(_Filing(path, job_id, status == "done",
                           None if status == "done" else f"{status}: {reason}", None))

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
        self._happened("held", reason=reason)
        log.warning("queue held: %s (release with `cfstream resume`)", reason)

    def release(self) -> None:
        """Release the held queue; OSError, the queue still held, when the journal cannot
        record it."""
        self._asked("released")
        self.held = None
        log.info("queue released")

    # -- the journal and a disk that fails ------------------------------------------------------

    def _asked(self, event: str, **fields: Any) -> dict[str, Any]:
        """Journal a change asked for, which is not made unless recorded: OSError during a
        disk fault, or when the write fails (which starts one)."""
        if self.disk_fault is not None:
            raise OSError(errno.EAGAIN, self.disk_fault)
        try:
            return self.journal.append(event, **fields)
        except OSError as exc:
            self.disk_failed(exc)
            raise

    def _happened(self, event: str, **fields: Any) -> dict[str, Any]:
        """Journal what has happened and cannot be refused; when the journal cannot take it
        (or still has older records waiting) it waits, in order, for :meth:`retry_disk`."""
        if not self._unwritten:
            try:
                return self.journal.append(event, **fields)
            except OSError as exc:
                self.disk_failed(exc)
        record = new_record(event, **fields)
        self._unwritten.append(record)
        return record

    def disk_failed(self, exc: OSError) -> None:
        """Enter (or stay in) the disk fault ``exc`` reports: the queue holds, new work is
        refused, until :meth:`retry_disk` succeeds."""
        if self.disk_fault is None:
            self.disk_fault = ("the state directory cannot be written "
                               f"({exc.strerror or exc}): new jobs refused")
            log.error("%s; the queue holds until it can be written again", self.disk_fault)

    def retry_disk(self) -> bool:
        """Try what a disk fault refused again: a probe write, the records waiting (in
        order), the files still to file. Clears the fault once all of it went through;
        whether it has (True also when there was none)."""
        if self.disk_fault is None:
            return True
        try:
            probe_space(self.spool.root, PROBE_BYTES)
            while self._unwritten:
                self.journal.write(self._unwritten[0])
                self._unwritten.pop(0)
        except OSError:
            return False
        unfiled, self._unfiled = self._unfiled, []
        self.disk_fault = None
        for filing in unfiled:  # one that fails for the filesystem brings the fault back
            self._file(filing)
        if self.disk_fault is None:
            log.warning("the state directory can be written again: %s", "queue held"
                        if self.held is not None else "the queue goes on")
        return self.disk_fault is None

    # -- reading it -----------------------------------------------------------------------------

    def phase(self) -> str:
        """``stopping``, ``running``, ``held`` or ``idle``."""
        if self.stopping:
            return "stopping"
        if self.current is not None:
            return "running"
        return "held" if self.held is not None or self.disk_fault is not None else "idle"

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
