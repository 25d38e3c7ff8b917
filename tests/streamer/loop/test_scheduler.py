"""The tick schedule on a fake clock: absolute deadlines (no drift), lateness recorded per
cycle, an overrun skipped and counted rather than burst."""

from __future__ import annotations

import numpy as np
from cfstream.streamer.loop.clock import VirtualClock
from cfstream.streamer.loop.scheduler import Schedule
from clock_support import LateClock
from hypothesis import given
from hypothesis import strategies as st

PERIOD_NS = 35_000_000


def test_deadlines_are_absolute_so_lateness_never_accumulates():
    rng = np.random.default_rng(7)
    delays = rng.integers(0, PERIOD_NS // 2, size=10_000)
    clock = LateClock(delays)
    schedule = Schedule(clock, 0.035, capacity=10_000)
    schedule.start()
    for _ in range(10_000):
        schedule.wait()
    np.testing.assert_array_equal(schedule.tick, np.arange(10_000))
    np.testing.assert_array_equal(schedule.lateness_ns(), delays)
    # the last tick is due exactly 9999 periods after the first: zero drift
    assert schedule.deadline_ns(9_999) - schedule.t0_ns == 9_999 * PERIOD_NS
    assert schedule.skipped == 0


def test_an_overrun_is_skipped_and_counted_not_burst():
    clock = VirtualClock()
    schedule = Schedule(clock, 0.035, capacity=20)
    schedule.start()
    got = []
    for cycle in range(8):
        got.append(schedule.wait())
        if cycle == 3:
            clock.advance(int(3.5 * PERIOD_NS))  # tick 3's work stalls for 3.5 periods
    assert got == [(0, 0), (1, 0), (2, 0), (3, 0), (6, 2), (7, 0), (8, 0), (9, 0)]
    assert schedule.skipped == 2
    wake = schedule.wake_ns[: schedule.cycles] - schedule.t0_ns
    # tick 6 is sent once, in its own period, and tick 7 waits for its deadline: no burst
    assert wake[4] == int(6.5 * PERIOD_NS)
    assert wake[5] == 7 * PERIOD_NS
    assert schedule.lateness_ns()[4] == int(2.5 * PERIOD_NS)  # against tick 4's deadline
    timing = schedule.timing()
    assert timing["missed"] == 2 and timing["late_max_us"] == 2.5 * PERIOD_NS / 1e3


@given(st.lists(st.integers(0, 5 * PERIOD_NS), min_size=1, max_size=200))
def test_skips_account_for_every_tick_and_cycles_never_share_a_period(stalls):
    clock = VirtualClock()
    schedule = Schedule(clock, 0.035, capacity=len(stalls))
    schedule.start()
    for stall in stalls:
        schedule.wait()
        clock.advance(stall)
    n = schedule.cycles
    ticks = schedule.tick[:n]
    assert np.all(np.diff(ticks) >= 1)
    assert schedule.skipped + n == ticks[-1] + 1
    own = schedule.wake_ns[:n] - (schedule.t0_ns + ticks * PERIOD_NS)
    assert np.all((own >= 0) & (own < PERIOD_NS))  # each cycle runs inside its tick's period
    assert np.all(schedule.lateness_ns() >= own)
