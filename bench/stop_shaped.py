"""Shaped stop benchmark: the paper's 4 m crane move stopped by the operator at many instants,
the shaped stop against the a_max ramp it replaces (its peer, in the same run).

1. The plant (config.yaml's, linear; then the nonlinear double pendulum): ``--stop-at`` at
   ``--instants`` instants spread over the move (fast, virtual time), each stopped shaped
   and by the ramp (``stops: {operator: ramp}``). Per instant: the residual hook sway, the
   time from the request to rest (the stop's last setpoint, 0, sent), the largest |dv|/Ts
   of the setpoints sent and of the trolley's velocity, against a_max.
2. The same through the CAN emulator (examples/config-can-virtual.yaml: a CiA 402 drive on
   python-can's virtual bus, the crane behind it), at ``--can-instants`` of the instants.
3. The time per stop plan, as the loop measured it in the tick of the request (median,
   worst), and ``--realtime`` real-time 35 ms runs each stopped once: missed cycles, the
   lateness of the tick after the request against the run's p99 and max.
4. ``--model-error N``: the nonlinear plant the config does not describe exactly (its cable
   5 % longer than the config's modes say; its hook started 3 mm out, a swing no setpoint
   caused), stopped at N instants, each planned from the sway observer (the model corrected
   by the plant's deflection readings, loop/sway.py) and from the model alone (its peer);
   and the observer's cost per tick (median, worst, in microseconds).

    .venv/bin/python bench/stop_shaped.py [--instants 50] [--can-instants 50] [--realtime 5]
        [--model-error 20]

A benchmark, not a test: its figures are this machine's (2 cores shared by others: the plan
times and lateness vary with the load).
"""

from __future__ import annotations

import argparse
import math
import statistics
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import cfstream.streamer  # noqa: F401  # before numpy: one BLAS thread, as cfstream runs

# isort: split

import numpy as np
import yaml

from cfstream.profiles.stop import SwayState
from cfstream.streamer.config import Config, parse_config
from cfstream.streamer.jobs import Job, load_job
from cfstream.streamer.loop.axes import open_drives
from cfstream.streamer.loop.runner import JobResult, prepare
from cfstream.streamer.loop.sequence import run_job
from cfstream.streamer.loop.sway import SwayTracker

ROOT = Path(__file__).resolve().parent.parent
JOB = ROOT / "examples" / "jobs" / "trolley-4m.yaml"
#: The issue's targets: residual sway (m), request to rest (s): median, worst.
SWAY_TARGET, MEDIAN_TARGET, WORST_TARGET = 0.002, 4.0, 8.0


def config(path: Path, *, ramp: bool = False, nonlinear: bool = False,
           realtime: bool = False) -> Config:
    """The config at ``path`` with the operator's stop a ramp, the plant nonlinear, or the
    missed-deadline limit out of the way (a loaded machine; the misses are counted)."""
    tree = yaml.safe_load(path.read_text())
    if ramp:
        tree["stops"] = {"operator": "ramp"}
    if nonlinear:
        tree["axes"]["trolley"]["drive"]["nonlinear"] = True
    if realtime:
        tree["watchdog"] = {"missed_limit": 999, "missed_window": 1000}
    return parse_config(tree, str(path))


def stopped(job: Job, cfg: Config, stop_at: float, speed: str = "fast") -> dict[str, Any]:
    """One run stopped at ``stop_at``: its figures."""
    with open_drives(cfg) as drives:
        result = run_job(job, cfg, drives, speed=speed, stop_at=stop_at)
    assert result.status == "cancelled" and result.stop is not None, result.reason
    period, a_max = cfg.period, cfg.axes["trolley"].a_max
    record = result.record
    assert record is not None
    sent = record.v_cmd[: record.cycles, 0]
    sent = sent[~np.isnan(sent)]
    velocity = record.velocity[: record.cycles, 0]
    velocity = velocity[~np.isnan(velocity)]
    return {"t": stop_at, "kind": result.stop.kind, "sway": result.residual_vibration,
            "to_rest": result.stop.at_rest_at - result.stop.requested_at,
            "a_cmd": float(np.abs(np.diff(sent, prepend=0.0)).max()) / period / a_max,
            "a_trolley": float(np.abs(np.diff(velocity)).max()) / period / a_max,
            "plan_ms": result.stop.plan_ms, "plan_cpu_ms": result.stop.plan_cpu_ms,
            "result": result}


