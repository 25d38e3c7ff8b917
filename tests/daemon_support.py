"""Harness for the daemon subprocess tests: a daemon process with a real notify socket.

The daemon runs as ``python -m cfstream daemon`` with ``NOTIFY_SOCKET`` pointing at an
AF_UNIX datagram socket bound here; a thread records every datagram with the time the daemon
sent it (the kernel's stamp). Also helpers for the in-process tests of the daemon's parts (a
job file queued on a :class:`~cfstream.streamer.daemon.state.DaemonState`, its journal read
back). Holds no tests itself (the name makes it importable next to them).
"""

from __future__ import annotations

import contextlib
import functools
import os
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import yaml

from cfstream.errors import InputError
from cfstream.streamer.daemon.control import call
from cfstream.streamer.daemon.journal import TERMINAL_EVENTS, read_records
from cfstream.streamer.daemon.requests import ControlRequests
from cfstream.streamer.daemon.spool import QueuedJob
from cfstream.streamer.daemon.state import DaemonState
from cfstream.streamer.jobs import Job

REPO = Path(__file__).resolve().parent.parent
SHORT_JOB = "axis: trolley\ndistance: {distance}\n"
#: Linux's SO_TIMESTAMPNS (= SCM_TIMESTAMPNS; not in Python's socket module): the kernel stamps
#: each datagram (CLOCK_REALTIME, a struct timespec) as it is sent to the socket
_SO_TIMESTAMPNS = 35
_TIMESPEC = struct.Struct("@qq")


class NotifyListener:
    """A bound notify socket; ``messages`` is a list of (monotonic s, text), the time being
    when the daemon sent the datagram: the kernel's stamp, not when this thread got to read
    it, which a loaded machine may delay by more than the pacing the tests measure."""

    def __init__(self, path: str) -> None:
        self.path = path
        self.messages: list[tuple[float, str]] = []
        self._socket = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self._socket.setsockopt(socket.SOL_SOCKET, _SO_TIMESTAMPNS, 1)
        self._socket.bind(path)
        self._socket.settimeout(0.1)
        self._running = True
        self._thread = threading.Thread(target=self._receive, daemon=True)
        self._thread.start()

    def _receive(self) -> None:
        while self._running:
            try:
                data, ancillary, _, _ = self._socket.recvmsg(
                    4096, socket.CMSG_SPACE(_TIMESPEC.size))
            except TimeoutError:
                continue
            except OSError:
                return
            self.messages.append((_sent_at(ancillary), data.decode()))

    def assignments(self) -> list[tuple[float, str]]:
        """Every KEY=VALUE received, one per entry, with the time it was sent."""
        return [(t, line) for t, text in list(self.messages) for line in text.split("\n")]

    def times_of(self, assignment: str) -> list[float]:
        return [t for t, line in self.assignments() if line == assignment]

    def statuses(self) -> list[str]:
        return [line[len("STATUS="):] for _, line in self.assignments()
                if line.startswith("STATUS=")]

    def close(self) -> None:
        self._running = False
        self._thread.join()
        self._socket.close()


def _sent_at(ancillary: list[tuple[int, int, bytes]]) -> float:
    """The monotonic time (s) of a datagram's kernel stamp: now, less the stamp's age on the
    real-time clock it was taken from."""
    [stamp] = [data for level, kind, data in ancillary
               if level == socket.SOL_SOCKET and kind == _SO_TIMESTAMPNS]
    seconds, nanoseconds = _TIMESPEC.unpack(stamp[:_TIMESPEC.size])
    return time.monotonic() - (time.time_ns() - seconds * 10**9 - nanoseconds) / 1e9


def raw_exchange(path: str, data: bytes) -> bytes:
    """Send raw bytes to a control socket and return all it answers (a refusal may come
    before everything is sent, and a reset may follow it)."""
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as conn:
        conn.settimeout(10)
        conn.connect(path)
        with contextlib.suppress(BrokenPipeError, ConnectionResetError):
            conn.sendall(data)
            conn.shutdown(socket.SHUT_WR)
        reply = b""
        with contextlib.suppress(ConnectionResetError):
            while chunk := conn.recv(65536):
                reply += chunk
        return reply


