"""Naming robust modes: ``--robust W`` matches W to a design mode by relative tolerance
(cfstream.profiles.validate.design_mode), the planner then designs over the uncertainty."""

from __future__ import annotations

import math

import pytest

from cfstream.errors import PlanError
from cfstream.profiles.validate import ROBUST_MATCH, design_mode, robust_indices

W1 = math.sqrt(2.0)
W2 = 4.4 * W1


def test_a_robust_mode_must_be_a_design_mode():
    with pytest.raises(PlanError, match="not one of the design modes") as refused:
        design_mode(2.0, (W1, W2))
    assert refused.value.key == "robust"
    with pytest.raises(PlanError) as refused:
        design_mode(-1.0, (W1, W2))
    assert refused.value.key == "robust"


def test_a_robust_mode_may_be_named_by_its_printed_digits():
    assert robust_indices((W1, W2), [float(f"{W1:.6g}")]) == {0}
    assert robust_indices((W1, W2), [W2, float(f"{W1:.6g}")]) == {0, 1}


def test_a_robust_mode_between_two_close_modes_is_ambiguous_unless_exact():
    close = (1.0, 1.000001)  # 1e-6 apart: both within the printed-digits match
    with pytest.raises(PlanError, match="matches 2 design modes") as refused:
        design_mode(1.0000005, close)
    assert refused.value.key == "robust"
    assert design_mode(1.000001, close) == 1  # exactly the second


def test_a_robust_mode_is_matched_by_relative_tolerance_not_digits():
    crane = (1.4515276096, 2.6065116217)  # the paper's crane's modes to 10 digits
    assert design_mode(1.4515, crane) == 0
    assert design_mode(crane[0] * (1.0 + 0.99 * ROBUST_MATCH), crane) == 0
    with pytest.raises(PlanError, match="not one of the design modes"):
        design_mode(crane[0] * (1.0 + 1.01 * ROBUST_MATCH), crane)
    with pytest.raises(PlanError, match="not one of the design modes"):
        design_mode(1.46, crane)
