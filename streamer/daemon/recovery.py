"""Start-up recovery: the daemon's state rebuilt from the journal and the spool after a restart.

A restart may follow a clean shutdown, a crash or a kill -9 at any point, so the journal and
the spool are taken as they are found. A job found ``started`` in the journal was interrupted:
it is recorded ``aborted``, moved to ``failed/`` and the queue held; it is never resumed. A job
still queued is validated again (the config may have changed meanwhile) and checked to be the
text accepted, and a file in ``queue/`` that the journal never recorded is admitted as if it
had just arrived. The journal decides: a file carrying the id of a job it records is that
job's, and a finished job's file left in ``queue/`` (``unfiled``) is filed, never run again.
A job's file is only ever one in ``queue/``. A submitted job waits under a hidden pending
name until its acceptance is journalled: one journalled is given its place, one not is
deleted (its client was never told it was taken), as are the temporaries of writes a crash
cut short.
"""

from __future__ import annotations

import logging
import os

from cfstream.errors import InputError
from cfstream.streamer.daemon.intake import Intake, text_digest
from cfstream.streamer.daemon.journal import (
    HOLDING_EVENTS,
    MOVING_EVENTS,
    JobHistory,
    read_records,
    replay,
)
from cfstream.streamer.daemon.spool import FiledEnd, QueuedJob, job_id_of
from cfstream.streamer.daemon.state import DaemonState, format_positions, result_positions

log = logging.getLogger("cfstream.daemon")