def compare(title: str, job: Job, shaped_cfg: Config, ramp_cfg: Config,
            instants: Sequence[float]) -> list[dict[str, Any]]:
    """Stop at each instant both ways; print a row each and the summary."""
    print(f"\n{title}: {len(instants)} instants")
    print("   t (s)   shaped sway   ramp sway   to rest: shaped   ramp   max |a|/a_max "
          "(setpoints, trolley)")
    rows = []
    for t in instants:
        shaped, ramp = stopped(job, shaped_cfg, t), stopped(job, ramp_cfg, t)
        assert ramp["kind"] == "ramp"
        rows.append({"shaped": shaped, "ramp": ramp})
        print(f"  {t:6.2f}   {shaped['sway'] * 100:8.4f} cm  {ramp['sway'] * 100:7.2f} cm"
              f"   {shaped['to_rest']:6.3f} s   {ramp['to_rest']:5.3f} s   "
              f"{shaped['a_cmd']:.6f}, {shaped['a_trolley']:.6f}"
              + ("" if shaped["kind"] == "shaped" else "   (fell back to the ramp)"))
    summarize(rows)
    return rows


def summarize(rows: list[dict[str, Any]]) -> None:
    shaped = [r["shaped"] for r in rows]
    ramp = [r["ramp"] for r in rows]
    sways = [s["sway"] for s in shaped]
    ramp_sways = [s["sway"] for s in ramp]
    moving = [r for r in ramp if r["to_rest"] > 0]  # stops with motion to stop
    times = [s["to_rest"] for s in shaped]
    print(f"  residual sway, shaped: median {statistics.median(sways) * 100:.4f} cm, worst "
          f"{max(sways) * 100:.4f} cm (target <= {SWAY_TARGET * 100:g} cm; "
          f"{sum(s <= SWAY_TARGET for s in sways)}/{len(sways)} within)")
    print(f"  residual sway, ramp:   median {statistics.median(ramp_sways) * 100:.2f} cm, "
          f"range {min(s['sway'] for s in moving) * 100:.2f} .. {max(ramp_sways) * 100:.2f} cm"
          f" (stops with the trolley moving); ratio of medians "
          f"{statistics.median(ramp_sways) / statistics.median(sways):.0f}x")
    print(f"  request to rest, shaped: median {statistics.median(times):.3f} s, worst "
          f"{max(times):.3f} s (targets {MEDIAN_TARGET:g} s, {WORST_TARGET:g} s); ramp: median "
          f"{statistics.median(r['to_rest'] for r in ramp):.3f} s, worst "
          f"{max(r['to_rest'] for r in ramp):.3f} s")
    print(f"  max |a| / a_max, shaped: setpoints {max(s['a_cmd'] for s in shaped):.9f}, "
          f"trolley {max(s['a_trolley'] for s in shaped):.9f}; shaped stops "
          f"{sum(s['kind'] == 'shaped' for s in shaped)}/{len(shaped)}")
    plans = [s["plan_ms"] for s in shaped if s["plan_ms"] is not None]
    cpu = [s["plan_cpu_ms"] for s in shaped if s["plan_cpu_ms"] is not None]
    print(f"  plan time in the loop (fast runs): median {statistics.median(plans):.1f} ms, "
          f"worst {max(plans):.1f} ms (CPU: median {statistics.median(cpu):.1f} ms, worst "
          f"{max(cpu):.1f} ms)")


def realtime_runs(job: Job, cfg: Config, instants: Sequence[float]) -> None:
    """Real-time runs, each stopped once: plan time, missed cycles, the stop tick's lateness."""
    print(f"\nreal time, 35 ms ticks: {len(instants)} runs, each stopped once")
    plans, cpu = [], []
    for t in instants:
        run = stopped(job, cfg, t, speed="realtime")
        result: JobResult = run["result"]
        record = result.record
        assert record is not None and result.stop is not None
        schedule = record.schedule
        late = schedule.lateness_ns()[: schedule.cycles] / 1e3
        ticks = schedule.tick[: schedule.cycles]
        request = round(result.stop.requested_at / cfg.period)
        after = late[np.searchsorted(ticks, request + 1)]
        plans.append(run["plan_ms"])
        cpu.append(run["plan_cpu_ms"])
        timing = result.timing
        print(f"  stop at {t:5.2f} s: plan {run['plan_ms']:5.1f} ms, next tick late "
              f"{after / 1e3:5.2f} ms (run: p99 {timing['late_p99_us'] / 1e3:.2f} ms, max "
              f"{timing['late_max_us'] / 1e3:.2f} ms), missed {timing['missed']} of "
              f"{timing['cycles'] + timing['missed']}, sway {run['sway'] * 100:.4f} cm, "
              f"to rest {run['to_rest']:.3f} s")
    print(f"  plan time (real time): median {statistics.median(plans):.1f} ms, worst "
          f"{max(plans):.1f} ms (CPU: median {statistics.median(cpu):.1f} ms, worst "
          f"{max(cpu):.1f} ms), against the 35 ms tick")


