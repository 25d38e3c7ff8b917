"""No move without a request: random kill cycles of a daemon process, with the invariants
checked after each. Used by tests/streamer/daemon/test_no_move_without_request.py (a short
run) and bench/kill_invariant.py (500 cycles and more). Holds no tests itself.

A cycle starts a daemon (the crane plant, on virtual time) on the same state directory,
does a few random things to it (submits, drops into ``incoming/``, resumes, cancels, a full
disk coming or going), then kills it with SIGKILL (now and then SIGTERM) at a random moment.
The daemon also SIGKILLs itself at random points of its own work (before or after a write,
rename or unlink in the state directory, at a tick of a move:
:func:`fault_support.self_kill_patch`), recovery included. The journal is compacted past a small
size, so compactions come and go as well. Disk faults are ENOSPC injected into the daemon's
writes (torn, then failing: :func:`fault_support.enospc_patch`) and, where a tmpfs can be
mounted, that filesystem filled for real (:func:`fault_support.fill`).

Every move the daemon starts is seen by an observer outside the state directory
(:func:`fault_support.observer_patch`), not taken from the daemon's own journal. The checks:

- every move started is of a job someone asked for (a submit answered ``ok`` or left without
  an answer by the kill, or a file dropped): never one refused;
- no job's move starts twice;
- a job the journal records ``aborted`` never moves after that;
- no journal holds two ends for one job;
- the daemon never dies by itself (a crash, a failed start) nor writes a traceback, and
  exits 0 on SIGTERM (unless it killed itself first);
- at the end, once the disk is free again and the queue released, every job accepted with an
  ``ok`` has ended or is still queued: none is lost.
"""

from __future__ import annotations

import collections
import contextlib
import os
import random
import signal
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from daemon_support import DaemonProcess, wait_until
from fault_support import (
    enospc_patch,
    fill,
    observed_moves,
    observer_patch,
    patches,
    self_kill_patch,
    small_compaction_patch,
)

from cfstream.streamer.daemon.control import DaemonUnreachable
from cfstream.streamer.daemon.journal import TERMINAL_EVENTS, read_records

#: the journal is compacted past this many bytes (about 20 short jobs' records)
COMPACT_BYTES = 4096
#: the size of the tmpfs a campaign mounts: room for thousands of short jobs' files
TMPFS_BYTES = 64 * 1024 * 1024
#: the parts of the state directory an injected full disk hits ("" is all of it)
INJECTED_PARTS = ("", "journal.jsonl", "done/", "queue/")
JOB = "axis: trolley\ndistance: {distance}\n"


@dataclass
class Outcome:
    """What a campaign did (``counts``) and every invariant it found broken."""

    counts: collections.Counter[str] = field(default_factory=collections.Counter)
    violations: list[str] = field(default_factory=list)

    def report(self) -> str:
        """The counts, one ``name value`` per line (crashes and tracebacks even when none),
        then the violations."""
        counts = {"crashes": 0, "tracebacks": 0, **self.counts}
        lines = [f"{name:<28} {value}" for name, value in sorted(counts.items())]
        lines.append(f"{'violations':<28} {len(self.violations)}")
        return "\n".join(lines + [f"  {v}" for v in self.violations])


