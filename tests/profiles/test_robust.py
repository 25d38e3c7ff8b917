"""Robust (ZVD-like) modes: a second factor per robust mode makes V and dV/dw zero there."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from profiles_support import check_command, moves

from cfstream.errors import PlanError
from cfstream.profiles.multimode import multi_mode
from cfstream.profiles.residual import insensitivity, residual

W1 = math.sqrt(2.0)
W2 = 4.4 * W1


def transform_derivative(command, w: float) -> float:
    """|dF/dw| of F(w) = sum_i A_i exp(j w t_i), relative to sum_i |A_i t_i| (analytic)."""
    amplitudes, times = command.steps()
    slope = np.sum(1j * times * amplitudes * np.exp(1j * w * times))
    return float(abs(slope) / np.sum(np.abs(amplitudes * times)))


@settings(max_examples=60, deadline=None)
@given(moves((1, 3)), st.data())
def test_robust_modes_have_a_double_zero(move, data):
    modes, fuel, alpha, distance = move
    robust = data.draw(st.lists(st.sampled_from(modes), min_size=1, max_size=2, unique=True))
    budget = data.draw(st.booleans())
    try:
        mm = multi_mode(modes, fuel, alpha, distance, robust=robust, budget=budget)
    except PlanError as exc:
        # The budget policy always finds a fuel that works, unless the search runs out of its
        # documented budget of MAX_CANDIDATES odd multiples (modes 1e-5 apart, one of them
        # robust, e.g.), which refuses naming the modes.
        assert not budget or (exc.key == "modes" and "tried more than" in exc.reason)
        return
    check_command(mm, fuel, distance, exact=not budget)
    assert mm.robust_modes == tuple(sorted(robust))
    for w in modes:
        cancelling = [f for f in mm.factors if w in f.cancels]
        assert len(cancelling) >= (2 if w in robust else 1)
        assert len({f.delay for f in cancelling}) == len(cancelling)  # distinct multiples
    for w in robust:
        assert transform_derivative(mm.command, w) < 1e-9
        # One-sided: V grows like dw^2 (a simple zero: like |dw|), so V(w + dw) / dw is a
        # quarter of V(w + 4 dw) / (4 dw); at a simple zero the two would be equal. V varies
        # on the scale 1 / duration in w, so dw is small against that; but the deceleration
        # factor 1 - exp(j w t9) has zeros 2 pi / t9 apart, and one can fall just beside w
        # (w = 18.117 rad/s, U = 3.619, alpha = 2.625, x_d = 18.117: 0.003 rad/s away, which
        # bent V(w + 10 dw) at dw = 1e-3 / duration), so the probe stays within 4e-4 /
        # duration. V's rounding grows with the phases w t (up to w * duration), one per step.
        dw = 1e-4 / mm.command.duration
        rounding = 1e-15 * w * mm.command.duration * len(mm.command.switch_times)
        near = residual(mm.command, w + dw) / dw
        far = residual(mm.command, w + 4 * dw) / (4 * dw)
        assert near <= 0.4 * far + rounding / dw


def test_a_plain_mode_has_a_simple_zero_and_a_robust_one_a_double_zero():
    plain = multi_mode([W1, W2], 3.0, 0.5, 20.0)
    robust = multi_mode([W1, W2], 3.0, 0.5, 20.0, robust=[W1])
    assert transform_derivative(plain.command, W1) > 1e-6
    assert transform_derivative(robust.command, W1) < 1e-12
    assert transform_derivative(robust.command, W2) > 1e-6  # mode 2 was not asked for


def test_robustness_widens_the_insensitivity_and_costs_time():
    plain = multi_mode([W1, W2], 3.0, 0.5, 20.0)
    robust = multi_mode([W1, W2], 3.0, 0.5, 20.0, robust=[W1, W2])
    for w in (W1, W2):
        assert insensitivity(robust.command, w) > 1.5 * insensitivity(plain.command, w)
    assert robust.command.duration > plain.command.duration
    assert len(robust.factors) == 4
    names = sorted(f.name for f in robust.factors)
    assert names == ["k1", "k1'", "k2", "k2'"]


def test_a_robust_mode_must_be_a_design_mode():
    with pytest.raises(PlanError, match="not one of the design modes") as refused:
        multi_mode([W1, W2], 3.0, 0.5, 20.0, robust=[2.0])
    assert refused.value.key == "robust"
    with pytest.raises(PlanError) as refused:
        multi_mode([W1, W2], 3.0, 0.5, 20.0, robust=[-1.0])
    assert refused.value.key == "robust"


def test_a_robust_mode_may_be_named_by_its_printed_digits():
    mm = multi_mode([W1, W2], 3.0, 0.5, 20.0, robust=[float(f"{W1:.6g}")])
    assert mm.robust_modes == (W1,)
    assert transform_derivative(mm.command, W1) < 1e-12


def test_a_robust_mode_between_two_close_modes_is_ambiguous_unless_exact():
    close = (1.0, 1.000001)  # 1e-6 apart: both within the printed-digits match
    with pytest.raises(PlanError, match="matches 2 design modes") as refused:
        multi_mode(close, 1.0, 0.5, 20.0, robust=[1.0000005])
    assert refused.value.key == "robust"
    mm = multi_mode(close, 1.0, 0.5, 20.0, robust=[1.000001])  # exactly the second
    assert mm.robust_modes == (1.000001,)


def test_a_robust_mode_is_matched_by_relative_tolerance_not_digits():
    crane = (1.4515276096, 2.6065116217)  # the paper's crane's modes to 10 digits
    mm = multi_mode(crane, 1.0, 0.678, 4.0, robust=[1.4515], budget=True)
    assert mm.robust_modes == (crane[0],)
    with pytest.raises(PlanError, match="not one of the design modes"):
        multi_mode(crane, 1.0, 0.678, 4.0, robust=[1.46], budget=True)
