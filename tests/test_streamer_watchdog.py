"""The watchdog alone: plan-time refusal naming the limit, per-setpoint checks, the missed-
deadline window, feedback supervision and the controlled-stop ramp."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from drivers.base import Feedback
from profiles.errors import PlanError
from streamer.config import WatchdogLimits
from streamer.watchdog import LIMIT_TOLERANCE, AxisLimits, Watchdog

TS = 0.035
TROLLEY = AxisLimits("trolley", v_max=0.339, a_max=0.678, following_error=0.05,
                     key="axes.trolley")
STEP = 0.678 * TS


def watchdog(**limits) -> Watchdog:
    return Watchdog([TROLLEY], WatchdogLimits(**limits), TS)


def ramp(top: float) -> np.ndarray:
    """Up at a_max to ``top``, hold, down at a_max: within the limits when top <= v_max."""
    up = np.arange(1, math.ceil(top / STEP) + 1) * STEP
    up = np.minimum(up, top)
    return np.concatenate((up, np.full(10, top), up[::-1][1:], [0.0]))


def test_a_sequence_inside_the_limits_passes_up_to_the_rounding_tolerance():
    watchdog().check_plan(0, ramp(0.339) * (1.0 + LIMIT_TOLERANCE / 2))


@pytest.mark.parametrize(
    ("sequence", "key"),
    [
        (ramp(0.339) * 1.001, "axes.trolley.limits.v_max"),
        (np.array([0.0, 2 * STEP, 2 * STEP, STEP, 0.0]), "axes.trolley.limits.a_max"),
        (np.array([STEP, 2 * STEP, 3 * STEP]), "axes.trolley.limits.a_max"),  # not back to rest
        (np.array([STEP, np.nan, 0.0]), "axes.trolley.limits.v_max"),
    ],
)
def test_plan_time_check_refuses_naming_the_limit(sequence, key):
    with pytest.raises(PlanError) as info:
        watchdog().check_plan(0, sequence)
    assert info.value.key == key
    assert "nothing moved" in str(info.value)


def test_each_setpoint_is_checked_before_it_leaves():
    w = watchdog()
    assert w.check_setpoint(0, 0.2, 0.2 - STEP, 1) is None
    assert "not finite" in w.check_setpoint(0, math.inf, 0.0, 1)
    assert "v_max" in w.check_setpoint(0, 0.34, 0.339, 1)
    assert "a_max" in w.check_setpoint(0, 0.2, 0.2 - 1.01 * STEP, 1)
    # after skipped ticks the drive held the old value longer: the rate is over the gap
    assert w.check_setpoint(0, 0.2, 0.2 - 2 * STEP, 2) is None


def test_missed_deadlines_trip_only_when_too_many_fall_in_the_window():
    w = watchdog(missed_limit=2, missed_window=10, feedback_timeout=3)
    assert w.check_ticks(5, 1) is None  # missed 4
    assert w.check_ticks(30, 1) is None  # missed 29
    assert w.check_ticks(60, 1) is None  # missed 59: three, but spread out
    assert w.check_ticks(62, 1) is None  # 61
    assert "3 deadlines missed within 10 ticks" in w.check_ticks(64, 1)  # 59, 61, 63
    assert watchdog(missed_limit=2, missed_window=10).check_ticks(100, 5) is not None


def test_feedback_supervision():
    w = watchdog(feedback_timeout=3)
    good = Feedback(position=1.00, velocity=0.3)
    assert w.check_feedback(0, good, None, 1.01) is None
    assert "drive fault: overcurrent" in w.check_feedback(0, good, "overcurrent", 1.0)
    assert w.check_feedback(0, None, None, 1.0) is None
    assert w.check_feedback(0, None, None, 1.0) is None
    assert "no feedback for 3 ticks" in w.check_feedback(0, None, None, 1.0)
    assert w.check_feedback(0, good, None, 1.0) is None  # feedback back: the count restarts
    assert w.check_feedback(0, None, None, 1.0) is None
    assert "following error -0.06" in w.check_feedback(0, good, None, 1.06)
    assert "following error" in w.check_feedback(0, Feedback(math.nan, 0.0), None, 1.0)


@given(st.floats(-0.339, 0.339))
def test_the_controlled_stop_reaches_rest_at_a_max(v):
    w = watchdog()
    sequence = [v]
    while sequence[-1] != 0.0:
        sequence.append(w.stop_setpoint(0, sequence[-1]))
        assert len(sequence) <= math.ceil(abs(v) / STEP) + 1
    steps = np.abs(np.diff(sequence))
    assert np.all(steps <= STEP * (1 + 1e-12))
    assert np.all(np.diff(np.abs(sequence)) <= 0.0)  # never speeds up, never reverses
    assert all(math.copysign(1.0, s) == math.copysign(1.0, v) for s in sequence if s)
