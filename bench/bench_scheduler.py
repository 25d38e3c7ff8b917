"""Scheduler benchmark: our tick loop against python-can's periodic sender, same run, same bus.

For each period (1 ms and 35 ms) two senders put one frame per tick on a python-can ``virtual``
bus for ``--seconds`` (default 30), taking turns for ``--rounds`` rounds (default 3; the
machine's load changes from run to run, so the p99 verdict takes the median of the rounds):
the streamer's real loop (``run_job`` on the plant drive, each setpoint also sent as a frame
carrying its tick, before the plant simulates it), and python-can's own ``bus.send_periodic``
thread task. A receiver on the same channel (a ``can.Notifier``) takes
every frame's bus timestamp, so both are measured the same way. Reported per sender:

- lateness p50 / p99 / max (us): timestamp minus the frame's deadline t0 + k Ts (ours: the
  schedule's own t0 and the tick the frame carries; python-can's: its first frame, which its
  thread sends at its own t0, and the frame index, since it never skips);
- drift (us): median lateness over the last second minus over the first (a schedule that adds
  a period to a late wake-up drifts; absolute deadlines do not);
- bursts: frames late by more than a period and sent within half a period of the previous
  one (catching up on missed ticks back to back);
- skipped: ticks our loop skipped after an overrun (python-can never skips; it bursts).

Then the CPU cost per cycle through the plant driver: ``time.process_time`` over a 1 kHz real
time run of the plant (loop, watchdog, crane model, and the kernel's cost of each sleep and
wake-up) divided by its cycles, the median of five runs; the same in fast mode (the
computation alone); a bare sleep-until loop (the wake-up cost alone); and python-can's
``send_periodic`` thread per frame. All four twice, taking turns: as configured, and with
``realtime.cpu_dma_latency: 0`` (PM QoS: the kernel keeps the CPUs out of idle states that
are slow to leave, so the idle CPU polls instead of halting; idle time is not counted to the
process, but the core no longer rests), when this machine lets the bench hold
``/dev/cpu_dma_latency``. Targets: at 1 kHz our p99 <= python-can's, zero drift, no bursts,
<= 50 us of CPU per cycle.

    .venv/bin/python bench/bench_scheduler.py [--seconds 30] [--rounds 3] [--periods 0.001 0.035]
        [--sched-fifo] [--cpu-dma-latency US]
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import statistics
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import cfstream.streamer  # noqa: F401  # before numpy: one BLAS thread, as cfstream runs

# isort: split

import can
import numpy as np

from cfstream.drivers.base import Drive, Feedback
from cfstream.drivers.plant import PlantDrive
from cfstream.streamer.config import Config, RealtimeOptions, load_config
from cfstream.streamer.jobs import Job, parse_job_text
from cfstream.streamer.loop.clock import MonotonicClock
from cfstream.streamer.loop.realtime import CPU_DMA_LATENCY, cpu_latency_held
from cfstream.streamer.loop.runner import run_job

REPO = Path(__file__).resolve().parent.parent
CHANNEL = "cfstream-bench"


class Stamps(can.Listener):
    """Collects the bus timestamp and the 4-byte counter of every received frame."""

    def __init__(self) -> None:
        self.times: list[float] = []
        self.ticks: list[int] = []

    def on_message_received(self, msg: can.Message) -> None:
        self.times.append(msg.timestamp)
        self.ticks.append(int.from_bytes(msg.data[:4], "little"))


class EchoDrive(Drive):
    """The plant drive that also sends each setpoint's tick as a frame (for the receiver)."""

    kind = "bench-echo"

    def __init__(self, plant: PlantDrive, bus: can.BusABC) -> None:
        self.plant, self.bus, self.writes = plant, bus, 0

    @classmethod
    def from_settings(cls, settings: Mapping[str, Any], *, period: float,
                      key: str) -> EchoDrive:
        """A plant drive from ``settings`` echoing on its own bus to the bench channel."""
        return cls(PlantDrive.from_settings(settings, period=period, key=key),
                   can.Bus(interface="virtual", channel=CHANNEL))

    def _close(self) -> None:
        self.plant.close()
        self.bus.shutdown()

    def _enable(self) -> None:
        self.plant.enable()

    def _disable(self) -> None:
        self.plant.disable()

    def _write(self, velocity: float) -> None:
        # The frame first: it stands for the setpoint leaving on the bus; the plant is the
        # drive and crane on the far side, whose simulation a real bus would not wait for.
        self.bus.send(can.Message(arbitration_id=0x200, is_extended_id=False,
                                  data=self.writes.to_bytes(4, "little")))
        self.writes += 1
        self.plant.write(velocity)

    def hold(self, ticks: int) -> None:
        self.plant.hold(ticks)

    def _read(self) -> Feedback | None:
        return self.plant.read()

    @property
    def fault(self) -> str | None:
        return self.plant.fault


