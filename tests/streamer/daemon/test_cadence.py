"""The supervisor's window around the real-time loop's ticks: when it may take the GIL, on a
clock the test moves (no wall-clock time); and the motion thread opening it, and the
supervisor's SCHED_FIFO priority, for a real-time move only, until its outcome is taken."""

from __future__ import annotations

import contextlib
import threading
import time

import pytest
import yaml
from daemon_support import realtime_config_text

from cfstream.streamer.config import parse_config
from cfstream.streamer.daemon import motion
from cfstream.streamer.daemon.cadence import AFTER_TICK_S, BEFORE_TICK_S, TickWindow
from cfstream.streamer.daemon.motion import MotionWorker
from cfstream.streamer.daemon.notify import Notifier, WatchdogPinger
from cfstream.streamer.jobs import Job
from cfstream.streamer.loop.sway import SwayTracker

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


# -- the motion thread's side: the window follows a real-time move, and the priority with it --


class Recorded:
    """partner_section, recorded: entered with which options, and whether it was left."""

    def __init__(self) -> None:
        self.entered: list[object] = []
        self.left = 0

    @contextlib.contextmanager
    def __call__(self, options):
        self.entered.append(options)
        try:
            yield []
        finally:
            self.left += 1


def _worker(monkeypatch, speed: str, seen: dict) -> tuple[MotionWorker, Recorded]:
    partner = Recorded()
    monkeypatch.setattr(motion, "partner_section", partner)
    woken = threading.Event()

    def run_job(job, config, drives, *, on_cycle, **_):
        on_cycle()  # a tick has just woken the loop
        seen["after a tick"] = worker.ticks.clear_in()
        seen["partner entered"] = len(partner.entered)
        return object()

    worker = MotionWorker(run_job, WatchdogPinger(Notifier(None), None), woken.set, speed)
    clock = Clock()  # the time stands still: "just after a tick" whatever the machine's load
    worker.ticks = TickWindow(clock, clock.sleep)
    worker.start()
    return worker, partner


@pytest.mark.parametrize("speed", ["realtime", "fast"])
def test_a_real_time_move_opens_the_window_and_the_partner_priority_until_its_end(
        monkeypatch, speed):
    seen: dict = {}
    worker, partner = _worker(monkeypatch, speed, seen)
    config = parse_config(yaml.safe_load(realtime_config_text()), "config.yaml")
    try:
        worker.start_job(Job("j", ()), config, {}, SwayTracker(config))
        outcome = None
        deadline = time.monotonic() + 30
        while outcome is None and time.monotonic() < deadline:
            time.sleep(0.01)
            outcome = worker.take_outcome()
        assert outcome is not None and outcome.error is None
    finally:
        worker.shutdown()
    if speed == "realtime":  # just after a tick: wait for the cycle
        assert seen["after a tick"] == AFTER_TICK_S
        assert seen["partner entered"] == 1 and partner.entered == [config.realtime]
    else:  # virtual time: no tick has a wall-clock moment
        assert seen["after a tick"] == 0.0 and partner.entered == []
    assert worker.ticks.clear_in() == 0.0  # the move is over
    assert partner.left == len(partner.entered)  # given back once the outcome was taken
