"""What the operator's page costs the daemon, and how late it shows a move's state changes.

A daemon streaming in real time (35 ms ticks) on the in-process plant, `cfstream hmi` beside
it, and the same move (examples/jobs/trolley-4m.yaml, 15.3 s; then the same move back) run
with no page open and with ``--pages`` pages open (Server-Sent Events clients reading
/api/events as a browser's EventSource does), alternately, ``--rounds`` times each. Reported:

* the loop's lateness: each move's p99 as the daemon reports it (with the load average), the
  median of those p99 per condition and its ratio to the median with no page (the issue's
  target: <= 1.2); and, pooled over the moves of a condition (actual minus planned send time
  of every cycle, from each move's cycle log), p50 and p99 and the ratio of the p99s;
* the time from a move's state change (the daemon's journal stamps ``started`` and the end,
  ms) to each page receiving the first event that shows it: median and worst.

Every condition runs as a plant deploys it: the daemon with deploy/config.yaml's
``realtime:`` (SCHED_FIFO for the loop; ``--realtime off``: not), the HMI at the ``Nice=``
of deploy/cfstream-hmi.service (``--nice`` overrides it). ``--busy-loops 2`` runs two busy
loops (``python3 -c 'while 1: pass'``) through the whole run, every condition alike. Then a
flood: 200 pages that open the event stream and drop it, and 200 connections dropped before
their request; the HMI's and the daemon's descriptors, threads and memory before and after.
The daemon and the HMI are started by the tests' harnesses (tests/daemon_support.py,
tests/hmi_support.py). Figures of the machine it runs on; a benchmark, not a test.

    .venv/bin/python bench/hmi_load.py --rounds 6 --pages 5 --rates 20,10 [--busy-loops 2]
"""

from __future__ import annotations

import argparse
import csv
import http.client
import io
import json
import statistics
import sys
import tempfile
import threading
import time
from datetime import datetime
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

import yaml  # noqa: E402
from daemon_support import (  # noqa: E402  (tests/, added above)
    DaemonProcess,
    realtime_config_text,
    recovered,
    resources,
    wait_until,
)
from deployed import busy_loops, deployed_realtime, load, steal_s, unit_nice  # noqa: E402
from hmi_support import HmiProcess, flood  # noqa: E402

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
             ) -> tuple[list[float], list[float], float]:
    """Run one move with ``pages`` pages open: every cycle's lateness (us), the delays (s)
    of the pages showing its start and its end, and the move's lateness p99 (us)."""
    wait_until(lambda: daemon.request("status")["state"] == "idle", 60, "idle")
    opened = [Page(hmi.port) for _ in range(pages)]
    for page in opened:
        page.start()
    for page in opened:
        page.ready.wait(30)
    stolen = steal_s()
    job = daemon.submit(text)["job"]
    end = daemon.wait_terminal(job, 120)
    started = daemon.wait_event(job, "started")
    time.sleep(1.0)  # the pages' last events
    for page in opened:
        page.close()
    move = daemon.request("move", job=job)["result"]
    assert move["status"] == "done", move
    cycles = csv.DictReader(io.StringIO(daemon.request("cycle_log", job=job)["csv"]))
    late = [1e6 * (float(c["actual_send"]) - float(c["planned_send"])) for c in cycles]
    delays = []
    for page in opened:
        for running, record in ((True, started), (False, end)):
            at = page.shown(job, running, _stamp(started) - 1.0 if running else _stamp(end))
            if at is not None:
                delays.append(at - _stamp(record))
    print(f"{pages} pages: job {job} lateness p50 {move['timing']['late_p50_us']:.0f} us, "
          f"p99 {move['timing']['late_p99_us']:.0f} us, max {move['timing']['late_max_us']:.0f}"
          f" us, missed {move['timing']['missed']} ({load()}, {steal_s() - stolen:.1f} s "
          "stolen)", flush=True)
    return late, delays, move["timing"]["late_p99_us"]


