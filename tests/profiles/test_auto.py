"""Uncertainty, the robust design and auto: the issue's box, the front, the refusals."""

from __future__ import annotations

import highspy
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from profiles_support import moves

from cfstream.errors import PlanError
from cfstream.profiles.planner import MoveRequest, plan
from cfstream.profiles.sampler import setpoints
from cfstream.profiles.uncertainty import (
    Uncertainty,
    grid_spread,
    percent_grid,
    sway_residuals,
    worst_residual,
)
from cfstream.sim.crane import CraneParams, crane_linear_model, crane_modes
from cfstream.sim.drive_model import DriveModel
from cfstream.sim.metrics import max_deflection, residual_vibration
from cfstream.sim.simulate import command_input
from cfstream.sim.stepper import CraneStepper
from cfstream.sim.uncertainty import box_uncertainty

BOX = {"cable_length": (3.42, 4.18), "payload_mass": (5.0, 30.0)}


def _request(tolerance):
    u = box_uncertainty(CraneParams(), BOX, crane_linear_model, tolerance)
    return MoveRequest(4.0, 0.678, crane_modes(CraneParams()), velocity_limit=0.339,
                       uncertainty=u)


@pytest.fixture(scope="module")
def auto_plan():
    return plan("auto", _request(0.0044))


def test_worst_residual_is_the_simulated_sway_at_the_worst_plant():
    p = plan("zvd", _request(0.0044))
    # the issue's ZVD x ZVD figure, and the sway the linear simulation leaves at a corner
    assert p.worst_residual == pytest.approx(0.0044, abs=0.0001)
    corner = crane_linear_model(CraneParams(cable_length=3.42, payload_mass=5.0))
    simulated = float(residual_vibration(corner, command_input(p.command))[0])
    plants = np.array([corner.frequencies]), np.array([corner.deflection_gains])
    assert simulated == pytest.approx(float(sway_residuals(p.command, plants)[0]), rel=1e-6)


def test_robust_beats_zvd_on_the_issue_box(auto_plan):
    zvd = next(c for c in auto_plan.candidates if c.profile == "zvd")
    robust = next(c for c in auto_plan.candidates if c.profile == "robust")
    assert robust.duration < zvd.duration - 0.5
    assert robust.worst_residual <= 0.0044
    # checked on a grid finer than the check's (and the design's)
    fine = worst_residual(plan("robust", _request(0.0044)).command,
                          _request(0.0044).uncertainty, 41)
    assert fine <= 0.0044 * 1.01


def test_auto_is_on_the_front(auto_plan):
    within = [c for c in auto_plan.candidates
              if c.worst_residual is not None and c.duration is not None
              and c.worst_residual <= 0.0044]
    assert auto_plan.command.duration == min(c.duration for c in within)
    assert auto_plan.worst_residual <= 0.0044


def test_auto_without_uncertainty_is_the_default():
    request = MoveRequest(4.0, 0.678, (1.4515, 2.6065), velocity_limit=0.339)
    assert plan("auto", request).command == plan("closed-form", request).command


@settings(max_examples=60, deadline=None)
@given(moves((1, 2)), st.sampled_from([None, "exact", "budget"]), st.booleans(), st.data())
def test_auto_without_uncertainty_plans_exactly_what_closed_form_plans(move, policy, damped,
                                                                      data):
    """auto is the default profile: with no uncertainty it gives closed-form's plan, bit for
    bit (summary included), or closed-form's refusal, whatever the move, policy or damping
    (closed-form being the default before it)."""
    modes, fuel, alpha, distance = move
    damping = tuple(data.draw(st.floats(0.0, 0.3)) for _ in modes) if damped else ()
    request = MoveRequest(distance, alpha, modes, fuel=fuel, policy=policy, damping=damping)
    try:
        expected = plan("closed-form", request)
    except PlanError as exc:
        with pytest.raises(PlanError) as refused:
            plan("auto", request)
        assert (refused.value.key, refused.value.reason) == (exc.key, exc.reason)
        return
    chosen = plan("auto", request)
    assert chosen.command == expected.command
    assert chosen.summary() == expected.summary()


def test_a_tolerance_nobody_meets_is_refused_naming_the_best():
    with pytest.raises(PlanError, match="best reachable worst-case residual is") as info:
        plan("auto", _request(1e-9))  # 1e-6 m is met, in 26.6 s
    assert info.value.key == "residual_tolerance"


