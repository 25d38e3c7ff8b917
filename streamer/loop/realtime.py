"""The OS real-time measures the config asks for while a move streams: CPU affinity,
SCHED_FIFO, mlockall, the PM QoS CPU latency, a held garbage collector, and always a 1 ns
timer slack. Each is undone when the move ends; one the OS refuses is a warning, not a stop.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import gc
import logging
import os
import struct
from collections.abc import Iterator

from cfstream.streamer.config import RealtimeOptions

#: The logger's name from when these measures lived with the schedule, kept for log filters.
log = logging.getLogger("cfstream.scheduler")

_MCL_CURRENT, _MCL_FUTURE = 1, 2
_PR_SET_TIMERSLACK, _PR_GET_TIMERSLACK = 29, 30
#: Timer slack (ns) while streaming. Linux lets a normal thread's sleep end up to 50 us late
#: to batch wake-ups; 1 ns asks for the exact deadline (needs no privilege).
STREAMING_TIMER_SLACK_NS = 1
#: The kernel's PM QoS CPU latency request: while a process holds it open with a latency
#: written (us, a binary s32), no CPU enters an idle state slower to leave than that.
CPU_DMA_LATENCY = "/dev/cpu_dma_latency"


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
def partner_section(options: RealtimeOptions) -> Iterator[list[str]]:
    """While a move streams, the calling thread (the daemon's supervisor, which shares Python's
    GIL with the streaming thread) under SCHED_FIFO one priority below the loop's, when the
    config asks for SCHED_FIFO; undone after. Yields the warnings, as :func:`realtime_section`.

    Why: a thread of normal priority that holds the GIL when the loop's tick is due holds up
    the loop for as long as other processes keep it off the CPU (the lock is not priority
    inheriting). Measured with bench/loop_disturbance.py: see docs/timing.md.
    """
    warnings: list[str] = []
    with contextlib.ExitStack() as undo:
        if options.sched_fifo:
            _sched_fifo(max(1, options.priority - 1), undo, warnings)
        yield warnings


@contextlib.contextmanager
def cpu_latency_held(microseconds: int) -> Iterator[None]:
    """Hold the PM QoS CPU latency at ``microseconds`` until the block ends (OSError when
    the file cannot be opened or written: it needs root or a udev rule, see deploy/).

    At 0 an idle CPU polls instead of halting: a wake-up then costs neither the exit from
    the halt nor, in a virtual machine, the host's rescheduling of the virtual CPU
    (docs/timing.md has the figures: at 1 kHz about 40 % less CPU per cycle and p99
    lateness). But no CPU rests while it is held, so cfstream holds it only while a move
    streams.
    """
    fd = os.open(CPU_DMA_LATENCY, os.O_WRONLY | os.O_CLOEXEC)
    try:
        os.write(fd, struct.pack("=i", microseconds))
        yield
    finally:
        os.close(fd)


def _refused(warnings: list[str], key: str, what: str, exc: Exception | str) -> None:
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