def flooded(daemon: DaemonProcess, hmi: HmiProcess) -> None:
    """200 pages opening the event stream and dropping it, 200 connections dropped before
    their request; what the HMI and the daemon hold before and after."""
    assert hmi.process is not None and daemon.process is not None
    pids = {"hmi": hmi.process.pid, "daemon": daemon.process.pid}
    time.sleep(2.0)
    before = {name: resources(pid) for name, pid in pids.items()}
    flood(hmi.port)
    after = recovered(pids, before)
    print("after 200 event streams and 200 bare connections dropped: " + "; ".join(
        f"{name} fds {before[name][0]} -> {after[name][0]}, threads {before[name][1]} -> "
        f"{after[name][1]}, memory {before[name][2] / 1024:.1f} -> "
        f"{after[name][2] / 1024:.1f} MiB" for name in pids))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--pages", type=int, default=5)
    parser.add_argument("--rates", default="20", metavar="HZ,...",
                        help="the HMI's polling rates to compare (one HMI each; default 20)")
    parser.add_argument("--nice", type=int, default=unit_nice("cfstream-hmi.service"),
                        help="the HMI's nice value (default: deploy/cfstream-hmi.service's)")
    parser.add_argument("--realtime", choices=("deployed", "off"), default="deployed",
                        help="the daemon's realtime: section (deployed: deploy/config.yaml's)")
    parser.add_argument("--busy-loops", type=int, default=0,
                        help="busy loops beside it all run long (2: every CPU contended)")
    args = parser.parse_args()
    rates = [float(rate) for rate in args.rates.split(",")]
    config = yaml.safe_load(realtime_config_text())
    if args.realtime == "deployed":
        config["realtime"] = deployed_realtime()
    print(f"daemon realtime: {config['realtime']}; HMI at nice {args.nice}; "
          f"{args.busy_loops} busy loops", flush=True)
    with (tempfile.TemporaryDirectory(prefix="cfstream-hmi-bench-") as where,
          busy_loops(args.busy_loops)):
        root = Path(where)
        daemon = DaemonProcess(root, speed="realtime",
                               config_text=yaml.safe_dump(config)).start()
        hmis = [HmiProcess(root, daemon.state_dir, nice=args.nice, rate=rate).start()
                for rate in rates]
        conditions = [("no page", hmis[0], 0)] + [
            (f"{args.pages} pages at {rate:g} Hz", hmi, args.pages)
            for rate, hmi in zip(rates, hmis, strict=True)]
        late: dict[str, list[float]] = {name: [] for name, _, _ in conditions}
        p99s: dict[str, list[float]] = {name: [] for name, _, _ in conditions}
        delays: dict[str, list[float]] = {name: [] for name, _, _ in conditions}
        moves = 0
        try:
            for r in range(args.rounds):
                for name, hmi, pages in conditions[r % 3:] + conditions[:r % 3]:
                    cycles, shown, p99 = one_move(daemon, hmi, OUT_AND_BACK[moves % 2], pages)
                    moves += 1
                    late[name] += cycles
                    delays[name] += shown
                    p99s[name].append(p99)
            flooded(daemon, hmis[0])
        finally:
            for hmi in hmis:
                hmi.close()
            daemon.close()
    base = float(np.percentile(late["no page"], 99))
    base_median = statistics.median(p99s["no page"])
    for name, _, _ in conditions:
        p50, p99 = np.percentile(late[name], (50, 99))
        shown = delays[name]
        median = statistics.median(p99s[name])
        print(f"{name:>18}: median of {args.rounds} moves' p99 {median:.0f} us, ratio to no "
              f"page {median / base_median:.2f} (target <= 1.2); pooled "
              f"({len(late[name])} cycles) p50 {p50:.0f} us, p99 {p99:.0f} us, ratio "
              f"{p99 / base:.2f}" + (f"; state change to page: median "
                                   f"{1e3 * statistics.median(shown):.0f} ms, worst "
                                   f"{1e3 * max(shown):.0f} ms ({len(shown)} seen)"
                                   if shown else ""))


if __name__ == "__main__":
    main()
