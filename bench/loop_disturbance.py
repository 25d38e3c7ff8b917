"""Where the real-time loop's lateness comes from: one daemon, the same move under each
disturbance in turn, with and without SCHED_FIFO.

A daemon streams a real-time move on the in-process plant (35 ms ticks, ``--seconds`` long)
under each of these, in a rotating order, ``--rounds`` times:

- ``quiet``: nothing but the daemon (and whatever else the machine runs);
- ``poll``: another process asking the daemon's ``telemetry`` at ``--poll-hz`` (the
  supervisor's thread answering it in the daemon's process, under the GIL; no gateway);
- ``hogs``: two busy loops (``python3 -c 'while 1: pass'``) at nice 0, one per CPU: the
  loop's thread must be given a CPU by the scheduler;
- ``hogs+poll``: both.

under each of the daemon's settings (``--settings``, a daemon each):

- ``off``: the config's ``realtime`` off (the loop at normal priority);
- ``loop``: ``realtime.sched_fifo`` for the loop's thread alone, the daemon's two measures
  against the GIL undone (by a patch of the daemon's process): the supervisor neither keeps
  off the GIL around the loop's ticks (streamer.daemon.cadence) nor runs under SCHED_FIFO
  below the loop (streamer.loop.realtime.partner_section);
- ``window``: ``loop`` plus the supervisor keeping off the GIL around the ticks;
- ``fifo``: everything the daemon does with ``sched_fifo: true``.

Printed per condition: the median over the rounds of each move's lateness p99 and max (us,
from the daemon's result) and its ratio to ``quiet`` of the same setting, the scheduling
policies of the daemon's threads mid-move (the supervisor's and the others': it shows
whether SCHED_FIFO was applied to the thread that streams), the load average and the CPU time the
hypervisor took from this machine's CPUs during the move (steal, from /proc/stat).

    .venv/bin/python bench/loop_disturbance.py [--seconds 15] [--rounds 3] [--poll-hz 200]
        [--settings off,loop,window,fifo]
"""

from __future__ import annotations

import argparse
import contextlib
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

from daemon_support import DaemonProcess, realtime_config_text
from deployed import busy_loops, steal_s

from cfstream.streamer.daemon.control import call

V_MAX = 0.339  # m/s, config.yaml's trolley
CONDITIONS = ("quiet", "poll", "hogs", "hogs+poll")
#: Python run in the daemon's process before it starts, per setting (see the docstring)
UNDO_WINDOW = ("import cfstream.streamer.daemon.cadence as cadence\n"
               "cadence.BEFORE_TICK_S = cadence.AFTER_TICK_S = 0.0\n")
UNDO_PARTNER = ("import contextlib\nimport cfstream.streamer.daemon.motion as motion\n"
                "motion.partner_section = lambda options: contextlib.nullcontext([])\n")
PATCHES = {"off": None, "loop": UNDO_WINDOW + UNDO_PARTNER, "window": UNDO_PARTNER,
           "fifo": None}
POLICIES = {os.SCHED_OTHER: "other", os.SCHED_FIFO: "fifo", os.SCHED_RR: "rr",
            os.SCHED_BATCH: "batch", os.SCHED_IDLE: "idle"}


@contextlib.contextmanager
def poller(state_dir: Path, hz: float) -> Iterator[list[int]]:
    """A process asking ``telemetry`` at ``hz``; yields [answers] once it has ended."""
    code = ("import sys,time\nfrom cfstream.streamer.daemon.control import call\n"
            "n=0\nperiod=1/float(sys.argv[2])\nnext_at=time.monotonic()\n"
            "try:\n while True:\n  call(sys.argv[1],{'op':'telemetry'},timeout=5); n+=1\n"
            "  next_at=max(next_at+period,time.monotonic())\n"
            "  time.sleep(max(0.0,next_at-time.monotonic()))\n"
            "except KeyboardInterrupt:\n print(n)\n")
    proc = subprocess.Popen([sys.executable, "-c", code, str(state_dir), str(hz)],
                            stdout=subprocess.PIPE, text=True)
    answers: list[int] = []
    try:
        yield answers
    finally:
        proc.send_signal(2)
        out, _ = proc.communicate(10)
        answers.append(int(out.strip() or 0))


