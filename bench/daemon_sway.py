"""Daemon benchmark: does any move start into sway? 20 jobs through one daemon, a trip injected
in every fourth.

The daemon runs as ``cfstream daemon --speed fast`` (virtual time) on config.yaml's in-process
crane plant. A small patch in its process wraps the streamer: every fourth job's drive reports
a fault halfway through the move (the watchdog trips, an a_max ramp stops the trolley and leaves
the load swinging; the fault is cleared after the job), and before every run of the loop the
plant's sway is written down, with what the run is: a cancelling motion or a move. The bench
releases each held queue with ``resume``, as an operator would, and prints the sway each move
started with.

The peer, in the same run: the same 20 jobs with residual_tolerance 100 m, so that no sway is
ever cancelled (what cfstream did before moves knew their sway). The check: with the default
tolerance, no move starts with more sway than it. The bench refuses to measure nothing: every
job must end as the patch meant it to (``tripped`` by the injected fault in every fourth,
``done`` otherwise; a job that ``failed``, say on a missing dependency, never moved), and each
trip must leave the peer's load swinging at least MIN_TRIP_SWAY.

    .venv/bin/python bench/daemon_sway.py
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from cfstream.streamer.config import DEFAULT_RESIDUAL_TOLERANCE
from cfstream.streamer.daemon.control import call
from cfstream.streamer.daemon.journal import TERMINAL_EVENTS, read_records

ROOT = Path(__file__).resolve().parents[1]
JOBS = 20
TRIP_EVERY = 4
#: alternating out and back, so that the trolley stays near home
DISTANCES = [2.0, -1.5, 1.0, -1.5]
INJECTED = "injected by the bench"
#: the least sway (m) a trip must leave the peer's load with for the bench to mean anything
MIN_TRIP_SWAY = 0.01

PATCH = '''
import json, os
import cfstream.streamer.loop.sequence as sequence
_run_prepared, _run_job = sequence.run_prepared, sequence.run_job
_log = open(os.environ["CFSTREAM_BENCH_LOG"], "a", buffering=1)
_count = [0]

def run_prepared(prepared, config, drives, **options):
    axis = prepared.axes[0]
    kind = "move" if axis.plan is not None else "cancel"
    _log.write(json.dumps({"job": _count[0], "kind": kind,
                           "sway": drives[axis.name].residual_sway()}) + "\\n")
    return _run_prepared(prepared, config, drives, **options)

def run_job(job, config, drives, progress=None, **options):
    _count[0] += 1
    drive = drives["trolley"]
    if _count[0] % int(os.environ["CFSTREAM_BENCH_TRIP_EVERY"]) == 0:
        inner = progress
        def progress(p):
            if p.fraction >= 0.5:
                drive.inject_fault(os.environ["CFSTREAM_BENCH_INJECTED"])
            if inner is not None:
                inner(p)
    try:
        return _run_job(job, config, drives, progress=progress, **options)
    finally:
        drive.inject_fault(None)

sequence.run_prepared, sequence.run_job = run_prepared, run_job
'''


def run_daemon(workdir: Path, tolerance: float) -> list[dict[str, object]]:
    """Run the 20 jobs through a daemon whose trolley has ``tolerance``; the patch's log."""
    config = (ROOT / "config.yaml").read_text().replace(
        "    drive:\n", f"    residual_tolerance: {tolerance}\n    drive:\n", 1)
    (workdir / "config.yaml").write_text(config)
    state, log = workdir / "state", workdir / "runs.jsonl"
    state.mkdir()
    env = {**os.environ, "CFSTREAM_BENCH_LOG": str(log),
           "CFSTREAM_BENCH_TRIP_EVERY": str(TRIP_EVERY), "CFSTREAM_BENCH_INJECTED": INJECTED}
    env.pop("NOTIFY_SOCKET", None)
    main = "import sys\nfrom cfstream.streamer.cli.main import main\nsys.exit(main(sys.argv[1:]))"
    with open(workdir / "daemon.log", "wb") as out:
        daemon = subprocess.Popen(
            [sys.executable, "-c", PATCH + main, "daemon", "--config",
             str(workdir / "config.yaml"), "--state-dir", str(state), "--speed", "fast"],
            cwd=ROOT, env=env, stdin=subprocess.DEVNULL, stdout=out, stderr=out)
    try:
        _wait(lambda: _status(state) is not None, "the daemon to answer")
        for i in range(JOBS):
            text = f"axis: trolley\ndistance: {DISTANCES[i % len(DISTANCES)]}\n"
            job = call(str(state), {"op": "submit", "text": text, "name": f"j{i + 1}.yaml"})
            end = _wait(lambda job=job: _terminal(state, job["job"]), f"job {job['job']}")
            _expect(i + 1, end)
            if end["event"] != "done":
                call(str(state), {"op": "resume"})
            held = _status(state)
            if held is not None and held["state"] == "held":
                raise SystemExit(f"the queue stays held: {held['held']}")
    finally:
        daemon.terminate()
        daemon.wait(30)
    return [json.loads(line) for line in log.read_text().splitlines()]


