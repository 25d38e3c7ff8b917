"""The tick schedule on a fake clock: absolute deadlines (no drift), lateness recorded per
cycle, an overrun skipped and counted rather than burst; the edges of a tick, the period and
the records."""

from __future__ import annotations

import numpy as np
import pytest
from clock_support import LateClock
from hypothesis import given
from hypothesis import strategies as st

from cfstream.streamer.loop.clock import VirtualClock
from cfstream.streamer.loop.scheduler import Schedule

PERIOD_NS = 35_000_000
#: a clock that does not start on a round number of periods
ODD_START_NS = 1_000_000_007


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


# -- found by mutation testing: the edges of a tick, the period and the records ----------------


def test_waking_exactly_one_period_late_skips_to_the_next_tick():
    """Tick 2 due at 2 Ts, woken at 3 Ts: that is tick 3's start. Sending tick 2 there would put
    tick 2 and tick 3 on the wire at the same instant."""
    clock = LateClock([0, 0, PERIOD_NS, 0], start_ns=ODD_START_NS)
    schedule = Schedule(clock, 0.035, capacity=4)
    schedule.start()
    assert [schedule.wait() for _ in range(4)] == [(0, 0), (1, 0), (3, 1), (4, 0)]
    assert schedule.skipped == 1
    wake = schedule.wake_ns[:4] - schedule.t0_ns
    assert list(wake) == [0, PERIOD_NS, 3 * PERIOD_NS, 4 * PERIOD_NS]
    clock = LateClock([0, 0, PERIOD_NS - 1], start_ns=ODD_START_NS)
    schedule = Schedule(clock, 0.035, capacity=3)
    schedule.start()
    assert [schedule.wait() for _ in range(3)] == [(0, 0), (1, 0), (2, 0)]  # just in time


class EarlyClock(VirtualClock):
    """Wakes each sleep up ``early`` ns before the deadline (the OS timer's resolution:
    MonotonicClock's docstring allows it)."""

    def __init__(self, early):
        super().__init__(5_000_000_000)
        self.early = early

    def sleep_until(self, deadline_ns):
        self._now_ns = max(self._now_ns, int(deadline_ns) - self.early)
        return self._now_ns


def test_an_early_wake_up_runs_its_own_tick_and_skips_nothing():
    schedule = Schedule(EarlyClock(1_000), 0.035, capacity=4)
    schedule.start()
    assert [schedule.wait() for _ in range(4)] == [(0, 0), (1, 0), (2, 0), (3, 0)]
    assert schedule.skipped == 0
    assert list(schedule.lateness_ns()) == [0, -1_000, -1_000, -1_000]


def test_skips_are_counted_from_the_start_of_the_move_not_from_clock_zero():
    clock = LateClock([0, int(2.5 * PERIOD_NS), 0], start_ns=12_345_678_901)
    schedule = Schedule(clock, 0.035, capacity=3)
    schedule.start()
    assert [schedule.wait() for _ in range(3)] == [(0, 0), (3, 2), (4, 0)]
    assert schedule.skipped == 2


def test_timing_reports_the_lateness_percentiles():
    delays = np.arange(100) * 1000  # ns: 0 .. 99 us, one cycle each
    schedule = Schedule(LateClock(delays.tolist(), start_ns=ODD_START_NS), 0.035, capacity=100)
    schedule.start()
    for _ in range(100):
        schedule.wait()
    timing = schedule.timing()
    assert timing["late_p50_us"] == pytest.approx(np.percentile(delays, 50) / 1e3)  # 49.5
    assert timing["late_p99_us"] == pytest.approx(np.percentile(delays, 99) / 1e3)  # 98.01
    assert timing["late_max_us"] == 99.0
    assert timing["missed"] == 0 and timing["cycles"] == 100


@pytest.mark.parametrize("period", [0.0, 4e-10, -0.035])
def test_a_period_under_half_a_nanosecond_is_refused(period):
    with pytest.raises(ValueError, match="at least 1 ns"):
        Schedule(VirtualClock(), period, capacity=4)


def test_a_one_nanosecond_period_is_accepted_and_used():
    clock = VirtualClock()
    schedule = Schedule(clock, 1e-9, capacity=4)
    assert schedule.period_ns == 1
    schedule.start()
    assert [schedule.wait() for _ in range(3)] == [(0, 0), (1, 0), (2, 0)]
    assert schedule.deadline_ns(3) - schedule.t0_ns == 3


def test_the_records_hold_exactly_capacity_cycles():
    schedule = Schedule(VirtualClock(), 0.035, capacity=7)
    assert schedule.tick.shape == (7,)
    assert schedule.wake_ns.shape == (7,)


def test_a_schedule_that_never_ran_a_cycle_reports_zeros():
    schedule = Schedule(VirtualClock(), 0.035, capacity=3)
    assert schedule.cycles == 0 and schedule.skipped == 0
    assert schedule.lateness_ns().size == 0
    assert schedule.timing() == {"late_p50_us": 0.0, "late_p99_us": 0.0, "late_max_us": 0.0,
                                 "missed": 0, "cycles": 0}
    schedule.start()
    assert schedule.timing()["cycles"] == 0
