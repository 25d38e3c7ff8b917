"""The tick schedule: absolute deadlines t0 + k Ts, lateness recorded every cycle, overruns
skipped (never burst), and the OS real-time measures the config asks for.

Deadlines are computed from the start, never by adding a period to the previous wake-up, so
rounding and lateness never accumulate (no drift). A cycle that wakes more than one period
after its deadline does not try to catch up by sending the missed setpoints back to back (a
burst that would hit the drive with several steps at once): it jumps to the tick whose period
it is in and counts the ticks it skipped. Each executed cycle's tick index and wake-up time go
into arrays allocated before the move, so the loop allocates nothing to measure itself.
"""

from __future__ import annotations

import array
import contextlib
import ctypes
import ctypes.util
import gc
import logging
import os
import struct
from collections.abc import Iterator

import numpy as np
from cfstream.streamer.config import RealtimeOptions
from cfstream.streamer.loop.clock import Clock

log = logging.getLogger("cfstream.scheduler")

_MCL_CURRENT, _MCL_FUTURE = 1, 2
_PR_SET_TIMERSLACK, _PR_GET_TIMERSLACK = 29, 30
#: Timer slack (ns) while streaming. Linux lets a normal thread's sleep end up to 50 us late
#: to batch wake-ups; 1 ns asks for the exact deadline (needs no privilege).
STREAMING_TIMER_SLACK_NS = 1
#: The kernel's PM QoS CPU latency request: while a process holds it open with a latency
#: written (us, a binary s32), no CPU enters an idle state slower to leave than that.
CPU_DMA_LATENCY = "/dev/cpu_dma_latency"


class Schedule:
    """Ticks k = 0, 1, ... with deadlines t0 + k Ts on ``clock``.

    Parameters
    ----------
    clock : Clock
        Where time comes from (MonotonicClock, or VirtualClock for fast mode).
    period : float
        Ts in s; the deadlines use it rounded to whole nanoseconds.
    capacity : int
        Most cycles that will be executed (sizes the preallocated records).
    """

    def __init__(self, clock: Clock, period: float, capacity: int) -> None:
        self.clock = clock
        self.period_ns = round(period * 1e9)
        if self.period_ns <= 0:
            raise ValueError("period must be at least 1 ns")
        # The loop stores into plain array.array buffers (a store is a few hundred bytes of
        # C, where numpy's item assignment runs through its indexing machinery: after each
        # sleep that code is cold again, and it showed in the CPU per cycle); ``tick`` and
        # ``wake_ns`` are numpy views of the same memory for everything read afterwards.
        self._tick = array.array("q", bytes(8 * capacity))
        self._wake_ns = array.array("q", bytes(8 * capacity))
        self.tick = np.frombuffer(self._tick, dtype=np.int64)  # k of each executed cycle
        self.wake_ns = np.frombuffer(self._wake_ns, dtype=np.int64)  # when each cycle started
        self.cycles = 0
        self.skipped = 0
        self.t0_ns = 0
        self._next_k = 0

    def start(self) -> None:
        """Tick 0 is due now."""
        self.t0_ns = self.clock.now_ns()
        self._next_k = 0
        self.cycles = self.skipped = 0

    def deadline_ns(self, k: int) -> int:
        """The absolute deadline of tick k."""
        return self.t0_ns + k * self.period_ns

    def wait(self) -> tuple[int, int]:
        """Sleep until the next tick is due and return ``(k, skipped)``.

        ``skipped`` is how many ticks before k were never executed because this cycle woke more
        than a period late; they are counted in ``self.skipped`` and never sent late.
        """
        k = self._next_k
        deadline = self.t0_ns + k * self.period_ns
        now = self.clock.sleep_until(deadline)
        skipped = 0
        if now - deadline >= self.period_ns:
            current = (now - self.t0_ns) // self.period_ns
            skipped = current - k
            k = current
            self.skipped += skipped
        i = self.cycles
        self._tick[i] = k
        self._wake_ns[i] = now
        self.cycles = i + 1
        self._next_k = k + 1
        return k, skipped

    def lateness_ns(self) -> np.ndarray:
        """Wake-up minus the deadline each executed cycle waited for (ns).

        That is the deadline of the tick after the previous cycle's, so a cycle that skipped
        ticks shows its whole overrun, not only its lateness within the tick it jumped to.
        """
        n = self.cycles
        awaited = np.concatenate(([0], self.tick[: n - 1] + 1)) if n else self.tick[:0]
        return self.wake_ns[:n] - (self.t0_ns + awaited * self.period_ns)

    def timing(self) -> dict[str, float | int]:
        """Lateness percentiles (us) and the count of skipped (missed) ticks."""
        late = self.lateness_ns() / 1e3
        if late.size == 0:
            return {"late_p50_us": 0.0, "late_p99_us": 0.0, "late_max_us": 0.0,
                    "missed": self.skipped, "cycles": 0}
        return {
            "late_p50_us": float(np.percentile(late, 50)),
            "late_p99_us": float(np.percentile(late, 99)),
            "late_max_us": float(late.max()),
            "missed": int(self.skipped),
            "cycles": int(self.cycles),
        }


