"""A daemon process for the benches (bench/flood_control.py, bench/restart_full_queue.py): the
repository's config.yaml with a ``daemon:`` section of the bench's choosing, virtual time, a
state directory of its own; started, timed until it answers, killed or stopped.

Not a benchmark itself (no ``bench_`` name, nothing to run).
"""

from __future__ import annotations

import os
import resource
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import yaml

from cfstream.streamer.daemon.control import DaemonUnreachable, call

ROOT = Path(__file__).resolve().parents[1]


def raise_open_files(needed: int) -> int:
    """This process's soft limit on open files raised to ``needed`` (or as far as the hard
    limit allows); the limit now."""
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    if soft < needed:
        soft = needed if hard == resource.RLIM_INFINITY else min(needed, hard)
        resource.setrlimit(resource.RLIMIT_NOFILE, (soft, hard))
    return soft


class Daemon:
    """``cfstream daemon --speed fast`` on ``root``/state, its config's ``daemon:`` being
    ``limits``; the log in ``root``/daemon.log."""

    def __init__(self, root: Path, **limits: Any) -> None:
        self.root = root
        self.state_dir = root / "state"
        self.config = root / "config.yaml"
        tree = yaml.safe_load((ROOT / "config.yaml").read_text())
        tree["daemon"] = limits
        self.config.write_text(yaml.safe_dump(tree))
        self.log_path = root / "daemon.log"
        self.process: subprocess.Popen[bytes] | None = None

    def start(self, timeout: float = 120.0) -> float:
        """Start it and wait until it answers ``status``; the seconds that took."""
        started = time.monotonic()
        with open(self.log_path, "ab") as log:
            self.process = subprocess.Popen(
                [sys.executable, "-m", "cfstream", "daemon", "--config", str(self.config),
                 "--state-dir", str(self.state_dir), "--speed", "fast"],
                cwd=self.root, stdin=subprocess.DEVNULL, stdout=log, stderr=log,
                env={k: v for k, v in os.environ.items() if k != "NOTIFY_SOCKET"})
        while time.monotonic() - started < timeout:
            if self.process.poll() is not None:
                raise SystemExit(f"the daemon exited {self.process.returncode}:\n{self.log()}")
            try:
                if call(str(self.state_dir), {"op": "status"}, timeout=5)["ok"]:
                    return time.monotonic() - started
            except DaemonUnreachable:
                time.sleep(0.02)
        raise SystemExit(f"the daemon did not answer within {timeout:g} s")

    def request(self, op: str, timeout: float = 10.0, **fields: Any) -> dict[str, Any]:
        return call(str(self.state_dir), {"op": op, **fields}, timeout=timeout)

    def rss_mib(self) -> float:
        """The daemon's resident memory (MiB)."""
        assert self.process is not None
        with open(f"/proc/{self.process.pid}/status") as status:
            kib = next(int(line.split()[1]) for line in status if line.startswith("VmRSS:"))
        return kib / 1024

    def kill(self) -> None:
        """kill -9, as a crash."""
        assert self.process is not None
        self.process.kill()
        self.process.wait()

    def stop(self) -> None:
        if self.process is not None and self.process.poll() is None:
            self.process.send_signal(signal.SIGTERM)
            self.process.wait(60)

    def log(self) -> str:
        return self.log_path.read_text(errors="replace")