class Campaign:
    """Kill cycles of daemons on ``root/state`` (or on ``tmpfs_dir/state``, a mounted tmpfs
    this campaign may fill), driven by ``rng``."""

    def __init__(self, root: Path, rng: random.Random, tmpfs_dir: Path | None = None,
                 kill_probability: float = 0.01) -> None:
        self.root = root
        self.rng = rng
        self.kill_probability = kill_probability
        self.tmpfs_dir = tmpfs_dir
        self.state_dir = (tmpfs_dir or root) / "state"
        self.flag = root / "full"
        self.moves_log = root / "moves.log"
        self.outcome = Outcome()
        self.asked: set[str] = set()  # names that may run (once): ok, unanswered, dropped
        self.accepted: set[str] = set()  # names answered ok
        self.refused: set[str] = set()  # names that must never run
        self.ended: set[str] = set()  # names with an end in a journal
        self.aborted_seen: dict[str, int] = {}  # aborted name -> its moves when first seen
        self._ballast: Path | None = None
        self._serial = 0

    # -- the cycles ---------------------------------------------------------------------------

    def run(self, cycles: int) -> Outcome:
        """``cycles`` kill cycles, then the final drain and checks."""
        for _ in range(cycles):
            self.cycle()
        self.drain()
        return self.outcome

    def cycle(self) -> None:
        """Start a daemon, act on it at random, kill it, check."""
        counts = self.outcome.counts
        counts["cycles"] += 1
        daemon = self._start()
        if daemon is not None:
            for _ in range(self.rng.randint(1, 6)):
                self._act(daemon)
            time.sleep(self.rng.uniform(0.0, 0.08))
            self._end(daemon, signal.SIGKILL if self.rng.random() < 0.9 else signal.SIGTERM)
        if self.rng.random() < 0.5:
            self._disk_free()
        self.check()

    def _start(self) -> DaemonProcess | None:
        patch = patches(enospc_patch(self.flag, self.state_dir),
                        self_kill_patch(self.state_dir, self.kill_probability,
                                        self.rng.randrange(2**32)),
                        observer_patch(self.moves_log), small_compaction_patch(COMPACT_BYTES))
        daemon = DaemonProcess(self.root, state_dir=self.state_dir, patch=patch)
        try:
            daemon.start()
        except AssertionError as exc:  # it exited, or never became ready
            daemon.close()
            if daemon.process is not None and daemon.process.returncode == -signal.SIGKILL:
                self.outcome.counts["kill -9 at a random point"] += 1  # during recovery
            else:
                self.outcome.counts["crashes"] += 1
                self.outcome.violations.append(f"start failed: {str(exc)[-400:]}")
            self._read_log(daemon)
            return None
        self.outcome.counts["starts"] += 1
        return daemon

    def _end(self, daemon: DaemonProcess, signum: int) -> None:
        assert daemon.process is not None
        if daemon.process.poll() is None:
            daemon.signal(signum)
            self.outcome.counts["SIGKILL" if signum == signal.SIGKILL else "SIGTERM"] += 1
            with contextlib.suppress(Exception):
                daemon.wait_exit(30)
            if signum == signal.SIGTERM and daemon.process.returncode not in (0, -signal.SIGKILL):
                self.outcome.violations.append(f"SIGTERM: exit {daemon.process.returncode}, "
                                               "not 0")
        elif daemon.process.returncode == -signal.SIGKILL:
            self.outcome.counts["kill -9 at a random point"] += 1
        else:
            self.outcome.counts["crashes"] += 1
            self.outcome.violations.append(f"daemon died by itself: exit "
                                           f"{daemon.process.returncode}: {daemon.log()[-400:]}")
        daemon.close()
        self._read_log(daemon)

    def _read_log(self, daemon: DaemonProcess) -> None:
        """Count what the daemon's log tells; a traceback is a violation."""
        log = daemon.log()
        self.outcome.counts["compactions"] += log.count(" compacted: ")
        self.outcome.counts["disk faults reported"] += log.count("cannot be written (")
        if "Traceback" in log:
            self.outcome.counts["tracebacks"] += 1
            self.outcome.violations.append(f"traceback: {log[log.index('Traceback'):][:600]}")
        daemon.stderr_path.unlink(missing_ok=True)

    def _act(self, daemon: DaemonProcess) -> None:
        roll = self.rng.random()
        if roll < 0.45:
            self._submit(daemon)
        elif roll < 0.6:
            self._drop(daemon)
        elif roll < 0.72:
            self._request(daemon, "resume")
        elif roll < 0.76:
            self._request(daemon, "cancel")
        elif roll < 0.88:
            self._disk_full()
        else:
            self._disk_free()
        time.sleep(self.rng.uniform(0.0, 0.03))

    def _name(self) -> str:
        self._serial += 1
        return f"r{self._serial:06d}"

    def _text(self) -> str:
        return JOB.format(distance=self.rng.choice((0.01, 0.05, 0.2)))

    def _submit(self, daemon: DaemonProcess) -> None:
        name = self._name()
        try:
            reply = daemon.submit(self._text(), f"{name}.yaml")
        except DaemonUnreachable:
            self.asked.add(name)
            self.outcome.counts["submits unanswered"] += 1
            return
        if reply.get("ok"):
            self.asked.add(name)
            self.accepted.add(name)
            self.outcome.counts["submits accepted"] += 1
        else:
            self.refused.add(name)
            self.outcome.counts["submits refused"] += 1

    def _drop(self, daemon: DaemonProcess) -> None:
        name = self._name()
        with contextlib.suppress(OSError):  # a full tmpfs: nothing dropped, nothing asked
            daemon.drop(f"{name}.yaml", self._text())
            self.asked.add(name)
            self.outcome.counts["drops"] += 1

    def _request(self, daemon: DaemonProcess, op: str) -> None:
        with contextlib.suppress(DaemonUnreachable):
            daemon.request(op)
            self.outcome.counts[f"{op} requests"] += 1

    def _disk_full(self) -> None:
        if self.tmpfs_dir is not None and self.rng.random() < 0.5:
            if self._ballast is None:
                self._ballast = fill(self.tmpfs_dir, self.rng.choice((0, 256, 4096, 65536)))
                self.outcome.counts["full-disk windows (tmpfs)"] += 1
        elif not self.flag.exists():
            self.flag.write_text(self.rng.choice(INJECTED_PARTS))
            self.outcome.counts["ENOSPC windows (injected)"] += 1

    def _disk_free(self) -> None:
        self.flag.unlink(missing_ok=True)
        if self._ballast is not None:
            self._ballast.unlink()
            self._ballast = None

    # -- the invariants -----------------------------------------------------------------------

    def _journals(self) -> list[list[dict[str, Any]]]:
        return [read_records(str(self.state_dir / name))[0]
                for name in ("journal.jsonl.1", "journal.jsonl")]

    def check(self) -> None:
        """The invariants of the module's doc, on what has happened so far."""
        moves = observed_moves(self.moves_log)
        self.outcome.counts["moves started"] = len(moves)
        violations = self.outcome.violations
        counted = collections.Counter(moves)
        for name, times in counted.items():
            if name not in self.asked:
                violations.append(f"{name} moved without a request"
                                  + (" (it was refused)" if name in self.refused else ""))
            if times > 1:
                violations.append(f"{name} moved {times} times")
        for journal in self._journals():
            ends = collections.Counter(r.get("job") for r in journal
                                       if r["event"] in TERMINAL_EVENTS)
            violations.extend(f"job {job} has {n} ends in one journal"
                              for job, n in ends.items() if n > 1)
            for record in journal:
                if record["event"] in TERMINAL_EVENTS and isinstance(record.get("name"), str):
                    self.ended.add(record["name"])
                    if record["event"] == "aborted":
                        self.aborted_seen.setdefault(record["name"], counted[record["name"]])
        for name, before in self.aborted_seen.items():
            if counted[name] > before:
                violations.append(f"{name} moved again after it was aborted")
        self.outcome.violations = list(dict.fromkeys(violations))  # each reported once

    def drain(self) -> None:
        """The disk free, a last daemon releasing its queue until it is empty; then: every
        job accepted ``ok`` ended or is still queued (none lost)."""
        self._disk_free()
        self.kill_probability = 0.0  # this one is not killed
        daemon = self._start()
        if daemon is None:
            return
        try:
            def settled() -> bool:
                status = daemon.request("status")
                if status["held"] is not None:
                    daemon.request("resume")
                return (status["current"] is None and not status["queue"]
                        and status["disk_fault"] is None)
            wait_until(settled, 120, "the queue drained")
            queued = {q["name"] for q in daemon.request("status")["queue"]}
        finally:
            self._end(daemon, signal.SIGTERM)
        self.outcome.counts["SIGTERM"] -= 1  # the drain's own stop is not a cycle's
        self.check()
        filed = {name.partition("-")[2].removesuffix(".yaml")
                 for directory in ("done", "failed")
                 for name in os.listdir(self.state_dir / directory)}
        lost = sorted(self.accepted - self.ended - filed - queued)
        self.outcome.violations.extend(f"{name} was accepted and lost" for name in lost)
        self.outcome.counts["jobs ended aborted"] = len(self.aborted_seen)