def bench_config(period: float, realtime: RealtimeOptions) -> Config:
    """The default crane at ``period`` with these real-time options, and a watchdog that lets
    a loaded machine finish."""
    config = load_config(REPO / "config.yaml")
    limits = dataclasses.replace(config.watchdog, missed_limit=999, missed_window=1000)
    return dataclasses.replace(config, period=period, watchdog=limits, realtime=realtime)


def long_job(config: Config, seconds: float) -> Job:
    """A closed-form trolley move lasting about ``seconds`` (at least)."""
    from cfstream.profiles.planner import plan

    v_max = config.axes["trolley"].v_max
    probe = parse_job_text("axis: trolley\ndistance: 1.0\n", config, "probe")
    overhead = plan("closed-form", probe.moves[0].request()).command.duration - 1.0 / v_max
    distance = v_max * max(seconds - overhead, 0.5) + 0.01
    return parse_job_text(f"name: bench\naxis: trolley\ndistance: {distance!r}\n", config, "b")


def figures(times: list[float], deadlines: np.ndarray, period: float) -> dict[str, float]:
    """Lateness, drift and bursts of one sender's frames (timestamps and deadlines in s)."""
    ts = np.asarray(times)
    late = ts - deadlines
    first, last = ts - ts[0] <= 1.0, ts - ts[-1] >= -1.0
    catching_up = (late[1:] > period) & (np.diff(ts) < 0.5 * period)
    return {
        "frames": len(ts),
        "p50": float(np.percentile(late, 50) * 1e6),
        "p99": float(np.percentile(late, 99) * 1e6),
        "max": float(late.max() * 1e6),
        "drift": float((np.median(late[last]) - np.median(late[first])) * 1e6),
        "bursts": int(np.sum(catching_up)),
    }


def run_ours(period: float, seconds: float,
             realtime: RealtimeOptions) -> tuple[dict[str, float], int]:
    """Our loop on the plant, each setpoint echoed on the bus; returns figures and skips."""
    config = bench_config(period, realtime)
    job = long_job(config, seconds)
    stamps = Stamps()
    settings = {k: v for k, v in config.axes["trolley"].drive.items() if k != "kind"}
    with can.Bus(interface="virtual", channel=CHANNEL) as rx, \
            EchoDrive.from_settings(settings, period=period, key="bench") as drive:
        notifier = can.Notifier(rx, [stamps], timeout=0.1)
        drive.enable()
        offset_ns = time.time_ns() - time.monotonic_ns()  # bus timestamps are wall-clock
        result = run_job(job, config, {"trolley": drive}, speed="realtime")
        time.sleep(0.2)
        notifier.stop()
    schedule = result.record.schedule
    sent_ticks = schedule.tick[: schedule.cycles - 1]  # the last cycle sends nothing
    ticks = sent_ticks[np.asarray(stamps.ticks)]  # each frame carries its write count
    deadlines = (schedule.t0_ns + offset_ns + ticks * schedule.period_ns) / 1e9
    return figures(stamps.times, deadlines, period), int(result.timing["missed"])


