"""The job spool: the directories a job file passes through, and the rules for its names.

::

    incoming/   writers drop job files here (write elsewhere on the same filesystem, then
                rename in: a rename is atomic, so the daemon never reads half a file)
    queue/      accepted jobs waiting or running, renamed to ``<id>-<name>``
    done/       jobs that ended ``done``, each with ``<file>.result.json``
    failed/     everything else: rejected (invalid), tripped, cancelled, aborted, failed;
                each with ``<file>.error`` (one line: the terminal state and its reason) and,
                when the job moved, ``<file>.result.json``

In ``incoming/``, names starting with ``.`` and names ending in ``.tmp``, ``.part``,
``.partial``, ``.swp`` or ``~`` are a writer's temporary files and are left alone; ``*.yaml``
and ``*.yml`` are jobs; anything else is rejected into ``failed/``. Arrival order is the
file's change time (a rename sets it), ties broken by name.

Every name the spool makes, ``<id>-<name>`` and what it puts beside it with their
temporaries (``.<id>-<name>.result.json.tmp`` is the longest), fits in NAME_MAX bytes:
a name too long for that is shortened by :func:`spool_name` (deterministic; the job id keeps
it unique).
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import stat
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from cfstream.errors import ConfigError
from cfstream.streamer.daemon.journal import TERMINAL_EVENTS, is_job_id
from cfstream.streamer.durable import fsync_directory, write_atomically
from cfstream.streamer.jobs import NOT_IN_NAME, Job
from cfstream.textfile import read_text

JOB_SUFFIXES = (".yaml", ".yml")
TEMPORARY_SUFFIXES = (".tmp", ".part", ".partial", ".swp", "~")
#: the longest directory entry name, in bytes of the filesystem encoding (Linux)
NAME_MAX = 255
#: what the spool adds around ``<id>-<name>`` at most: the hidden temporary of the result
#: beside it (``.`` + ``.result.json`` + ``.tmp``, see durable.write_atomically)
_ADDED_BYTES = len(".") + len(".result.json") + len(".tmp")
#: a submitted job's name is kept this short (bytes; before its suffix is added)
_SUBMITTED_NAME_BYTES = 80
#: marks where a shortened name was cut
_CUT_MARK = "~"
#: what a pending submission's name ends in (see Spool.write_submitted); with its hidden
#: temporary (``..<id>-<name>.submitted.tmp``) it adds 16 bytes, within _ADDED_BYTES
PENDING_SUFFIX = ".submitted"


@dataclass
class QueuedJob:
    """A validated job waiting in (or running from) ``queue/``."""

    job_id: str
    job: Job
    path: str

    @property
    def name(self) -> str:
        return self.job.name

    def label(self) -> str:
        return f"{self.job_id} {self.name}"


@dataclass(frozen=True)
class FiledEnd:
    """How a job ended, as filed: its terminal state, the reason, and its result (None for
    a job that never moved)."""

    status: str
    reason: str
    result: dict[str, Any] | None


@dataclass(frozen=True)
class Arrival:
    """A file found in ``incoming/``: its change time (ns) and whether it is a regular file
    (else a directory, a symlink, ...), as seen when ``incoming/`` was scanned."""

    path: str
    name: str
    changed_ns: int
    regular: bool


def pending_path(path: str) -> str:
    """Where a submitted job to be at ``path`` waits until its acceptance is journalled:
    ``.<id>-<name>.submitted`` beside it (hidden: nothing admits it meanwhile)."""
    directory, name = os.path.split(path)
    return os.path.join(directory, f".{name}{PENDING_SUFFIX}")


def _delete(path: str) -> None:
    """Delete a file, or a tree (a directory rejected from incoming/); gone already is fine."""
    with contextlib.suppress(FileNotFoundError):
        if os.path.isdir(path) and not os.path.islink(path):
            shutil.rmtree(path)
        else:
            os.unlink(path)


def is_temporary(name: str) -> bool:
    """True for a writer's temporary name, which the daemon never touches."""
    return name.startswith(".") or name.endswith(TEMPORARY_SUFFIXES)


