"""Parts of the tick schedule that mutation testing found unpinned: a wake-up exactly one
period late skips (else two setpoints leave at the same instant), the skip arithmetic on a
clock that does not start at 0, the refusal of a period that rounds to no nanoseconds, the size
of the preallocated records, the lateness percentiles, the figures of a schedule with no
executed cycle, and the timer slack asked for and given back."""

from __future__ import annotations

import numpy as np
import pytest
from cfstream.streamer.config import RealtimeOptions
from cfstream.streamer.loop import realtime as realtime_module
from cfstream.streamer.loop.clock import VirtualClock
from cfstream.streamer.loop.realtime import STREAMING_TIMER_SLACK_NS, realtime_section
from cfstream.streamer.loop.scheduler import Schedule
from clock_support import LateClock

PERIOD_NS = 35_000_000
#: a clock that does not start on a round number of periods
ODD_START_NS = 1_000_000_007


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


class RecordingLibc:
    """prctl only: the timer slack is ``slack`` ns; records every call."""

    def __init__(self, slack=50_000, set_result=0):
        self.slack, self.set_result, self.calls = slack, set_result, []

    def __call__(self):
        return self

    def prctl(self, option, value, *_):
        self.calls.append((option, value))
        return self.slack if option == realtime_module._PR_GET_TIMERSLACK else self.set_result


def test_the_timer_slack_is_asked_for_while_streaming_and_given_back_after(monkeypatch):
    libc = RecordingLibc()
    monkeypatch.setattr(realtime_module, "_libc", libc)
    with realtime_section(RealtimeOptions()) as warnings:
        assert libc.calls == [(realtime_module._PR_GET_TIMERSLACK, 0),
                              (realtime_module._PR_SET_TIMERSLACK, STREAMING_TIMER_SLACK_NS)]
    assert warnings == []
    assert libc.calls[-1] == (realtime_module._PR_SET_TIMERSLACK, 50_000)
    assert len(libc.calls) == 3


@pytest.mark.parametrize(("slack", "set_result"), [(-1, 0), (50_000, -1)],
                         ids=["get-refused", "set-refused"])
def test_a_timer_slack_never_changed_is_not_restored(monkeypatch, slack, set_result):
    libc = RecordingLibc(slack, set_result)
    monkeypatch.setattr(realtime_module, "_libc", libc)
    with realtime_section(RealtimeOptions()):
        pass
    assert all(value != slack for option, value in libc.calls
               if option == realtime_module._PR_SET_TIMERSLACK)
    assert len(libc.calls) == (1 if slack < 0 else 2)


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
