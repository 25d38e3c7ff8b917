"""The N-mode command: zero vibration at every design mode, never longer than the seed,
shared factors, both fuel policies and the stated fuel limit."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import event, given, settings
from hypothesis import strategies as st
from profiles_support import check_command, moves, stated_limit

from cfstream.errors import PlanError
from cfstream.profiles import multimode
from cfstream.profiles.closed_form import (
    closed_form_single_mode,
    closed_form_two_mode,
    fastest_two_mode,
)
from cfstream.profiles.multimode import MAX_FACTORS, multi_mode

W1 = math.sqrt(2.0)
W2 = 4.4 * W1


@settings(max_examples=80, deadline=None)
@given(moves((1, 4)))
def test_exact_n_mode_commands_cancel_every_mode_or_state_a_limit_that_works(move):
    modes, fuel, alpha, distance = move
    try:
        mm = multi_mode(modes, fuel, alpha, distance)
    except PlanError as refused:
        event("refused: too much fuel")
        limit, just_under = stated_limit(refused)
        works = multi_mode(modes, limit * (1 - 1e-6) if just_under else limit, alpha, distance)
        check_command(works, works.fuel, distance, exact=True)
        with pytest.raises(PlanError):
            multi_mode(modes, limit * 1.0001, alpha, distance)
        return
    event(f"{len(mm.factors)} factors for {len(modes)} modes")
    check_command(mm, fuel, distance, exact=True)


@settings(max_examples=50, deadline=None)
@given(moves((1, 3)))
def test_budget_is_never_slower_than_exact_at_or_below_the_cap(move):
    modes, cap, alpha, distance = move
    best = multi_mode(modes, cap, alpha, distance, budget=True)
    check_command(best, cap, distance, exact=False)
    for fuel in np.linspace(cap / 30.0, cap, 12):
        try:
            exact = multi_mode(modes, fuel, alpha, distance)
        except PlanError:
            continue
        assert best.command.duration <= exact.command.duration * (1 + 1e-12)


@settings(max_examples=120, deadline=None)
@given(moves(2))
def test_two_modes_never_longer_than_the_seed(move):
    modes, fuel, alpha, distance = move
    try:
        seed = closed_form_two_mode(*modes, fuel, alpha, distance)
    except PlanError:
        seed = None
    try:
        mm = multi_mode(modes, fuel, alpha, distance)
    except PlanError:
        assert seed is None  # the seed's choice is among the candidates
        return
    if seed is not None:
        assert mm.command.duration <= seed.command.duration * (1 + 1e-12)
    budget_seed = fastest_two_mode(*modes, fuel, alpha, distance)
    budget = multi_mode(modes, fuel, alpha, distance, budget=True)
    assert budget.command.duration <= budget_seed.command.duration * (1 + 1e-12)


def test_the_other_order_beats_the_seed_in_the_issue_case():
    seed = closed_form_two_mode(W1, W2, 6.0, 0.5, 20.0)
    mm = multi_mode([W1, W2], 6.0, 0.5, 20.0)
    assert seed.command.duration == pytest.approx(22.26, abs=0.005)
    # Mode 1's delay inside: d1 = T1/2 = 2.2214, d2 = 7 T2/2 = 3.5341 > d1 + U/8.
    t9, d1, d2 = 40.0 / 3.0, math.pi / W1, 7 * math.pi / W2
    assert mm.command.duration == pytest.approx(t9 + d1 + d2 + 6.0 / 8.0, rel=1e-12)
    assert mm.command.duration == pytest.approx(19.84, abs=0.005)
    assert sorted((f.name, f.multiple) for f in mm.factors) == [("k1", 0), ("k2", 3)]


def test_one_mode_equals_the_single_mode_closed_form():
    for fuel in (0.5, 2.0, 4.0):
        mm = multi_mode([1.3], fuel, 0.7, 12.0)
        single = closed_form_single_mode(1.3, fuel, 0.7, 12.0)
        np.testing.assert_allclose(mm.command.switch_times, single.command.switch_times,
                                   rtol=1e-14)
        assert mm.command.levels == single.command.levels


def test_a_factor_shared_by_two_modes_is_used():
    # w2 = 3 w1: d = T1/2 = 3 T2/2 cancels both, so one factor and pulses of U/4.
    mm = multi_mode([1.0, 3.0], 2.0, 1.0, 10.0)
    assert len(mm.factors) == 1
    assert mm.factors[0].cancels == (1.0, 3.0)
    check_command(mm, 2.0, 10.0, exact=True)
    seed = closed_form_two_mode(1.0, 3.0, 2.0, 1.0, 10.0)
    assert mm.command.duration < seed.command.duration
    assert mm.command.duration == pytest.approx(10.0 + math.pi + 2.0 / 4.0, rel=1e-12)


def test_a_near_miss_ratio_is_not_taken_for_a_shared_factor():
    mm = multi_mode([1.0, 3.0 * (1 + 1e-6)], 2.0, 1.0, 10.0)
    assert len(mm.factors) == 2
    check_command(mm, 2.0, 10.0, exact=True)


def test_three_harmonic_modes_share_one_factor():
    mm = multi_mode([1.0, 3.0, 5.0], 1.0, 1.0, 10.0)
    assert len(mm.factors) == 1 and mm.factors[0].cancels == (1.0, 3.0, 5.0)
    check_command(mm, 1.0, 10.0, exact=True)


def test_too_many_factors_are_refused():
    modes = [1.0 + 0.37 * i for i in range(MAX_FACTORS + 1)]
    with pytest.raises(PlanError, match="at most"):
        multi_mode(modes, 1.0, 1.0, 10.0)


def test_a_large_multiple_cancels_its_own_mode_despite_rounding():
    # w2 = 3e4: the fast factor's multiple is about 3000, where cos(w d / 2) computes to
    # ~1e-12 from rounding alone. It still cancels its own mode: two factors, the smallest
    # multiple clearing the pulse width U/8 (d2 > U/8), the slow one at T1/2.
    w2, fuel, alpha, distance = 3e4, 5.0, 0.5, 20.0
    mm = multi_mode([1.0, w2], fuel, alpha, distance)
    k = math.ceil((fuel / 8.0 * w2 / math.pi - 1.0) / 2.0)
    assert sorted((f.name, f.multiple) for f in mm.factors) == [("k1", 0), ("k2", k)]
    d2 = (2 * k + 1) * math.pi / w2
    t9 = 2.0 * distance / (alpha * fuel)
    assert mm.command.duration == pytest.approx(t9 + math.pi + d2 + fuel / 8.0, rel=1e-12)
    check_command(mm, fuel, distance, exact=True)


def test_a_search_too_large_is_refused_naming_the_modes(monkeypatch):
    # Modes three decades apart under a budget try about a hundred multiples; with the cap
    # lowered below that the plan stops with a PlanError instead of searching on.
    monkeypatch.setattr(multimode, "MAX_CANDIDATES", 50)
    with pytest.raises(PlanError, match="tried more than 50") as refused:
        multi_mode([1.0, 1e3], 5.0, 0.5, 20.0, budget=True)
    assert refused.value.key == "modes"


def test_a_refusal_whose_limit_the_search_cannot_find_says_so(monkeypatch):
    # 13 s is beyond 2 sqrt(x_d / alpha) = 12.6 s: refused at once, then the largest fuel is
    # sought, and the lowered cap stops that search.
    monkeypatch.setattr(multimode, "MAX_CANDIDATES", 3)
    with pytest.raises(PlanError, match="largest fuel that works was not found") as refused:
        multi_mode([W1, W2, 3.3 * W2], 13.0, 0.5, 20.0)
    assert refused.value.key == "fuel"


def test_a_mode_too_fast_for_double_precision_is_refused_naming_the_modes():
    # Half period 3e-300 s against pulses of 0.625 s: no odd multiple of it is a float.
    with pytest.raises(PlanError, match="double precision") as refused:
        multi_mode([1.0, 1e300], 5.0, 0.5, 20.0)
    assert refused.value.key == "modes"


@pytest.mark.parametrize("budget", [False, True])
def test_negative_distance_mirrors_the_move(budget):
    ahead = multi_mode([W1, W2], 3.0, 0.5, 20.0, budget=budget)
    back = multi_mode([W1, W2], 3.0, 0.5, -20.0, budget=budget)
    assert back.command.switch_times == ahead.command.switch_times
    assert back.command.levels == tuple(-lv for lv in ahead.command.levels)


@given(alpha=st.floats(0.1, 5.0), distance=st.floats(0.5, 50.0))
@settings(max_examples=30, deadline=None)
def test_budget_at_a_huge_cap_is_feasible_and_uses_no_more_than_the_largest_fuel(alpha, distance):
    modes = (W1, W2)
    best = multi_mode(modes, 1e6, alpha, distance, budget=True)
    check_command(best, 1e6, distance, exact=False)
    with pytest.raises(PlanError) as refused:
        multi_mode(modes, 1e6, alpha, distance)
    limit, _ = stated_limit(refused.value)
    assert best.fuel <= limit * 1.0001
