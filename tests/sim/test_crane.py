"""The crane model: closed-form modes, linearization, nonlinear RK4 accuracy and energy."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from cfstream.errors import ModelError
from cfstream.profiles.planner import MoveRequest, plan
from cfstream.sim.crane import (
    CraneParams,
    crane_linear_model,
    crane_linear_plants,
    crane_matrices,
    crane_modes,
)
from cfstream.sim.drive_model import DriveLoop, DriveModel
from cfstream.sim.nonlinear import MAX_STEP, CraneDynamics
from cfstream.sim.stepper import CraneStepper

cranes = st.builds(
    CraneParams,
    cable_length=st.floats(0.5, 20.0),
    rigging_length=st.floats(0.2, 10.0),
    hook_mass=st.floats(5.0, 500.0),
    payload_mass=st.floats(0.5, 2000.0),
)


def test_paper_crane_modes():
    w1, w2 = crane_modes(CraneParams())
    assert_allclose((w1, w2), (1.4515, 2.6065), atol=5e-5)
    assert (round(w1, 2), round(w2, 2)) == (1.45, 2.61)  # the paper's values


def test_lighter_payload_shifts_modes_by_plus_2_and_minus_5_9_percent():
    base = np.array(crane_modes(CraneParams()))
    light = np.array(crane_modes(CraneParams(payload_mass=10.0)))
    # The paper says +2 % and -5 %; the geometry gives +2.05 % and -5.85 %.
    assert_allclose(light / base - 1.0, (0.0205, -0.0585), atol=5e-4)


@settings(max_examples=60, deadline=None)
@given(cranes)
def test_closed_form_modes_are_the_eigenvalues_of_the_linearized_model(params):
    mass, stiffness, _ = crane_matrices(params)
    eig = np.sort(np.sqrt(np.linalg.eigvals(np.linalg.solve(mass, stiffness)).real))
    assert_allclose(crane_modes(params), eig, rtol=1e-9)
    assert_allclose(crane_linear_model(params).frequencies, eig, rtol=1e-9)


@settings(max_examples=30, deadline=None)
@given(cranes)
def test_closed_form_modes_match_the_jacobian_of_the_nonlinear_equations(params):
    # Independent of the linear derivation: differentiate the full equations at rest.
    dynamics, eps = CraneDynamics(params), 1e-7
    jac = np.empty((4, 4))
    for i in range(4):
        up, down = np.zeros(4), np.zeros(4)
        up[i], down[i] = eps, -eps
        jac[:, i] = (np.subtract(dynamics.derivative(tuple(up), 0.0),
                                 dynamics.derivative(tuple(down), 0.0))) / (2 * eps)
    eig = np.sort(np.abs(np.linalg.eigvals(jac).imag))[::2]
    assert_allclose(crane_modes(params), eig, rtol=1e-6)


def cartesian_velocities(params: CraneParams, q, qd, trolley_velocity: float):
    """Hook and payload velocities from their positions (x + l1 sin th1, -l1 cos th1) and
    (hook + (l2 sin th2, -l2 cos th2)), and their partial derivatives by th and th'."""
    l1, l2 = params.cable_length, params.rigging_length
    (c1, s1), (c2, s2) = (math.cos(q[0]), math.sin(q[0])), (math.cos(q[1]), math.sin(q[1]))
    hook = np.array([trolley_velocity + l1 * c1 * qd[0], l1 * s1 * qd[0]])
    payload = hook + np.array([l2 * c2 * qd[1], l2 * s2 * qd[1]])
    by_rate = (np.array([l1 * c1, l1 * s1]), np.array([l2 * c2, l2 * s2]))  # d v / d th'_i
    by_angle = (np.array([-l1 * s1, l1 * c1]) * qd[0], np.array([-l2 * s2, l2 * c2]) * qd[1])
    return hook, payload, by_rate, by_angle


def lagrange_terms(params: CraneParams, q, qd, trolley_velocity: float):
    """(dL/dth', dL/dth) of L = T - V written in Cartesian coordinates."""
    m1, m2, g = params.hook_mass, params.payload_mass, params.gravity
    hook, payload, by_rate, by_angle = cartesian_velocities(params, q, qd, trolley_velocity)
    # th1 moves both masses, th2 only the payload.
    momentum = np.array([m1 * hook @ by_rate[0] + m2 * payload @ by_rate[0],
                         m2 * payload @ by_rate[1]])
    l1, l2 = params.cable_length, params.rigging_length
    force = np.array([m1 * hook @ by_angle[0] + m2 * payload @ by_angle[0]
                      - (m1 + m2) * g * l1 * math.sin(q[0]),
                      m2 * payload @ by_angle[1] - m2 * g * l2 * math.sin(q[1])])
    return momentum, force


@settings(max_examples=30, deadline=None)
@given(cranes, st.lists(st.floats(-1.3, 1.3), min_size=2, max_size=2),
       st.lists(st.floats(-2.0, 2.0), min_size=2, max_size=2), st.floats(-1.0, 1.0),
       st.floats(-3.0, 3.0))
