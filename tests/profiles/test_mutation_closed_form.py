"""Closed-form branch arithmetic that mutation testing found unpinned: the lower ends of the
derived two-mode fuel range (the m- and the n-term), the one-mode branches (range, delay sum,
the branch holding a fuel) and the one-mode ``budget`` policy, which no test called."""

from __future__ import annotations

import itertools
import math

import pytest
from cfstream.profiles.closed_form import (
    closed_form_single_mode,
    single_mode_branch,
    single_mode_branches,
    two_mode_branch,
    two_mode_fuel_range,
    two_mode_multiples,
)
from cfstream.profiles.residual import residual
from profiles_support import stated_limit

from cfstream.errors import PlanError

#: Mode pairs whose first branches have lower ends set by the m-term, 4 (2m-1) T2, and by the
#: n-term, 4 (2n-1) T1 - 4 (2m+1) T2 (both kinds occur in the first six branches of each).
MODE_PAIRS = [(1.0, 4.4), (1.0, 1.5), (0.7, 6.3), (2.0, 2.3)]


def _branch_lows(w1: float, w2: float, count: int) -> list[tuple[tuple[int, int], float]]:
    """The first ``count`` (m, n) in ascending fuel order with the fuel where each begins,
    found from the multiples alone (bisection on two_mode_multiples, no range formula)."""
    out, fuel = [], 0.0
    key = two_mode_multiples(w1, w2, fuel)
    out.append((key, 0.0))
    while len(out) < count:
        lo, hi = fuel, fuel + 1.0
        while two_mode_multiples(w1, w2, hi) == key:
            lo, hi = hi, 2.0 * hi + 1.0
        for _ in range(200):  # the first fuel with other multiples than ``key``
            mid = 0.5 * (lo + hi)
            if not lo < mid < hi:
                break
            lo, hi = (mid, hi) if two_mode_multiples(w1, w2, mid) == key else (lo, mid)
        fuel, key = hi, two_mode_multiples(w1, w2, hi)
        out.append((key, fuel))
    return out


@pytest.mark.parametrize(("w1", "w2"), MODE_PAIRS)
def test_the_two_mode_fuel_range_is_where_the_multiples_hold(w1, w2):
    seen_m_term = seen_n_term = False
    T1, T2 = 2.0 * math.pi / w1, 2.0 * math.pi / w2
    starts = _branch_lows(w1, w2, 7)
    for (key, start), (_, end) in itertools.pairwise(starts):
        m, n = key
        low, high = two_mode_fuel_range(w1, w2, m, n)
        assert low == pytest.approx(start, rel=1e-12, abs=1e-12), key
        assert high == pytest.approx(end, rel=1e-12), key
        branch = two_mode_branch(w1, w2, 0.5 * (low + high))
        assert (branch.low, branch.high, branch.key) == (low, high, key)
        seen_m_term |= m >= 1 and low == pytest.approx(4 * (2 * m - 1) * T2, rel=1e-12)
        seen_n_term |= n >= 1 and low == pytest.approx(
            4 * (2 * n - 1) * T1 - 4 * (2 * m + 1) * T2, rel=1e-12)
    assert seen_m_term and seen_n_term


def test_a_two_mode_branch_above_the_first_does_not_start_at_zero():
    """w = (1, 4.4) rad/s: branch (1, 0) starts at U = 4 T2 (t3 jumps to 3 T2 / 2 when U / 8
    reaches T2 / 2), branch (1, 1) where t6 reaches t7: U = 4 T1 - 12 T2."""
    T1, T2 = 2.0 * math.pi, 2.0 * math.pi / 4.4
    assert two_mode_fuel_range(1.0, 4.4, 1, 0) == pytest.approx((4 * T2, 4 * T1 - 12 * T2))
    assert two_mode_fuel_range(1.0, 4.4, 1, 1) == pytest.approx((4 * T1 - 12 * T2, 12 * T2))
    assert two_mode_fuel_range(1.0, 1.5, 0, 1)[0] == pytest.approx(4 * T1 - 4 * (T1 / 1.5))


