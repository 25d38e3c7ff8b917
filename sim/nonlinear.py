"""The crane's full nonlinear equations of motion (sim.crane's docstring), integrated by fixed
step classical Runge-Kutta (RK4) under a segment of trolley acceleration.

The state is (theta1, theta2, theta1', theta2'). The optional modal damping enters as the
linear viscous generalized force -C q' of cfstream.sim.crane.crane_damping_matrix. A segment is
subdivided into equal RK4 steps no longer than ``max_step``; its input is smooth inside (the
drive's switches are segment ends), so RK4 keeps its fourth order. A single pendulum (empty
hook, sim.crane) keeps the same state, theta2 and its rate staying 0.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

from cfstream.sim.crane import CraneParams, crane_damping_matrix

#: Default RK4 step (s). Against a 16x finer reference the hook offset error of the 4 m BCB
#: crane move is 3.4e-10 m (tests/test_sim_crane.py bounds it by 1e-9 m).
MAX_STEP = 0.005

State = tuple[float, float, float, float]


class CraneDynamics:
    """theta'' of the double pendulum for a given state and trolley acceleration."""

    def __init__(self, params: CraneParams) -> None:
        l1, l2, g = params.cable_length, params.rigging_length, params.gravity
        m2, total = params.payload_mass, params.hook_mass + params.payload_mass
        self.params = params
        self._m11, self._m12, self._m22 = total * l1 * l1, m2 * l1 * l2, m2 * l2 * l2
        self._k1, self._k2 = total * g * l1, m2 * g * l2
        self._f1, self._f2 = total * l1, m2 * l2
        c = crane_damping_matrix(params)
        self._single = params.single
        if self._single:  # the payload, if any, hangs at the hook: the hook's row alone
            self._m12 = self._m22 = self._k2 = self._f2 = 0.0
            self._c = (float(c[0, 0]), 0.0, 0.0, 0.0)
        else:
            self._c = (float(c[0, 0]), float(c[0, 1]), float(c[1, 0]), float(c[1, 1]))

    def derivative(self, state: State, accel: float) -> State:
        """d/dt of (theta1, theta2, theta1', theta2') at trolley acceleration ``accel``."""
        th1, th2, w1, w2 = state
        if self._single:
            return (w1, 0.0, -(self._k1 * math.sin(th1) + self._f1 * math.cos(th1) * accel
                               + self._c[0] * w1) / self._m11, 0.0)
        s12, c12 = math.sin(th1 - th2), math.cos(th1 - th2)
        m12 = self._m12 * c12
        c11, c12d, c21, c22 = self._c
        r1 = (-self._m12 * s12 * w2 * w2 - self._k1 * math.sin(th1)
              - self._f1 * math.cos(th1) * accel - c11 * w1 - c12d * w2)
        r2 = (self._m12 * s12 * w1 * w1 - self._k2 * math.sin(th2)
              - self._f2 * math.cos(th2) * accel - c21 * w1 - c22 * w2)
        det = self._m11 * self._m22 - m12 * m12
        return (w1, w2, (self._m22 * r1 - m12 * r2) / det, (self._m11 * r2 - m12 * r1) / det)

    def integrate(self, state: State, duration: float, accel: float, decay_accel: float = 0.0,
                  lag: float = 0.0, max_step: float = MAX_STEP) -> State:
        """The state after ``duration`` s of a(tau) = accel + decay_accel exp(-tau/lag)."""
        steps = max(1, math.ceil(duration / max_step - 1e-9))
        h = duration / steps
        f = self.derivative
        for i in range(steps):
            if decay_accel:
                t0 = i * h
                a0 = accel + decay_accel * math.exp(-t0 / lag)
                am = accel + decay_accel * math.exp(-(t0 + 0.5 * h) / lag)
                a1 = accel + decay_accel * math.exp(-(t0 + h) / lag)
            else:
                a0 = am = a1 = accel
            k1 = f(state, a0)
            k2 = f(_axpy(state, 0.5 * h, k1), am)
            k3 = f(_axpy(state, 0.5 * h, k2), am)
            k4 = f(_axpy(state, h, k3), a1)
            state = _state(s + h / 6.0 * (p + 2.0 * q + 2.0 * r + u)
                           for s, p, q, r, u in zip(state, k1, k2, k3, k4, strict=True))
        return state

    def energy(self, state: State) -> float:
        """Mechanical energy of the pendulum with the trolley at rest (J), zero hanging still:
        conserved when the trolley does not move and the damping is zero."""
        th1, th2, w1, w2 = state
        kinetic = 0.5 * (self._m11 * w1 * w1 + self._m22 * w2 * w2) \
            + self._m12 * math.cos(th1 - th2) * w1 * w2
        potential = self._k1 * (1.0 - math.cos(th1)) + self._k2 * (1.0 - math.cos(th2))
        return kinetic + potential


def _axpy(state: State, h: float, slope: State) -> State:
    return _state(s + h * d for s, d in zip(state, slope, strict=True))


def _state(values: Iterable[float]) -> State:
    """The four values, in order, as a State (the arithmetic above runs over generators)."""
    th1, th2, w1, w2 = values
    return th1, th2, w1, w2
