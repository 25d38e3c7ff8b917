"""When the supervisor keeps off Python's GIL: around each wake-up of the real-time loop.

The supervisor (control requests, telemetry, the spool) and the motion thread share one
interpreter, so one GIL. When a tick is due and the supervisor holds the lock, the loop's
thread wakes on time (SCHED_FIFO gives it a CPU at once) and then waits for the lock: for the
rest of the supervisor's request (a ``telemetry`` answer holds it for about 0.25 ms), or up to
the interpreter's switch interval, or, when other processes deschedule the supervisor while it
holds the lock, for as long as they run. Measured (bench/loop_disturbance.py, SCHED_FIFO,
median p99 of 3 moves, docs/timing.md): a process asking ``telemetry`` 200 times a second
raised the 35 ms loop's lateness p99 from 180 to 608 us; with this window, 117 us (116 quiet).
The other half, a supervisor descheduled while it holds the lock, is met by running it under
SCHED_FIFO below the loop while a move streams (streamer.loop.realtime.partner_section).

:class:`TickWindow` removes the overlap instead of shortening it: the motion thread notes the
time of every wake-up (one clock read per tick), and before each piece of work the supervisor
asks how long to wait: until the loop's cycle is over when the next tick is due within
:data:`BEFORE_TICK_S`, or when a cycle has just begun. The ticks are on a fixed grid (absolute
deadlines t0 + k Ts, streamer.loop.scheduler), so the last wake-up tells when the next one is
due; it errs late by that wake-up's own lateness, which the lead of BEFORE_TICK_S covers. A
request waits at most BEFORE_TICK_S + AFTER_TICK_S (2.5 ms) longer; the loop does not wait
for the supervisor at all unless one piece of work outlasts the lead.
"""

from __future__ import annotations

import time
from collections.abc import Callable

#: the supervisor starts nothing this close before the loop's next tick (s): longer than one
#: control request holds the GIL (about 0.25 ms for ``telemetry``, 0.5 ms for ``plan``)
BEFORE_TICK_S = 0.002
#: ... nor this soon after a tick: the loop's cycle (tens of us of work) runs then (s)
AFTER_TICK_S = 0.0005


class TickWindow:
    """The real-time loop's wake-ups as the supervisor needs them (see the module's text).

    The motion thread calls :meth:`start` before a move streams in real time, :meth:`woke` at
    every tick and :meth:`stop` after it; the supervisor calls :meth:`wait_clear`. Between
    moves, and for a move on a virtual clock, there is nothing to keep clear of.
    """

    def __init__(self, clock_ns: Callable[[], int] = time.monotonic_ns,
                 sleep: Callable[[float], None] = time.sleep) -> None:
        self._clock_ns = clock_ns
        self._sleep = sleep
        self._period_ns = 0
        self._woke_ns: int | None = None  # set by the motion thread, read by the supervisor

    def start(self, period_s: float) -> None:
        """A move at ``period_s`` ticks begins streaming in real time."""
        self._woke_ns = None
        self._period_ns = round(period_s * 1e9)

    def woke(self) -> None:
        """The loop's thread has just woken for a tick (called once per cycle: cheap)."""
        self._woke_ns = self._clock_ns()

    def stop(self) -> None:
        """The move has ended: nothing to keep clear of."""
        self._woke_ns = None

    def clear_in(self) -> float:
        """Seconds to wait before the supervisor may take the GIL for a while (0: now)."""
        woke, period = self._woke_ns, self._period_ns
        if woke is None or period <= 0:
            return 0.0
        since = (self._clock_ns() - woke) % period
        if period - since <= BEFORE_TICK_S * 1e9:
            return (period - since) / 1e9 + AFTER_TICK_S
        if since < AFTER_TICK_S * 1e9:
            return AFTER_TICK_S - since / 1e9
        return 0.0

    def wait_clear(self) -> None:
        """Sleep (the GIL released) until the supervisor may work without delaying a tick."""
        wait = self.clear_in()
        if wait > 0.0:
            self._sleep(wait)
