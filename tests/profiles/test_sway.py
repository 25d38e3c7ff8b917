"""The modal sway state of a streamed staircase and the motion that cancels it, checked
against the crane plant (sim.stepper), which is stepped independently of this model."""

from __future__ import annotations

import numpy as np
import pytest

from cfstream.profiles import sway
from cfstream.sim.crane import CraneParams, crane_linear_model
from cfstream.sim.drive_model import DriveModel
from cfstream.sim.stepper import CraneStepper

PERIOD, V_MAX, A_MAX = 0.035, 0.339, 0.678
MODES = crane_linear_model(CraneParams()).frequencies


def _ramp_stopped() -> np.ndarray:
    """Accelerate at a_max to v_max, then ramp back to 0 at once: a stop that leaves sway."""
    up = np.minimum(V_MAX, A_MAX * PERIOD * np.arange(1, 20))
    return np.concatenate((up, up[::-1][1:], [0.0]))


def _stepper(setpoints: np.ndarray) -> CraneStepper:
    stepper = CraneStepper(CraneParams(), DriveModel(accel_limit=1000 * A_MAX))
    for v in setpoints:
        stepper.advance(float(v), PERIOD)
    return stepper


def test_the_phasors_are_the_plants_unit_gain_modes():
    """eta_j and eta_j' of the plant's unit-gain modes are Re(c_j) and -w_j Im(c_j) (a drive
    fast enough to follow the staircase: the model assumes the steps are taken at once)."""
    v = _ramp_stopped()
    c = sway.advance(np.zeros(2), MODES, v, np.arange(len(v)), len(v), PERIOD)
    eta, deta = _stepper(v).modal_state()
    np.testing.assert_allclose(c.real, eta, atol=2e-3 * np.abs(c).max())
    np.testing.assert_allclose(-np.asarray(MODES) * c.imag, deta,
                               atol=2e-3 * np.abs(c).max() * max(MODES))


def test_advancing_in_two_runs_is_advancing_in_one():
    v = _ramp_stopped()
    whole = sway.advance(np.zeros(2), MODES, v, np.arange(len(v)), len(v) + 7, PERIOD)
    half = len(v) // 2
    first = sway.advance(np.zeros(2), MODES, v[:half], np.arange(half), half, PERIOD)
    second = sway.advance(first, MODES, v[half:], np.arange(len(v) - half), len(v) - half + 7,
                          PERIOD, v_before=v[half - 1])
    np.testing.assert_allclose(second, whole, atol=1e-12)


def test_the_cancel_brings_the_plant_to_rest_within_the_limits():
    v = _ramp_stopped()
    c = sway.advance(np.zeros(2), MODES, v, np.arange(len(v)), len(v), PERIOD)
    stepper = _stepper(v)
    before = stepper.residual_sway()
    cancel = sway.cancel_setpoints(c, MODES, PERIOD, V_MAX, A_MAX)
    assert cancel is not None and cancel[-1] == 0.0
    assert np.abs(cancel).max() <= V_MAX
    assert np.abs(np.diff(np.concatenate(([0.0], cancel)))).max() <= A_MAX * PERIOD
    for value in cancel:
        stepper.advance(float(value), PERIOD)
    assert before > 0.05  # the ramp stop left centimetres of sway ...
    assert stepper.residual_sway() < 1e-3 * before  # ... the cancel leaves a thousandth


def test_the_cancel_is_the_shortest():
    """One setpoint fewer cannot bring the modes to rest (the bisection found the least)."""
    v = _ramp_stopped()
    c = sway.advance(np.zeros(2), MODES, v, np.arange(len(v)), len(v), PERIOD)
    cancel = sway.cancel_setpoints(c, MODES, PERIOD, V_MAX, A_MAX)
    assert cancel is not None
    assert sway._cancel(c, np.asarray(MODES), PERIOD, V_MAX, A_MAX, len(cancel) - 2) is None


def test_no_sway_needs_no_motion_and_too_much_has_none_within_reach():
    assert sway.cancel_setpoints(np.zeros(2, complex), MODES, PERIOD, V_MAX, A_MAX).tolist() \
        == [0.0]
    assert sway.cancel_setpoints(np.array([50.0, 0.0], complex), MODES, PERIOD, V_MAX,
                                 A_MAX) is None  # 50 m of sway: no motion within the limits


@pytest.mark.parametrize("seconds", [0.0, 1.3, 10.0])
def test_rotating_keeps_the_amplitude(seconds):
    c = np.array([0.1 + 0.2j, -0.05j])
    assert sway.amplitude(sway.rotate(c, MODES, seconds)) == pytest.approx(sway.amplitude(c))
