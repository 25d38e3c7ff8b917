"""From an on-off command to the velocity setpoints streamed once per tick.

Setpoint v_k is sent at t_k = k Ts and held by the drive until t_{k+1}. Three relations to the
exact (piecewise-linear) command velocity v(t) and position x(t) were measured, ``RULES``:

- ``start``: v_k = v(t_k), the value when it is sent;
- ``end``:   v_k = v(t_{k+1}), the value due when the next setpoint comes;
- ``mean``:  v_k = (x(t_{k+1}) - x(t_k)) / Ts, the command's mean over the interval (so the
  setpoints integrate to the distance: the sum telescopes); evaluated exactly from the
  velocity, see :func:`interval_means`.

Decision: ``mean``. Measured through sim's drive model and crane (the paper's crane, modes
1.4515 and 2.6065 rad/s; Ts = 35 ms; 4 m at v_max 0.339 m/s, a_max 0.678 m/s^2; drive
accel_limit 0.678, no lag), hook residual sway after the move and final position error:

    ======  ======================  ======================
    rule    closed-form             bang-coast-bang
    ======  ======================  ======================
    start   0.179 mm,  -0.041 mm    275.21 mm,  -0.091 mm
    end     0.179 mm,  -0.041 mm    275.21 mm,  -0.091 mm
    mean    0.0065 mm, -0.0004 mm   275.06 mm,  +0.006 mm
    ======  ======================  ======================

(with a 0.2 s velocity-loop lag: closed-form 0.148 mm for start/end, 0.0019 mm for mean; with
a drive limit of 1.0 m/s^2 instead of 0.678: 0.169 mm and 0.0046 mm. The same figures come from
cfstream.sim.metrics.sampling_effect and from stepping sim's CraneStepper.)
``start`` is ``end`` one tick later, hence identical residuals. Point samples move the part of
a pulse that falls inside an interval to the interval's start, always in the same direction,
so the errors of the 16 switch edges add up; the mean is centred on the interval and its
errors cancel to second order. ``tests/test_streamer_sampler.py`` re-measures the ranking.

The mean is also safe for the limits: the mean of a function bounded by v_max is bounded by
v_max, and consecutive means of a function with slope <= a_max differ by <= a_max Ts.

The sequence has n + 1 values, n = ceil(duration / Ts), and ends with an exact 0.0 (the mean
over [t_n, t_n + Ts] is at rest). It is a pure function of the command and Ts: the same job
gives bit-identical setpoints.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from cfstream.profiles.onoff import OnOffCommand
from cfstream.profiles.validate import positive

RULES = ("start", "end", "mean")
#: The rule the streamer uses (see the module docstring for the measurement behind it).
SAMPLER_RULE = "mean"


def sample_times(count: int, period: float) -> np.ndarray:
    """t_k = k Ts for k = 0 .. count - 1 (computed as k * Ts: no accumulated rounding)."""
    return np.arange(count, dtype=float) * period


def setpoints(command: OnOffCommand, period: float, rule: str = SAMPLER_RULE) -> np.ndarray:
    """The velocity setpoints v_0 .. v_n of ``command`` at period ``period`` (s).

    Returns a read-only float64 array whose last value is exactly 0.0.
    """
    period = positive("period", period)
    if rule not in RULES:
        raise ValueError(f"unknown sampler rule {rule!r}; known: {', '.join(RULES)}")
    n = math.ceil(command.duration / period)
    t = sample_times(n + 2, period)  # t_0 .. t_{n+1}: every interval's two ends
    if rule == "mean":
        values = interval_means(command, t)
    elif rule == "start":
        values = command.velocity(t[:-1])
    else:
        values = command.velocity(t[1:])
    values[-1] = 0.0
    values.flags.writeable = False
    return values


def interval_means(command: OnOffCommand, t: np.ndarray) -> np.ndarray:
    """Mean command velocity over each interval [t_k, t_{k+1}] of the ascending grid ``t``.

    Exact for a piecewise-linear velocity: the trapezoid rule over the grid and the switch
    times inside it. Working from velocities rather than differences of positions keeps the
    rounding at a few ulps of v: x(t_{k+1}) - x(t_k) loses digits to x itself (20 m over
    1 ms leaves errors of 1e-11 m/s, 1e-7 of a_max Ts). Dividing by the interval length as
    computed (not by Ts) makes a plateau's mean its level exactly.
    """
    switches = np.asarray(command.switch_times, dtype=float)
    points = np.union1d(t, switches[(switches > t[0]) & (switches < t[-1])])
    v = command.velocity(points)
    areas = 0.5 * (v[1:] + v[:-1]) * np.diff(points)
    return np.add.reduceat(areas, np.searchsorted(points, t[:-1])) / np.diff(t)


def align(sequences: Sequence[np.ndarray]) -> list[np.ndarray]:
    """Pad each axis's setpoints with trailing zeros (at rest) to the longest: one tick count."""
    length = max(len(s) for s in sequences)
    padded = []
    for s in sequences:
        out = np.zeros(length)
        out[: len(s)] = s
        out.flags.writeable = False
        padded.append(out)
    return padded
