"""The modal fit of cfstream identify: frequencies, damping and gains recovered from records
the crane model itself makes, and the records it refuses."""

from __future__ import annotations

import numpy as np
import pytest

from cfstream.errors import InputError
from cfstream.profiles.planner import MoveRequest, plan
from cfstream.profiles.sampler import setpoints
from cfstream.sim.crane import CraneParams, crane_linear_model, crane_modes
from cfstream.sim.drive_model import DriveModel
from cfstream.sim.identify import identify_modes
from cfstream.sim.stepper import CraneStepper

PERIOD = 0.035


def record(params: CraneParams, seconds: float = 40.0, distance: float = 0.5,
           nonlinear: bool = False) -> tuple[np.ndarray, ...]:
    """(t, position, velocity, sway) of a bang-coast-bang test move and the free swing."""
    held = setpoints(plan("bang-coast-bang", MoveRequest(distance, 0.4, (),
                                                         velocity_limit=0.5)).command, PERIOD)
    count = round(seconds / PERIOD)
    held = np.concatenate([held, np.zeros(max(0, count - held.size))])[:count]
    stepper = CraneStepper(params, DriveModel(accel_limit=0.4), nonlinear=nonlinear)
    rows = []
    for v in held:
        rows.append(stepper.state())
        stepper.advance(float(v), PERIOD)
    x, v, y = (np.array(c) for c in zip(*rows, strict=True))
    return np.arange(count) * PERIOD, x, v, y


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
    assert np.all(np.abs(np.array(fit.modes) - true) < 5 * sigma + 2e-4 * true)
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