def run_python_can(period: float, seconds: float, realtime: RealtimeOptions) -> dict[str, float]:
    """python-can's ThreadBasedCyclicSendTask on the same virtual bus (under the PM QoS CPU
    latency ``realtime`` asks for, if any: it holds for the whole machine)."""
    stamps = Stamps()
    with held_latency(realtime), can.Bus(interface="virtual", channel=CHANNEL) as tx, \
            can.Bus(interface="virtual", channel=CHANNEL) as rx:
        notifier = can.Notifier(rx, [stamps], timeout=0.1)
        message = can.Message(arbitration_id=0x200, is_extended_id=False, data=bytes(4))
        task = tx.send_periodic(message, period, duration=seconds)
        time.sleep(seconds + 0.2)
        task.stop()
        notifier.stop()
    # its own schedule starts at its first frame: t0 + k Ts from there, k = frame index
    deadlines = stamps.times[0] + np.arange(len(stamps.times)) * period
    return figures(stamps.times, deadlines, period)


def cpu_per_cycle(seconds: float, setups: Mapping[str, RealtimeOptions],
                  runs: int = 5) -> dict[str, dict[str, Any]]:
    """CPU (us) per cycle at 1 kHz under each of ``setups`` (name -> the config's real-time
    options), the median of ``runs`` rounds of ``seconds`` each, the setups taking turns in
    every round: our loop through the plant driver in real time and in fast mode (the
    computation alone), a bare sleep-until loop doing nothing else (what waking 1000 times a
    second costs here), and python-can's ``send_periodic`` thread on a virtual bus (the peer:
    a periodic sender that computes nothing and simulates nothing). A setup's
    ``cpu_dma_latency`` is held for the bare loop and python-can's thread too, so that all
    three wake up the same way. ``own`` is the median over rounds of real time minus the bare
    loop, ``spread`` the real-time runs' range."""
    from cfstream.streamer.loop.axes import open_drives

    names = ("realtime", "fast", "bare", "python-can")
    samples = {setup: {name: [] for name in names} for setup in setups}
    configs = {setup: bench_config(0.001, options) for setup, options in setups.items()}
    jobs = {setup: long_job(config, seconds) for setup, config in configs.items()}
    for _ in range(runs):
        for setup, options in setups.items():
            config, job = configs[setup], jobs[setup]
            for speed in ("realtime", "fast"):
                with open_drives(config) as drives:
                    start = time.process_time()
                    result = run_job(job, config, drives, speed=speed)
                    cpu = time.process_time() - start
                samples[setup][speed].append(cpu / result.timing["cycles"] * 1e6)
            with held_latency(options):
                clock, cycles = MonotonicClock(), int(seconds * 1000)
                start, t0 = time.process_time(), clock.now_ns()
                for k in range(cycles):
                    clock.sleep_until(t0 + k * 1_000_000)
                samples[setup]["bare"].append((time.process_time() - start) / cycles * 1e6)
                samples[setup]["python-can"].append(python_can_cpu_per_frame(seconds))
    by_setup = {}
    for setup, by_name in samples.items():
        own = [total - bare for total, bare in zip(by_name["realtime"], by_name["bare"],
                                                   strict=True)]
        by_setup[setup] = {"own": statistics.median(own),
                           "spread": (min(by_name["realtime"]), max(by_name["realtime"])),
                           **{name: statistics.median(values) for name, values in by_name.items()}}
    return by_setup


def latency_refusal() -> str | None:
    """Why the PM QoS CPU latency cannot be held here (None: it can)."""
    try:
        with cpu_latency_held(0):
            return None
    except OSError as exc:
        return f"{CPU_DMA_LATENCY}: {exc.strerror or exc}"


def held_latency(options: RealtimeOptions) -> contextlib.AbstractContextManager[None]:
    """The PM QoS CPU latency of ``options`` held (cfstream.streamer.loop.realtime), or nothing."""
    if options.cpu_dma_latency is None:
        return contextlib.nullcontext()
    return cpu_latency_held(options.cpu_dma_latency)