class Recovery:
    """Rebuilds a fresh ``state`` from its journal and spool, admitting through ``intake``."""

    def __init__(self, state: DaemonState, intake: Intake) -> None:
        self.state = state
        self.spool = state.spool
        self.intake = intake

    def recover(self) -> None:
        """Rebuild the state from the journal; an interrupted job is aborted, never resumed.

        A job is filed before its end is journalled (see
        :meth:`~cfstream.streamer.daemon.state.DaemonState.terminal`): one that a crash left
        filed, wholly or in part, without its end in the journal ends as filed instead
        (:meth:`_end_as_filed`), and so does a job rejected into ``failed/`` on arrival
        before the journal had any record of it. That trusts what is filed under a job's
        ``<id>-<name>`` to be its own, so no id is given twice: not one the journal has
        seen (compaction keeps the next id), nor one a name in ``done/`` or ``failed/``
        carries (a job file moved back into ``queue/`` by hand gets a new id).
        """
        state = self.state
        records, skipped = read_records(state.journal.path)
        if skipped:
            log.warning("journal: skipped %d unreadable line(s) (torn by a power loss?)",
                        skipped)
        replayed = replay(records)
        state.next_id, state.held = replayed.next_id, replayed.held
        state.positions = dict(replayed.positions)
        state.positions_restored = bool(state.positions)
        state.last_results.extend(dict(history.record) for history in replayed.results())
        for history in replayed.jobs.values():
            if history.submission_key is not None:
                state.remember_submission(history.submission_key, history.job, history.name)
        for history in replayed.unfinished():
            path = self.spool.queued_path(history.job, history.file)
            if path is not None and not os.path.lexists(path):  # accepted, not yet in place
                self.spool.complete_submission(path)
            filed = self.spool.filed_end(path, history.job) if path is not None else None
            if path is not None and filed is not None:
                self._end_as_filed(history.job, history.name, path, filed,
                                   started=history.state in MOVING_EVENTS)
            elif history.state in MOVING_EVENTS:
                reason = ("the daemon stopped during the move (crash or power loss); "
                          "not resumed")
                state.terminal("aborted", history.job, history.name, path, reason)
                state.hold(f"aborted: job {history.job} {history.name} was interrupted; "
                           "check the machine")
            elif path is not None and os.path.exists(path):
                self._requeue(history, path)
            else:
                state.terminal("failed", history.job, history.name, path,
                               "its spool file is missing")
        for history in replayed.results():
            if history.record.get("unfiled"):
                self._file_again(history)
        self._journal_unrecorded_rejections(replayed.next_id)
        self._clean_queue()
        state.next_id = max(state.next_id, self.spool.highest_id() + 1)
        self._admit_unrecorded(replayed.next_id, set(replayed.jobs),
                               {history.file for history in replayed.jobs.values()})
        state.prune_failed()  # daemon.failed_keep may have been lowered meanwhile
        if state.positions_restored:
            log.info("last known positions from the journal: %s", format_positions(
                state.positions))

    def _clean_queue(self) -> None:
        """Delete the submissions a crash left pending (never journalled, so never
        accepted: their clients got no answer) and temporaries, in one log line."""
        names = self.spool.clean_queue()
        if names:
            shown = ", ".join(names[:5]) + (f" and {len(names) - 5} more" if len(names) > 5
                                            else "")
            log.warning("queue/: deleted %d file(s) a crash left, never accepted: %s",
                        len(names), shown)

    def _admit_unrecorded(self, next_id: int, known_jobs: set[str],
                          known: set[str | None]) -> None:
        """Admit the files in ``queue/`` the journal does not know (queued, or rejected
        while being filed, just before a crash: their ids are ``next_id``, the journal's
        next, on). One with an id given before gets a new id: what is filed under the old
        one is not its own. A file under a name the journal records, or carrying the id of
        a job it records (``known_jobs``), is that job's, however it ended: never admitted
        again (the journal, not the listing, says what is to run)."""
        filed_ids = self.spool.filed_ids()
        for name in sorted(os.listdir(self.spool.queue)):
            path = os.path.join(self.spool.queue, name)
            job_id = job_id_of(name)
            if name.startswith(".") or self.state.relative(path) in known:
                continue
            if job_id in known_jobs:
                log.warning("queue/%s carries the id of job %s, which the journal records: "
                            "not admitted (submit it again to run it)", name, job_id)
                continue
            if self._ended_rejected(path, next_id):
                continue
            if job_id is None or int(job_id) < next_id or int(job_id) in filed_ids:
                job_id = self.state.new_id()
                log.warning("queue/%s carries an id given before: it is job %s", name, job_id)
            self.state.next_id = max(self.state.next_id, int(job_id) + 1)
            self.intake.admit(path, name, job_id=job_id)

    def _journal_unrecorded_rejections(self, next_id: int) -> None:
        """Journal the jobs a crash left rejected into ``failed/`` on arrival before the
        journal had a record of them: their ids are ``next_id`` (the journal's next) on."""
        for name in self.spool.failed_jobs():
            self._ended_rejected(os.path.join(self.spool.failed, name), next_id)

    def _ended_rejected(self, path: str, next_id: int) -> bool:
        """Journal ``path``'s job as its filed rejection, if its id is one the journal has
        not seen (``next_id`` on) and its rejection was filed (wholly, or its note only);
        whether it was."""
        name = os.path.basename(path)
        job_id = job_id_of(name)
        if job_id is None or int(job_id) < next_id:
            return False
        filed = self.spool.filed_end(path, job_id)
        if filed is None or filed.status != "rejected":
            return False
        self._end_as_filed(job_id, name.removeprefix(f"{job_id}-"), path, filed, started=False)
        return True

    def _end_as_filed(self, job_id: str, name: str, path: str, filed: FiledEnd, *,
                      started: bool) -> None:
        """Journal the end of a job that the daemon stopped after filing (or while filing)
        and before journalling it, as the filed note or result says, and hold the queue as
        that end did (HOLDING_EVENTS, after the job ``started``).
        Filing it again completes what was cut short."""
        log.warning("job %s %s was filed as %s before the daemon stopped; journalling that",
                    job_id, name, filed.status)
        if filed.result is not None:
            self.state.positions.update(result_positions(filed.result))
        self.state.terminal(filed.status, job_id, name, path, filed.reason, filed.result)
        if started and filed.status in HOLDING_EVENTS:
            self.state.hold(f"{filed.status}: {filed.reason} (job {job_id} {name})")

    def _file_again(self, history: JobHistory) -> None:
        """File a finished job the journal records ``unfiled``, if its file is still in
        ``queue/``."""
        path = self.spool.queued_path(history.job, history.file)
        if path is not None and os.path.lexists(path):
            log.info("job %s %s ended %s; filing it now", history.job, history.name,
                     history.state)
            self.state.file_again(path, history.job, history.state,
                                  str(history.record.get("reason", "")))

    def _requeue(self, history: JobHistory, path: str) -> None:
        """Queue again a job the journal has accepted and the restart found still queued, if
        its file still holds the text accepted and it is still valid (the config may have
        changed); else reject it."""
        job_id, name = history.job, os.path.basename(path)
        try:
            text = self.spool.read(path)
            accepted = history.record.get("sha256")
            if accepted is not None and text_digest(text) != accepted:
                self.state.reject(job_id, name, path, "its file has changed since it was "
                                  "accepted: not the job that was asked for")
                return
            job = self.intake.validate(path, text)
        except InputError as exc:
            self.state.reject(job_id, name, path,
                              f"invalid under the current configuration: {exc}")
            return
        self.state.queue.append(QueuedJob(job_id, job, path))
        log.info("job %s %s still queued from before the restart", job_id, job.name)