def policies_of(pid: int, found: list[str]) -> None:
    """Record the scheduling policy and priority of the daemon's threads mid-move: the main
    thread (the supervisor) and the others (the motion thread, which streams)."""
    time.sleep(2.0)
    def policy(tid: int) -> str:
        return (f"{POLICIES.get(os.sched_getscheduler(tid), '?')}/"
                f"{os.sched_getparam(tid).sched_priority}")
    others = sorted({policy(int(t)) for t in os.listdir(f"/proc/{pid}/task") if int(t) != pid})
    found.append(f"supervisor {policy(pid)}, others {'+'.join(others)}")


def move(daemon: DaemonProcess, seconds: float, direction: float) -> tuple[dict, str]:
    """One move; its result's timing and the daemon's threads' policies."""
    assert daemon.process is not None
    reply = daemon.submit(f"axis: trolley\ndistance: {direction * V_MAX * (seconds - 3):.3f}\n",
                          name="bench.yaml")
    found: list[str] = []
    watcher = threading.Thread(target=policies_of, args=(daemon.process.pid, found))
    time.sleep(1.0)
    watcher.start()
    end = daemon.wait_terminal(reply["job"], timeout=seconds * 3 + 60)
    watcher.join()
    result = call(str(daemon.state_dir), {"op": "move", "job": reply["job"]})["result"]
    if end["event"] != "done":  # a trip on missed ticks, say: counted, the queue released
        found.append(f"ended {end['event']}: {end.get('reason')}")
        call(str(daemon.state_dir), {"op": "resume"})
    return result["timing"], "; ".join(found) or "?"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=15.0)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--poll-hz", type=float, default=200.0)
    parser.add_argument("--settings", default="off,loop,window,fifo",
                        help="the daemon's settings to compare (see above; comma-separated)")
    args = parser.parse_args()
    settings = args.settings.split(",")
    rows: dict[tuple[str, str], list[dict]] = {}
    policies: dict[str, set[str]] = {}
    with tempfile.TemporaryDirectory() as where, contextlib.ExitStack() as daemons:
        started: dict[str, DaemonProcess] = {}
        for setting in settings:
            config = yaml.safe_load(realtime_config_text())
            config["realtime"] = {"sched_fifo": setting != "off", "priority": 50}
            root = Path(where) / setting
            root.mkdir()
            started[setting] = DaemonProcess(root, speed="realtime", patch=PATCHES[setting],
                                             config_text=yaml.safe_dump(config)).start()
            daemons.callback(started[setting].close)
        for r in range(args.rounds):  # every setting under each condition in turn
            for condition in CONDITIONS[r % 4:] + CONDITIONS[:r % 4]:
                for setting in settings[r % len(settings):] + settings[:r % len(settings)]:
                    daemon = started[setting]
                    with contextlib.ExitStack() as stack:
                        if "hogs" in condition:
                            stack.enter_context(busy_loops(2))
                        answers = (stack.enter_context(poller(daemon.state_dir, args.poll_hz))
                                   if "poll" in condition else None)
                        stolen = steal_s()
                        done = sum(len(v) for (s, _), v in rows.items() if s == setting)
                        timing, policy = move(daemon, args.seconds, (-1) ** done)
                        stolen = steal_s() - stolen
                    policies.setdefault(setting, set()).add(policy)
                    rows.setdefault((setting, condition), []).append(timing)
                    print(f"round {r + 1} {setting:>6} {condition:>9}: p99 "
                          f"{timing['late_p99_us']:.0f} us, max {timing['late_max_us']:.0f}"
                          f" us, missed {timing['missed']}, {policy}"
                          + (f", {answers[0]} telemetry answers" if answers else "")
                          + f" (load {os.getloadavg()[0]:.1f}, steal {stolen:.1f} s)",
                          flush=True)
    for setting in settings:
        base = statistics.median(t["late_p99_us"] for t in rows[(setting, "quiet")])
        for condition in CONDITIONS:
            got = rows[(setting, condition)]
            p99 = statistics.median(t["late_p99_us"] for t in got)
            worst = statistics.median(t["late_max_us"] for t in got)
            print(f"{setting:>6} {condition:>9}: median of {len(got)} p99 {p99:.0f} us "
                  f"(x{p99 / base:.2f} quiet), max {worst:.0f} us; "
                  f"{', '.join(sorted(policies[setting]))}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