def python_can_cpu_per_frame(seconds: float) -> float:
    """CPU (us) per frame of python-can's 1 kHz ``send_periodic`` thread (virtual bus, no
    receiver)."""
    with can.Bus(interface="virtual", channel=CHANNEL + "-cpu") as tx:
        message = can.Message(arbitration_id=0x200, is_extended_id=False, data=bytes(4))
        start = time.process_time()
        task = tx.send_periodic(message, 0.001, duration=seconds)
        time.sleep(seconds)
        task.stop()
        cpu = time.process_time() - start
    return cpu / (seconds * 1000) * 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=30.0, help="per sender and period")
    parser.add_argument("--periods", type=float, nargs="+", default=[0.001, 0.035])
    parser.add_argument("--rounds", type=int, default=3,
                        help="alternating runs of the two senders per period (the p99 verdict "
                             "takes the median: the machine's load changes from run to run)")
    parser.add_argument("--sched-fifo", action="store_true",
                        help="our loop with the config's SCHED_FIFO and gc hold (python-can's "
                             "thread stays as it is)")
    parser.add_argument("--cpu-dma-latency", type=int, metavar="US",
                        help="the lateness rounds under realtime.cpu_dma_latency US, for both "
                             "senders (the CPU section measures 0 us beside the default anyway)")
    args = parser.parse_args()
    realtime = RealtimeOptions(sched_fifo=args.sched_fifo, hold_gc=args.sched_fifo,
                               cpu_dma_latency=args.cpu_dma_latency)
    print(f"{'period':>8} {'sender':<12} {'frames':>7} {'p50 us':>8} {'p99 us':>8} "
          f"{'max us':>9} {'drift us':>9} {'bursts':>7} {'skipped':>8}")
    verdicts = []
    for period in args.periods:
        rounds = []
        for r in range(args.rounds):
            ours, skipped = run_ours(period, args.seconds, realtime)
            peer = run_python_can(period, args.seconds, realtime)
            rounds.append((ours, peer))
            for name, f, skip in (("cfstream", ours, skipped), ("python-can", peer, "-")):
                print(f"{period * 1e3:6.0f}ms {name:<12} {f['frames']:7d} {f['p50']:8.1f} "
                      f"{f['p99']:8.1f} {f['max']:9.1f} {f['drift']:9.1f} {f['bursts']:7d} "
                      f"{skip!s:>8}   round {r + 1}")
        sides = list(zip(*rounds, strict=True))  # (our rounds, python-can's rounds)
        p99 = [statistics.median(f["p99"] for f in side) for side in sides]
        bursts = [sum(f["bursts"] for f in side) for side in sides]
        drift = [max((f["drift"] for f in side), key=abs) for side in sides]
        if period == 0.001:
            verdicts.append(("1 kHz p99 <= python-can's", p99[0] <= p99[1],
                             f"{p99[0]:.1f} vs {p99[1]:.1f} us, median of {args.rounds} "
                             f"rounds (ratio {p99[0] / p99[1]:.2f})"))
        verdicts.append((f"{period * 1e3:.0f} ms no bursts", bursts[0] == 0,
                         f"{bursts[0]} (python-can {bursts[1]})"))
        verdicts.append((f"{period * 1e3:.0f} ms zero drift", abs(drift[0]) < 100.0,
                         f"worst {drift[0]:.1f} us (python-can {drift[1]:.1f} us)"))
    setups = {"as configured": dataclasses.replace(realtime, cpu_dma_latency=None)}
    refusal = latency_refusal()
    if refusal is None:
        setups["cpu_dma_latency 0"] = dataclasses.replace(realtime, cpu_dma_latency=0)
    else:
        print(f"\nCPU per cycle with realtime.cpu_dma_latency 0 not measured: {refusal}")
    for setup, cpu in cpu_per_cycle(max(args.seconds / 6.0, 2.0), setups).items():
        low, high = cpu["spread"]
        verdicts.append((f"CPU per cycle <= 50 us, {setup}", cpu["realtime"] <= 50.0,
                         f"{cpu['realtime']:.1f} us real time, median of 5 runs ({low:.1f}-"
                         f"{high:.1f}); of it a bare sleep loop costs {cpu['bare']:.1f} us "
                         f"here, the rest is ours: {cpu['own']:.1f} us ({cpu['fast']:.1f} us "
                         f"computing in fast mode); python-can's send_periodic "
                         f"{cpu['python-can']:.1f} us per frame"))
    print()
    for what, ok, detail in verdicts:
        print(f"{'PASS' if ok else 'MISS'}  {what:<44} {detail}")


if __name__ == "__main__":
    main()
