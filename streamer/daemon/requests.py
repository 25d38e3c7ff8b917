"""The daemon's control-socket operations: status, telemetry, submit, cancel, stop, resume
(and the read-only views of :mod:`~cfstream.streamer.daemon.views`).

Each takes the parsed request (a JSON object with ``op``) and returns the reply; a refusal is
``control.refusal(...)`` with ``key`` naming the field at fault. They run on the supervisor's
thread, between its other events, and change the daemon's state only through
:class:`~cfstream.streamer.daemon.state.DaemonState`'s operations (accept, terminal, hold,
cancel_current, ...), so every state change is journalled the same way whichever door it came
through.
"""

from __future__ import annotations

import contextlib
import logging
import os
import re
from collections.abc import Callable, Mapping
from typing import Any

from cfstream.errors import CfstreamError, InputError
from cfstream.streamer.daemon import control
from cfstream.streamer.daemon.intake import text_digest
from cfstream.streamer.daemon.machine import Machine
from cfstream.streamer.daemon.spool import QueuedJob, pending_path
from cfstream.streamer.daemon.state import DaemonState
from cfstream.streamer.jobs import Job

log = logging.getLogger("cfstream.daemon")

Request = dict[str, Any]
Reply = dict[str, Any]
#: validates the job stored at a path from its text (InputError for a refusal)
Validate = Callable[[str, str], Job]
#: a client's submission key: a uuid4 (what ``cfstream submit`` sends) or any such token
SUBMISSION_KEY = re.compile(r"[A-Za-z0-9._:-]{1,128}")


