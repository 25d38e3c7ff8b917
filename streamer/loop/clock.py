"""The streamer's clocks: CLOCK_MONOTONIC for real time, a virtual clock for ``--speed fast``.

The scheduler asks a clock two things, the time now and to sleep until an absolute deadline
(which answers with the time it woke), both in monotonic nanoseconds (``now_ns``,
``deadline_ns``). Swapping the clock is the only difference between real time and fast mode:
the schedule, the loop and the watchdog are the same. A clock also says whether it is
``virtual``: the runner tells the drives, so that one whose feedback comes from another thread
or process waits for it instead of giving it a wall-clock tick that virtual time does not have.
"""

from __future__ import annotations

import time
from typing import Protocol


class Clock(Protocol):
    """What the scheduler needs of a clock (monotonic nanoseconds)."""

    #: True when time passes only by sleeping (no wall-clock length to a tick)
    virtual: bool

    def now_ns(self) -> int:
        """The time now."""
        ...

    def sleep_until(self, deadline_ns: int) -> int:
        """Return at or after ``deadline_ns`` (at once if it has passed), with the time then
        (the scheduler's wake-up time: one call per cycle instead of two)."""
        ...


class MonotonicClock:
    """The OS monotonic clock; sleeps through ``time.sleep`` (clock_nanosleep in CPython).

    The remaining time is recomputed just before sleeping, so an early wake-up is impossible
    only up to the OS's timer resolution; the scheduler measures the lateness either way.
    """

    virtual = False

    def now_ns(self) -> int:
        return time.monotonic_ns()

    def sleep_until(self, deadline_ns: int) -> int:
        now = time.monotonic_ns()
        if now < deadline_ns:
            time.sleep((deadline_ns - now) * 1e-9)
            now = time.monotonic_ns()
        return now


class VirtualClock:
    """Virtual time: sleeping jumps straight to the deadline, nothing waits.

    ``advance`` moves time on by itself: a test's way to make one cycle take too long.
    """

    virtual = True

    def __init__(self, start_ns: int = 0) -> None:
        self._now_ns = int(start_ns)

    def now_ns(self) -> int:
        return self._now_ns

    def sleep_until(self, deadline_ns: int) -> int:
        self._now_ns = max(self._now_ns, int(deadline_ns))
        return self._now_ns

    def advance(self, duration_ns: int) -> None:
        """Let ``duration_ns`` pass (a stalled cycle)."""
        self._now_ns += int(duration_ns)
