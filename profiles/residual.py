"""Residual vibration of an on-off command, sensitivity curves and 5 % insensitivity.

A mode w driven by the acceleration a(t) = alpha * sum_i A_i H(t - t_i) is left, after the
last step, oscillating with amplitude (alpha / w^2) * |sum_i A_i exp(j w t_i)|. A single unit
step leaves alpha / w^2, so the normalized residual

    V(w) = |sum_i A_i exp(j w t_i)|                                  (cf. Eq. (2))

is the vibration relative to a step: the paper's "5 % of the vibration induced by a step" is
V <= 0.05. Taken over the whole command (acceleration and deceleration).
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import brentq

from profiles.onoff import OnOffCommand

#: The paper's tolerable vibration level for insensitivity (fraction of a step's).
TOLERANCE = 0.05


def residual(command: OnOffCommand, w: np.ndarray | float) -> np.ndarray:
    """V(w) for one frequency or an array of frequencies (rad/s), vectorized."""
    amplitudes, times = command.steps()
    w = np.asarray(w, dtype=float)
    phase = np.multiply.outer(w, times)
    return np.hypot(np.cos(phase) @ amplitudes, np.sin(phase) @ amplitudes)


def sensitivity_curve(
    command: OnOffCommand, w0: float, ratio_span: tuple[float, float] = (0.5, 1.5),
    points: int = 1000,
) -> tuple[np.ndarray, np.ndarray]:
    """(w / w0, V(w)) over ``points`` normalized frequencies in ``ratio_span``."""
    ratios = np.linspace(ratio_span[0], ratio_span[1], points)
    return ratios, residual(command, ratios * w0)


def insensitivity(command: OnOffCommand, w0: float, level: float = TOLERANCE) -> float:
    """Width of the contiguous frequency band around ``w0`` where V <= ``level``, divided by
    ``w0`` (0 when V(w0) > level). Band edges are found by bracketing and Brent's method.
    """
    v = lambda w: float(residual(command, w)) - level  # noqa: E731 - a local scalar function
    if v(w0) > 0.0:
        return 0.0
    # The residual varies on the scale of 1/duration in w; step by a fraction of that.
    step = min(0.01 * w0, 0.25 / max(command.duration, 1e-9))
    edges = []
    for direction in (-1.0, 1.0):
        inner = w0
        outer = w0 + direction * step
        while v(outer) <= 0.0:
            inner, outer = outer, outer + direction * step
            if outer <= 0.0 or abs(outer - w0) > 10.0 * w0:
                outer = None
                break
        edges.append(inner if outer is None else brentq(v, inner, outer, xtol=1e-12 * w0))
    return (edges[1] - edges[0]) / w0