@pytest.mark.parametrize("w", [1.0, 2.0, 0.37])
def test_one_mode_branches_tile_the_fuel_axis_at_odd_half_periods(w):
    """Branch n: (2n-1) T/2 <= U/4 < (2n+1) T/2, delay (2n+1) T/2."""
    T = 2.0 * math.pi / w
    branches = list(itertools.islice(single_mode_branches(w), 5))
    assert [b.key for b in branches] == [(n,) for n in range(5)]
    assert branches[0].low == 0.0
    for n, b in enumerate(branches):
        if n:
            assert b.low == pytest.approx(2 * (2 * n - 1) * T, rel=1e-15)
            assert b.low == branches[n - 1].high
        assert b.high == pytest.approx(2 * (2 * n + 1) * T, rel=1e-15)
        assert b.c == pytest.approx((2 * n + 1) * T / 2, rel=1e-15)
        assert b.width == 0.25
        for fuel in (b.low * (1 + 1e-9) + 1e-12, 0.5 * (b.low + b.high), b.high * (1 - 1e-9)):
            assert single_mode_branch(w, fuel) == b
    assert single_mode_branch(w, branches[2].high * (1 + 1e-9)).key == (3,)


def test_one_mode_budget_takes_the_top_of_a_lower_branch_when_faster():
    """w = 1 rad/s, 100 m at 1 m/s^2, cap 13 s. The cap is on branch n = 1 (U/4 > T/2):
    200/13 + 3 pi + 13/4 = 28.06 s. The top of branch 0, U = 2 T = 4 pi, has the two pulses
    touching (one pulse of width T): 200/(4 pi) + 2 pi = 22.20 s."""
    exact = closed_form_single_mode(1.0, 13.0, 1.0, 100.0)
    assert exact.multiples == (1,)
    assert exact.command.duration == pytest.approx(200 / 13 + 3 * math.pi + 13 / 4)
    best = closed_form_single_mode(1.0, 13.0, 1.0, 100.0, budget=True)
    assert best.multiples == (0,)
    assert best.fuel == pytest.approx(4 * math.pi, rel=1e-12)
    t9 = 200 / (4 * math.pi)
    assert best.command.switch_times == pytest.approx((0.0, 2 * math.pi, t9, t9 + 2 * math.pi))
    assert best.command.levels == (1, 0, -1, 0)
    assert best.command.distance == pytest.approx(100.0, rel=1e-12)
    assert float(residual(best.command, 1.0)) < 1e-9
    mirrored = closed_form_single_mode(1.0, 13.0, 1.0, -100.0, budget=True)
    assert mirrored.command.levels == (-1, 0, 1, 0)


@pytest.mark.parametrize("cap", [0.5, 3.0, 12.0])
def test_one_mode_budget_below_the_first_branch_top_uses_the_cap(cap):
    best = closed_form_single_mode(1.0, cap, 1.0, 100.0, budget=True)
    exact = closed_form_single_mode(1.0, cap, 1.0, 100.0)
    assert best.fuel == cap and best.multiples == (0,)
    assert best.command == exact.command


def test_one_mode_budget_never_slower_than_an_exact_fuel_below_the_cap():
    w, alpha, distance, cap = 2.0, 0.8, 60.0, 14.0
    best = closed_form_single_mode(w, cap, alpha, distance, budget=True)
    assert best.fuel <= cap
    for fuel in [cap * k / 200 for k in range(1, 201)]:
        try:
            exact = closed_form_single_mode(w, fuel, alpha, distance)
        except PlanError:
            continue
        assert best.command.duration <= exact.command.duration * (1 + 1e-12)


@pytest.mark.parametrize(("w", "alpha", "distance", "fuel"),
                         [(2.0, 1.0, 100.0, 19.0), (3.0, 0.5, 40.0, 17.0), (0.5, 2.0, 8.0, 3.9)])
def test_one_mode_too_much_fuel_states_a_limit_that_works(w, alpha, distance, fuel):
    with pytest.raises(PlanError) as refused:
        closed_form_single_mode(w, fuel, alpha, distance)
    assert refused.value.key == "fuel"
    limit, just_under = stated_limit(refused.value)
    works = limit * (1 - 1e-6) if just_under else limit
    closed_form_single_mode(w, works, alpha, distance)
    with pytest.raises(PlanError):
        closed_form_single_mode(w, limit * 1.001, alpha, distance)
