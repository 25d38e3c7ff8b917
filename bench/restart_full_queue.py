"""Restart time with a full queue (issue 19, B5: an unbounded queue of 112 333 jobs took 54.7 s
and 316 MB to restart, just under systemd's TimeoutStartSec=60).

A daemon (virtual time, the repository's config, ``daemon.queue_limit`` as given, default
the config's default) is stopped (the queue held) and sent submits until one is refused for
the limit; then it is killed (kill -9) and started again, ``--restarts`` times (default 5),
and the time from exec until it answers ``status`` is measured (its start-up recovery
validates every queued job again), against the same restart with an empty queue (the peer).
Printed: median and worst, the daemon's resident memory after the restart, and the journal's
size.

    .venv/bin/python bench/restart_full_queue.py [--queue-limit 500] [--restarts 5]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
from pathlib import Path

from daemon_process import ROOT, Daemon

from cfstream.streamer.config import DaemonLimits

JOB = (ROOT / "examples" / "jobs" / "trolley-4m.yaml").read_text()


def fill(daemon: Daemon) -> int:
    """Submit until the queue limit refuses one; the number queued."""
    daemon.request("stop")
    queued = 0
    while True:
        reply = daemon.request("submit", text=JOB, name=f"j{queued}.yaml")
        if not reply["ok"]:
            assert "queue_limit" in reply["error"], reply
            return queued
        queued += 1


def restarts(daemon: Daemon, count: int) -> tuple[list[float], float]:
    """Seconds until each of ``count`` restarts after a kill -9 answers; the RSS (MiB)."""
    took = []
    for _ in range(count):
        daemon.kill()
        took.append(daemon.start())
    return took, daemon.rss_mib()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--queue-limit", type=int, default=DaemonLimits.queue_limit)
    parser.add_argument("--restarts", type=int, default=5)
    args = parser.parse_args()
    print(f"restart after kill -9, {args.restarts} restarts each (exec to first answer)")
    for name, full in (("empty queue (peer)", False), (f"full queue ({args.queue_limit})", True)):
        with tempfile.TemporaryDirectory(prefix="cfstream-restart-") as root:
            daemon = Daemon(Path(root), queue_limit=args.queue_limit)
            daemon.start()
            try:
                queued = fill(daemon) if full else 0
                took, rss = restarts(daemon, args.restarts)
                assert len(daemon.request("status")["queue"]) == queued
                journal = (daemon.state_dir / "journal.jsonl").stat().st_size
            finally:
                daemon.stop()
        print(f"  {name:<22} {queued:5d} queued  median {statistics.median(took):6.2f} s  "
              f"worst {max(took):6.2f} s  RSS {rss:6.1f} MiB  journal {journal / 1024:7.1f} KiB")


if __name__ == "__main__":
    main()
