"""Exact simulation: the modal closed form against the matrix exponential, switches inside a
step, the drive model, residuals against the analytic V(w), stepper against batch."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose
from scipy.integrate import solve_ivp
from scipy.linalg import expm

from cfstream.profiles.onoff import OnOffCommand
from cfstream.profiles.planner import MoveRequest, plan
from cfstream.profiles.residual import residual
from cfstream.sim.crane import CraneParams, crane_linear_model, crane_modes
from cfstream.sim.drive_model import DriveLoop, DriveModel
from cfstream.sim.metrics import evaluate, residual_vibration
from cfstream.sim.modal import advance_mode
from cfstream.sim.simulate import command_input, setpoint_input, simulate
from cfstream.sim.stepper import CraneStepper

CRANE = CraneParams()
MODEL = crane_linear_model(CRANE)


def _crane_plan(profile: str, distance: float = 4.0):
    return plan(profile, MoveRequest(distance, 0.678, crane_modes(CRANE), velocity_limit=0.339))


@settings(max_examples=80, deadline=None)
@given(st.floats(0.1, 20.0), st.floats(0.0, 0.9), st.floats(0.0, 5.0), st.floats(-2.0, 2.0),
       st.floats(-2.0, 2.0), st.floats(-1.0, 1.0), st.floats(-3.0, 3.0), st.floats(0.01, 2.0))
def test_modal_closed_form_is_the_matrix_exponential(w, zeta, h, eta, deta, a, b, lag):
    # Augmented state (eta, eta', c, e): c' = 0 (constant input), e' = -e / lag.
    pole = complex(-zeta * w, w * math.sqrt(1 - zeta * zeta))
    a_mat = np.array([[0, 1, 0, 0], [-w * w, -2 * zeta * w, 1, 1], [0, 0, 0, 0],
                      [0, 0, 0, -1 / lag]])
    expected = expm(a_mat * h) @ np.array([eta, deta, a, b])
    got = advance_mode(eta, deta, h, a, b, 1 / lag, w, zeta, pole)
    scale = 1 + abs(eta) + abs(deta) + (abs(a) + abs(b)) / w**2
    assert_allclose(got, expected[:2], atol=1e-10 * scale * (1 + w))


def test_response_is_exact_between_samples_and_at_switches_inside_steps():
    # Samples every 0.35 s never hit the CF switch times; compare with the superposition of
    # step responses, alpha A_i (1 - cos w (t - t_i)) / w^2, derived independently.
    command = _crane_plan("closed-form").command
    t = np.arange(0.0, 25.0, 0.35) + 0.01
    r = simulate(MODEL, command_input(command), t)
    amps, times = command.steps()
    w = np.array(MODEL.frequencies)
    tau = np.clip(t[:, None, None] - times[None, :, None], 0.0, None)
    eta = np.sum(command.alpha * amps[None, :, None] * (1 - np.cos(w * tau)) / w**2, axis=1)
    assert_allclose(r.deflection[0], eta @ MODEL.deflection_gains, atol=1e-13)
    assert_allclose(r.position[0], command.position(t), atol=1e-13)
    assert_allclose(r.velocity[0], command.velocity(t), atol=1e-14)


def test_bcb_residual_matches_the_analytic_prediction():
    command = _crane_plan("bang-coast-bang").command
    w = np.array(MODEL.frequencies)
    predicted = np.sum(np.abs(MODEL.deflection_gains) * command.alpha
                       * residual(command, w) / w**2)
    assert predicted > 0.1  # 27.5 cm: the baseline really swings
    assert_allclose(residual_vibration(MODEL, command_input(command)), predicted, rtol=1e-10)


def test_closed_form_leaves_a_millionth_of_the_bcb_residual():
    cf = residual_vibration(MODEL, command_input(_crane_plan("closed-form").command))
    bcb = residual_vibration(MODEL, command_input(_crane_plan("bang-coast-bang").command))
    assert cf[0] < 1e-6 * bcb[0]


def test_ideal_follower_splits_the_step_where_the_ramp_ends():
    loop = DriveLoop(DriveModel(1.0))
    segments = loop.advance(0.1, 0.035) + loop.advance(0.1, 0.035) + loop.advance(0.1, 0.035)
    # Ramp at 1 m/s^2 from 0 to 0.1 m/s takes 0.1 s: inside the third step, at 0.1 s.
    assert [s.accel for s in segments] == [1.0, 1.0, 1.0, 0.0]
    assert_allclose(segments[3].start, 0.1, atol=1e-15)
    assert loop.velocity == 0.1
    assert_allclose(loop.position, 0.5 * 0.1**2 + 0.1 * 0.005, atol=1e-15)


def test_stepper_deflection_equals_the_equivalent_on_off_command():
    # Setpoints 0.1 m/s for 10 steps, then 0: the ideal follower at 1 m/s^2 makes the on-off
    # command (+1 for 0.1 s, coast, -1 for 0.1 s), with switches inside steps.
    stepper = CraneStepper(CRANE, DriveModel(1.0))
    times, deflection = [], []
    for v in [0.1] * 10 + [0.0] * 60:
        stepper.advance(v, 0.035)
        times.append(stepper.time)
        deflection.append(stepper.deflection)
    command = OnOffCommand((0.0, 0.1, 0.35, 0.45), (1, 0, -1, 0), 1.0)
    r = simulate(MODEL, command_input(command), np.array(times))
    assert_allclose(deflection, r.deflection[0], atol=1e-14)
    assert_allclose(stepper.position, command.distance, atol=1e-15)


def _lag_reference(drive: DriveModel, setpoints: np.ndarray, period: float, t_end: float):
    """The drive's velocity by adaptive integration of v' = clip((s(t - dead) - v) / lag)."""
    def s(t):
        k = math.floor((t - drive.dead_time) / period + 1e-12)
        return 0.0 if k < 0 else float(setpoints[min(k, len(setpoints) - 1)])

    def f(t, y):
        a = np.clip((s(t) - y[1]) / drive.lag, -drive.accel_limit, drive.accel_limit)
        return [y[1], a]

    breaks = np.arange(0.0, t_end, period) + drive.dead_time
    y, out = [0.0, 0.0], []
    edges = np.unique(np.concatenate(([0.0], breaks[breaks < t_end], [t_end])))
    for t0, t1 in itertools.pairwise(edges):
        sol = solve_ivp(f, (t0, t1), y, rtol=1e-11, atol=1e-13, max_step=period / 20)
        y = sol.y[:, -1]
        out.append((t1, *y))
    return np.array(out)


def test_lagging_drive_with_dead_time_matches_direct_integration():
    drive = DriveModel(0.678, lag=0.08, dead_time=0.05)
    command = _crane_plan("bang-coast-bang").command
    v = command.velocity(np.arange(0.0, command.duration + 0.035, 0.035))
    inputs = setpoint_input(v, 0.035, drive)
    reference = _lag_reference(drive, v, 0.035, 14.0)
    r = simulate(MODEL, inputs, reference[:, 0])
    assert_allclose(r.position[0], reference[:, 1], atol=1e-8)
    assert_allclose(r.velocity[0], reference[:, 2], atol=1e-8)


@settings(max_examples=25, deadline=None)
@given(st.lists(st.floats(-0.4, 0.4), min_size=3, max_size=40), st.floats(0.2, 2.0),
       st.one_of(st.just(0.0), st.floats(1e-3, 0.3)), st.floats(0.0, 0.1), st.floats(0.0, 0.1))
def test_stepper_and_batch_agree(setpoints, accel, lag, dead_time, zeta):
    setpoints = [*setpoints, 0.0]
    params, drive = CraneParams(damping_ratio=zeta), DriveModel(accel, lag, dead_time)
    stepper = CraneStepper(params, drive)
    times, deflection, position = [], [], []
    for v in setpoints:
        stepper.advance(v, 0.035)
        times.append(stepper.time)
        deflection.append(stepper.deflection)
        position.append(stepper.position)
    r = simulate(crane_linear_model(params), setpoint_input(np.array(setpoints), 0.035, drive),
                 np.array(times))
    assert_allclose(r.deflection[0], deflection, atol=1e-12)
    assert_allclose(r.position[0], position, atol=1e-12)


def test_batched_sweep_equals_one_at_a_time():
    commands = [_crane_plan(p, d).command for p in ("closed-form", "bang-coast-bang")
                for d in np.linspace(1.0, 8.0, 6)]
    distances = np.array([c.distance for c in commands])
    batch = evaluate(MODEL, command_input(commands), distances)
    for i, c in enumerate(commands):
        one = evaluate(MODEL, command_input(c), c.distance)
        for name in ("duration", "max_deflection", "residual_vibration",
                     "final_position_error"):
            assert_allclose(getattr(batch, name)[i], getattr(one, name)[0], atol=1e-12)


def test_batch_of_parameter_sets():
    # One command, two payloads in one pass: each row equals its own simulation.
    models = [crane_linear_model(CraneParams(payload_mass=m)) for m in (15.0, 10.0)]
    inputs = command_input(_crane_plan("closed-form").command)
    both = residual_vibration(models, inputs)
    assert_allclose(both, [residual_vibration(m, inputs)[0] for m in models], rtol=1e-12)
    assert both[0] < 1e-12 < 1e-3 < both[1]


@pytest.mark.parametrize("drive", [DriveModel(0.678), DriveModel(0.678, 0.1, 0.035)])
def test_residual_sway_of_the_stepper_is_the_batch_residual(drive):
    command = _crane_plan("bang-coast-bang").command
    v = command.velocity(np.arange(0.0, command.duration + 0.035, 0.035))
    stepper = CraneStepper(CRANE, drive)
    for vk in [*v, *([0.0] * 200)]:
        stepper.advance(float(vk), 0.035)
    expected = residual_vibration(MODEL, setpoint_input(v, 0.035, drive))[0]
    assert_allclose(stepper.residual_sway(), expected, rtol=1e-9)