@contextlib.contextmanager
def realtime_section(options: RealtimeOptions) -> Iterator[list[str]]:
    """Apply the configured OS real-time measures to the calling thread; undo them after.

    Yields the list of warnings issued (each also logged): a measure the OS refuses degrades
    the timing, it does not stop the move.
    """
    warnings: list[str] = []
    with contextlib.ExitStack() as undo:
        _timer_slack(undo)
        if options.cpu_affinity:
            _affinity(options.cpu_affinity, undo, warnings)
        if options.sched_fifo:
            _sched_fifo(options.priority, undo, warnings)
        if options.mlockall:
            _mlockall(undo, warnings)
        if options.cpu_dma_latency is not None:
            _cpu_dma_latency(options.cpu_dma_latency, undo, warnings)
        if options.hold_gc:
            gc.collect()
            gc.freeze()
            gc.disable()
            undo.callback(gc.unfreeze)
            undo.callback(gc.enable)
        yield warnings


@contextlib.contextmanager
def cpu_latency_held(microseconds: int) -> Iterator[None]:
    """Hold the PM QoS CPU latency at ``microseconds`` until the block ends (OSError when
    the file cannot be opened or written: it needs root or a udev rule, see deploy/).

    At 0 an idle CPU polls instead of halting: a wake-up then costs neither the exit from
    the halt nor, in a virtual machine, the host's rescheduling of the virtual CPU (README
    "Timing" has the figures: at 1 kHz about 40 % less CPU per cycle and p99 lateness). But no
    CPU rests while it is held, so cfstream holds it only while a move streams.
    """
    fd = os.open(CPU_DMA_LATENCY, os.O_WRONLY | os.O_CLOEXEC)
    try:
        os.write(fd, struct.pack("=i", microseconds))
        yield
    finally:
        os.close(fd)


def _refused(warnings: list[str], key: str, what: str, exc: OSError | str) -> None:
    reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
    message = f"realtime.{key}: the OS refused {what} ({reason}); streaming without it"
    warnings.append(message)
    log.warning(message)


def _libc() -> ctypes.CDLL | None:
    name = ctypes.util.find_library("c")
    return ctypes.CDLL(name, use_errno=True) if name else None


def _timer_slack(undo: contextlib.ExitStack) -> None:
    libc = _libc()
    if libc is None or not hasattr(libc, "prctl"):
        return
    previous = libc.prctl(_PR_GET_TIMERSLACK, 0, 0, 0, 0)
    if previous >= 0 and libc.prctl(_PR_SET_TIMERSLACK, STREAMING_TIMER_SLACK_NS, 0, 0, 0) == 0:
        undo.callback(libc.prctl, _PR_SET_TIMERSLACK, previous, 0, 0, 0)


def _affinity(cpus: tuple[int, ...], undo: contextlib.ExitStack, warnings: list[str]) -> None:
    try:
        previous = os.sched_getaffinity(0)
        os.sched_setaffinity(0, cpus)
    except (OSError, OverflowError, AttributeError) as exc:  # Overflow: no such CPU number
        _refused(warnings, "cpu_affinity", f"pinning to CPUs {list(cpus)}",
                 exc if isinstance(exc, OSError | OverflowError) else "not supported here")
        return
    undo.callback(os.sched_setaffinity, 0, previous)


def _sched_fifo(priority: int, undo: contextlib.ExitStack, warnings: list[str]) -> None:
    try:
        policy, param = os.sched_getscheduler(0), os.sched_getparam(0)
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, AttributeError) as exc:
        _refused(warnings, "sched_fifo", f"SCHED_FIFO priority {priority} "
                 "(grant CAP_SYS_NICE or an rtprio limit)",
                 exc if isinstance(exc, OSError) else "not supported here")
        return
    undo.callback(os.sched_setscheduler, 0, policy, param)


def _cpu_dma_latency(microseconds: int, undo: contextlib.ExitStack,
                     warnings: list[str]) -> None:
    try:
        undo.enter_context(cpu_latency_held(microseconds))
    except OSError as exc:
        _refused(warnings, "cpu_dma_latency", f"holding the CPU wake-up latency at "
                 f"{microseconds} us (needs write access to {CPU_DMA_LATENCY})", exc)


def _mlockall(undo: contextlib.ExitStack, warnings: list[str]) -> None:
    libc = _libc()
    if libc is None or not hasattr(libc, "mlockall"):
        _refused(warnings, "mlockall", "locking memory", "no mlockall here")
        return
    if libc.mlockall(_MCL_CURRENT | _MCL_FUTURE) != 0:
        errno = ctypes.get_errno()
        _refused(warnings, "mlockall", "locking memory (raise the memlock limit)",
                 OSError(errno, os.strerror(errno)))
        return
    undo.callback(libc.munlockall)
