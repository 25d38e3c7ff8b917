"""CAN driver benchmark: CPU per cycle on python-can's virtual bus, the highest tick rate held
with zero missed cycles, and the bus's physical limit for our frames.

1. CPU per cycle (fast loop: ``write`` then ``read`` back to back, ``--cycles`` of them), from
   the per-thread CPU clocks, split into the driver (the caller's thread: RPDO + SYNC out,
   waiting for the TPDOs; and its bus reader thread: TPDO decoding, heartbeat, EMCY), the
   drive emulator (its bus reader thread: SYNC handling, the crane plant, the TPDOs out) and
   the rest (heartbeat timer). The peer, in the same run: the plant driver's write + read.
2. The highest rate sustained for ``--seconds`` (default 30) with zero missed cycles: the
   streamer's absolute-deadline schedule at each rate of ``--rates`` (searched downward, a
   trial ends at its first miss); a cycle is missed when the schedule skips a tick or the
   drive's feedback for the previous tick has not arrived (read() returns None). Driver and
   emulator share this process (and its GIL): a real drive answers from its own CPU.
3. The physical limit at 1 Mbit/s: per tick one RPDO (6 data bytes), one SYNC (0), TPDO1 (6)
   and TPDO2 (8 with the sway sensor, else 4); classic CAN 2.0A frames (11-bit identifiers),
   worst-case bit stuffing, the 3-bit interframe space included, no other traffic (heartbeats
   add one 1-byte frame per heartbeat period, under 0.1 % here).

    .venv/bin/python bench/bench_can.py [--seconds 30] [--cycles 5000] [--rates 2000 1000 ...]
                                        [--realtime]
"""

from __future__ import annotations

import argparse
import math
import threading
import time
from collections.abc import Callable

import cfstream.streamer  # noqa: F401  # before numpy: one BLAS thread, as cfstream runs

# isort: split

from cfstream.drivers.base import Drive
from cfstream.drivers.can import CanDrive
from cfstream.drivers.can_config import parse_can_settings
from cfstream.drivers.cia402 import RPDO_COMMAND, TPDO_POSITION, TPDO_POSITION_SWAY, TPDO_STATUS
from cfstream.drivers.emulator import DriveEmulator, plant_stepper
from cfstream.drivers.plant import PlantDrive
from cfstream.streamer.config import RealtimeOptions
from cfstream.streamer.loop.clock import MonotonicClock
from cfstream.streamer.loop.realtime import realtime_section
from cfstream.streamer.loop.scheduler import Schedule

PLANT = {"accel_limit": 0.678}
BITRATE = 1_000_000
EMULATOR_TAG = " (emulator)"


def worst_case_frame_bits(data_bytes: int) -> int:
    """Bits on the wire of a classic 11-bit-identifier data frame, worst-case stuffing.

    34 + 8n bits (SOF, identifier, RTR, IDE, r0, DLC, data, CRC) are stuffed, at worst one
    stuff bit per 4 after the first 5: floor((34 + 8n - 1) / 4); then CRC delimiter, ACK slot
    and delimiter, EOF (10 bits) and the interframe space (3): 8n + 47 + floor((8n + 33) / 4).
    """
    return 8 * data_bytes + 47 + (8 * data_bytes + 33) // 4


def tick_bits(sway_sensor: bool) -> int:
    """Worst-case bits per tick: RPDO, SYNC, TPDO1, TPDO2."""
    position = TPDO_POSITION_SWAY if sway_sensor else TPDO_POSITION
    sizes = (RPDO_COMMAND.payload.size, 0, TPDO_STATUS.payload.size, position.payload.size)
    return sum(worst_case_frame_bits(n) for n in sizes)


class Bench:
    """A CAN drive and its emulator on a private virtual channel, period ``period``;
    read() waits at most ``feedback_wait`` periods."""

    def __init__(self, period: float, channel: str, feedback_wait: float) -> None:
        raw = {"interface": "virtual", "channel": channel, "node_id": 5,
               "scale": {"counts_per_metre": 100_000}, "sway_sensor": True,
               "heartbeat_period": 0.1, "feedback_wait": feedback_wait * period}
        settings = parse_can_settings(raw, period=period, key="bench")
        bus = settings.open_bus()
        bus.channel_info += EMULATOR_TAG  # names the emulator's reader thread
        self.emulator = DriveEmulator(bus, 5, settings.scale,
                                      plant_stepper(PLANT, period=period, key="plant"),
                                      settings.eds)
        self.drive = CanDrive(settings)

    def __enter__(self) -> CanDrive:
        self.emulator.start()
        self.drive.enable()
        return self.drive

    def __exit__(self, *exc_info: object) -> None:
        self.drive.close()
        self.emulator.stop()


def thread_cpu() -> dict[str, float]:
    """CPU seconds of every live thread, by role."""
    roles: dict[str, float] = {"driver": 0.0, "emulator": 0.0, "other": 0.0}
    main = threading.main_thread()
    for thread in threading.enumerate():
        try:
            seconds = time.clock_gettime(time.pthread_getcpuclockid(thread.ident))
        except (OSError, TypeError):  # the thread ended meanwhile
            continue
        if EMULATOR_TAG in thread.name:  # python-can names a reader after its bus
            roles["emulator"] += seconds
        elif thread is main or "Notifier" in thread.name:
            roles["driver"] += seconds
        else:
            roles["other"] += seconds
    return roles