def wait_until(predicate: Callable[[], Any], timeout: float = 20.0, what: str = "") -> Any:
    """Poll ``predicate`` until it returns something true; fail after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.02)
    raise AssertionError(f"timed out waiting for {what or predicate}")


def resources(pid: int) -> tuple[int, int, int]:
    """(open file descriptors, threads, resident memory in KiB) of process ``pid``: what a
    flood of connections must not leave behind."""
    with open(f"/proc/{pid}/status") as status:
        rss = next(int(line.split()[1]) for line in status if line.startswith("VmRSS:"))
    return len(os.listdir(f"/proc/{pid}/fd")), len(os.listdir(f"/proc/{pid}/task")), rss


def settled(pids: Mapping[str, int]) -> dict[str, tuple[int, int]] | None:
    """The (descriptors, threads) of each process in ``pids`` once two readings 0.5 s apart
    agree (None while they change): the counts a flood must come back to."""
    first = {name: resources(pid)[:2] for name, pid in pids.items()}
    time.sleep(0.5)
    second = {name: resources(pid)[:2] for name, pid in pids.items()}
    return first if first == second else None


def recovered(pids: Mapping[str, int], before: Mapping[str, tuple[int, int, int]],
              timeout: float = 30.0) -> dict[str, tuple[int, int, int]]:
    """The resources of each process in ``pids`` once its descriptors and threads are back
    to ``before`` (read each second), or as they are at ``timeout``: after a flood."""
    after = dict(before)
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        time.sleep(1.0)
        after = {name: resources(pid) for name, pid in pids.items()}
        if all(after[name][:2] <= before[name][:2] for name in pids):
            break
    return after


@functools.cache
def may_use_sched_fifo() -> bool:
    """Whether this process may set SCHED_FIFO (root, CAP_SYS_NICE or an rtprio limit),
    tried on a thread of its own and given back."""
    allowed: list[bool] = []

    def attempt() -> None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
        except (OSError, AttributeError):
            allowed.append(False)
            return
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        allowed.append(True)

    thread = threading.Thread(target=attempt)
    thread.start()
    thread.join()
    return allowed == [True]


def realtime_config_text() -> str:
    """config.yaml for a daemon streaming in real time, which the tests do to have a move
    lasting long enough to interrupt: with the missed-deadline limit out of the way (999 of
    1000 ticks), since a loaded machine may stall the daemon for more ticks than the default
    accepts, and those tests are about signals, kills and requests mid-move, not about that
    limit (tests/streamer/loop has its own). Where this process may grant it, the loop runs
    under SCHED_FIFO, as deploy/config.yaml runs it: with both CPUs busy, a loop at normal
    priority skipped ticks enough to stretch a shaped stop (tests/streamer/daemon/
    test_stops.py) past its bound; elsewhere (no privilege) it stays off, warning nothing."""
    tree = yaml.safe_load((REPO / "config.yaml").read_text())
    tree["watchdog"].update(missed_limit=999, missed_window=1000)
    tree["realtime"]["sched_fifo"] = may_use_sched_fifo()
    return yaml.safe_dump(tree)


class DaemonProcess:
    """One daemon on ``state_dir`` with its own config file and notify socket.

    The config is ``config_text``, by default config.yaml (:func:`realtime_config_text` with
    ``speed="realtime"``). ``patch`` is Python run in the daemon's process before the CLI
    starts (to monkeypatch a function and make it fail on purpose).
    """

    def __init__(self, root: Path, *, state_dir: Path | None = None, speed: str = "fast",
                 watchdog_usec: int | None = None, config_text: str | None = None,
                 patch: str | None = None) -> None:
        self.root = root
        self.state_dir = state_dir or root / "state"
        self.config_path = root / "config.yaml"
        if config_text is None:
            config_text = (realtime_config_text() if speed == "realtime"
                           else (REPO / "config.yaml").read_text())
        if not self.config_path.exists():
            self.config_path.write_text(config_text)
        self.speed = speed
        self.patch = patch
        self.watchdog_usec = watchdog_usec
        self.stderr_path = root / f"daemon-{time.monotonic_ns()}.log"
        self.notify = NotifyListener(str(root / f"notify-{time.monotonic_ns() % 10**9}"))
        self.process: subprocess.Popen[bytes] | None = None

    def start(self, *, wait_ready: bool = True) -> DaemonProcess:
        env = {**os.environ, "NOTIFY_SOCKET": self.notify.path, "PYTHONUNBUFFERED": "1"}
        env.pop("STATE_DIRECTORY", None)
        if self.watchdog_usec is not None:
            env["WATCHDOG_USEC"] = str(self.watchdog_usec)
        with open(self.stderr_path, "wb") as stderr:
            self.process = subprocess.Popen(
                [*self._interpreter(), "daemon", "--config",
                 str(self.config_path), "--state-dir", str(self.state_dir),
                 "--speed", self.speed],
                cwd=REPO, env=env, stdin=subprocess.DEVNULL, stdout=stderr, stderr=stderr)
        if wait_ready:
            wait_until(lambda: self.notify.times_of("READY=1") or self._died(), 30,
                       "READY=1")
            assert self.process.poll() is None, self.log()
        return self

    def _interpreter(self) -> list[str]:
        if self.patch is None:
            return [sys.executable, "-m", "cfstream"]
        return [sys.executable, "-c", f"{self.patch}\nimport sys\n"
                "from cfstream.streamer.cli.main import main\nsys.exit(main(sys.argv[1:]))"]

    def _died(self) -> bool:
        if self.process is not None and self.process.poll() is not None:
            raise AssertionError(f"daemon exited {self.process.returncode}:\n{self.log()}")
        return False

    def log(self) -> str:
        return self.stderr_path.read_text() if self.stderr_path.exists() else ""

    def request(self, op: str, **fields: Any) -> dict[str, Any]:
        return call(str(self.state_dir), {"op": op, **fields})

    def submit(self, text: str, name: str = "job.yaml") -> dict[str, Any]:
        return self.request("submit", text=text, name=name)

    def drop(self, name: str, text: str) -> None:
        """Write a job the documented way: elsewhere on the filesystem, then rename in."""
        staging = self.state_dir / ".staging"  # short: ``name`` may be NAME_MAX bytes
        staging.write_text(text)
        os.rename(staging, self.state_dir / "incoming" / name)

    def journal(self) -> list[dict[str, Any]]:
        return read_records(str(self.state_dir / "journal.jsonl"))[0]

    def events_of(self, job: str) -> list[str]:
        return [r["event"] for r in self.journal() if r.get("job") == job]

    def wait_terminal(self, job: str, timeout: float = 30.0) -> dict[str, Any]:
        return self._wait_record(lambda r: r.get("job") == job
                                 and r["event"] in TERMINAL_EVENTS, timeout,
                                 f"a terminal event of job {job}")

    def wait_event(self, job: str, event: str, timeout: float = 30.0) -> dict[str, Any]:
        return self._wait_record(lambda r: r.get("job") == job and r["event"] == event,
                                 timeout, f"{event} of job {job}")

    def _wait_record(self, match: Callable[[dict[str, Any]], bool], timeout: float,
                     what: str) -> dict[str, Any]:
        def found():
            record = next((r for r in self.journal() if match(r)), None)
            return record if record is not None else self._died()
        return wait_until(found, timeout, what)

    def signal(self, signum: int) -> None:
        assert self.process is not None
        self.process.send_signal(signum)

    def wait_exit(self, timeout: float = 20.0) -> int:
        assert self.process is not None
        return self.process.wait(timeout)

    def close(self) -> None:
        """End the daemon if the test left it running (SIGTERM, then SIGKILL), and the socket."""
        if self.process is not None and self.process.poll() is None:
            self.process.send_signal(signal.SIGTERM)
            try:
                self.process.wait(15)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        self.notify.close()


def queued_file(state: DaemonState, name: str = "job.yaml") -> QueuedJob:
    """A job file written into ``state``'s ``queue/`` under a new id, in its place as a
    submit leaves it once accepted (not yet accepted here; the job itself moves nothing)."""
    job_id = state.new_id()
    path = state.spool.write_submitted(SHORT_JOB.format(distance=0.1), name, job_id)
    state.spool.complete_submission(path)
    return QueuedJob(job_id, Job(name, ()), path)


def journalled(state: DaemonState) -> list[dict[str, Any]]:
    """``state``'s journal records, without their time stamps."""
    records, _ = read_records(state.journal.path)
    return [{key: value for key, value in record.items() if key != "ts"} for record in records]


def _validate(path: str, text: str) -> Job:
    """A stand-in for the intake's validation: ``distance: 0`` is refused, anything else is a
    job that moves nothing, named after its spool file."""
    if "distance: 0\n" in text:
        raise InputError("distance", "must not be 0")
    return Job(os.path.basename(path).partition("-")[2], ())


def requests_on(state: DaemonState, *drives: Any) -> ControlRequests:
    """The control requests on ``state`` alone (in-process), ``drives`` being what ``resume``
    enables and :func:`_validate` the validation."""
    machine = SimpleNamespace(drives={f"axis{i}": drive for i, drive in enumerate(drives)})
    return ControlRequests(state, machine,  # type: ignore[arg-type]
                           _validate, lambda: {"ok": True, "state": "idle"},
                           lambda: {"ok": True, "queue": 0})


def end_process(process: subprocess.Popen[Any] | None, grace: float) -> None:
    """Terminate ``process`` if it still runs, and kill it if it has not ended ``grace`` s
    later (the gateways' harnesses end their server processes so)."""
    if process is not None and process.poll() is None:
        process.terminate()
        try:
            process.wait(grace)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()
