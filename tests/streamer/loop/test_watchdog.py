"""The watchdog alone: plan-time refusal naming the limit, per-setpoint checks, the missed-
deadline window, feedback supervision and the controlled-stop ramp."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from cfstream.drivers.base import Feedback
from cfstream.errors import PlanError
from cfstream.streamer.config import WatchdogLimits
from cfstream.streamer.loop.watchdog import LIMIT_TOLERANCE, AxisLimits, Watchdog

TS = 0.035
V_MAX, A_MAX = 0.339, 0.678
TROLLEY = AxisLimits("trolley", v_max=V_MAX, a_max=A_MAX, following_error=0.05,
                     key="axes.trolley")
STEP = A_MAX * TS
# The bounds as documented: 1e-9 relative above the limit (a literal here on purpose: the
# tests of the boundaries pin the tolerance, they do not follow it).
V_EDGE = V_MAX * (1.0 + 1e-9)
DV_EDGE = A_MAX * TS * (1.0 + 1e-9)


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


# -- the boundaries: inclusive up to the rounding tolerance, the missed window, timeouts --


def test_the_rounding_tolerance_is_one_part_in_a_billion_and_no_more():
    w = watchdog()
    just_over = V_MAX * (1.0 + 1.5e-9)
    assert w.check_setpoint(0, just_over, just_over, 1) is not None
    assert w.check_setpoint(0, V_EDGE, V_EDGE, 1) is None
    ramp = np.arange(1, 15) * STEP
    with pytest.raises(PlanError) as info:
        w.check_plan(0, np.concatenate((ramp, [just_over], ramp[::-1], [0.0])))
    assert info.value.key == "axes.trolley.limits.v_max"
    with pytest.raises(PlanError) as info:
        w.check_plan(0, np.array([STEP * (1.0 + 1.5e-9), 0.0]))
    assert info.value.key == "axes.trolley.limits.a_max"
    assert w.check_setpoint(0, 1.5e-9 * STEP + STEP, 0.0, 1) is not None  # dv just over


def test_a_setpoint_exactly_at_the_tolerated_limits_is_sent():
    w = watchdog()
    assert w.check_setpoint(0, V_EDGE, V_EDGE, 1) is None
    assert w.check_setpoint(0, DV_EDGE, 0.0, 1) is None


def test_a_plan_exactly_at_the_tolerated_limits_is_accepted():
    w = watchdog()
    w.check_plan(0, np.array([DV_EDGE, 0.0]))  # steps DV_EDGE, DV_EDGE from and to rest
    ramp_up = np.arange(1, 17) * STEP
    plateau = np.concatenate((ramp_up[ramp_up < V_MAX], [V_EDGE] * 5,
                              ramp_up[ramp_up < V_MAX][::-1], [0.0]))
    w.check_plan(0, plateau)


def test_a_plan_refusal_names_the_first_offending_setpoint():
    w = watchdog()
    v = np.array([STEP, 2 * STEP, 3 * STEP, 0.4, 0.4, 0.4])
    with pytest.raises(PlanError) as info:
        w.check_plan(0, np.concatenate((v, v[::-1], [0.0])))
    assert info.value.key == "axes.trolley.limits.v_max"
    assert "setpoint 3 (t = 0.105 s)" in str(info.value)
    with pytest.raises(PlanError) as info:
        w.check_plan(0, np.array([STEP, 2 * STEP, 4 * STEP, 6 * STEP, 3 * STEP, 0.0]))
    assert info.value.key == "axes.trolley.limits.a_max"
    assert "setpoint 2 (t = 0.070 s)" in str(info.value)


def test_exactly_missed_limit_misses_in_the_window_do_not_trip():
    w = watchdog(missed_limit=2, missed_window=10)
    assert w.check_ticks(5, 1) is None  # missed 4
    assert w.check_ticks(7, 1) is None  # missed 6: two in the window, the limit, not over it
    assert w.check_ticks(9, 1) is not None  # missed 8: three within 10 ticks


def test_one_skip_of_more_than_missed_limit_ticks_trips_at_once():
    assert watchdog(missed_limit=2, missed_window=10).check_ticks(20, 3) is not None
    assert watchdog(missed_limit=2, missed_window=10).check_ticks(20, 2) is None


def test_the_missed_window_includes_its_oldest_tick():
    """At tick 13 the last 10 ticks are 3..12: misses at 3, 5 and 12 are three within them."""
    w = watchdog(missed_limit=2, missed_window=10)
    assert w.check_ticks(4, 1) is None  # missed 3
    assert w.check_ticks(6, 1) is None  # missed 5
    assert "3 deadlines missed within 10 ticks" in w.check_ticks(13, 1)  # missed 12
    w = watchdog(missed_limit=2, missed_window=10)
    assert w.check_ticks(3, 1) is None  # missed 2: outside 3..12
    assert w.check_ticks(6, 1) is None
    assert w.check_ticks(13, 1) is None


def test_missing_feedback_from_the_first_cycle_trips_after_feedback_timeout_ticks():
    w = watchdog(feedback_timeout=3)
    assert w.check_feedback(0, None, None, 0.0) is None
    assert w.check_feedback(0, None, None, 0.0) is None
    assert "no feedback for 3 ticks" in w.check_feedback(0, None, None, 0.0)


def test_feedback_counts_are_per_axis():
    hoist = AxisLimits("hoist", v_max=0.2, a_max=0.4, following_error=0.05, key="axes.hoist")
    w = Watchdog([TROLLEY, hoist], WatchdogLimits(feedback_timeout=2), TS)
    assert w.check_feedback(0, None, None, 0.0) is None
    assert w.check_feedback(1, None, None, 0.0) is None
    assert "axis hoist: no feedback for 2 ticks" in w.check_feedback(1, None, None, 0.0)


def test_a_following_error_equal_to_the_limit_is_not_beyond_it():
    w = watchdog()
    assert w.check_feedback(0, Feedback(position=0.05, velocity=0.0), None, 0.0) is None
    assert w.check_feedback(0, Feedback(position=-0.05, velocity=0.0), None, 0.0) is None
    assert "following error +0.05" in w.check_feedback(
        0, Feedback(position=0.0500001, velocity=0.0), None, 0.0)
