"""The supervisor's window around the real-time loop's ticks: when it may take the GIL, on a
clock the test moves (no wall-clock time)."""

from __future__ import annotations

import pytest

from cfstream.streamer.daemon.cadence import AFTER_TICK_S, BEFORE_TICK_S, TickWindow

PERIOD_S = 0.035
MS = 1_000_000  # ns


class Clock:
    def __init__(self) -> None:
        self.now_ns = 1_000 * MS
        self.slept: list[float] = []

    def __call__(self) -> int:
        return self.now_ns

    def sleep(self, seconds: float) -> None:
        self.slept.append(seconds)


@pytest.fixture
def window() -> tuple[TickWindow, Clock]:
    clock = Clock()
    ticks = TickWindow(clock, clock.sleep)
    ticks.start(PERIOD_S)
    ticks.woke()  # a tick now, at 1000 ms
    return ticks, clock


def test_between_moves_the_supervisor_never_waits():
    clock = Clock()
    ticks = TickWindow(clock, clock.sleep)
    assert ticks.clear_in() == 0.0
    ticks.start(PERIOD_S)  # started, no tick yet
    assert ticks.clear_in() == 0.0
    ticks.wait_clear()
    assert clock.slept == []


def test_mid_period_the_supervisor_goes_on_at_once(window):
    ticks, clock = window
    clock.now_ns += 10 * MS
    assert ticks.clear_in() == 0.0
    clock.now_ns += 22 * MS  # 3 ms before the next tick: still outside the lead
    assert BEFORE_TICK_S < 0.003
    assert ticks.clear_in() == 0.0


def test_just_before_a_tick_it_waits_until_the_cycle_is_over(window):
    ticks, clock = window
    clock.now_ns += 34 * MS  # the next tick is due in 1 ms
    assert ticks.clear_in() == pytest.approx(0.001 + AFTER_TICK_S)
    ticks.wait_clear()
    assert clock.slept == [pytest.approx(0.001 + AFTER_TICK_S)]


def test_just_after_a_tick_it_waits_for_the_cycle(window):
    ticks, clock = window
    clock.now_ns += MS // 5  # 0.2 ms into the cycle
    assert ticks.clear_in() == pytest.approx(AFTER_TICK_S - 0.0002)


def test_the_grid_of_ticks_goes_on_past_a_late_or_missing_wake_up(window):
    ticks, clock = window
    clock.now_ns += 3 * 35 * MS - MS  # three periods on, 1 ms before a tick: still due then
    assert ticks.clear_in() == pytest.approx(0.001 + AFTER_TICK_S)


def test_after_the_move_nothing_is_kept_clear(window):
    ticks, clock = window
    ticks.stop()
    clock.now_ns += 34 * MS
    assert ticks.clear_in() == 0.0
