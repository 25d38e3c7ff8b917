"""Connection-flood benchmark: how long ``stop`` waits for its answer with 0 and with 1 000
idle connections open to the daemon's control socket (issue 19, B6: with 300 idle ones it
failed after 10.3 s, 3 times out of 3).

Three cases, each on a fresh daemon (virtual time, the repository's config): no idle
connections (the peer); 1 000 idle connections under the default limits (one user: the daemon
keeps that user's newest ``connections_per_user`` and closes the rest, each with a one-line
reason); and 1 000 idle connections the daemon really holds at once (``connections`` and
``connections_per_user`` raised to 1 100 and ``request_timeout`` to 60 s, so none is closed).
For each, ``--stops`` stop requests (default 21) are timed from connect to reply; the median
and the worst are printed, with how many idle connections the daemon closed and how many log
lines ``control:`` it wrote.

    .venv/bin/python bench/flood_control.py [--idle 1000] [--stops 21]
"""

from __future__ import annotations

import argparse
import socket
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

from daemon_process import Daemon, raise_open_files


def flood(path: str, count: int) -> list[socket.socket]:
    """``count`` connections that send nothing (blocking connects: they wait while the
    backlog is full)."""
    conns = []
    for _ in range(count):
        conn = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        conn.connect(path)
        conns.append(conn)
    return conns


def closed_by_daemon(conns: list[socket.socket]) -> int:
    """How many of ``conns`` the daemon has closed (their reply and EOF are readable)."""
    closed = 0
    for conn in conns:
        conn.setblocking(False)
        try:
            conn.recv(4096)
            closed += 1
        except BlockingIOError:
            pass
        except OSError:
            closed += 1
    return closed


def case(idle: int, stops: int, **limits: Any) -> tuple[list[float], int, int]:
    """Stop latencies (s) with ``idle`` idle connections open, the number the daemon closed,
    and its ``control:`` log lines."""
    with tempfile.TemporaryDirectory(prefix="cfstream-flood-") as root:
        daemon = Daemon(Path(root), **limits)
        daemon.start()
        try:
            conns = flood(str(daemon.state_dir / "control.sock"), idle)
            latencies = []
            for _ in range(stops):
                started = time.perf_counter()
                assert daemon.request("stop", timeout=30)["ok"]
                latencies.append(time.perf_counter() - started)
            closed = closed_by_daemon(conns)
            for conn in conns:
                conn.close()
        finally:
            daemon.stop()
        lines = sum("control:" in line for line in daemon.log().splitlines())
    return latencies, closed, lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--idle", type=int, default=1000, help="idle connections (1000)")
    parser.add_argument("--stops", type=int, default=21, help="stops timed per case (21)")
    args = parser.parse_args()
    raise_open_files(args.idle + 256)
    held = args.idle + 100
    cases = {
        "0 idle (peer)": (0, {}),
        f"{args.idle} idle, default limits": (args.idle, {}),
        f"{args.idle} idle, all held": (args.idle, {"connections": held,
                                                    "connections_per_user": held,
                                                    "request_timeout": 60}),
    }
    print(f"stop latency, {args.stops} stops per case (connect to reply)")
    peer = None
    for name, (idle, limits) in cases.items():
        latencies, closed, lines = case(idle, args.stops, **limits)
        median = statistics.median(latencies)
        peer = median if peer is None else peer
        print(f"  {name:<32} median {median * 1e3:7.2f} ms  worst {max(latencies) * 1e3:7.2f} ms"
              f"  ({median / peer:5.2f} x peer)  idle closed by the daemon {closed:4d}"
              f"  log lines {lines}")


if __name__ == "__main__":
    main()
