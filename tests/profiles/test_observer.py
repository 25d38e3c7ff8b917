"""The sway observer: its steady-state gain corrects a wrong modal state from deflection
readings alone, and leaves a right one where it is."""

from __future__ import annotations

import numpy as np
import pytest

from cfstream.profiles.observer import SwayObserver
from cfstream.profiles.stop import StopModes, SwayState
from cfstream.sim.crane import CraneParams, crane_linear_model

TS = 0.035


def _paper() -> tuple[StopModes, tuple[float, ...]]:
    model = crane_linear_model(CraneParams())
    return StopModes(model.frequencies, 0.0, TS), model.deflection_gains


def _reading(state: SwayState, gains, modes: StopModes, delay: float) -> float:
    """The deflection a load following ``state`` ``delay`` s late shows now."""
    late = np.exp(-modes.poles * delay)
    return float(np.sum(np.asarray(gains) * (state.current() * late).real))


def test_readings_alone_teach_the_observer_an_unseen_swing():
    modes, gains = _paper()
    observer = SwayObserver(modes, gains, delay=0.0)
    truth = SwayState(modes, np.array([0.003 + 0.001j, -0.002j]))
    estimate = SwayState(modes)
    for _ in range(400):  # 14 s at rest
        observer.correct(estimate, _reading(truth, gains, modes, 0.0))
        truth.send(0.0)
        estimate.send(0.0)
    error = np.abs(estimate.current() - truth.current()).max()
    assert error < 0.02 * np.abs(truth.current()).max()


def test_a_right_state_read_half_a_tick_late_stays_right():
    modes, gains = _paper()
    observer = SwayObserver(modes, gains)  # the delay: half a tick by default
    rng = np.random.default_rng(1)
    truth, estimate = SwayState(modes), SwayState(modes)
    for v in np.cumsum(rng.uniform(-0.02, 0.02, 300)):
        observer.correct(estimate, _reading(truth, gains, modes, TS / 2))
        truth.send(float(v))
        estimate.send(float(v))
    np.testing.assert_allclose(estimate.current(), truth.current(), atol=1e-12)


def test_the_gain_is_refused_for_the_wrong_number_of_modes():
    modes, gains = _paper()
    with pytest.raises(ValueError, match="1 deflection gains for 2 modes"):
        SwayObserver(modes, gains[:1])
