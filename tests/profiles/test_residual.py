"""Residual vibration V(w), sensitivity curves and the 5 % insensitivity (its band edges,
the bound V <= w U used below w = level / U only)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose
from scipy.integrate import solve_ivp

from cfstream.profiles.bang_coast_bang import bang_coast_bang
from cfstream.profiles.closed_form import closed_form_single_mode, closed_form_two_mode
from cfstream.profiles.onoff import OnOffCommand
from cfstream.profiles.planner import MoveRequest, plan
from cfstream.profiles.residual import (
    TOLERANCE,
    _mirror,
    coast_bound,
    insensitivity,
    magnitudes,
    residual,
    residual_many,
    residual_on_grid,
    sensitivity_curve,
)

W1 = math.sqrt(2.0)
W2 = 4.4 * W1


def paper_command(fuel: float = 3.0) -> OnOffCommand:
    return closed_form_two_mode(W1, W2, fuel, 0.5, 20.0).command


def test_a_unit_step_leaves_unit_vibration_and_the_whole_command_counts():
    step = OnOffCommand((0.0, 1e9), (1, 0), 1.0)  # a step, ended long after
    assert residual(step, np.array([1e-9 * math.pi]))[0] == pytest.approx(2.0)
    assert float(residual(step, 2.0 * math.pi * 1e-9)) < 1e-9
    # A command accelerating without vibration but stopping abruptly: V counts the stop.
    c = OnOffCommand((0.0, 1.0, 2.0, 3.0), (1, 0, -1, 0), 1.0)
    amplitudes, times = c.steps()
    w = 2.5
    expected = abs(sum(a * np.exp(1j * w * t) for a, t in zip(amplitudes, times, strict=True)))
    assert float(residual(c, w)) == pytest.approx(expected, rel=1e-14)


def simulated_vibration(c: OnOffCommand, w: float) -> float:
    """Amplitude a mode q'' = w^2 (u - q) is left with after the command u(t) (the levels),
    integrated numerically segment by segment (scipy); a unit step leaves amplitude 1."""
    state = np.zeros(2)
    for start, end, level in zip(c.switch_times, c.switch_times[1:], c.levels, strict=False):
        rhs = lambda _t, y, u=level: [y[1], w * w * (u - y[0])]  # noqa: E731
        state = solve_ivp(rhs, (start, end), state, method="DOP853", rtol=1e-12,
                          atol=1e-13).y[:, -1]
    return float(math.hypot(state[0], state[1] / w))


def test_residual_is_the_vibration_a_mode_is_left_with():
    c = paper_command()
    for w in (0.9, W1, 3.3, W2):
        assert simulated_vibration(c, w) == pytest.approx(float(residual(c, w)), abs=1e-8)


@settings(max_examples=40, deadline=None)
@given(first=st.floats(0.01, 5.0), step=st.floats(1e-4, 0.1), count=st.integers(1, 3000),
       fuel=st.floats(0.5, 5.0))
def test_grid_evaluation_equals_the_direct_sum(first, step, count, fuel):
    c = paper_command(fuel)
    w = first + step * np.arange(count)
    # Both evaluate the same terms A_i exp(j w t_i); they differ only in how the phase w t_i
    # is rounded (direct: (first + k step) t_i; grid: (first + j step) t_i plus (b B step) t_i,
    # two exponentials multiplied), each rounding off by about eps |w t_i|. So term i may
    # differ by a few eps |A_i| (1 + w t_i), and the sums by the total over the terms: the
    # tolerance is relative to the magnitudes summed, not absolute (a fixed 1e-11 was beaten
    # by 3.1e-11 at w ~ 300 rad/s on a 46 s command). 8 eps covers the few roundings; 600
    # random cases of this test's ranges reached 1.1 eps.
    amplitudes, times = c.steps()
    summed = (np.abs(amplitudes) * (1.0 + np.multiply.outer(w, np.abs(times)))).sum(axis=1)
    difference = np.abs(residual_on_grid(c, first, step, count) - residual(c, w))
    assert np.all(difference <= 8.0 * np.finfo(float).eps * summed)


def test_sensitivity_curve_is_normalized_and_zero_at_the_design_modes():
    c = paper_command()
    for w0 in (W1, W2):
        ratios, v = sensitivity_curve(c, w0, (0.5, 1.5), 10_001)
        assert ratios[0] == 0.5 and ratios[-1] == 1.5 and len(v) == 10_001
        assert v[5000] < 1e-9  # ratio 1
        assert_allclose(v, residual(c, ratios * w0), atol=1e-11)


def brute_force_insensitivity(c: OnOffCommand, w0: float) -> float:
    ratios = np.linspace(1e-4, 3.0, 600_001)
    ok = residual_on_grid(c, ratios[0] * w0, (ratios[1] - ratios[0]) * w0, len(ratios)) <= 0.05
    centre = int(np.searchsorted(ratios, 1.0))
    low = centre - int(np.argmin(ok[centre::-1])) + 1
    high = centre + int(np.argmin(ok[centre:])) - 1
    return ratios[high] - ratios[low]


@pytest.mark.parametrize("profile", ["multi-mode", "zvd", "ei"])
def test_insensitivity_matches_a_dense_scan(profile):
    # A simple zero at each mode (multi-mode), a double one (ZVD x ZVD) and EI's wide band.
    c = plan(profile, MoveRequest(20.0, 0.5, (W1, W2), fuel=3.0)).command
    for w0 in (W1, W2):
        assert insensitivity(c, w0) == pytest.approx(brute_force_insensitivity(c, w0), abs=2e-5)


def test_insensitivity_matches_a_dense_scan_without_a_coast():
    # At the feasibility limit t9 = t8: the last accelerating pulse runs into the first
    # decelerating one, so there is no separate acceleration phase to bound V by.
    fuel = 8.640263795582609  # the largest fuel for the paper's case, x_d = 20
    c = closed_form_two_mode(W1, W2, fuel, 0.5, 20.0).command
    assert len(c.steps()[1]) % 2 == 1  # the two pulses merged
    for w0 in (W1, W2):
        assert insensitivity(c, w0) == pytest.approx(brute_force_insensitivity(c, w0), abs=2e-5)


def test_insensitivity_is_normalized_by_the_mode_frequency():
    # Scaling time by s scales every frequency by 1/s: the normalized width is unchanged.
    c = paper_command()
    s = 3.0
    slower = OnOffCommand(tuple(s * t for t in c.switch_times), c.levels, c.alpha)
    for w0 in (W1, W2):
        assert insensitivity(slower, w0 / s) == pytest.approx(insensitivity(c, w0), rel=1e-9)


def test_no_insensitivity_where_the_command_vibrates():
    c = paper_command()
    assert insensitivity(c, 0.8 * W2) == 0.0


@settings(max_examples=30, deadline=None)
@given(w0=st.floats(0.1, 10.0), fuel=st.floats(1e-2, 0.5), ratio=st.floats(1.5, 5.0))
def test_residual_never_exceeds_frequency_times_fuel(w0, fuel, ratio):
    # The bound insensitivity relies on: each on-segment of width h adds at most w h to V.
    c = closed_form_two_mode(w0, ratio * w0, fuel, 1.0, 100.0).command
    w = np.linspace(0.0, 20.0 * w0, 2001)
    rounding = 4.0 * len(c.switch_times) * np.finfo(float).eps * (1.0 + w * c.duration)
    assert np.all(residual(c, w) <= w * c.fuel * (1 + 1e-12) + rounding)


def test_a_command_below_the_level_everywhere_has_the_whole_band():
    # U = 1e-3 s: V <= w U <= 0.05 up to 50 rad/s, beyond 11 w0 for w0 = 1 and 4.4. Without
    # the bound the scan would walk 11 w0 in steps of 0.25 / duration (duration 8e4 s).
    c = closed_form_two_mode(1.0, 4.4, 1e-3, 0.5, 20.0).command
    assert c.duration > 5e4
    assert insensitivity(c, 1.0) == 11.0 and insensitivity(c, 4.4) == 11.0


def envelope_band(c: OnOffCommand, w0: float) -> tuple[float, float]:
    """Edges of the band around w0 where 2 |S(w)| <= 0.05, S the acceleration phase's step
    transform, by a dense scan. The command is that phase and its negative t9 later, so
    V = |S| |1 - exp(j w t9)| <= 2 |S|, with equality within every 2 pi / t9 in w."""
    amplitudes, times = c.steps()
    half = len(times) // 2
    grid = w0 * np.linspace(0.0, 11.0, 220_001)
    s = np.abs(np.exp(1j * np.multiply.outer(grid, times[:half])) @ amplitudes[:half])
    ok = 2.0 * s <= 0.05
    centre = int(np.searchsorted(grid, w0))
    low = centre - int(np.argmin(ok[centre::-1])) + 1 if not ok[0:centre + 1].all() else 0
    high = centre + int(np.argmin(ok[centre:])) - 1
    return grid[low], grid[high]


def test_a_very_long_command_has_the_band_of_its_envelope():
    # 4e7 s of coast, more grid points than the scan allows at V's own resolution: V is
    # scanned from where its bound 2 |S| first exceeds the level, and the band is that of the
    # envelope to within the dense scan's step (5e-5 w0).
    c = closed_form_two_mode(1.0, 4.4, 1.0, 0.5, 1e7).command
    assert c.duration > 4e7
    for w0 in (1.0, 4.4):
        low, high = envelope_band(c, w0)
        assert insensitivity(c, w0) == pytest.approx((high - low) / w0, abs=1e-4)


def test_a_mode_far_below_one_over_the_fuel_has_the_whole_band_at_once():
    # w0 = 1e-300 rad/s: V <= w U stays below 5 % far beyond 11 w0, so there is nothing to
    # scan (a scan in steps of w0 / 100 would never reach 0.05 / U = 0.01 rad/s).
    c = bang_coast_bang(5.0, 0.5, 20.0)
    assert insensitivity(c, 1e-300) == 11.0


# -- found by mutation testing: band edges (near level / U, far off, none), a one-point curve --


def dense_band(c: OnOffCommand, w0: float) -> tuple[float, float]:
    """Edges (/ w0) of the band around w0 where V <= 5 %, by a scan of 0..11 w0 in 1e-5 w0."""
    ratios = np.linspace(0.0, 11.0, 1_100_001)
    ok = residual(c, ratios * w0) <= TOLERANCE
    centre = 100_000
    assert ratios[centre] == 1.0 and ok[centre]
    low = 0 if ok[:centre + 1].all() else centre - int(np.argmin(ok[centre::-1])) + 1
    high = len(ok) - 1 if ok[centre:].all() else centre + int(np.argmin(ok[centre:])) - 1
    return ratios[low], ratios[high]


@pytest.mark.parametrize(("make", "w0"), [
    (lambda: closed_form_single_mode(0.1, 4.0, 0.5, 40.0).command, 0.1),
    (lambda: closed_form_two_mode(0.1, 0.35, 5.0, 0.5, 200.0).command, 0.1),
])
def test_a_low_band_edge_between_level_over_u_and_level_times_u_is_found(make, w0):
    """U = 4 and 5 s, w0 = 0.1 rad/s: the band's low edge (about 0.091 rad/s) lies above
    0.05 / U, where V <= w U <= 0.05 stops being guaranteed, and below 0.05 U."""
    c = make()
    low, high = dense_band(c, w0)
    assert TOLERANCE / c.fuel < low * w0 < TOLERANCE * c.fuel
    assert insensitivity(c, w0) == pytest.approx(high - low, abs=2e-5)


def test_a_one_point_sensitivity_curve_is_the_residual_at_the_span_start():
    c = closed_form_two_mode(1.0, 4.4, 3.0, 0.5, 20.0).command
    ratios, v = sensitivity_curve(c, 2.0, (0.75, 1.5), 1)
    assert ratios.tolist() == [0.75]
    assert v == pytest.approx([float(residual(c, 1.5))], abs=1e-12)


def test_a_band_edge_many_scan_chunks_away_is_found_upward():
    """A doublet (+1 for h, -1 for h): V = 4 sin^2(w h / 2), above 5 % from w h = 0.2241
    on. With w0 = 0.022 / h the scan starts at 0.05 / U = 0.025 / h (below it V <= w U)
    and steps 0.01 w0: the edge is about 900 steps on, past the first chunk of 512."""
    h = 2.0
    c = OnOffCommand((0.0, h, 2 * h), (1, -1, 0), 1.0)
    assert c.steps()[0].tolist() == [1.0, -2.0, 1.0]  # odd: no acceleration envelope
    w0 = 0.022 / h
    edge = 2.0 * np.arcsin(np.sqrt(TOLERANCE) / 2.0) / h
    assert (edge - TOLERANCE / c.fuel) / (0.01 * w0) > 512
    assert insensitivity(c, w0) == pytest.approx(edge / w0, rel=1e-9)
    assert insensitivity(c, w0) == pytest.approx(dense_band(c, w0)[1], abs=2e-5)


def test_a_band_reaching_zero_under_the_envelope_has_no_low_edge():
    """w = (1, 4.4) rad/s, U = 0.1 s: V <= w U <= 5 % below 0.5 rad/s, and from there to
    w0 = 1 the acceleration envelope 2 |S| stays under 3.6 %: no low edge (the envelope scan
    finds none and the low side ends there), the band is [0, high]."""
    c = closed_form_two_mode(1.0, 4.4, 0.1, 0.5, 20.0).command
    low, high = dense_band(c, 1.0)
    assert low == 0.0 and 1.2 < high < 1.4
    assert insensitivity(c, 1.0) == pytest.approx(high, abs=2e-5)


def test_residual_many_is_the_residual_through_the_acceleration_phase():
    """residual_many (V = 2 |S_acc| |sin(w d / 2)|) equals residual for the profiles'
    commands, shaped ones included, and falls back to it for a command of another shape."""
    request = MoveRequest(4.0, 0.678, (1.4515, 2.6065), velocity_limit=0.339)
    w = np.linspace(0.5, 4.0, 701)
    for profile in ("closed-form", "bang-coast-bang", "zvd", "ei2", "si"):
        command = plan(profile, request).command
        np.testing.assert_allclose(residual_many(command, w), residual(command, w),
                                   rtol=1e-9, atol=1e-13)
    odd = OnOffCommand((0.0, 1.0, 2.5), (1, -1, 0), 1.0)  # one pulse: no deceleration phase
    np.testing.assert_array_equal(residual_many(odd, w), residual(odd, w))


@settings(max_examples=300, deadline=None)
@given(st.lists(st.floats(-1.0, 1.0), min_size=1, max_size=30),
       st.lists(st.floats(0.01, 3.0), min_size=1, max_size=30),
       st.sampled_from(["mirrored", "opposite", "as drawn"]), st.booleans(),
       st.floats(0.0, 50.0))
def test_magnitudes_of_mirrored_steps_are_the_direct_sum(a, gaps, shape, odd, start):
    """magnitudes' half-phase sums (steps mirrored with equal or opposite amplitudes) and its
    fallback give |sum_i A_i exp(j w t_i)| to rounding."""
    gaps = (gaps * len(a))[:len(a)]
    left = start + np.cumsum([0.0, *gaps[:-1]])
    centre = left[-1] + gaps[-1]
    a = np.asarray(a)
    if shape == "as drawn":
        amplitudes, times = a, left
    else:
        sign = 1.0 if shape == "mirrored" else -1.0
        middle = [a[0]] if odd and sign > 0.0 else [0.0] if odd else []
        amplitudes = np.array([*a, *middle, *(sign * a[::-1])])
        times = np.array([*left, *([centre] if odd else []), *(2.0 * centre - left[::-1])])
        if np.any(a != 0.0):  # the half-phase sum is the one taken
            assert _mirror(amplitudes, times) == sign
    w = np.linspace(0.0, 40.0, 257)
    direct = np.abs(np.exp(1j * np.multiply.outer(w, times)) @ amplitudes)
    np.testing.assert_allclose(magnitudes(amplitudes, times, w), direct,
                               atol=1e-11 * (1.0 + np.sum(np.abs(amplitudes))))


@settings(max_examples=300, deadline=None)
@given(st.floats(-100.0, 100.0), st.floats(0.0, 4.0))
def test_coast_bound_is_the_largest_sine_within_the_width(phase, width):
    x = np.linspace(phase - width, phase + width, 20001)
    dense = float(np.max(np.abs(np.sin(x))))
    bound = float(coast_bound(np.array([phase]), np.array([width]))[0])
    assert dense - 1e-12 <= bound <= dense + 2e-8  # the dense grid's step: 2 width / 20000


def test_residual_many_takes_an_unsampled_coast_at_its_crest():
    """A grid point whose neighbours are far apart in the coast factor's phase stands for
    plants where that factor reaches 1: residual_many takes |S_acc| there; a finely sampled
    one (below UNSAMPLED) keeps its own value."""
    command = plan("zvd", MoveRequest(19.0, 2.285, (4.75,), velocity_limit=0.21)).command
    w = np.array([4.0, 4.5, 5.0])
    envelope = residual_many(command, w, np.full(3, 10.0))  # half-widths far beyond UNSAMPLED
    _, times = command.steps()
    shift = float(times[len(times) // 2] - times[0])
    np.testing.assert_allclose(envelope * np.abs(np.sin(0.5 * w * shift)),
                               residual_many(command, w), rtol=1e-9, atol=1e-15)
    fine = np.full(3, 0.4 / shift)  # half-widths of 0.2 rad in phase
    np.testing.assert_array_equal(residual_many(command, w, fine), residual_many(command, w))
