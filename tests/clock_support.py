"""A fake clock for the schedule's tests: virtual time whose sleeps wake up late on demand."""

from __future__ import annotations

from collections.abc import Iterable

from cfstream.streamer.loop.clock import VirtualClock


class LateClock(VirtualClock):
    """Wakes each sleep up late by the next of ``delays`` (ns; 0 once they run out)."""

    def __init__(self, delays: Iterable[int], start_ns: int = 1_000_000_000) -> None:
        super().__init__(start_ns)
        self.delays = iter(delays)

    def sleep_until(self, deadline_ns: int) -> int:
        super().sleep_until(deadline_ns)
        self.advance(next(self.delays, 0))
        return self.now_ns()
