"""What the operator's page costs the daemon, and how late it shows a move's state changes.

A daemon streaming in real time (35 ms ticks) on the in-process plant, `cfstream hmi` beside
it, and the same move (examples/jobs/trolley-4m.yaml, 15.3 s; then the same move back) run
with no page open and with ``--pages`` pages open (Server-Sent Events clients reading
/api/events as a browser's EventSource does), alternately, ``--rounds`` times each. Reported:

* the loop's lateness p99 of each move (the daemon's own figure, ``timing.late_p99_us``), the
  median over the rounds with and without pages, and their ratio (the issue's target: <= 1.2);
* the time from a move's state change (the daemon's journal stamps ``started`` and the end,
  ms) to each page receiving the first event that shows it: median and worst.

The daemon and the HMI are started by the tests' harnesses (tests/daemon_support.py,
tests/hmi_support.py). Figures of the machine it runs on; a benchmark, not a test.

    .venv/bin/python bench/hmi_load.py --rounds 3 --pages 5
"""

from __future__ import annotations

import argparse
import http.client
import json
import statistics
import sys
import tempfile
import threading
import time
from datetime import datetime
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from daemon_support import DaemonProcess, wait_until  # noqa: E402  (tests/, added above)
from hmi_support import HmiProcess  # noqa: E402

OUT_AND_BACK = ("axis: trolley\ndistance: 4.0\n", "axis: trolley\ndistance: -4.0\n")


class Page(threading.Thread):
    """One page's event stream: every ``tick`` with the wall time it arrived."""

    def __init__(self, port: int) -> None:
        super().__init__(daemon=True)
        self.conn = http.client.HTTPConnection("127.0.0.1", port, timeout=30)
        self.ticks: list[tuple[float, dict]] = []
        self.ready = threading.Event()

    def run(self) -> None:
        self.conn.request("GET", "/api/events", headers={"Accept": "text/event-stream"})
        response = self.conn.getresponse()
        kind = None
        try:
            for raw in response:
                line = raw.decode().rstrip("\n")
                if line.startswith("event: "):
                    kind = line[7:]
                elif line.startswith("data: ") and kind == "tick":
                    self.ticks.append((time.time(), json.loads(line[6:])))
                    self.ready.set()
        except (OSError, ValueError):  # closed by close()
            return

    def close(self) -> None:
        self.conn.sock and self.conn.sock.close()  # type: ignore[func-returns-value]

    def shown(self, job: str, running: bool, after: float) -> float | None:
        """When this page first got a tick showing ``job`` running (or no longer running)."""
        for at, tick in self.ticks:
            if at < after:
                continue
            current = (tick.get("current") or {}).get("job")
            if (current == job) == running:
                return at
        return None


def _stamp(record: dict) -> float:
    return datetime.fromisoformat(record["ts"].replace("Z", "+00:00")).timestamp()


def one_move(daemon: DaemonProcess, hmi: HmiProcess, text: str, pages: int
             ) -> tuple[float, list[float]]:
    """Run one move with ``pages`` pages open: its lateness p99 (us) and the delays (s)
    of the pages showing its start and its end."""
    wait_until(lambda: daemon.request("status")["state"] == "idle", 60, "idle")
    opened = [Page(hmi.port) for _ in range(pages)]
    for page in opened:
        page.start()
    for page in opened:
        page.ready.wait(30)
    job = daemon.submit(text)["job"]
    end = daemon.wait_terminal(job, 120)
    started = daemon.wait_event(job, "started")
    time.sleep(1.0)  # the pages' last events
    for page in opened:
        page.close()
    move = daemon.request("move", job=job)["result"]
    assert move["status"] == "done", move
    delays = []
    for page in opened:
        for running, record in ((True, started), (False, end)):
            at = page.shown(job, running, _stamp(started) - 1.0 if running else _stamp(end))
            if at is not None:
                delays.append(at - _stamp(record))
    print(f"  job {job}: timing {move['timing']}", flush=True)
    return float(move["timing"]["late_p99_us"]), delays


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--pages", type=int, default=5)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="cfstream-hmi-bench-") as where:
        root = Path(where)
        daemon = DaemonProcess(root, speed="realtime").start()
        hmi = HmiProcess(root, daemon.state_dir).start()
        p99: dict[int, list[float]] = {0: [], args.pages: []}
        delays: list[float] = []
        try:
            for r in range(args.rounds):
                order = (0, args.pages) if r % 2 == 0 else (args.pages, 0)
                for i, pages in enumerate(order):
                    late, shown = one_move(daemon, hmi, OUT_AND_BACK[i], pages)
                    p99[pages].append(late)
                    delays += shown
                    print(f"round {r + 1}: {pages} pages, lateness p99 {late:8.0f} us",
                          flush=True)
        finally:
            hmi.close()
            daemon.close()
    none, some = statistics.median(p99[0]), statistics.median(p99[args.pages])
    print(f"lateness p99, median of {args.rounds} moves: no page {none:.0f} us, "
          f"{args.pages} pages {some:.0f} us, ratio {some / none:.2f} (target <= 1.2)")
    if delays:
        print(f"state change to page: median {1e3 * statistics.median(delays):.0f} ms, worst "
              f"{1e3 * max(delays):.0f} ms over {len(delays)} changes seen "
              f"(journal stamps, ms resolution)")


if __name__ == "__main__":
    main()
