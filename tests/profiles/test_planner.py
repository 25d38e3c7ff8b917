"""The planner: profile registry, fuel policies, robust modes and the plan summary."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cfstream.errors import PlanError
from cfstream.profiles.planner import PROFILES, MoveRequest, plan
from cfstream.profiles.uncertainty import Uncertainty, percent_grid

W1 = math.sqrt(2.0)
W2 = 4.4 * W1


def request(**changes) -> MoveRequest:
    values = {"distance": 20.0, "alpha": 0.5, "modes": (W1, W2), "fuel": 6.0} | changes
    return MoveRequest(**values)


def test_multi_mode_is_registered_and_beats_the_seed_in_the_issue_case():
    assert "multi-mode" in PROFILES
    seed, mm = plan("closed-form", request()), plan("multi-mode", request())
    assert mm.command.duration < seed.command.duration
    assert mm.policy == seed.policy == "exact"


def test_a_velocity_limit_defaults_to_budget_and_caps_the_fuel():
    p = plan("multi-mode", request(fuel=None, velocity_limit=1.5))  # U <= 2 V / alpha = 6
    assert p.policy == "budget" and p.fuel <= 6.0
    assert p.command.peak_velocity <= 1.5 * (1 + 1e-12)
    assert p.command.duration <= plan("multi-mode", request()).command.duration


@pytest.mark.parametrize("profile", ["closed-form", "bang-coast-bang", "zvd"])
def test_profiles_of_a_fixed_shape_refuse_robust_modes_pointing_to_the_robust_design(profile):
    with pytest.raises(PlanError, match="robust design") as refused:
        plan(profile, request(robust_modes=(W1,)))
    assert refused.value.key == "robust"


def _percent(tolerance, percent=10.0):
    modes = (W1, W2)
    return Uncertainty(percent_grid(modes, (1.0, 1.0), percent),
                       (np.array([modes]), np.array([[1.0, 1.0]])), tolerance,
                       f"modes +-{percent:g} %")


@pytest.mark.parametrize("profile", ["multi-mode", "auto", "robust"])
def test_robust_modes_are_the_robust_design_and_it_beats_zvd(profile):
    """--robust W (the former second on-off factor of multi-mode) plans the robust design
    over the move's uncertainty: shorter than ZVD x ZVD at ZVD's worst residual, with the
    default's plan of the same move as what robustness costs."""
    zvd = plan("zvd", request(uncertainty=_percent(1.0)))
    tolerance = zvd.worst_residual
    p = plan(profile, request(robust_modes=(float(f"{W1:.5g}"),),
                              uncertainty=_percent(tolerance)))
    assert p.profile == "robust" and p.robust_modes == (W1,)
    assert p.worst_residual <= tolerance
    assert p.command.duration < zvd.command.duration
    plain = p.without_robust
    assert plain is not None and not plain.robust_modes
    assert plain.command == plan("closed-form", request()).command
    summary = p.summary()
    assert summary["robust_modes"] == [W1]
    assert summary["insensitivity_without_robust"] == pytest.approx(list(plain.insensitivities))
    assert summary["duration_without_robust"] == plain.command.duration
    assert any("insensitivity" in note for note in p.notes)


@pytest.mark.parametrize("zeta", [0.0, 0.05, 0.2])
def test_a_robust_mode_is_named_to_a_relative_tolerance_with_or_without_damping(zeta):
    """W1 quoted to 4 digits names the design mode W1, also with a damping that moves the
    damped frequency 2 % below W1 (sqrt(1 - 0.2^2) = 0.98): the plan is the one of W1 given
    exactly."""
    damping = (zeta, zeta) if zeta else ()
    box = _percent(plan("zvd", request(uncertainty=_percent(1.0))).worst_residual)
    exact = plan("multi-mode", request(robust_modes=(W1,), damping=damping, uncertainty=box))
    quoted = plan("multi-mode", request(robust_modes=(round(W1, 4),), damping=damping,
                                        uncertainty=box))
    assert quoted.robust_modes == exact.robust_modes == (W1,)
    assert quoted.command.switch_times == exact.command.switch_times
    with pytest.raises(PlanError, match="not one of the design modes") as refused:
        plan("multi-mode", request(robust_modes=(W1 * 1.01,), damping=damping,
                                   uncertainty=box))
    assert refused.value.key == "robust"


def test_robust_modes_without_an_uncertainty_are_refused_naming_robust():
    with pytest.raises(PlanError, match="uncertainty") as refused:
        plan("multi-mode", request(robust_modes=(W1,)))
    assert refused.value.key == "robust"
    with pytest.raises(PlanError, match="not one of the design modes") as refused:
        plan("multi-mode", request(robust_modes=(2.0,), uncertainty=_percent(1.0)))
    assert refused.value.key == "robust"


def test_the_summary_keeps_the_design_keys_and_adds_factors():
    summary = plan("closed-form", request()).summary()
    for key in ("profile", "switch_times", "levels", "accel", "duration", "fuel",
                "peak_velocity", "distance", "residual"):
        assert key in summary
    assert [f["name"] for f in summary["factors"]] == ["m", "n"]
    assert [f["multiple"] for f in summary["factors"]] == summary["multiples"] == [1, 1]
    assert summary["factors"][0]["mode"] == W2  # m places t3 = (2m+1) T2/2
    assert len(summary["insensitivity"]) == 2 and "insensitivity_without_robust" not in summary


def test_shared_factors_are_noted():
    p = plan("multi-mode", request(modes=(1.0, 3.0), fuel=2.0, distance=10.0, alpha=1.0))
    assert len(p.factors) == 1
    assert any("also cancels" in note for note in p.notes)


def test_three_modes_need_multi_mode():
    with pytest.raises(PlanError, match="multi-mode"):
        plan("closed-form", request(modes=(1.0, 2.0, 3.5)))
    assert len(plan("multi-mode", request(modes=(1.0, 2.0, 3.5), fuel=1.0)).residuals) == 3


@pytest.mark.parametrize("profile", ["closed-form", "multi-mode"])
def test_a_mode_too_fast_to_cancel_in_double_precision_is_refused(profile):
    # w2 = 1e9 rad/s: t3 = pi / w2 is placed to 1e-16 * 20 s, a phase error of 2e-6 rad per
    # switch. The plan would vibrate; it is refused naming the modes instead.
    with pytest.raises(PlanError, match="too fast") as refused:
        plan(profile, request(modes=(1.0, 1e9), fuel=5.0))
    assert refused.value.key == "modes"
    fine = plan(profile, request(modes=(1.0, 1e6), fuel=5.0))
    assert max(fine.residuals) < 1e-7


@pytest.mark.parametrize("profile", ["closed-form", "multi-mode", "bang-coast-bang"])
@pytest.mark.parametrize(("changes", "key"), [
    ({"fuel": 1e-300}, "fuel"),  # pulses of 1e-301 s in a 1e302 s command
    ({"alpha": 1e-300}, "fuel"),  # t9 = 8e300 s against pulses of 0.75 s
    ({"distance": 1e300, "fuel": 1e-300}, "distance"),  # t9 overflows
])
def test_moves_beyond_floating_point_are_refused_naming_the_parameter(profile, changes, key):
    with pytest.raises(PlanError) as refused:
        plan(profile, request(**changes))
    assert refused.value.key == key
