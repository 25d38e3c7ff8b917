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
"""

from __future__ import annotations

import json
import os
import re
import stat
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from profiles.errors import ConfigError
from streamer.durable import fsync_directory, write_atomically
from streamer.jobs import Job
from streamer.schema import read_text

JOB_SUFFIXES = (".yaml", ".yml")
TEMPORARY_SUFFIXES = (".tmp", ".part", ".partial", ".swp", "~")
_UNSAFE = re.compile(r"[^A-Za-z0-9._-]+")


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
class Arrival:
    """A file found in ``incoming/``."""

    path: str
    name: str


def is_temporary(name: str) -> bool:
    """True for a writer's temporary name, which the daemon never touches."""
    return name.startswith(".") or name.endswith(TEMPORARY_SUFFIXES)


def safe_name(name: str) -> str:
    """``name`` reduced to a harmless file name ending in ``.yaml`` (for submitted jobs)."""
    stem = _UNSAFE.sub("_", os.path.basename(name)).lstrip(".")[:80] or "job"
    return stem if stem.endswith(JOB_SUFFIXES) else f"{stem}.yaml"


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
                    changed_ns = entry.stat(follow_symlinks=False).st_ctime_ns
                except FileNotFoundError:  # renamed away meanwhile
                    continue
                found.append((changed_ns, entry.name, entry.path))
        return [Arrival(path, name) for _, name, path in sorted(found)]

    def read(self, path: str) -> str:
        """The text of a job file; ConfigError when it cannot be a job.

        The error names the file by its name alone, never its ``queue/`` path: a rejected
        job is filed into ``failed/`` under the same name, with the error beside it.
        """
        name = os.path.basename(path)
        if not stat.S_ISREG(os.lstat(path).st_mode):
            raise ConfigError(name, "not a regular file")
        if not name.endswith(JOB_SUFFIXES):
            raise ConfigError(name, f"not a job file name (expected {' or '.join(JOB_SUFFIXES)})")
        try:
            return read_text(path, "job")
        except ConfigError as exc:
            raise ConfigError(name, exc.reason) from None

    def enqueue(self, path: str, job_id: str) -> str:
        """Move an accepted file from ``incoming/`` into ``queue/``; its new path."""
        return self._move(path, self.queue, f"{job_id}-{os.path.basename(path)}")

    def write_submitted(self, text: str, name: str, job_id: str) -> str:
        """Store a job submitted over the control socket in ``queue/`` (atomically)."""
        final = os.path.join(self.queue, f"{job_id}-{safe_name(name)}")
        write_atomically(final, text.encode())
        return final

    def finish(self, path: str, *, done: bool, note: str | None = None,
               result: Mapping[str, Any] | None = None, job_id: str | None = None) -> str:
        """Move a job file to ``done/`` or ``failed/`` with its note and result beside it.

        ``job_id`` prefixes the name of a file that never went through ``queue/``.
        """
        target = self.done if done else self.failed
        name = os.path.basename(path)
        if job_id is not None and not name.startswith(f"{job_id}-"):
            name = f"{job_id}-{name}"
        final = os.path.join(target, name)
        if result is not None:
            write_atomically(f"{final}.result.json",
                              (json.dumps(result, indent=2, sort_keys=True) + "\n").encode())
        if note is not None:
            write_atomically(f"{final}.error", (note + "\n").encode())
        if os.path.lexists(path):
            self._move(path, target, name)
        return final

    def _move(self, path: str, directory: str, name: str) -> str:
        final = os.path.join(directory, name)
        os.rename(path, final)
        for changed in {os.path.dirname(path), directory}:
            fsync_directory(changed)
        return final

