"""Evaluation measures: residual from the modal state against a long simulated window,
analytic V(w) against simulation, durations and position errors behind the drive model."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from cfstream.errors import ModelError
from cfstream.profiles.planner import MoveRequest, plan
from cfstream.profiles.residual import TOLERANCE, residual
from cfstream.profiles.sampler import setpoints
from cfstream.sim import metrics
from cfstream.sim.crane import CraneParams, crane_linear_model, crane_modes
from cfstream.sim.drive_model import DriveModel
from cfstream.sim.metrics import (
    final_position_error,
    insensitivity_per_mode,
    max_deflection,
    move_duration,
    normalized_residual,
    residual_vibration,
    sampling_effect,
)
from cfstream.sim.modal import ModalModel
from cfstream.sim.simulate import command_input, setpoint_input, simulate

MODEL = crane_linear_model(CraneParams())
MODES = crane_modes(CraneParams())


def _plan(profile, distance=4.0):
    return plan(profile, MoveRequest(distance, 0.678, MODES, velocity_limit=0.339)).command


def test_residual_is_the_envelope_the_free_swing_reaches():
    command = _plan("bang-coast-bang")
    amplitude = residual_vibration(MODEL, command_input(command))[0]
    t = np.linspace(command.duration, command.duration + 600.0, 200_000)
    swing = np.abs(simulate(MODEL, command_input(command), t).deflection[0])
    assert swing.max() <= amplitude * (1 + 1e-12)
    assert swing.max() > 0.99 * amplitude  # two incommensurate modes come close to in phase


def test_simulated_v_matches_the_analytic_v():
    for profile in ("closed-form", "bang-coast-bang"):
        command = _plan(profile)
        w = np.array([0.8, 1.2, MODES[0], 2.0, MODES[1], 3.5])
        assert_allclose(normalized_residual(command, w), residual(command, w), atol=1e-12)


def test_insensitivity_band_edges_sit_at_five_percent_by_simulation():
    command = _plan("closed-form")
    widths = insensitivity_per_mode(command, MODES)
    assert all(0.0 < width < 1.0 for width in widths)
    assert insensitivity_per_mode(_plan("bang-coast-bang"), MODES) == (0.0, 0.0)
    for w0, width in zip(MODES, widths, strict=True):
        grid = w0 * np.linspace(1 - 2 * width, 1 + 2 * width, 4001)
        inside = normalized_residual(command, grid) <= TOLERANCE
        # The contiguous band around w0 where simulation says V <= 5 % has the same width.
        centre = len(grid) // 2
        low = centre - np.argmin(inside[centre::-1])
        high = centre + np.argmin(inside[centre:])
        assert (grid[high - 1] - grid[low + 1]) / w0 == pytest.approx(width, abs=1.1e-3 * width
                                                                        + 2e-3 * width)


def test_duration_and_position_error_behind_an_ideal_drive():
    command = _plan("closed-form")
    v = setpoints(command, 0.035, "start")
    inputs = setpoint_input(v, 0.035, DriveModel(0.678))
    # Point samples delay the command by one period; the drive ramps within it.
    assert move_duration(inputs)[0] == pytest.approx(command.duration + 0.035, abs=0.035)
    assert_allclose(final_position_error(inputs, 4.0), np.sum(v) * 0.035 - 4.0, atol=1e-3)


def test_lagging_drive_rest_position_includes_the_tail():
    command = _plan("bang-coast-bang")
    inputs = setpoint_input(setpoints(command, 0.035, "mean"), 0.035, DriveModel(0.678, 0.3))
    far = simulate(MODEL, inputs, np.array([200.0])).position[0, 0]
    assert_allclose(final_position_error(inputs, 4.0)[0], far - 4.0, atol=1e-12)


def test_max_deflection_matches_a_dense_search():
    command = _plan("bang-coast-bang")
    t = np.linspace(0.0, command.duration, 400_001)
    dense = np.max(np.abs(simulate(MODEL, command_input(command), t).deflection))
    assert_allclose(max_deflection(MODEL, command_input(command)), dense, rtol=2e-4)


def test_sampling_costs_the_closed_form_little_and_the_mean_least():
    effect = sampling_effect(MODEL, DriveModel(0.678), _plan("closed-form"), 0.035, setpoints,
                             ("start", "end", "mean"))
    assert effect.continuous < 1e-12
    assert effect.sampled["mean"] < effect.sampled["start"] / 10 < 1e-4
    assert effect.sampled["start"] == pytest.approx(effect.sampled["end"], rel=1e-9)


def test_max_deflection_in_time_chunks_is_the_same_as_in_one(monkeypatch):
    # Long moves are sampled CHUNK_SAMPLES times at a time; the chunk boundaries change
    # nothing (7 samples a chunk against one chunk for the whole batch).
    commands = [_plan(p, d) for p in ("closed-form", "bang-coast-bang") for d in (0.5, 4.0)]
    inputs = setpoint_input([setpoints(c, 0.035) for c in commands], 0.035,
                            DriveModel(1.0, lag=0.1))
    monkeypatch.setattr(metrics, "CHUNK_SAMPLES", 10**9)
    whole = max_deflection(MODEL, inputs)
    monkeypatch.setattr(metrics, "CHUNK_SAMPLES", 7)
    assert np.array_equal(max_deflection(MODEL, inputs), whole)
    assert np.all(whole > 0.01)


def test_too_many_samples_for_max_deflection_are_refused_naming_the_modes():
    fast = ModalModel((1.0, 1e6), 0.0, (1.0, 1.0), (1.0, 1.0))
    with pytest.raises(ModelError, match="samples per period") as refused:
        max_deflection(fast, command_input(_plan("closed-form")))
    assert refused.value.key == "modes"