class ControlRequests:
    """The operations on one daemon's ``state``; :meth:`handle` is the control server's
    handler.

    ``machine`` holds the drives that ``resume`` enables again, ``validate`` is the intake's
    validation of a submitted job, and ``status`` and ``telemetry`` make the replies to
    those requests (they read the motion thread's progress, which the state does not hold);
    ``views`` are more read-only requests by op (:mod:`~cfstream.streamer.daemon.views`).
    """

    def __init__(self, state: DaemonState, machine: Machine, validate: Validate,
                 status: Callable[[], Reply], telemetry: Callable[[], Reply],
                 views: Mapping[str, Callable[[Request], Reply]] | None = None) -> None:
        self.state = state
        self.machine = machine
        self.validate = validate
        self.operations: dict[str, Callable[[Request], Reply]] = {
            "status": lambda _request: status(),
            "telemetry": lambda _request: telemetry(), "submit": self.submit,
            "cancel": self.cancel, "stop": self.stop, "resume": self.resume, **(views or {})}

    def handle(self, request: Request) -> Reply:
        """Dispatch ``request`` by its ``op``; an unknown op is refused, naming ``op``."""
        operation = self.operations.get(request["op"])
        if operation is None:
            return control.refusal(f"unknown op {request['op']!r}; known: "
                                   f"{', '.join(self.operations)}", key="op")
        return operation(request)

    def submit(self, request: Request) -> Reply:
        """Store, validate and queue a job sent as text; an invalid one goes to ``failed/``.

        A ``submission_key`` makes the submit idempotent: a submit with a key the daemon has
        accepted a job under is answered with that job (``"repeated": true``) and queues
        nothing, so a client may send it again when the first answer was lost (the key is
        journalled with the acceptance: it holds across a crash and restart)."""
        state = self.state
        text, name = request.get("text"), request.get("name", "job.yaml")
        if not isinstance(text, str) or not isinstance(name, str):
            return control.refusal("submit needs 'text' and 'name' strings", key="text")
        key = request.get("submission_key")
        if key is not None and not (isinstance(key, str) and SUBMISSION_KEY.fullmatch(key)):
            return control.refusal("'submission_key' must be 1 to 128 letters, digits, '.', "
                                   "'_', ':' or '-'", key="submission_key")
        if key is not None and key in state.submissions:
            return self._repeated(key)
        if state.stopping:
            return control.refusal("the daemon is stopping; submit again after it restarts")
        if state.queue_full():
            return control.refusal(
                f"the queue is full: {state.limits.queue_limit} jobs queued or running, the "
                "limit daemon.queue_limit; submit again once some have run")
        if state.disk_fault is not None:
            return control.refusal(f"not queued: {state.disk_fault}")
        job_id = state.new_id()
        try:
            path = state.spool.write_submitted(text, name, job_id)
        except OSError as exc:
            state.disk_failed(exc)
            return control.refusal(f"job {job_id} not queued: cannot store it "
                                   f"({exc.strerror or exc})")
        try:
            job = self.validate(path, text)
        except InputError as exc:
            state.reject(job_id, name, path, str(exc))
            return control.refusal(f"job {job_id} rejected: {exc.reason}", key=exc.key)
        try:
            item = state.accept(QueuedJob(job_id, job, path), via="socket", submission_key=key,
                                sha256=text_digest(text))
        except OSError as exc:  # not journalled: it must not run after a restart either
            with contextlib.suppress(OSError):
                os.unlink(pending_path(path))
            log.error("job %s not queued: the journal could not record it (%s)", job_id, exc)
            return control.refusal(f"job {job_id} not queued: the journal could not record "
                                   f"it ({exc.strerror or exc})")
        try:
            state.spool.complete_submission(path)
        except OSError as exc:  # accepted all the same: filed from its pending name, and a
            # restart completes it
            log.error("job %s: cannot rename its file into queue/ (%s)", job_id, exc)
        return {"ok": True, "job": item.job_id, "name": item.name,
                "position": len(state.queue), "held": state.held}

    def _repeated(self, key: str) -> Reply:
        """The answer to a submit whose key queued a job before: that job, where it is now
        (``position`` in the queue, None once it runs or has ended)."""
        state = self.state
        job_id, name = state.submissions[key]
        position = next((n for n, item in enumerate(state.queue, 1) if item.job_id == job_id),
                        None)
        running = state.current is not None and state.current.job_id == job_id
        log.info("job %s %s: submitted again with the same key, not queued again", job_id, name)
        return {"ok": True, "job": job_id, "name": name, "position": position,
                "held": state.held, "repeated": True,
                "state": "queued" if position else "running" if running else "ended"}

    def cancel(self, request: Request) -> Reply:
        """Controlled stop of the running job (or of ``job`` when it runs), or drop ``job``
        from the queue."""
        state = self.state
        wanted = request.get("job")
        if wanted is not None and not isinstance(wanted, str):
            return control.refusal("'job' must be a job id or name", key="JOB")
        current = state.current
        if current is not None and wanted in (None, current.job_id, current.name):
            state.cancel_current("cancelled by request")
            log.info("job %s: cancel requested, controlled stop", current.label())
            return {"ok": True, "job": current.job_id, "name": current.name,
                    "action": "stopping"}
        if wanted is None:
            return control.refusal("no job is running", key="JOB")
        for item in state.queue:
            if wanted in (item.job_id, item.name):
                state.drop(item, "cancelled", "dropped from the queue by request")
                return {"ok": True, "job": item.job_id, "name": item.name,
                        "action": "dropped"}
        return control.refusal(f"no job {wanted!r} is running or queued", key="JOB")

    def stop(self, _request: Request) -> Reply:
        """Controlled stop of the running job now, and the queue held."""
        state = self.state
        current = state.current
        if current is not None:  # its end (cancelled) holds the queue
            log.info("stop requested: controlled stop of job %s", current.label())
            state.cancel_current("stopped by request")
        elif state.held is None:
            state.hold("stopped by request")
        return {"ok": True, "stopping": None if current is None else current.job_id,
                "held": state.held}

    def resume(self, _request: Request) -> Reply:
        """Release a held queue, enabling the drives again (a trip disabled them)."""
        state = self.state
        if state.stopping:
            return control.refusal("the daemon is stopping")
        if state.held is None:
            return {"ok": True, "released": False, "queue": len(state.queue)}
        if state.current is not None:
            return control.refusal(f"job {state.current.label()} is still stopping; try again")
        try:  # a person has now looked at the machine
            for drive in self.machine.drives.values():
                drive.enable()
        except CfstreamError as exc:
            return control.refusal(f"cannot enable the drives, queue still held: {exc}")
        try:
            state.release()
        except OSError as exc:
            return control.refusal(f"queue still held: the journal could not record the "
                                   f"release ({exc.strerror or exc})")
        return {"ok": True, "released": True, "queue": len(state.queue)}