def _expect(number: int, end: dict[str, object]) -> None:
    """Fail loudly unless job ``number`` ended as the patch meant: tripped by the injected
    fault, or done (anything else means the bench measured something else, or nothing)."""
    trip = number % TRIP_EVERY == 0
    expected = "tripped" if trip else "done"
    reason = str(end.get("reason"))
    if end["event"] != expected or (trip and INJECTED not in reason):
        raise SystemExit(f"job j{number} ended {end['event']} ({reason}), the bench expected "
                         f"{expected}{' by its injected fault' if trip else ''}: nothing to "
                         "measure")


def _check_trips(peer_moves: list[dict[str, object]]) -> None:
    """Fail loudly unless each trip left the peer's next move starting into large sway."""
    after = {int(str(m["job"])): float(str(m["sway"])) for m in peer_moves}
    for job in range(TRIP_EVERY + 1, JOBS + 1, TRIP_EVERY):
        if after[job] < MIN_TRIP_SWAY:
            raise SystemExit(f"the trip in job {job - 1} left the peer's load swinging only "
                             f"{after[job] * 100:.4f} cm (less than {MIN_TRIP_SWAY * 100:g} cm): "
                             "the injected fault did not leave it swinging")


def _status(state: Path) -> dict[str, object] | None:
    try:
        return call(str(state), {"op": "status"})
    except Exception:  # not up yet
        return None


def _terminal(state: Path, job: str) -> dict[str, object] | None:
    records = read_records(str(state / "journal.jsonl"))[0]
    return next((r for r in records if r.get("job") == job
                 and r["event"] in TERMINAL_EVENTS), None)


def _wait(predicate, what: str, timeout: float = 120.0):  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        found = predicate()
        if found:
            return found
        time.sleep(0.05)
    raise SystemExit(f"timed out waiting for {what}")


def main() -> int:
    tolerance = DEFAULT_RESIDUAL_TOLERANCE
    with tempfile.TemporaryDirectory() as cancelling, tempfile.TemporaryDirectory() as peer:
        started = time.monotonic()
        ours = run_daemon(Path(cancelling), tolerance)
        took = time.monotonic() - started
        theirs = run_daemon(Path(peer), 100.0)
    moves = [r for r in ours if r["kind"] == "move"]
    cancels = [r for r in ours if r["kind"] == "cancel"]
    peer_moves = [r for r in theirs if r["kind"] == "move"]
    _check_trips(peer_moves)
    print(f"{JOBS} jobs, a trip in every {TRIP_EVERY}th, daemon on virtual time ({took:.1f} s)")
    print(f"residual_tolerance {tolerance * 100:.3f} cm")
    print("job  sway at the move's start (cm)   peer, never cancelling (cm)   cancel before it")
    for move, peer_move in zip(moves, peer_moves, strict=True):
        cancel = next((c for c in cancels if c["job"] == move["job"]), None)
        before = "" if cancel is None else f"from {float(cancel['sway']) * 100:.3f} cm"
        print(f"{move['job']:3}  {float(move['sway']) * 100:28.4f}   "
              f"{float(peer_move['sway']) * 100:27.4f}   {before}")
    worst = max(float(m["sway"]) for m in moves)
    peer_worst = max(float(m["sway"]) for m in peer_moves)
    ratio = f"{peer_worst / worst:.0f} times more" if worst > 0 else "ours none"
    print(f"worst at a move's start: {worst * 100:.4f} cm (peer {peer_worst * 100:.3f} cm, "
          f"{ratio}); {len(cancels)} cancelling motions")
    if len(moves) != JOBS or worst > tolerance:
        print(f"FAILED: a move started with {worst * 100:.4f} cm of sway", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