def safe_name(name: str) -> str:
    """``name`` reduced to a harmless file name ending in ``.yaml`` (for submitted jobs)."""
    stem = shortened(NOT_IN_NAME.sub("_", os.path.basename(name)).lstrip("."),
                     _SUBMITTED_NAME_BYTES) or "job"
    return stem if stem.endswith(JOB_SUFFIXES) else f"{stem}.yaml"


def shortened(name: str, max_bytes: int) -> str:
    """``name`` itself when it fits in ``max_bytes`` bytes of the filesystem encoding; else
    as much of its start as fits (never half a UTF-8 character), then ``~``, then its job
    suffix if it had one: a job file stays one, and any other name still is not one.

    Names may be any bytes (``os.fsdecode``'s surrogate escapes): they are measured and cut
    as the bytes the filesystem sees.
    """
    raw = os.fsencode(name)
    if len(raw) <= max_bytes:
        return name
    suffix = next((s for s in JOB_SUFFIXES if name.endswith(s)), "")
    cut = max(0, max_bytes - len(_CUT_MARK) - len(suffix))
    while cut > 0 and (raw[cut] & 0xC0) == 0x80:  # a UTF-8 continuation byte: not a boundary
        cut -= 1
    return os.fsdecode(raw[:cut]) + _CUT_MARK + suffix


def spool_name(job_id: str, name: str) -> str:
    """The spool's name for job ``job_id`` from a file called ``name``: ``<id>-<name>``,
    with ``name`` shortened so that everything beside it fits in NAME_MAX bytes."""
    return f"{job_id}-{shortened(name, NAME_MAX - _ADDED_BYTES - len(job_id) - 1)}"


#: The states a note in ``failed/`` can give (``done`` is filed as a result in ``done/``).
FAILED_STATES = TERMINAL_EVENTS - {"done"}


def job_id_of(name: str) -> str | None:
    """The job id a spool name ``<id>-<name>`` starts with (ASCII digits), else None."""
    head, dash, _ = name.partition("-")
    return head if dash and is_job_id(head) else None


def _filed_name(path: str, job_id: str) -> str:
    """The name job ``job_id``, its file at ``path``, is filed under: ``<id>-<name>``."""
    return spool_name(job_id, os.path.basename(path).removeprefix(f"{job_id}-"))


def _read_result(path: str) -> dict[str, Any] | None:
    """A filed result (written whole: see durable.write_atomically); None when missing."""
    try:
        with open(path, "rb") as handle:
            result = json.loads(handle.read())
    except (OSError, ValueError):  # missing, or not as written (an edit by hand, say)
        return None
    return result if isinstance(result, dict) else None


