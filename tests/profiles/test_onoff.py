"""OnOffCommand: exact evaluation checked against numerical integration (scipy), steps,
pulse merging, the one-mode closed form and bang-coast-bang (Eq. 15)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from cfstream.profiles.bang_coast_bang import bang_coast_bang
from cfstream.profiles.closed_form import closed_form_single_mode
from cfstream.profiles.onoff import OnOffCommand
from cfstream.profiles.residual import residual
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose
from profiles_support import fuel_below_bcb_limit
from scipy.integrate import quad

from cfstream.errors import PlanError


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
