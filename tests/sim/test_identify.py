"""The modal fit of cfstream identify: frequencies, damping and gains recovered from records
the crane model itself makes, and the records it refuses."""

from __future__ import annotations

import numpy as np
import pytest
from identify_support import OWN, PERIOD, record

from cfstream.errors import InputError
from cfstream.sim.crane import CraneParams, crane_linear_model, crane_modes
from cfstream.sim.identify import identify_modes


@pytest.mark.parametrize("params", [CraneParams(damping_ratio=0.02),
                                    CraneParams(6.0, 1.5, 200.0, 0.0, damping_ratio=0.01)],
                         ids=["paper", "empty-hook"])
def test_a_noise_free_record_gives_the_model_back(params):
    t, x, v, y = record(params)
    fit = identify_modes(t, x, y, velocity=v)
    np.testing.assert_allclose(fit.modes, crane_modes(params), rtol=1e-4)
    np.testing.assert_allclose(fit.damping_ratios, params.damping_ratio, rtol=1e-2)
    # the gains are the model's hook gains (sim.modal's unit-gain modes)
    np.testing.assert_allclose(fit.gains, crane_linear_model(params).deflection_gains,
                               rtol=1e-3)
    # what is left is the drive's partial periods (the velocity not linear inside them)
    assert fit.fit_rms < 2e-4 * np.max(np.abs(y)) and fit.fit_percent > 99.9


def test_noise_shows_in_the_uncertainty_and_the_truth_lies_within_it():
    params = CraneParams(damping_ratio=0.02)
    t, x, _v, y = record(params, nonlinear=True)
    noisy = y + np.random.default_rng(3).normal(0.0, 1e-3, y.size)
    fit = identify_modes(t, x, noisy, 2)  # no velocity: the position's central difference
    true = np.array(crane_modes(params))
    sigma = np.array(fit.uncertainty["modes"])
    assert np.all(sigma > 0)
    # the uncertainty covers the error, the nonlinear plant's amplitude dependence included
    assert np.all(np.abs(np.array(fit.modes) - true) < 3 * sigma)
    assert fit.notes == ()  # both modes known well enough for planning
    assert abs(fit.fit_rms - 1e-3) < 2e-4  # what is left is the noise


def test_a_mode_not_excited_is_refused():
    params = CraneParams(6.0, 1.5, 200.0, 0.0)  # one mode only
    t, x, v, y = record(params)
    with pytest.raises(InputError, match="not excited"):
        identify_modes(t, x, y + np.random.default_rng(0).normal(0, 1e-3, y.size), 2,
                       velocity=v)


def test_a_record_too_short_to_separate_the_modes_is_refused():
    t, x, v, y = record(CraneParams(), seconds=10.0)
    with pytest.raises(InputError, match="too short"):
        identify_modes(t, x, y, 2, velocity=v)


def test_a_record_without_swing_is_refused():
    t = np.arange(200) * PERIOD
    with pytest.raises(InputError, match="no mode"):
        identify_modes(t, np.zeros_like(t), np.zeros_like(t))


def test_a_mode_the_test_move_leaves_still_is_named_with_the_move_that_swings_it():
    """The own crane's 0.5 m bang-coast-bang accelerates 1.12 s, nearly a period of its
    second mode (1.20 s): that mode is barely left swinging, its frequency known to about
    0.6 % (the Cramér-Rao bound of the record, whatever the fit), and identify says so, with
    the cap a pi / w_2 = 0.24 m/s; capped so, the same move gives it to 0.1 %."""
    noise = np.random.default_rng(0).normal(0.0, 1e-3, round(60.0 / PERIOD))
    true = np.array(crane_modes(OWN))
    t, x, v, y = record(OWN, 60.0, nonlinear=True)
    fit = identify_modes(t, x, y + noise, 2, velocity=v)
    sigma = np.array(fit.uncertainty["modes"])
    assert sigma[1] > 3e-3 * true[1]
    assert np.all(np.abs(np.array(fit.modes) - true) < 3 * sigma)
    assert len(fit.notes) == 1 and fit.notes[0].startswith("mode 2 ")
    assert "0.24 m/s" in fit.notes[0] and "--excite" in fit.notes[0]
    t, x, v, y = record(OWN, 60.0, nonlinear=True, velocity_limit=0.4 * np.pi / true[1])
    fit = identify_modes(t, x, y + noise, 2, velocity=v)
    assert fit.notes == ()
    np.testing.assert_allclose(fit.modes, true, rtol=1e-3)
    np.testing.assert_allclose(fit.damping_ratios, 0.02, rtol=0.1)


def test_a_record_that_starts_swinging_is_not_taken_to_start_at_rest():
    params = CraneParams(damping_ratio=0.02)
    noise = np.random.default_rng(1).normal(0.0, 1e-3, round(40.0 / PERIOD))
    t, x, v, y = record(params, swinging=0.05)
    fit = identify_modes(t, x, y + noise, 2, velocity=v)
    assert not any("rest" in a for a in fit.assumed)
    np.testing.assert_allclose(fit.modes, crane_modes(params), rtol=1e-3)
    t, x, v, y = record(params)  # from rest, the same noise: the constraint is kept
    assert any("rest" in a for a in identify_modes(t, x, y + noise, 2, velocity=v).assumed)