class Spool:
    """The spool directories under ``root``, created when missing."""

    def __init__(self, root: str) -> None:
        self.root = root
        self.incoming = os.path.join(root, "incoming")
        self.queue = os.path.join(root, "queue")
        self.done = os.path.join(root, "done")
        self.failed = os.path.join(root, "failed")
        for path, mode in ((self.incoming, 0o2770), (self.queue, 0o750),
                           (self.done, 0o750), (self.failed, 0o750)):
            if not os.path.isdir(path):
                os.makedirs(path, exist_ok=True)
                os.chmod(path, mode)  # incoming: group members may drop jobs; setgid keeps group

    def arrivals(self) -> list[Arrival]:
        """Files waiting in ``incoming/`` in arrival order, temporary names skipped."""
        found = []
        with os.scandir(self.incoming) as entries:
            for entry in entries:
                if is_temporary(entry.name):
                    continue
                try:
                    status = entry.stat(follow_symlinks=False)
                except FileNotFoundError:  # renamed away meanwhile
                    continue
                found.append(Arrival(entry.path, entry.name, status.st_ctime_ns,
                                     stat.S_ISREG(status.st_mode)))
        return sorted(found, key=lambda arrival: (arrival.changed_ns, arrival.name))

    def read(self, path: str) -> str:
        """The text of a job file; ConfigError when it cannot be a job.

        The error names the file by its name alone, never its ``queue/`` path: a rejected
        job is filed into ``failed/`` under the same name, with the error beside it.
        """
        name = os.path.basename(path)
        try:
            mode = os.lstat(path).st_mode
        except OSError as exc:  # gone, say: a read error like read_text's, not a bug
            raise ConfigError(name, f"cannot read the job: {exc.strerror or exc}") from None
        if not stat.S_ISREG(mode):
            raise ConfigError(name, "not a regular file")
        if not name.endswith(JOB_SUFFIXES):
            raise ConfigError(name, f"not a job file name (expected {' or '.join(JOB_SUFFIXES)})")
        try:
            return read_text(path, "job", follow_symlinks=False)  # a link swapped in: refused
        except ConfigError as exc:
            raise ConfigError(name, exc.reason) from None

    def enqueue(self, path: str, job_id: str) -> str:
        """Move an accepted file from ``incoming/`` into ``queue/``; its new path."""
        return self._move(path, self.queue, spool_name(job_id, os.path.basename(path)))

    def own(self, path: str, text: str) -> None:
        """Replace the file at ``path`` (in ``queue/``) by a new one holding ``text``, owned
        by the daemon (mode 0640): the entry is no longer its dropper's file."""
        write_atomically(path, text.encode())

    def give_back(self, path: str, name: str) -> bool:
        """Move ``path`` (not accepted) back into ``incoming/`` as ``name``, unless a file of
        that name is there; whether it went. One rename: a crash never leaves it in both
        places, where it would be admitted (and run) twice."""
        back = os.path.join(self.incoming, name)
        if os.path.lexists(back):
            return False
        try:
            os.rename(path, back)
        except OSError:
            return False
        for changed in (self.incoming, self.queue):
            fsync_directory(changed)
        return True

    def write_submitted(self, text: str, name: str, job_id: str) -> str:
        """Store a job submitted over the control socket in ``queue/``, atomically, as
        pending (:func:`pending_path`); return the path it will have once its acceptance is
        journalled (:meth:`complete_submission`).

        Until then no restart admits it: a submit's acceptance is its journal record, and a
        client whose daemon died before that record was never told its job was taken (it
        may send it again: issue 19, B9). A pending file is filed by :meth:`finish` like
        the job's own, and one left by a crash is rolled forward or deleted at start-up
        (:meth:`complete_submission`, :meth:`clean_queue`).
        """
        final = os.path.join(self.queue, spool_name(job_id, safe_name(name)))
        write_atomically(pending_path(final), text.encode())
        return final

    def complete_submission(self, path: str) -> bool:
        """Give the pending file of the submitted job to be at ``path`` its place (once its
        acceptance is journalled); whether there was one."""
        try:
            os.rename(pending_path(path), path)
        except FileNotFoundError:
            return False
        fsync_directory(self.queue)
        return True

    def clean_queue(self) -> list[str]:
        """Delete what a crash left in ``queue/`` besides jobs (at start-up, once journalled
        submissions are completed): pending submissions the journal never accepted, and
        temporaries of atomic writes (``.<name>.tmp``); the names deleted."""
        names = [name for name in os.listdir(self.queue) if name.startswith(".")
                 and name.endswith((PENDING_SUFFIX, ".tmp"))]
        for name in names:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(os.path.join(self.queue, name))
        if names:
            fsync_directory(self.queue)
        return names

    def prune_failed(self, keep: int) -> int:
        """Delete the oldest jobs (by id) in ``failed/`` beyond the newest ``keep``, with
        what is filed beside them; the number of jobs deleted."""
        by_id: dict[int, list[str]] = {}
        for name in os.listdir(self.failed):
            if (job_id := job_id_of(name)) is not None:
                by_id.setdefault(int(job_id), []).append(name)
        oldest = sorted(by_id)[:max(0, len(by_id) - keep)]
        for job in oldest:
            for name in by_id[job]:
                _delete(os.path.join(self.failed, name))
        if oldest:
            fsync_directory(self.failed)
        return len(oldest)

    def finish(self, path: str, *, job_id: str, done: bool, note: str | None = None,
               result: Mapping[str, Any] | None = None) -> str:
        """Move job ``job_id``'s file to ``done/`` or ``failed/`` as ``<id>-<name>``
        (whether or not it went through ``queue/``), its note and result beside it.

        The note (``failed/``) or the result (``done/``) is written first: from then on
        :meth:`filed_end` finds how the job ended, should the daemon die before its
        journal says so. Doing it again completes a filing cut short and changes nothing
        else. A failed job's result comes after its note: a kill between the two leaves the
        end known (and journalled so on restart) but the result lost.
        """
        target = self.done if done else self.failed
        final = os.path.join(target, _filed_name(path, job_id))
        if note is not None:  # a name's undecodable bytes as escapes, as in the log
            write_atomically(f"{final}.error", (note + "\n").encode(errors="backslashreplace"))
        if result is not None:
            write_atomically(f"{final}.result.json",
                              (json.dumps(result, indent=2, sort_keys=True) + "\n").encode())
        if os.path.lexists(path):
            self._move(path, target, os.path.basename(final))
        elif os.path.lexists(pending_path(path)):  # a submission not completed (rejected)
            self._move(pending_path(path), target, os.path.basename(final))
        return final

    def filed_end(self, path: str, job_id: str) -> FiledEnd | None:
        """How job ``job_id`` (its file at ``path`` before) ended, as :meth:`finish` has
        begun to file it; None when it has not, or when the files do not read as the daemon
        writes them (a ``done`` only as a result in ``done/``, a note only as
        ``<status>: <reason>`` with a status of FAILED_STATES): then nothing is known.

        Job ids are never given twice (see the daemon's recovery), so what is filed under
        ``<id>-<name>`` is this job's own.
        """
        name = _filed_name(path, job_id)
        result = _read_result(os.path.join(self.done, f"{name}.result.json"))
        if result is not None:
            return FiledEnd("done", str(result.get("reason") or ""), result)
        try:
            with open(os.path.join(self.failed, f"{name}.error"), "rb") as handle:
                note = handle.read().decode(errors="replace").removesuffix("\n")
        except OSError:  # missing (or unreadable: then it cannot tell)
            return None
        status, colon, reason = note.partition(": ")
        if not colon or status not in FAILED_STATES:
            return None
        return FiledEnd(status, reason,
                        _read_result(os.path.join(self.failed, f"{name}.result.json")))

    def queued_path(self, job_id: str, recorded: str | None) -> str | None:
        """Job ``job_id``'s file in ``queue/``: ``recorded`` (a path relative to the root, as
        the journal names it) if it is one there, else the one whose name carries the id;
        None when neither is. Nothing outside ``queue/`` is ever a job's file: a journal
        line torn, or edited by hand, names no other file the daemon would move."""
        if recorded is not None:
            path = os.path.normpath(os.path.join(self.root, recorded))
            if os.path.dirname(path) == os.path.normpath(self.queue):
                return path
        for name in sorted(os.listdir(self.queue)):
            if job_id_of(name) == job_id:
                return os.path.join(self.queue, name)
        return None

    def failed_jobs(self) -> list[str]:
        """The names of the job files in ``failed/`` (with their note beside them), sorted."""
        names = set(os.listdir(self.failed))
        return sorted(name for name in names if f"{name}.error" in names)

    def filed_ids(self) -> set[int]:
        """The job ids the names in ``done/`` and ``failed/`` carry."""
        return {int(job_id) for directory in (self.done, self.failed)
                for name in os.listdir(directory) if (job_id := job_id_of(name)) is not None}

    def highest_id(self) -> int:
        """The highest job id a name in ``queue/``, ``done/`` or ``failed/`` carries; 0 when
        none does."""
        queued = {int(job_id) for name in os.listdir(self.queue)
                  if (job_id := job_id_of(name)) is not None}
        return max(queued | self.filed_ids(), default=0)

    def _move(self, path: str, directory: str, name: str) -> str:
        final = os.path.join(directory, name)
        os.rename(path, final)
        for changed in {os.path.dirname(path), directory}:
            fsync_directory(changed)
        return final

