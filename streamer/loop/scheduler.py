"""The tick schedule: absolute deadlines t0 + k Ts, lateness recorded every cycle, overruns
skipped (never burst). The OS real-time measures around it are in streamer.loop.realtime.

Deadlines are computed from the start, never by adding a period to the previous wake-up, so
rounding and lateness never accumulate (no drift). A cycle that wakes more than one period
after its deadline does not try to catch up by sending the missed setpoints back to back (a
burst that would hit the drive with several steps at once): it jumps to the tick whose period
it is in and counts the ticks it skipped. Each executed cycle's tick index and wake-up time go
into arrays allocated before the move, so the loop allocates nothing to measure itself.
"""

from __future__ import annotations

import array
from collections.abc import Sequence

import numpy as np

from cfstream.streamer.loop.clock import Clock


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
        return timing_of([self])


def timing_of(schedules: Sequence[Schedule]) -> dict[str, float | int]:
    """:meth:`Schedule.timing` over the cycles of several schedules together (the runs of a
    job of steps)."""
    late = np.concatenate([s.lateness_ns() for s in schedules] or [np.zeros(0)]) / 1e3
    missed = sum(s.skipped for s in schedules)
    if late.size == 0:
        return {"late_p50_us": 0.0, "late_p99_us": 0.0, "late_max_us": 0.0,
                "missed": missed, "cycles": 0}
    return {
        "late_p50_us": float(np.percentile(late, 50)),
        "late_p99_us": float(np.percentile(late, 99)),
        "late_max_us": float(late.max()),
        "missed": int(missed),
        "cycles": int(late.size),
    }