def test_nonlinear_equations_are_euler_lagrange_of_the_cartesian_energies(params, q, qd, v,
                                                                          accel):
    # Independent of the module's derivation: d/dt dL/dth' = dL/dth with the trolley
    # velocity v prescribed (v' = accel), the time derivative of the momentum by central
    # differences of the exact momentum above.
    h = 1e-6
    q, qd = np.array(q), np.array(qd)

    def momentum(dq=(0.0, 0.0), dqd=(0.0, 0.0), dv=0.0):
        return lagrange_terms(params, q + np.asarray(dq), qd + np.asarray(dqd), v + dv)[0]

    inertia = np.column_stack([(momentum(dqd=e) - momentum(dqd=-e)) / (2 * h)
                               for e in np.eye(2) * h])
    by_angle = np.column_stack([(momentum(dq=e) - momentum(dq=-e)) / (2 * h)
                                for e in np.eye(2) * h])
    by_trolley = (momentum(dv=h) - momentum(dv=-h)) / (2 * h)
    force = lagrange_terms(params, q, qd, v)[1]
    expected = np.linalg.solve(inertia, force - by_angle @ qd - by_trolley * accel)
    ours = CraneDynamics(params).derivative((*q, *qd), accel)
    assert_allclose(ours[:2], qd)
    assert_allclose(ours[2:], expected, rtol=1e-6, atol=1e-6 * (1 + np.abs(expected).max()))


def test_bad_geometry_names_the_field():
    with pytest.raises(ModelError, match="cable_length"):
        CraneParams(cable_length=-1.0)
    with pytest.raises(ModelError, match="damping_ratio"):
        CraneParams(damping_ratio=1.0)


def _crane_move(scale: float = 1.0):
    modes = crane_modes(CraneParams())
    return plan("closed-form", MoveRequest(4.0 * scale, 0.678 * scale, modes,
                                           velocity_limit=0.339 * scale)).command


def _run(stepper: CraneStepper, command, period=0.035, tail=8.0):
    t = np.arange(0.0, command.duration + tail, period)
    out = []
    for v in command.velocity(t):
        stepper.advance(float(v), period)
        out.append(stepper.deflection)
    return np.array(out)


@pytest.mark.parametrize("zeta", [0.0, 0.03])
def test_linear_and_nonlinear_agree_for_small_swings(zeta):
    # A 100x gentler move: swings of ~0.5 mm, where sin(theta) = theta to ~1e-8.
    params, drive = CraneParams(damping_ratio=zeta), DriveModel(0.00678)
    command = _crane_move(0.01)
    linear = _run(CraneStepper(params, drive), command)
    nonlinear = _run(CraneStepper(params, drive, nonlinear=True), command)
    peak = np.max(np.abs(linear))
    assert 3e-4 < peak < 1e-3
    assert np.max(np.abs(linear - nonlinear)) < 1e-5 * peak


def test_nonlinear_differs_from_linear_at_large_swings():
    # A sanity check that the nonlinear path is not the linear one: a harsh 3 m/s^2 BCB.
    params, drive = CraneParams(), DriveModel(3.0)
    command = plan("bang-coast-bang", MoveRequest(4.0, 3.0, (), fuel=0.5)).command
    linear = _run(CraneStepper(params, drive), command)
    nonlinear = _run(CraneStepper(params, drive, nonlinear=True), command)
    assert np.max(np.abs(linear - nonlinear)) > 1e-3 * np.max(np.abs(linear))


def test_undamped_free_swing_conserves_energy():
    # theta1 = 0.4 rad (23 degrees), theta2 = -0.3 rad, trolley at rest, 120 s of RK4 at the
    # default step: the relative energy drift (9.2e-10 measured) stays below 2e-9.
    dynamics = CraneDynamics(CraneParams())
    state = (0.4, -0.3, 0.0, 0.0)
    e0 = dynamics.energy(state)
    energies = []
    for _ in range(120):
        state = dynamics.integrate(state, 1.0, 0.0)
        energies.append(dynamics.energy(state))
    assert np.max(np.abs(np.array(energies) / e0 - 1.0)) < 2e-9


def test_rk4_error_is_bounded_against_a_16x_finer_reference():
    # The 4 m BCB move (the larger swings) through the drive model at 35 ms.
    dynamics = CraneDynamics(CraneParams())
    command = plan("bang-coast-bang", MoveRequest(4.0, 0.678, (), velocity_limit=0.339)).command
    loop = DriveLoop(DriveModel(0.678))
    coarse = fine = (0.0, 0.0, 0.0, 0.0)
    worst = 0.0
    for v in command.velocity(np.arange(0.0, command.duration + 5.0, 0.035)):
        for seg in loop.advance(float(v), 0.035):
            coarse = dynamics.integrate(coarse, seg.duration, seg.accel)
            fine = dynamics.integrate(fine, seg.duration, seg.accel, max_step=MAX_STEP / 16)
        worst = max(worst, 3.8 * abs(math.sin(coarse[0]) - math.sin(fine[0])))
    assert worst < 1e-9  # m of hook offset, against swings of ~0.25 m


def test_a_grid_of_cranes_in_one_eigensolve_is_each_crane_s_model():
    """crane_linear_plants (stacked numpy eigh) gives crane_linear_model's modes and hook
    gains (scipy, one crane at a time) for every crane of a grid, and declines a single
    pendulum."""
    base = CraneParams(hook_mass=40.0, rigging_length=1.7)
    lengths, masses = np.meshgrid(np.linspace(2.0, 6.0, 7), np.linspace(3.0, 90.0, 5))
    w, gains = crane_linear_plants(base, {"cable_length": lengths.ravel(),
                                          "payload_mass": masses.ravel()})
    for k, (length, mass) in enumerate(zip(lengths.ravel(), masses.ravel(), strict=True)):
        model = crane_linear_model(dataclasses.replace(base, cable_length=float(length),
                                                       payload_mass=float(mass)))
        np.testing.assert_allclose(w[k], model.frequencies, rtol=1e-12)
        np.testing.assert_allclose(gains[k], model.deflection_gains, rtol=1e-10, atol=1e-14)
    assert crane_linear_plants(base, {"payload_mass": np.array([0.0, 5.0])}) is None
