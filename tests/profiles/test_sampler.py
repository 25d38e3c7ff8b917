"""The sampler: exact-zero ending, exact distance, limits kept, bit-identical repeats, and the
measurement behind the choice of the interval-mean rule."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import quad

from cfstream.errors import PlanError
from cfstream.profiles.onoff import OnOffCommand
from cfstream.profiles.planner import MoveRequest, plan
from cfstream.profiles.sampler import RULES, SAMPLER_RULE, align, interval_means, setpoints
from cfstream.sim.crane import CraneParams, crane_linear_model, crane_modes
from cfstream.sim.drive_model import DriveModel
from cfstream.sim.metrics import sampling_effect
from cfstream.streamer.loop.watchdog import LIMIT_TOLERANCE

moves = st.tuples(
    st.sampled_from(["closed-form", "bang-coast-bang"]),
    st.floats(0.05, 20.0) | st.floats(-20.0, -0.05),  # distance (m)
    st.floats(0.05, 1.0),  # velocity limit (m/s)
    st.floats(0.1, 2.0),  # accel (m/s^2)
    st.sampled_from([0.001, 0.01, 0.035, 0.1]),  # period (s)
)


def planned(profile, distance, v_limit, accel):
    request = MoveRequest(distance, accel, crane_modes(CraneParams()), velocity_limit=v_limit)
    return plan(profile, request).command


@settings(max_examples=60, deadline=None)
@given(moves)
def test_setpoints_end_at_zero_reach_the_distance_and_keep_the_limits(move):
    profile, distance, v_limit, accel, period = move
    command = planned(profile, distance, v_limit, accel)
    v = setpoints(command, period)
    assert v[-1] == 0.0
    assert len(v) == math.ceil(command.duration / period) + 1
    np.testing.assert_allclose(v.sum() * period, distance, rtol=1e-9)
    scale = 1.0 + LIMIT_TOLERANCE
    assert np.abs(v).max() <= command.peak_velocity * scale
    assert np.abs(np.diff(v, prepend=0.0)).max() <= accel * period * scale
    again = setpoints(planned(profile, distance, v_limit, accel), period)
    assert again.tobytes() == v.tobytes()


def test_mean_rule_matches_numerical_integration_of_the_velocity():
    command = OnOffCommand((0.0, 1.0, 3.0, 4.0), (1, 0, -1, 0), 0.5)
    period = 0.3
    v = setpoints(command, period, "mean")
    expected = [quad(lambda t: float(command.velocity(t)), k * period, (k + 1) * period,
                     points=[1.0, 3.0, 4.0])[0] / period for k in range(len(v))]
    np.testing.assert_allclose(v, expected, atol=1e-12)


def test_point_rules_sample_the_velocity():
    command = OnOffCommand((0.0, 1.0, 3.0, 4.0), (1, 0, -1, 0), 0.5)
    k = np.arange(15)
    np.testing.assert_array_equal(setpoints(command, 0.3, "start")[:-1],
                                  command.velocity(k[:-1] * 0.3))
    np.testing.assert_array_equal(setpoints(command, 0.3, "end")[:-1],
                                  command.velocity(k[1:] * 0.3))


def test_setpoints_are_read_only_and_align_pads_with_rest():
    command = OnOffCommand((0.0, 1.0, 3.0, 4.0), (1, 0, -1, 0), 0.5)
    short, long_ = setpoints(command, 0.5), setpoints(command, 0.25)
    with pytest.raises(ValueError):
        short[0] = 1.0
    a, b = align([short, long_])
    assert len(a) == len(b) == len(long_)
    np.testing.assert_array_equal(a[: len(short)], short)
    assert not a[len(short):].any()
    for padded in (a, b):  # read-only like the setpoints they come from
        assert not padded.flags.writeable
        with pytest.raises(ValueError):
            padded[-1] = 1.0


#: Ramp up 1 s, coast 2 s, ramp down 1 s.
COMMAND = OnOffCommand((0.0, 1.0, 3.0, 4.0), (1, 0, -1, 0), 0.5)


@pytest.mark.parametrize("grid", [
    [0.0, 0.4, 0.8, 1.2],  # ends inside the command: the switch at 1.0 is in the last interval
    [0.5, 1.5, 2.95, 3.05],  # uneven, the switch at 3.0 in the last interval
    [0.0, 1.0, 2.0, 3.0, 4.0, 4.5],  # switches on grid points
])
def test_interval_means_are_exact_on_any_ascending_grid(grid):
    t = np.array(grid)
    exact = [quad(lambda s: float(COMMAND.velocity(s)), a, b, points=[1.0, 3.0, 4.0])[0]
             / (b - a) for a, b in itertools.pairwise(t)]
    np.testing.assert_allclose(interval_means(COMMAND, t), exact, atol=1e-12)


@pytest.mark.parametrize("period", [0.0, -0.035, math.nan, math.inf])
def test_a_period_that_is_not_positive_and_finite_is_refused(period):
    with pytest.raises(PlanError) as refused:
        setpoints(COMMAND, period)
    assert refused.value.key == "period"


def test_an_unknown_rule_is_refused_not_sampled_as_another():
    with pytest.raises(ValueError, match="unknown sampler rule 'middle'"):
        setpoints(COMMAND, 0.5, "middle")


@pytest.mark.parametrize("profile", ["closed-form", "bang-coast-bang"])
def test_the_chosen_rule_leaves_the_least_residual_through_the_drive_model(profile):
    """The decision in profiles.sampler's docstring, re-measured with sim's own evaluation."""
    params = CraneParams()
    command = planned(profile, 4.0, 0.339, 0.678)
    effect = sampling_effect(crane_linear_model(params), DriveModel(0.678), command, 0.035,
                             setpoints, RULES)
    chosen = effect.sampled[SAMPLER_RULE]
    assert chosen == min(effect.sampled.values())
    assert abs(effect.position_error[SAMPLER_RULE]) == min(map(abs,
                                                              effect.position_error.values()))
    if profile == "closed-form":
        assert chosen < 1e-5  # m: 6.5 um measured; the point rules leave 0.18 mm
        assert min(effect.sampled["start"], effect.sampled["end"]) > 10 * chosen
    else:
        assert chosen > 0.2  # m: bang-coast-bang swings regardless of sampling