def cpu_per_cycle(drive: Drive, cycles: int) -> tuple[dict[str, float], float, int]:
    """(CPU us per cycle by role, wall us per cycle, feedback lost) of ``cycles`` write + read
    pairs."""
    setpoints = [0.1 * math.sin(2 * math.pi * k / 500) for k in range(cycles)]
    lost = 0
    before, wall = thread_cpu(), time.perf_counter()
    for v in setpoints:
        drive.write(v)
        lost += drive.read() is None
    wall = time.perf_counter() - wall
    after = thread_cpu()
    return ({role: (after[role] - before[role]) / cycles * 1e6 for role in after},
            wall / cycles * 1e6, lost)


def sustained(rate: float, seconds: float, options: RealtimeOptions,
              on_progress: Callable[[str], None]) -> str | None:
    """None if ``rate`` Hz held for ``seconds`` with no missed cycle, else what was missed.

    ``options`` apply before the drive and the emulator start, so their threads inherit them.
    """
    period = 1.0 / rate
    cycles = round(seconds * rate)
    with (realtime_section(options),
          Bench(period, f"bench-rate-{rate:g}", feedback_wait=0.5) as drive):
        schedule = Schedule(MonotonicClock(), period, cycles + 1)
        schedule.start()
        for c in range(cycles):
            _, skipped = schedule.wait()
            if skipped:
                return f"cycle {c}: woke {skipped} period(s) late"
            if drive.read() is None or drive.fault is not None:
                return f"cycle {c}: feedback not in within half a period"
            drive.write(0.05 * math.sin(2 * math.pi * c * period))
    on_progress(f"  {rate:g} Hz held for {seconds:g} s ({cycles} cycles), zero missed")
    return None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=30.0,
                        help="how long a rate must hold (default 30 s)")
    parser.add_argument("--cycles", type=int, default=5000, help="cycles per CPU measurement")
    parser.add_argument("--rates", type=float, nargs="+",
                        default=[4000, 3000, 2000, 1500, 1000, 750, 500, 350, 250, 100, 50],
                        help="tick rates to try, Hz (searched from the highest)")
    parser.add_argument("--realtime", action="store_true",
                        help="SCHED_FIFO (inherited by the bus threads) and no GC in the trials")
    args = parser.parse_args()
    options = RealtimeOptions(sched_fifo=args.realtime, hold_gc=args.realtime)

    print(f"CPU per cycle, {args.cycles} cycles (fast loop, period 35 ms for the drive's "
          f"cycle period object)")
    with Bench(0.035, "bench-cpu", feedback_wait=0.9) as drive:
        cpu_per_cycle(drive, 200)  # warm up
        roles, wall, lost = cpu_per_cycle(drive, args.cycles)
    plant = PlantDrive.from_settings(PLANT, period=0.035, key="plant")
    plant.enable()
    cpu_per_cycle(plant, 200)
    plant_roles, plant_wall, _ = cpu_per_cycle(plant, args.cycles)
    total = sum(roles.values())
    print(f"  can driver     {roles['driver']:8.1f} us  (caller + its bus reader thread)")
    print(f"  emulator       {roles['emulator']:8.1f} us  (SYNC, crane plant, TPDOs)")
    print(f"  other threads  {roles['other']:8.1f} us  (the emulator's heartbeat timer)")
    print(f"  total          {total:8.1f} us CPU, {wall:8.1f} us wall per cycle "
          f"({lost} of {args.cycles} feedbacks later than feedback_wait)")
    print(f"  peer: plant    {plant_roles['driver']:8.1f} us CPU, {plant_wall:8.1f} us wall "
          f"per cycle")
    print(f"  ratio can driver / plant driver: {roles['driver'] / plant_roles['driver']:.1f}")

    print(f"\nhighest rate with zero missed cycles for {args.seconds:g} s (realtime schedule, "
          f"emulator in-process, {'SCHED_FIFO, no GC' if args.realtime else 'default policy'})")
    best = None
    for rate in sorted(args.rates, reverse=True):
        missed = sustained(rate, args.seconds, options, print)
        if missed is None:
            best = rate
            break
        print(f"  {rate:g} Hz: missed {missed}")
    print(f"  sustained: {best:g} Hz" if best else "  sustained: none of the rates tried")

    print(f"\nbus limit at {BITRATE / 1e6:g} Mbit/s (11-bit ids, worst-case stuffing)")
    for sway in (True, False):
        bits = tick_bits(sway)
        print(f"  {'with' if sway else 'without'} sway sensor: {bits} bits per tick "
              f"(4 frames) -> {BITRATE / bits:.0f} ticks/s, {4 * BITRATE / bits:.0f} frames/s")
    if best:
        bits = tick_bits(True)
        print(f"  sustained rate uses {best * bits / BITRATE:.1%} of the bus")


if __name__ == "__main__":
    main()
