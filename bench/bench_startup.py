"""Startup benchmark: wall time of a ``cfstream`` verb from exec to exit, against the bare
interpreter.

Each case runs in a fresh process ``--runs`` times (default 21), the cases taking turns; the
median is printed with its excess over the peer, ``python -c pass`` (the interpreter's own
start, which no verb can beat). The client verbs talk to a daemon that is not there (an empty
state directory): they import what they need, send nothing and exit 1 ("daemon unreachable"),
which is the cost a person waits for before any reply. ``plan --help`` builds one verb's
parser and exits 0.

    .venv/bin/python bench/bench_startup.py [--runs 21]
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
JOB = ROOT / "examples" / "jobs" / "trolley-4m.yaml"


def cases(state_dir: str) -> dict[str, list[str]]:
    """name -> argv (after the interpreter) of each measured command."""
    cli = ["-m", "cfstream"]
    return {
        "python -c pass (peer)": ["-c", "pass"],
        "cfstream --version": [*cli, "--version"],
        "cfstream status": [*cli, "status", "--state-dir", state_dir],
        "cfstream submit JOB": [*cli, "submit", str(JOB), "--state-dir", state_dir],
        "cfstream plan --help": [*cli, "plan", "--help"],
    }


def wall(argv: list[str], cwd: str) -> float:
    """Wall time (s) of one fresh process running ``argv`` in ``cwd`` (not the repository,
    whose folders would shadow the installed package)."""
    start = time.perf_counter()
    subprocess.run([sys.executable, *argv], cwd=cwd, stdout=subprocess.DEVNULL,
                   stderr=subprocess.DEVNULL, check=False)
    return time.perf_counter() - start


def medians(commands: dict[str, list[str]], runs: int, cwd: str) -> dict[str, float]:
    """Median wall time (s) of each command over ``runs`` rounds; each round runs every
    command once, so a change in the machine's load shifts all of them alike."""
    times: dict[str, list[float]] = {name: [] for name in commands}
    for _ in range(runs):
        for name, argv in commands.items():
            times[name].append(wall(argv, cwd))
    return {name: statistics.median(values) for name, values in times.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=21, help="processes per case (default 21)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as state_dir:
        found = medians(cases(state_dir), args.runs, state_dir)
    peer = next(iter(found.values()))
    print(f"median wall time of {args.runs} runs each ({sys.executable})")
    for name, median in found.items():
        print(f"  {name:<24} {median * 1e3:7.1f} ms   {(median - peer) * 1e3:+7.1f} ms over peer")


if __name__ == "__main__":
    main()
