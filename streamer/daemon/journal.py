"""The daemon's journal: append-only JSON lines, each one on disk before the daemon goes on.

One record per state change of a job (``accepted``, ``started``, ``progress`` checkpoints with
the axis positions, then exactly one terminal event: ``done``, ``tripped``, ``cancelled``,
``aborted``, ``rejected`` or ``failed``) and of the queue (``held``, ``released``). Each record
is written with a single ``write`` and ``fsync``'d, so after a crash the file holds every state
change that was reported to anyone, plus at most one torn last line (power loss mid-write).
A torn line is skipped when read, and the next append starts on a fresh line. An append that
fails (a full disk) is cut back off the file before the error is raised, so a record is in the
journal whole or not at all, and never glued to half of another. A submitted job's
``accepted`` record carries its client's ``submission_key`` when it sent one (see
:mod:`~cfstream.streamer.daemon.requests`); compaction keeps it with the job's record.

``replay`` turns the records into what a restarting daemon needs: the jobs still unfinished
(a job left ``started`` was interrupted and is recorded ``aborted``, never resumed), the last
known axis positions, whether the queue is held, and the next job id. A move's end other than
``done`` or ``rejected`` holds the queue by itself, worded as the ``held`` record written
right after it, which a crash may have kept from the file.

The file would grow by a few lines per job for as long as the daemon lives, and every start
replays all of it, so :meth:`Journal.compact` rewrites it (the daemon does so when idle and the
file has passed ``COMPACT_BYTES``) as the records that replay to the same state: each
unfinished job's latest record, the last few finished jobs' terminal records (and those of
every finished job whose file could not be filed, ``unfiled``: the journal must go on knowing
that file in ``queue/`` is a finished job's, never a new one), and one
``compacted`` record carrying the positions and the next job id, then ``held`` if the queue
is held. The previous file is kept beside it as ``<name>.1`` (one generation), and at every
instant the journal's name holds either the old file or the whole new one.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import json
import logging
import os
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any

from cfstream.profiles.validate import finite_real
from cfstream.streamer.durable import fsync_directory, write_all, write_atomically

log = logging.getLogger(__name__)

#: events that end a job; each job gets exactly one
TERMINAL_EVENTS = frozenset({"done", "tripped", "cancelled", "aborted", "rejected", "failed"})
#: events that mean the job's move had begun
MOVING_EVENTS = frozenset({"started", "progress"})
#: the ends of a job that had begun moving that hold the queue
HOLDING_EVENTS = TERMINAL_EVENTS - {"done", "rejected"}
#: a journal past this size (bytes) is compacted when the daemon is idle: about 15 000 short
#: jobs or 2 200 15-second moves (measured: 0.5 KiB and 3.7 KiB each, progress every 0.5 s);
#: a synthetic journal of 25 000 plain jobs is 8.5 MiB and is read and replayed in 0.47 s
COMPACT_BYTES = 8 * 1024 * 1024


def _timestamp() -> str:
    """UTC wall-clock time for people reading the journal (ordering is by line, not by this)."""
    return dt.datetime.now(dt.UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z")


class Journal:
    """An open journal file; ``append`` returns only once the record is on disk."""

    def __init__(self, path: str) -> None:
        self.path = path
        created = not os.path.exists(path)
        self._fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT | os.O_CLOEXEC, 0o640)
        if created:  # make the new directory entry durable too
            fsync_directory(os.path.dirname(os.path.abspath(path)))
        self._torn_tail = self._ends_torn()
        if self._torn_tail:
            log.warning("journal %s: last line is incomplete (power loss?); it is skipped", path)

    def append(self, event: str, **fields: Any) -> dict[str, Any]:
        """Write one record ``{"ts", "event", **fields}``, flushed and fsync'd; return it."""
        record = new_record(event, **fields)
        self.write(record)
        return record

    def write(self, record: Mapping[str, Any]) -> None:
        """Append ``record`` (made by :meth:`append`, perhaps written later) all or nothing.

        A write or fsync that fails (a full disk, an I/O error) is cut back off the file, so
        the next record never lands on the end of half of this one; should even that fail,
        the journal counts as torn and the next record starts on a fresh line. The OSError
        is raised either way: the record is not in the journal.
        """
        data = (b"\n" if self._torn_tail else b"") + _line(record)
        before = os.fstat(self._fd).st_size
        try:
            write_all(self._fd, data)
            os.fsync(self._fd)
        except OSError:
            self._cut_back(before)
            raise
        self._torn_tail = False

    def _cut_back(self, size: int) -> None:
        """Truncate the file to ``size`` bytes after a failed write (see :meth:`write`)."""
        try:
            os.ftruncate(self._fd, size)
            os.fsync(self._fd)
        except OSError as exc:
            log.error("journal %s: cannot cut a failed write back off (%s)", self.path, exc)
            self._torn_tail = True
            return
        self._torn_tail = self._ends_torn()

    def _ends_torn(self) -> bool:
        """Whether the file's last line is incomplete (True when that cannot be read)."""
        try:
            return os.fstat(self._fd).st_size > 0 and _last_byte(self.path) != b"\n"
        except OSError:
            return True

    @property
    def size(self) -> int:
        """The file's size in bytes."""
        return os.fstat(self._fd).st_size

    def compact(self, keep_results: int) -> int:
        """Rewrite the journal as the records its replay needs, keeping the last
        ``keep_results`` finished jobs (see the module doc); return the number of records
        dropped. The old file stays as ``<path>.1``, replacing an older one."""
        records, _ = read_records(self.path)
        kept = compacted(replay(records), keep_results)
        previous = self.path + ".1"
        with contextlib.suppress(FileNotFoundError):
            os.unlink(previous + ".tmp")
        os.link(self.path, previous + ".tmp")  # the old records under a second name ...
        os.replace(previous + ".tmp", previous)
        write_atomically(self.path, b"".join(_line(r) for r in kept))  # ... then the swap
        os.close(self._fd)
        self._fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CLOEXEC)
        self._torn_tail = False
        log.info("journal %s compacted: %d records -> %d (the old file is %s)", self.path,
                 len(records), len(kept), previous)
        return len(records) - len(kept)

    def close(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1

    def __enter__(self) -> Journal:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


def new_record(event: str, **fields: Any) -> dict[str, Any]:
    """The record ``{"ts", "event", **fields}``, time-stamped now."""
    return {"ts": _timestamp(), "event": event, **fields}


def _line(record: Mapping[str, Any]) -> bytes:
    return (json.dumps(record, separators=(",", ":"), allow_nan=False) + "\n").encode()


def _last_byte(path: str) -> bytes:
    with open(path, "rb") as handle:
        handle.seek(-1, os.SEEK_END)
        return handle.read(1)


def read_records(path: str) -> tuple[list[dict[str, Any]], int]:
    """All well-formed records of the journal at ``path`` and the number of lines skipped.

    A missing file is an empty journal. A line that is not a JSON object with an ``event``
    (a torn write, zero bytes left by a power loss) is skipped and counted.
    """
    try:
        with open(path, "rb") as handle:
            raw_lines = handle.read().split(b"\n")
    except FileNotFoundError:
        return [], 0
    records, skipped = [], 0
    for raw in raw_lines:
        if not raw.strip():
            continue
        record = _parse_line(raw)
        if record is None:
            skipped += 1
        else:
            records.append(record)
    return records, skipped


def _parse_line(raw: bytes) -> dict[str, Any] | None:
    """One record, or None for a line that is not one: the journal is written as strict JSON,
    so a NaN or Infinity (a hand edit) is refused here like a torn line, not carried into a
    compaction that could not write it back."""
    try:
        record = json.loads(raw.decode("utf-8"), parse_constant=_no_constant)
    except (UnicodeDecodeError, ValueError):
        return None
    if not isinstance(record, dict) or not isinstance(record.get("event"), str):
        return None
    return record


@dataclass
class JobHistory:
    """What the journal says about one job: its latest event and the record that set it."""

    job: str
    name: str
    file: str | None
    state: str
    record: Mapping[str, Any]
    #: the client's submission key its ``accepted`` record carries, if any
    submission_key: str | None = None

    @property
    def finished(self) -> bool:
        return self.state in TERMINAL_EVENTS


@dataclass
class Replay:
    """The daemon state a journal leads to.

    ``jobs`` in order of first appearance; ``positions`` the last axis positions recorded;
    ``held`` the reason the queue is held, or None; ``next_id`` the first unused job id.
    """

    jobs: dict[str, JobHistory] = field(default_factory=dict)
    positions: dict[str, float] = field(default_factory=dict)
    held: str | None = None
    next_id: int = 1
    ended: list[str] = field(default_factory=list)  # finished jobs' ids, in finishing order

    def unfinished(self) -> list[JobHistory]:
        """Jobs without a terminal event, in order of arrival."""
        return [history for history in self.jobs.values() if not history.finished]

    def results(self) -> Iterator[JobHistory]:
        """Finished jobs, in the order they finished."""
        return (self.jobs[job] for job in self.ended)


def _no_constant(name: str) -> float:
    raise ValueError(f"{name} is not strict JSON")


def is_job_id(text: str) -> bool:
    """Whether ``text`` is a job id: ASCII digits (str.isdigit alone takes '²', which int()
    cannot read)."""
    return text.isascii() and text.isdigit()


def replay(records: Iterable[Mapping[str, Any]]) -> Replay:
    """Fold journal records into the state a restarting daemon resumes from (pure)."""
    state = Replay()
    for record in records:
        event = record["event"]
        positions = record.get("positions")
        if isinstance(positions, dict):  # a record edited by hand must not stop the start
            state.positions.update({str(axis): number for axis, x in positions.items()
                                    if (number := finite_real(x)) is not None})
        if event == "held":
            state.held = str(record.get("reason", "held"))
        elif event == "released":
            state.held = None
        elif event == "compacted" and isinstance(record.get("next_id"), int):
            state.next_id = max(state.next_id, record["next_id"])
        job = record.get("job")
        if not isinstance(job, str):
            continue
        known = state.jobs.get(job)
        was_finished = known is not None and known.finished
        if known is None:
            key = record.get("submission_key")
            known = state.jobs[job] = JobHistory(job, str(record.get("name", job)),
                                                 record.get("file"), event, record,
                                                 key if isinstance(key, str) else None)
        elif not known.finished:  # a terminal event is final; anything after it is ignored
            if known.state in MOVING_EVENTS and event in HOLDING_EVENTS:
                # the queue is held from here, as the ``held`` record that follows says: a
                # crash can come before it is written
                state.held = f"{event}: {record.get('reason', '')} (job {job} {known.name})"
            known.state, known.record = event, record
            known.file = record.get("file", known.file)
        if known.finished and not was_finished:
            state.ended.append(job)
        if is_job_id(job):
            state.next_id = max(state.next_id, int(job) + 1)
    return state


def compacted(state: Replay, keep_results: int) -> list[dict[str, Any]]:
    """Records whose replay gives ``state`` again, with only the last ``keep_results`` of its
    finished jobs (and every one ``unfiled``): their latest records in the order they
    finished, the unfinished jobs' in their order of arrival, then a ``compacted`` record
    with the positions and the next job id (after the jobs' records, whose older positions
    it must override), then ``held`` if the queue is held."""
    finished = list(state.results())
    first_kept = max(0, len(finished) - keep_results)
    kept = [history for n, history in enumerate(finished)
            if n >= first_kept or history.record.get("unfiled")]
    records = []
    for history in [*kept, *state.unfinished()]:
        # The name and spool file come from a job's first records; its latest (``progress``,
        # say) may carry neither, and it is now the only one. (A finished job's file is not
        # needed, but for one left unfiled in queue/: recovery files it, and admits nothing
        # from it.)
        record = {**history.record, "name": history.name}
        if history.file is not None and (not history.finished or history.record.get("unfiled")):
            record["file"] = history.file
        if history.submission_key is not None:  # a retry of its submit still finds it
            record["submission_key"] = history.submission_key
        records.append(record)
    records.append({"ts": _timestamp(), "event": "compacted", "next_id": state.next_id,
                    "positions": dict(state.positions)})
    if state.held is not None:
        records.append({"ts": _timestamp(), "event": "held", "reason": state.held})
    return records
