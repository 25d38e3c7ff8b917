"""The daemon's intake: jobs arriving in ``incoming/`` are admitted into the queue or rejected.

A job is validated when it arrives, under the config in force and from the known positions;
an invalid one is rejected into ``failed/`` and never reaches the drives. Before that, the file
renamed into ``queue/`` is replaced by the daemon's own copy of the text read (mode 0640): its
dropper keeps no handle on what is validated and run (a second name for the file, an open
descriptor), and the ``accepted`` record holds the text's sha256, which a restart checks.
Admitted jobs are validated again after a reload, since the new config may not fit them. A
submit over the control socket and start-up recovery use the same validation
(:meth:`Intake.validate`).
"""

from __future__ import annotations

import dataclasses
import hashlib
import logging
import os

from cfstream.errors import ConfigError, InputError
from cfstream.streamer.daemon.machine import Machine
from cfstream.streamer.daemon.spool import Arrival, QueuedJob, job_id_of, spool_name
from cfstream.streamer.daemon.state import DaemonState
from cfstream.streamer.daemon.validation import validate_job
from cfstream.streamer.jobs import Job

log = logging.getLogger("cfstream.daemon")


class Intake:
    """Admits the jobs of one daemon's ``state`` under ``machine``'s config."""

    def __init__(self, state: DaemonState, machine: Machine) -> None:
        self.state = state
        self.machine = machine
        #: arrivals (name, change time) refused but not movable out of incoming/
        self._left_alone: set[tuple[str, int]] = set()
        self._waiting = False  # arrivals wait in incoming/ for room in the queue (logged)

    def validate(self, path: str, text: str | None = None) -> Job:
        """The job in ``path`` (or its ``text``) validated under the config in force and the
        known positions (see :func:`~cfstream.streamer.daemon.validation.validate_job`)."""
        return validate_job(self.state.spool, path, text, self.machine.config,
                            self.state.positions)

    def admit_arrivals(self) -> None:
        """Move each file waiting in ``incoming/`` into ``queue/`` under a new job id, in
        arrival order, and admit it (:meth:`admit`); while the queue is full
        (``daemon.queue_limit``) they wait in ``incoming/``."""
        for arrival in self.state.spool.arrivals():
            if self.state.disk_fault is not None:  # they wait in incoming/ until it clears
                return
            if (arrival.name, arrival.changed_ns) in self._left_alone:
                continue
            if self.state.queue_full():
                if not self._waiting:
                    log.warning("queue full (daemon.queue_limit: %d): files in incoming/ "
                                "wait there", self.state.limits.queue_limit)
                self._waiting = True
                return
            self._waiting = False
            job_id = self.state.new_id()
            try:
                path = self.state.spool.enqueue(arrival.path, job_id)
            except FileNotFoundError:  # its writer took it back since the scan
                continue
            except OSError as exc:
                self._refuse_arrival(arrival, job_id, exc)
                continue
            self.admit(path, arrival.name, job_id=job_id)

    def _refuse_arrival(self, arrival: Arrival, job_id: str, exc: OSError) -> None:
        """Reject a file that cannot be moved into ``queue/`` (a directory that a daemon not
        running as root may not rename, say) and file it into ``failed/`` if that works;
        else it stays in ``incoming/``, and this process never looks at it again."""
        why = "not a regular file" if not arrival.regular else (
            f"cannot be moved into queue/: {exc.strerror or exc}")
        refusal = ConfigError(spool_name(job_id, arrival.name), why)  # worded as admit's
        self.state.reject(job_id, arrival.name, arrival.path, str(refusal))
        if os.path.lexists(arrival.path):  # not filed: still in incoming/
            self._left_alone.add((arrival.name, arrival.changed_ns))
            log.warning("incoming/%s is ignored until the daemon restarts", arrival.name)

    def admit(self, path: str, name: str, *, job_id: str) -> None:
        """Make a file in ``queue/`` the daemon's own copy, validate it and queue its job, or
        reject it into ``failed/``. When the disk cannot take the copy or the journal the
        acceptance, the file goes back into ``incoming/`` (as ``name`` without an id) to be
        admitted once it can."""
        try:
            text = self.state.spool.read(path)
        except InputError as exc:
            self.state.reject(job_id, name, path, str(exc))
            return
        try:
            self.state.spool.own(path, text)
        except OSError as exc:
            self.state.disk_failed(exc)
            self._give_back(path, name, job_id)
            return
        try:
            job = self.validate(path, text)
        except InputError as exc:
            self.state.reject(job_id, name, path, str(exc))
            return
        try:
            self.state.accept(QueuedJob(job_id, job, path), via="spool",
                              sha256=text_digest(text))
        except OSError:
            self._give_back(path, name, job_id)

    def _give_back(self, path: str, name: str, job_id: str) -> None:
        """Put a file that could not be accepted back into ``incoming/`` (see admit)."""
        given = job_id_of(name)
        back = name.removeprefix(f"{given}-") if given is not None else name
        if self.state.spool.give_back(path, back):
            log.warning("job %s not accepted: the state directory cannot be written; "
                        "incoming/%s waits until it can", job_id, back)
        else:
            log.error("job %s not accepted: the state directory cannot be written; %s stays "
                      "and is admitted at the next start", job_id, self.state.relative(path))

    def revalidate_queue(self) -> None:
        """After a reload: validate the queued jobs again under the new config; one that no
        longer fits is dropped from the queue and rejected."""
        queue = self.state.queue
        for item in list(queue):  # jobs accepted under the old config must still fit
            try:
                queue[queue.index(item)] = dataclasses.replace(item, job=self.validate(item.path))
            except InputError as exc:
                self.state.drop(item, "rejected",
                                f"invalid under the reloaded configuration: {exc}")


def text_digest(text: str) -> str:
    """The sha256 of a job's text, as the ``accepted`` record holds it."""
    return hashlib.sha256(text.encode()).hexdigest()