def test_robust_needs_an_uncertainty():
    with pytest.raises(PlanError, match="uncertainty"):
        plan("robust", MoveRequest(4.0, 0.678, (1.4515, 2.6065), velocity_limit=0.339))


@pytest.mark.parametrize("corner", [(3.42, 5.0), (4.18, 30.0), (3.42, 30.0), (4.18, 5.0)])
def test_robust_streamed_to_the_box_corners_stays_within_the_tolerance(corner):
    """The robust plan sampled at 35 ms through the drive model, on the linear and the
    nonlinear crane at each corner of the box: the sway left is within the tolerance (10 %
    allowed for the sampling and the nonlinearity, which the planner does not model)."""
    p = plan("robust", _request(0.0044))
    params = CraneParams(cable_length=corner[0], payload_mass=corner[1])
    for nonlinear in (False, True):
        crane = CraneStepper(params, DriveModel(accel_limit=0.678), nonlinear=nonlinear)
        for v in setpoints(p.command, 0.035):
            crane.advance(float(v), 0.035)
        assert crane.residual_sway() <= 0.0044 * 1.1


def test_robust_plans_after_another_highs_model_ran():
    """HiGHS's scheduler is global: a model that set its own thread count after another had
    run (the shaped stop's LP, say) would fail to solve. The robust design leaves the
    options that are global alone."""
    other = highspy.Highs()
    other.setOptionValue("output_flag", False)
    other.addCol(1.0, 0.0, 1.0, 0, np.zeros(0, dtype=np.int32), np.zeros(0))
    other.run()
    p = plan("robust", _request(0.0044))
    assert p.worst_residual <= 0.0044


def test_each_candidates_peak_sway_is_the_simulated_one(auto_plan):
    """The candidates' peak sway (running sums over the steps) is the largest hook offset of
    the linear crane simulated through the move, to its sampling (a twentieth of a period
    leaves the peak up to 1.3 % lower)."""
    nominal = crane_linear_model(CraneParams())
    for c in auto_plan.candidates:
        simulated = float(max_deflection(nominal, command_input(plan(c.profile,
                                                                      _request(0.0044)).command))[0])
        assert c.peak_sway == pytest.approx(simulated, rel=0.013), c.profile


def _long_move(tolerance):
    """A 19 m move at 0.21 m/s over a mode of 4.75 rad/s +-37 % (found by
    bench/fuzz_robust.py): the coast's factor |sin(w d / 2)| of its residual turns by about
    7 rad between neighbouring points of the 49-point grid."""
    modes, gains = (4.75155,), (0.8297,)
    unc = Uncertainty(percent_grid(modes, gains, 37.43),
                      (np.asarray([modes]), np.asarray([gains])), tolerance, "modes +-37.43 %")
    return MoveRequest(-19.039, 2.285, modes, velocity_limit=0.2105, uncertainty=unc)


@pytest.mark.parametrize("tolerance", [1e-4, 2e-4, 1e-3])
def test_a_long_move_over_a_wide_box_is_within_the_tolerance_between_the_grid_points(
        tolerance):
    for profile in ("robust", "auto"):
        p = plan(profile, _long_move(tolerance))
        dense = float(np.max(sway_residuals(p.command, p.uncertainty.grid(20001))))
        assert dense <= tolerance, profile


def test_a_long_move_refuses_what_only_the_grid_points_would_meet():
    """6.59e-5 m was met at the grid points, with 4.4 times as much between them (the coast
    factor's crests): now refused, naming the best reachable."""
    with pytest.raises(PlanError, match=r"best reachable worst-case residual is 9\.4e-05 m"):
        plan("auto", _long_move(6.59e-5))


def test_grid_spread_is_half_the_step_to_the_neighbours():
    """On a modes_percent grid each mode moves along its own axis only: half its step, at the
    edges as inside; a single plant stands for itself alone."""
    w, _ = percent_grid((2.0, 5.0), (1.0, 1.0), 10.0)(5)
    np.testing.assert_allclose(grid_spread(w, 5), np.broadcast_to([0.05, 0.125], w.shape))
    assert not np.any(grid_spread(np.array([[2.0, 5.0]]), 5))