def model_error(job: Job, instants: Sequence[float]) -> None:
    """Stops on a plant the config is wrong about: from the observer and from the model."""
    cases = {"cable 5 % longer than configured": (1.05, 0.0),
             "hook started 3 mm out, unseen": (1.0, 0.003)}
    for title, (longer, hook) in cases.items():
        tree = yaml.safe_load((ROOT / "config.yaml").read_text())
        drive = tree["axes"]["trolley"]["drive"]
        drive["crane"] = {**drive["crane"], "cable_length": drive["crane"]["cable_length"]
                          * longer}
        drive["nonlinear"] = True
        cfg = parse_config(tree, "model-error")
        print(f"\nmodel error, nonlinear plant, {title}: {len(instants)} instants")
        print("   t (s)   observer sway   model sway")
        rows = []
        for t in instants:
            sways = []
            for observe in (True, False):
                with open_drives(cfg) as drives:
                    drives["trolley"].stepper.displace(hook)
                    result = run_job(job, cfg, drives, speed="fast", stop_at=t,
                                     sway=SwayTracker(cfg, observe))
                assert result.stop is not None and result.residual_vibration is not None
                sways.append(result.residual_vibration)
            rows.append(sways)
            print(f"  {t:6.2f}   {sways[0] * 100:9.4f} cm   {sways[1] * 100:8.4f} cm")
        observed, modelled = (sorted(r[i] for r in rows) for i in (0, 1))
        print(f"  residual sway: observer median {statistics.median(observed) * 100:.4f} cm, "
              f"worst {observed[-1] * 100:.4f} cm; model alone median "
              f"{statistics.median(modelled) * 100:.4f} cm, worst {modelled[-1] * 100:.4f} cm;"
              f" ratio of medians {statistics.median(modelled) / statistics.median(observed):.1f}x"
              f"; observer better at {sum(o < m for o, m in rows)}/{len(rows)}")
    observer_cost(job)


def observer_cost(job: Job, repeats: int = 20) -> None:
    """The observer's correction per tick, timed call by call over the move's ticks."""
    cfg = config(ROOT / "config.yaml")
    tracker = SwayTracker(cfg)
    with open_drives(cfg) as drives:
        observer = tracker.observer("trolley", drives["trolley"])
    assert observer is not None
    state = SwayState(observer.modes)
    setpoints = prepare(job, cfg).axes[0].setpoints.tolist()
    costs = []
    for _ in range(repeats):
        for v in setpoints:
            started = time.perf_counter_ns()
            observer.correct(state, 0.01)
            costs.append(time.perf_counter_ns() - started)
            state.send(v)
    costs.sort()
    print(f"\nobserver per tick ({len(costs)} corrections, 2 modes): median "
          f"{costs[len(costs) // 2] / 1e3:.2f} us, p99 {costs[len(costs) * 99 // 100] / 1e3:.2f}"
          f" us, worst {costs[-1] / 1e3:.2f} us (the gain, once per axis: DARE)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--instants", type=int, default=50)
    parser.add_argument("--can-instants", type=int, default=50)
    parser.add_argument("--realtime", type=int, default=5)
    parser.add_argument("--model-error", type=int, default=20)
    args = parser.parse_args()
    plant = config(ROOT / "config.yaml")
    job = load_job(JOB, plant)
    duration = prepare(job, plant).planned_duration
    # spread over the move, its two ends left out (at rest: nothing to stop)
    instants = list(np.linspace(0.0, duration, args.instants + 2)[1:-1])
    print(f"the paper's 4 m move: {duration:.3f} s planned, a_max "
          f"{plant.axes['trolley'].a_max} m/s^2, v_max {plant.axes['trolley'].v_max} m/s")
    compare("plant, linear", job, plant, config(ROOT / "config.yaml", ramp=True), instants)
    compare("plant, nonlinear double pendulum", job,
            config(ROOT / "config.yaml", nonlinear=True),
            config(ROOT / "config.yaml", ramp=True, nonlinear=True), instants)
    if args.can_instants:
        can = ROOT / "examples" / "config-can-virtual.yaml"
        picked = instants[:: max(1, math.ceil(len(instants) / args.can_instants))]
        compare("CAN emulator, virtual bus (CiA 402, csv mode)", load_job(JOB, config(can)),
                config(can), config(can, ramp=True), picked)
    if args.model_error:
        model_error(job, list(np.linspace(0.0, duration, args.model_error + 2)[1:-1]))
    if args.realtime:
        picks = list(np.linspace(0.0, duration, args.realtime + 2)[1:-1])
        realtime_runs(job, config(ROOT / "config.yaml", realtime=True), picks)


if __name__ == "__main__":
    main()
