"""What the benches of the loop under load share: the deployment's own settings, read from
the files a plant installs (deploy/config.yaml's ``realtime:``, the units' ``Nice=``), busy
loops on every CPU, the load average and the CPU time the hypervisor took.

Not a benchmark itself (no ``bench_`` name, nothing to run).
"""

from __future__ import annotations

import contextlib
import os
import re
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import yaml

ROOT = Path(__file__).resolve().parents[1]
DEPLOY = ROOT / "deploy"


def deployed_realtime() -> dict[str, Any]:
    """The ``realtime:`` section of deploy/config.yaml (what the plant's daemon runs with)."""
    return dict(yaml.safe_load((DEPLOY / "config.yaml").read_text())["realtime"])


def unit_nice(unit: str) -> int:
    """The ``Nice=`` of deploy/``unit`` (0 when it sets none)."""
    found = re.search(r"^Nice=(-?\d+)\s*$", (DEPLOY / unit).read_text(), re.MULTILINE)
    return int(found.group(1)) if found else 0


@contextlib.contextmanager
def busy_loops(n: int) -> Iterator[list[int]]:
    """``n`` processes ``python3 -c 'while 1: pass'`` at nice 0 (their PIDs), ended by PID."""
    procs = [subprocess.Popen([sys.executable, "-c", "while 1: pass"]) for _ in range(n)]
    try:
        yield [p.pid for p in procs]
    finally:
        for p in procs:
            p.terminate()
            p.wait()


def load() -> str:
    """The 1-minute load average, as uptime shows it."""
    return f"load {os.getloadavg()[0]:.1f}"


def steal_s() -> float:
    """CPU seconds the hypervisor has taken from this machine's CPUs so far (all of them,
    /proc/stat): what no setting inside a virtual machine can give back to its loop."""
    with open("/proc/stat") as stat:
        fields = stat.readline().split()
    return int(fields[8]) / os.sysconf("SC_CLK_TCK")
