"""OnOffCommand: exact evaluation checked against numerical integration (scipy), steps,
pulse merging (its tolerance in both builders), the one-mode closed form (its branches, budget
and limit) and bang-coast-bang (Eq. 15)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose
from profiles_support import fuel_below_bcb_limit, stated_limit
from scipy.integrate import quad

from cfstream.errors import PlanError
from cfstream.profiles.bang_coast_bang import bang_coast_bang
from cfstream.profiles.closed_form import (
    closed_form_single_mode,
    single_mode_branch,
    single_mode_branches,
)
from cfstream.profiles.onoff import MERGE_TOLERANCE, OnOffCommand
from cfstream.profiles.residual import residual


@st.composite
def pulse_commands(draw):
    """Random non-overlapping pulses of either sign, the first at t = 0."""
    count = draw(st.integers(1, 8))
    gaps = draw(st.lists(st.floats(0.0, 3.0), min_size=count, max_size=count))
    widths = draw(st.lists(st.floats(0.05, 2.0), min_size=count, max_size=count))
    signs = draw(st.lists(st.sampled_from([1, -1]), min_size=count, max_size=count))
    starts, t = [], 0.0
    for i, (gap, width) in enumerate(zip(gaps, widths, strict=True)):
        t += 0.0 if i == 0 else gap
        starts.append(t)
        t += width
    return OnOffCommand.from_pulses(starts, widths, signs, draw(st.floats(0.1, 5.0)))


def integrated(command: OnOffCommand, t: float) -> tuple[float, float]:
    """Velocity and position at t by adaptive quadrature of the acceleration:
    v(t) = int_0^t a, x(t) = int_0^t (t - s) a(s) ds (Cauchy's formula for a double integral)."""
    a = lambda s: float(command.acceleration(s))  # noqa: E731
    # One quadrature per stretch between switches: a switch a few ulps before t would
    # otherwise leave quad a sub-interval it warns about (IntegrationWarning). A stretch
    # shorter than 1e-12 of the command adds less than the tolerance, and is left out.
    edges = [0.0, *(s for s in command.switch_times if 0.0 < s < t), t]
    v = x = 0.0
    for low, high in itertools.pairwise(edges):
        if high - low > 1e-12 * command.duration:
            v += quad(a, low, high, limit=200, epsabs=1e-12, epsrel=1e-12)[0]
            x += quad(lambda s: (t - s) * a(s), low, high, limit=200, epsabs=1e-12,
                      epsrel=1e-12)[0]
    return v, x


@settings(max_examples=40, deadline=None)
@given(pulse_commands(), st.lists(st.floats(0.0, 1.2), min_size=1, max_size=3))
def test_exact_evaluation_matches_numerical_integration(command, fractions):
    for fraction in fractions:
        t = fraction * command.duration
        v, x = integrated(command, t)
        scale = command.alpha * command.duration
        assert float(command.velocity(t)) == pytest.approx(v, abs=1e-9 * scale)
        assert float(command.position(t)) == pytest.approx(x, abs=1e-9 * scale * command.duration)


@settings(max_examples=60, deadline=None)
@given(pulse_commands())
def test_steps_rebuild_the_acceleration_and_the_scalars_agree(command):
    amplitudes, times = command.steps()
    assert times[0] == 0.0 and np.all(np.diff(times) > 0)
    probe = np.linspace(0.0, command.duration * 1.1, 257)
    rebuilt = command.alpha * np.array([amplitudes[times <= t].sum() for t in probe])
    assert_allclose(command.acceleration(probe), rebuilt, atol=1e-12)
    on = np.diff(command.switch_times)[np.asarray(command.levels[:-1]) != 0]
    assert command.fuel == pytest.approx(on.sum(), rel=1e-12)
    samples = np.linspace(0.0, command.duration, 2001)
    assert command.peak_velocity >= np.abs(command.velocity(samples)).max() * (1 - 1e-12)
    assert command.distance == pytest.approx(float(command.position(command.duration)))
    assert amplitudes.sum() == 0.0  # back at level 0: V(0) = |sum A_i| = 0


def test_touching_pulses_merge_and_overlapping_ones_are_refused():
    merged = OnOffCommand.from_pulses([0.0, 1.0, 3.0], [1.0, 1.0, 1.0], [1, 1, -1], 2.0)
    assert merged.switch_times == (0.0, 2.0, 3.0, 4.0)
    assert merged.levels == (1, 0, -1, 0)
    with pytest.raises(PlanError, match="overlap"):
        OnOffCommand.from_pulses([0.0, 0.5], [1.0, 1.0], [1, -1], 1.0)
    with pytest.raises(PlanError, match="t = 0"):
        OnOffCommand.from_pulses([1.0], [1.0], [1], 1.0)


@pytest.mark.parametrize(
    ("times", "levels", "alpha"),
    [((0.0,), (0,), 1.0), ((0.0, 1.0), (1, 1), 1.0), ((0.0, 1.0, 1.0), (1, 0, 0), 1.0),
     ((0.5, 1.0), (1, 0), 1.0), ((0.0, 1.0), (2, 0), 1.0), ((0.0, 1.0), (1, 0), 0.0),
     ((0.0, math.inf), (1, 0), 1.0), ((0.0, 1.0), ([1], 0), 1.0)],
)
def test_malformed_commands_are_refused(times, levels, alpha):
    with pytest.raises(PlanError):
        OnOffCommand(times, levels, alpha)


@settings(max_examples=60, deadline=None)
@given(w=st.floats(0.1, 20.0), alpha=st.floats(0.1, 5.0), distance=st.floats(0.5, 100.0),
       data=st.data())
def test_one_mode_command_is_two_pulses_apart_by_an_odd_half_period(w, alpha, distance, data):
    fuel = fuel_below_bcb_limit(data.draw, distance, alpha)
    try:
        cf = closed_form_single_mode(w, fuel, alpha, distance)
    except PlanError:
        return
    (n,) = cf.multiples
    delay = (2 * n + 1) * math.pi / w
    assert delay > fuel / 4.0 and (n == 0 or (2 * n - 1) * math.pi / w <= fuel / 4.0)
    t9 = 2.0 * distance / (alpha * fuel)
    expected = [0.0, fuel / 4, delay, delay + fuel / 4]
    assert_allclose(cf.command.switch_times, expected + [t9 + t for t in expected],
                    rtol=1e-12, atol=1e-12)
    assert float(residual(cf.command, w)) < 1e-9
    assert cf.command.distance == pytest.approx(distance, rel=1e-9)


@settings(max_examples=60, deadline=None)
@given(alpha=st.floats(0.1, 5.0), distance=st.floats(0.5, 100.0), data=st.data())
def test_bang_coast_bang_is_eq15(alpha, distance, data):
    fuel = fuel_below_bcb_limit(data.draw, distance, alpha, low=0.05)
    amplitudes, times = bang_coast_bang(fuel, alpha, distance).steps()
    t3 = 2.0 * distance / (alpha * fuel)  # Eq. (15)
    assert_allclose(amplitudes, [1, -1, -1, 1])
    assert_allclose(times, [0.0, fuel / 2.0, t3, t3 + fuel / 2.0], rtol=1e-14)
    mirrored = bang_coast_bang(fuel, alpha, -distance)
    assert mirrored.distance == pytest.approx(-distance, rel=1e-9)


# -- found by mutation testing: both builders' merging, its tolerance scaled by the command's end


#: Two pulses of each sign, the second of each starting ``gap`` after the first one ends;
#: the last ends at 230 s, so touching means within MERGE_TOLERANCE * 230 s.
STARTS = (0.0, 40.0, 150.0, 190.0)
WIDTH = 40.0
SIGNS = (1, 1, -1, -1)
END = 230.0


def _train(gap: float) -> tuple[list[float], list[float], list[int]]:
    starts = [STARTS[0], STARTS[1] + gap, STARTS[2], STARTS[3] + gap]
    return starts, [WIDTH] * 4, list(SIGNS)


def _build(builder: str, starts, widths, signs) -> OnOffCommand:
    if builder == "pulses":
        return OnOffCommand.from_pulses(starts, widths, signs, 0.5)
    return OnOffCommand.from_pulse_train(starts, widths[0], signs, 0.5)


@pytest.mark.parametrize("builder", ["pulses", "pulse_train"])
def test_a_gap_within_the_tolerance_of_a_long_command_merges(builder):
    """A gap of 0.9 * 1e-12 * 230 s is far more than 1e-12 s, and than 1e-12 times any one
    pulse's start or end but the last: only the command's end makes it a touch."""
    gap = 0.9 * MERGE_TOLERANCE * END
    c = _build(builder, *_train(gap))
    assert c.levels == (1, 0, -1, 0)
    assert c.switch_times == pytest.approx((0.0, 80.0, 150.0, 230.0), abs=1e-9)
    assert c.fuel == pytest.approx(160.0, abs=1e-9)


@pytest.mark.parametrize("builder", ["pulses", "pulse_train"])
def test_a_gap_beyond_the_tolerance_of_a_long_command_is_a_coast(builder):
    gap = 1.5 * MERGE_TOLERANCE * END
    c = _build(builder, *_train(gap))
    assert c.levels == (1, 0, 1, 0, -1, 0, -1, 0)
    assert len(c.switch_times) == 8


@pytest.mark.parametrize("builder", ["pulses", "pulse_train"])
def test_an_overlap_within_the_tolerance_of_a_long_command_merges(builder):
    starts, widths, signs = _train(-0.9 * MERGE_TOLERANCE * END)
    assert _build(builder, starts, widths, signs).levels == (1, 0, -1, 0)
    starts, widths, signs = _train(-1.5 * MERGE_TOLERANCE * END)
    with pytest.raises(PlanError, match="overlap"):
        _build(builder, starts, widths, signs)


@pytest.mark.parametrize("builder", ["pulses", "pulse_train"])
def test_the_tolerance_of_a_short_command_is_that_of_one_second(builder):
    """A 20 ms command: gaps and overlaps of 0.5e-12 s are touches (the floor is 1e-12 s,
    not 1e-12 times the 20 ms), so the four pulses are one bang-bang."""
    gap = 0.5 * MERGE_TOLERANCE
    starts = [0.0, 0.005 + gap, 0.010, 0.015 + gap]  # the third starts gap before the 2nd ends
    c = _build(builder, starts, [0.005] * 4, [1, 1, -1, -1])
    assert c.levels == (1, -1, 0)
    assert c.switch_times == pytest.approx((0.0, 0.010, 0.020), abs=1e-11)


@pytest.mark.parametrize("builder", ["pulses", "pulse_train"])
def test_a_pulse_touching_one_of_the_other_sign_switches_level_there(builder):
    """+1 on [0, 1], -1 on [2, 3], +1 on [3, 4]: the third touches the second, whose sign is
    not its own (though it is the first pulse's): a switch from -1 to +1 at 3, no extension."""
    c = _build(builder, [0.0, 2.0, 3.0], [1.0] * 3, [1, -1, 1])
    assert c.switch_times == (0.0, 1.0, 2.0, 3.0, 4.0)
    assert c.levels == (1, 0, -1, 1, 0)
    assert c.fuel == 3.0


@pytest.mark.parametrize("builder", ["pulses", "pulse_train"])
def test_a_pulse_touching_one_of_its_sign_extends_it_after_a_sign_change(builder):
    """+1 on [0, 1], -1 on [1, 2] and -1 on [2, 3]: one switch to -1 at 1, none at 2."""
    c = _build(builder, [0.0, 1.0, 2.0], [1.0] * 3, [1, -1, -1])
    assert c.switch_times == (0.0, 1.0, 3.0)
    assert c.levels == (1, -1, 0)
    assert c.velocity(3.0) == pytest.approx(-0.5)


# -- found by mutation testing: the one-mode branches, budget policy and fuel limit ------------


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
