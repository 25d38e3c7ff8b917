"""Sway as state: the oscillation a streamed velocity history leaves in an axis's design modes,
and the small motion from rest that cancels it.

Each design mode w_j is a unit-gain oscillator driven by the axis's acceleration,
eta_j'' + w_j^2 eta_j = a(t) (the normalization of :mod:`cfstream.profiles.residual` and
``sim.modal``: a unit acceleration step leaves the amplitude 1 / w_j^2). Its free motion is
eta_j(t) = Re(c_j exp(j w_j t)) with the phasor c_j = eta_j - j eta_j' / w_j, whose modulus
is the mode's amplitude (m). The setpoints are a staircase held one period each, so the
acceleration is a train of impulses: a velocity change dv at time t_m adds -j dv / w_j
exp(j w_j (t - t_m)) to c_j exp(...). Undamped: the estimate never decays by itself, which
errs on the side of cancelling (a real load's sway dies out slowly).

For a crane the hook's offset is sum_j g_j eta_j with |g_j| <= 1 and sum_j g_j = -1 (the
paper's crane: -0.733, -0.267), so :func:`amplitude`, sum_j |c_j|, bounds the hook's swing
from above.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

#: Longest cancelling motion searched for, in periods of the slowest mode: a few swings are
#: plenty for the small residual a stopped or sampled move leaves (measured: one to two).
CANCEL_SWINGS = 4.0
#: The cancelling motion keeps this fraction of the axis's a_max (and v_max), so that its
#: setpoints pass the watchdog's checks with room for rounding.
MARGIN = 0.999


def advance(phasors: np.ndarray, modes: Sequence[float], velocities: np.ndarray,
            ticks: np.ndarray, end_tick: int, period: float, v_before: float = 0.0) -> np.ndarray:
    """The phasors ``end_tick`` periods after the start of a staircase.

    ``velocities[i]`` was sent at tick ``ticks[i]`` (ascending) and held until the next one;
    ``phasors`` is the state at tick 0, with the velocity ``v_before`` held before it. The
    result is the state at ``end_tick`` (the last setpoint held until then).
    """
    w = np.asarray(modes, dtype=float)
    v = np.asarray(velocities, dtype=float)
    dv = np.diff(np.concatenate(([v_before], v)))
    ahead = (end_tick - np.asarray(ticks, dtype=float)) * period
    kicks: np.ndarray = (-1j * (np.exp(1j * np.multiply.outer(w, ahead)) @ dv)) / w
    turned: np.ndarray = np.asarray(phasors, dtype=complex) * np.exp(1j * w * end_tick * period)
    result: np.ndarray = turned + kicks
    return result


def rotate(phasors: np.ndarray, modes: Sequence[float], seconds: float) -> np.ndarray:
    """The phasors after ``seconds`` of free swing, the axis at rest."""
    result: np.ndarray = np.asarray(phasors, dtype=complex) * np.exp(
        1j * np.asarray(modes, dtype=float) * seconds)
    return result


def amplitude(phasors: np.ndarray) -> float:
    """The largest swing (m) the modes can reach together: sum_j |c_j|."""
    return float(np.abs(np.asarray(phasors, dtype=complex)).sum())


def cancel_setpoints(phasors: np.ndarray, modes: Sequence[float], period: float,
                     v_max: float, a_max: float) -> np.ndarray | None:
    """The shortest sampled velocity sequence from rest to rest, within ``v_max`` and
    ``a_max`` (their MARGIN), that leaves every design mode at rest; None when none exists
    within CANCEL_SWINGS periods of the slowest mode.

    The last value is 0.0. With N setpoints v_0..v_{N-1} (v_-1 = v_N = 0), mode j ends at
    rest when sum_k v_k exp(-j w k Ts) (1 - exp(-j w Ts)) = -j w c_j: two linear equalities
    per mode. The shortest N is found by bisection (feasibility grows with N: a solution
    padded with zeros is one), each a linear program (scipy's HiGHS) that, among the
    solutions of that length, takes the least sum |v_k| Ts (the least travel). A hand-written
    planner would need the same LP: the closed forms of cfstream.profiles start and end at
    rest with no sway.
    """
    w = np.asarray(modes, dtype=float)
    c = np.asarray(phasors, dtype=complex)
    if not len(w) or amplitude(c) == 0.0:
        return np.zeros(1)
    longest = max(2, math.ceil(CANCEL_SWINGS * math.tau / float(w.min()) / period))
    best = _cancel(c, w, period, v_max, a_max, longest)
    if best is None:
        return None
    low, high = 1, longest  # infeasible at low (a single setpoint cannot end at 0 and move)
    while high - low > 1:
        middle = (low + high) // 2
        found = _cancel(c, w, period, v_max, a_max, middle)
        if found is None:
            low = middle
        else:
            high, best = middle, found
    return np.concatenate((best, [0.0]))


def _cancel(c: np.ndarray, w: np.ndarray, period: float, v_max: float, a_max: float,
            n: int) -> np.ndarray | None:
    """The least-travel N-setpoint solution of :func:`cancel_setpoints`, None if none."""
    # scipy.optimize is imported here, not at the top: it takes half a second, which every
    # cfstream command would pay at start
    from scipy.optimize import linprog

    k = np.arange(n)
    rows = np.exp(-1j * np.multiply.outer(w, k * period)) * (1.0 - np.exp(-1j * w * period))[
        :, None]
    rhs = -1j * w * c
    # variables: v_0..v_{n-1}, then u_0..u_{n-1} >= |v_k| (the objective sum u)
    eq = np.hstack((np.vstack((rows.real, rows.imag)), np.zeros((2 * len(w), n))))
    b_eq = np.concatenate((rhs.real, rhs.imag))
    step = MARGIN * a_max * period
    diff = np.zeros((n + 1, n))
    diff[np.arange(n), np.arange(n)] = 1.0
    diff[np.arange(1, n + 1), np.arange(n)] -= 1.0  # row m: v_m - v_{m-1}, v_-1 = v_n = 0
    eye = np.eye(n)
    upper = np.vstack((np.hstack((diff, np.zeros((n + 1, n)))),
                       np.hstack((-diff, np.zeros((n + 1, n)))),
                       np.hstack((eye, -eye)), np.hstack((-eye, -eye))))
    b_upper = np.concatenate((np.full(2 * (n + 1), step), np.zeros(2 * n)))
    speed = MARGIN * v_max
    bounds = [(-speed, speed)] * n + [(0.0, speed)] * n
    result = linprog(np.concatenate((np.zeros(n), np.full(n, period))), A_ub=upper,
                     b_ub=b_upper, A_eq=eq, b_eq=b_eq, bounds=bounds, method="highs")
    if result.status != 0 or result.x is None:
        return None
    found: np.ndarray = result.x[:n]
    return found
