"""The seed's two-mode closed form (Eqs. 3-14), its fuel branches and their ranges, policies
and limits."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose
from profiles_support import fuel_below_bcb_limit, stated_limit, switch_rounding

from cfstream.errors import PlanError
from cfstream.profiles import branches
from cfstream.profiles.closed_form import (
    TWO_MODE_WIDTH,
    closed_form_two_mode,
    fastest_two_mode,
    two_mode_branch,
    two_mode_command,
    two_mode_fuel_range,
    two_mode_multiples,
)
from cfstream.profiles.onoff import MERGE_TOLERANCE
from cfstream.profiles.pulse_train import assemble, odd_multiple_delay
from cfstream.profiles.residual import residual

W1 = math.sqrt(2.0)
W2 = 4.4 * W1
T2 = 2.0 * math.pi / W2


def eq8_eq14(w1: float, w2: float, fuel: float, alpha: float, distance: float):
    """Switch times and levels written out from Eqs. (3)-(8), (13), (14), m and n by search."""
    big_t1, big_t2 = 2.0 * math.pi / w1, 2.0 * math.pi / w2
    tau = fuel / 8.0
    m = next(m for m in range(10_000) if (2 * m + 1) * big_t2 / 2.0 > tau)  # Eq. (6): t2 < t3
    t3 = (2 * m + 1) * big_t2 / 2.0  # Eq. (3)
    n = next(n for n in range(10_000) if (2 * n + 1) * big_t1 / 2.0 > t3 + tau)  # t4 < t5
    t5 = (2 * n + 1) * big_t1 / 2.0  # Eq. (4)
    t7 = t5 + t3  # Eq. (5)
    accelerating = [0.0, tau, t3, t3 + tau, t5, t5 + tau, t7, t7 + tau]  # Eq. (8)
    t9 = 2.0 * abs(distance) / (alpha * fuel)  # Eq. (13)
    times = accelerating + [t9 + t for t in accelerating]  # Eq. (14)
    sign = 1 if distance > 0 else -1
    levels = [sign, 0] * 4 + [-sign, 0] * 4
    return (m, n), times, levels


@st.composite
def two_mode_moves(draw):
    w1 = draw(st.floats(0.1, 20.0))
    ratio = draw(st.floats(1.05, 10.0))
    alpha = draw(st.floats(0.1, 5.0))
    distance = draw(st.floats(0.5, 100.0)) * draw(st.sampled_from([1.0, -1.0]))
    return w1, w1 * ratio, fuel_below_bcb_limit(draw, distance, alpha), alpha, distance


@settings(max_examples=150, deadline=None)
@given(two_mode_moves())
def test_exact_command_is_eq8_eq14_cancels_both_modes_and_moves_x_d(move):
    w1, w2, fuel, alpha, distance = move
    try:
        cf = closed_form_two_mode(w1, w2, fuel, alpha, distance)
    except PlanError:
        _, times, _ = eq8_eq14(w1, w2, fuel, alpha, distance)
        assert times[8] < times[7]  # refused only when t9 < t8
        return
    c = cf.command
    multiples, times, levels = eq8_eq14(w1, w2, fuel, alpha, distance)
    assert cf.multiples == multiples
    assert c.levels == tuple(levels)
    assert_allclose(c.switch_times, times, rtol=1e-12, atol=1e-12)
    assert np.all(np.diff(c.switch_times) > 0)  # no overlapping or touching pulses
    assert np.max(residual(c, [w1, w2])) < 1e-9
    assert abs(c.final_velocity) <= 1e-9 * c.peak_velocity
    assert c.distance == pytest.approx(distance, rel=1e-9)
    assert c.fuel == pytest.approx(fuel, rel=1e-12, abs=switch_rounding(c))
    assert c.peak_velocity == pytest.approx(alpha * fuel / 2.0, rel=1e-12)


@settings(max_examples=60, deadline=None)
@given(two_mode_moves())
def test_budget_is_never_slower_than_any_exact_fuel_up_to_the_cap(move):
    w1, w2, cap, alpha, distance = move
    best = fastest_two_mode(w1, w2, cap, alpha, distance)
    c = best.command
    assert best.fuel <= cap
    assert c.fuel == pytest.approx(best.fuel, rel=1e-12, abs=switch_rounding(c))
    assert np.max(residual(c, [w1, w2])) < 1e-9
    assert c.distance == pytest.approx(distance, rel=1e-9)
    for fuel in np.linspace(cap / 40.0, cap, 25):
        try:
            exact = closed_form_two_mode(w1, w2, fuel, alpha, distance)
        except PlanError:
            continue
        assert c.duration <= exact.command.duration * (1 + 1e-12)


@settings(max_examples=60, deadline=None)
@given(w1=st.floats(0.1, 20.0), ratio=st.floats(1.05, 10.0), alpha=st.floats(0.1, 5.0),
       distance=st.floats(0.5, 100.0), excess=st.floats(1.0, 1.5))
def test_too_much_fuel_is_refused_with_a_limit_that_works(w1, ratio, alpha, distance, excess):
    fuel = excess * 2.0 * math.sqrt(distance / alpha)  # at or beyond the BCB limit: refused
    with pytest.raises(PlanError) as refused:
        closed_form_two_mode(w1, w1 * ratio, fuel, alpha, distance)
    assert refused.value.key == "fuel"
    limit, just_under = stated_limit(refused.value)
    works = limit * (1 - 1e-6) if just_under else limit
    closed_form_two_mode(w1, w1 * ratio, works, alpha, distance)
    for above in (1.0001, 1.01):  # a slightly larger fuel is refused
        with pytest.raises(PlanError):
            closed_form_two_mode(w1, w1 * ratio, limit * above, alpha, distance)


def test_fig5_t3_jumps_to_one_and_a_half_t2_when_u_over_8_reaches_t2_over_2():
    for fuel in np.linspace(0.1, 4.0 * T2 * (1 - 1e-9), 30):  # U/8 < T2/2
        cf = closed_form_two_mode(W1, W2, fuel, 0.5, 20.0)
        assert cf.multiples[0] == 0
        assert cf.command.switch_times[2] == pytest.approx(T2 / 2.0, rel=1e-12)
    for fuel in (4.0 * T2, 4.0 * T2 * (1 + 1e-9), 5.0):  # U/8 = T2/2 and beyond
        cf = closed_form_two_mode(W1, W2, fuel, 0.5, 20.0)
        assert cf.multiples[0] == 1
        assert cf.command.switch_times[2] == pytest.approx(1.5 * T2, rel=1e-12)


def test_fig5_the_jump_lengthens_the_move():
    just_below = closed_form_two_mode(W1, W2, 4.0 * T2 * (1 - 1e-9), 0.5, 20.0)
    at_jump = closed_form_two_mode(W1, W2, 4.0 * T2, 0.5, 20.0)
    assert at_jump.command.duration > just_below.command.duration + 0.9 * T2


def test_issue_case_more_fuel_is_slower_and_budget_keeps_the_faster():
    durations = [closed_form_two_mode(W1, W2, u, 0.5, 20.0).command.duration for u in (5, 6)]
    assert_allclose(durations, [20.36, 22.26], atol=0.005)
    budget = fastest_two_mode(W1, W2, 6.0, 0.5, 20.0)
    assert budget.command.duration <= durations[0]
    assert budget.fuel <= 6.0


def test_modes_are_sorted_and_bad_modes_refused():
    a = closed_form_two_mode(W2, W1, 5.0, 0.5, 20.0)
    b = closed_form_two_mode(W1, W2, 5.0, 0.5, 20.0)
    assert a.command == b.command and a.modes == (W1, W2)
    for w1, w2 in ((1.0, 1.0), (0.0, 2.0), (-1.0, 2.0), (math.nan, 2.0)):
        with pytest.raises(PlanError, match="modes"):
            closed_form_two_mode(w1, w2, 1.0, 1.0, 10.0)


def test_the_largest_fuel_is_found_across_half_a_million_branches():
    # w2 = 1e4 rad/s: a branch every 8 T2 = 5e-3 s of fuel, over 5e5 of them below the limit
    # (bisection over the branches, not a walk).
    w1, w2, alpha, distance = 1.0, 1e4, 0.5, 1e6
    with pytest.raises(PlanError) as refused:
        closed_form_two_mode(w1, w2, 1e9, alpha, distance)
    limit, just_under = stated_limit(refused.value)
    assert limit > 5e5 * 8.0 * 2.0 * math.pi / w2
    works = closed_form_two_mode(w1, w2, limit * (1 - 1e-6) if just_under else limit, alpha,
                                 distance)
    assert works.command.distance == pytest.approx(distance, rel=1e-9)
    with pytest.raises(PlanError):
        closed_form_two_mode(w1, w2, limit * 1.0001, alpha, distance)


def test_a_budget_over_too_many_branches_is_refused_naming_the_fuel(monkeypatch):
    # w2 = 1e4 rad/s: a branch every 8 T2 = 5e-3 s of fuel, a thousand below a 5 s cap.
    monkeypatch.setattr(branches, "MAX_BRANCHES", 100)
    with pytest.raises(PlanError, match="exactly") as refused:
        fastest_two_mode(1.0, 1e4, 5.0, 0.5, 20.0)
    assert refused.value.key == "fuel"


@pytest.mark.parametrize(("fuel", "distance", "key"),
                         [(1e150, 1e300, "modes"), (1e300, 20.0, "fuel")])
def test_a_mode_too_fast_to_count_its_half_periods_is_refused(fuel, distance, key):
    # w2 = 1e300 rad/s: (U/8) / (T2/2) overflows for U = 1e150 s (a move of 1e300 allows
    # up to 2 sqrt(x_d / alpha) = 2.8e150 s); U = 1e300 s for 20 is beyond any command and
    # refused as too much fuel before its multiples are sought.
    with pytest.raises(PlanError) as refused:
        closed_form_two_mode(1.0, 1e300, fuel, 0.5, distance)
    assert refused.value.key == key


# -- the written-out switch times (two_mode_command) against the general pulse train -----------


def _both_ways(delays, fuel, alpha, distance):
    """two_mode_command and assemble on the same arguments: their commands, or the refusal."""
    built = []
    for build in (two_mode_command, lambda *a: assemble(*a[:1], TWO_MODE_WIDTH, *a[1:])):
        try:
            built.append(build(delays, fuel, alpha, distance))
        except PlanError as exc:
            built.append(str(exc))
    return built


@settings(max_examples=300, deadline=None)
@given(two_mode_moves())
def test_the_written_out_switch_times_are_the_pulse_trains_to_the_last_bit(move):
    w1, w2, fuel, alpha, distance = move
    m, n = two_mode_multiples(w1, w2, fuel)
    delays = (odd_multiple_delay(w2, m), odd_multiple_delay(w1, n))
    written, general = _both_ways(delays, fuel, alpha, distance)
    assert written == general  # same switch times (==, not approx), levels, alpha; or refusal


@pytest.mark.parametrize("where", ["t2 = t3", "t4 = t5", "t8 = t9"])
@pytest.mark.parametrize("gap", [-0.5, 0.0, 0.5, 1.5, 3.0, 10.0])
def test_pulses_at_or_near_touching_merge_as_the_pulse_train_merges_them(where, gap):
    """A gap of ``gap`` merge tolerances between two pulses: within one they merge (fewer
    than 16 switches), beyond it they stay apart; below two the written-out path hands the
    move to assemble, above it builds it itself; either way both give the same command."""
    fuel, alpha = 4.0, 0.5
    tau = fuel / 8.0
    t3, t5, coast = tau + 1.0, 2 * tau + 3.0, 5.0  # coast: t9 - t8
    end = 2 * (t3 + t5 + tau) + coast  # before the gap is set: close enough for the tolerance
    gap_s = gap * MERGE_TOLERANCE * end
    if where == "t2 = t3":
        t3 = tau + gap_s
        end = 2 * (t3 + t5 + tau) + coast
    elif where == "t4 = t5":
        t5 = t3 + tau + gap_s
        end = 2 * (t3 + t5 + tau) + coast
    else:
        coast = gap_s
    distance = alpha * fuel * (t3 + t5 + tau + coast) / 2.0  # t9 = t8 + coast
    written, general = _both_ways((t3, t5), fuel, alpha, distance)
    assert written == general
    assert (len(written.switch_times) == 16) == (gap > 1.0)


def test_a_refused_move_is_refused_by_the_written_out_path_as_by_the_pulse_train():
    too_short = _both_ways((1.0, 3.0), 1e-12, 1.0, 1e6)  # pulses 1e-9 of a 1e16 s command
    overflow = _both_ways((1.0, 3.0), 1e-300, 1e-300, 1e300)  # t9 overflows
    for written, general in (too_short, overflow):
        assert isinstance(written, str) and written == general
    assert "fuel" in too_short[0] and "distance" in overflow[0]


# -- found by mutation testing: each branch's fuel range, its m- and n-term lower ends ---------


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
