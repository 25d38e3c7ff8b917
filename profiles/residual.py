"""Residual vibration of an on-off command, sensitivity curves and 5 % insensitivity.

A mode w driven by the acceleration a(t) = alpha * sum_i A_i H(t - t_i) is left, after the
last step, oscillating with amplitude (alpha / w^2) * |sum_i A_i exp(j w t_i)|. A single unit
step leaves alpha / w^2, so the normalized residual

    V(w) = |sum_i A_i exp(j w t_i)|                                  (cf. Eq. (2))

is the vibration relative to a step: the paper's "5 % of the vibration induced by a step" is
V <= 0.05. Taken over the whole command (acceleration and deceleration).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import brentq

from profiles.onoff import OnOffCommand

#: The paper's tolerable vibration level for insensitivity (fraction of a step's).
TOLERANCE = 0.05

#: Frequencies evaluated per vectorized chunk while scanning for an insensitivity band edge.
_SCAN_CHUNK = 512


def residual(command: OnOffCommand, w: np.ndarray | float) -> np.ndarray:
    """V(w) for one frequency or an array of frequencies (rad/s), vectorized.

    >>> c = OnOffCommand((0.0, 1.0), (1, 0), 1.0)  # a unit pulse: steps +1 at 0, -1 at 1
    >>> float(residual(c, 2.0 * np.pi)) < 1e-12, round(float(residual(c, np.pi)), 12)
    (True, 2.0)
    """
    amplitudes, times = command.steps()
    w = np.asarray(w, dtype=float)
    phase = np.multiply.outer(w, times)
    return np.hypot(np.cos(phase) @ amplitudes, np.sin(phase) @ amplitudes)


def residual_on_grid(command: OnOffCommand, w_first: float, w_step: float,
                     count: int) -> np.ndarray:
    """V(w) at the ``count`` evenly spaced frequencies w_first + k w_step.

    The same values as :func:`residual`, with about 2 sqrt(count) complex exponentials per
    step instead of count: writing k = b B + j, exp(j w_k t) = exp(j (w_first + j dw) t) *
    exp(j b B dw t), so the sums over the steps for every k form one (count/B x n) @ (n x B)
    matrix product. Each term is one product of two directly computed exponentials, so the
    rounding is that of the direct evaluation (no recurrence accumulates error).
    """
    amplitudes, times = command.steps()
    block = max(1, math.isqrt(count))
    blocks = -(-count // block)
    inner = np.exp(1j * np.multiply.outer(w_first + w_step * np.arange(block), times))
    outer = np.exp(1j * np.multiply.outer(w_step * block * np.arange(blocks), times))
    sums = outer @ (inner * amplitudes).T
    return np.abs(sums.ravel()[:count])


def sensitivity_curve(
    command: OnOffCommand, w0: float, ratio_span: tuple[float, float] = (0.5, 1.5),
    points: int = 1000,
) -> tuple[np.ndarray, np.ndarray]:
    """(w / w0, V(w)) over ``points`` evenly spaced normalized frequencies in ``ratio_span``.

    >>> from profiles.closed_form import closed_form_single_mode
    >>> c = closed_form_single_mode(1.0, 1.0, 1.0, 5.0).command
    >>> ratios, v = sensitivity_curve(c, 1.0, points=5)
    >>> ratios.tolist(), bool(v[2] < 1e-12)
    ([0.5, 0.75, 1.0, 1.25, 1.5], True)
    """
    ratios = np.linspace(ratio_span[0], ratio_span[1], points)
    step = (ratio_span[1] - ratio_span[0]) / (points - 1) if points > 1 else 0.0
    return ratios, residual_on_grid(command, ratio_span[0] * w0, step * w0, points)


def _band_edge(command: OnOffCommand, w0: float, step: float, limit: float,
               level: float) -> float:
    """The first frequency from ``w0`` toward ``limit`` (in steps of signed ``step``) where V
    rises above ``level``, refined by Brent's method; ``limit`` if V never does."""
    v = lambda w: float(residual(command, w)) - level  # noqa: E731 - a local scalar function
    start = w0
    while (limit - start) * step > 0.0:
        count = min(_SCAN_CHUNK, math.ceil((limit - start) / step))
        above = np.flatnonzero(residual_on_grid(command, start + step, step, count) > level)
        if above.size:
            outer = start + step * (above[0] + 1)
            inner = outer - step
            return brentq(v, min(inner, outer), max(inner, outer), xtol=1e-12 * w0)
        start += step * count
    return limit


def insensitivity(command: OnOffCommand, w0: float, level: float = TOLERANCE) -> float:
    """Width of the contiguous frequency band around ``w0`` where V <= ``level``, divided by
    ``w0`` (0 when V(w0) > level): the paper's "5 % insensitivity" (Fig. 10).

    The band is scanned outward on a grid, vectorized, and each edge refined by Brent's
    method. The grid step is well below the scale on which V varies (1 / duration in w). The
    band is searched between 0 and 11 w0.

    >>> from profiles.closed_form import closed_form_single_mode
    >>> c = closed_form_single_mode(1.0, 1.0, 1.0, 5.0).command
    >>> 0.0 < insensitivity(c, 1.0) < 0.5
    True
    """
    if float(residual(command, w0)) > level:
        return 0.0
    step = min(0.01 * w0, 0.25 / max(command.duration, 1e-9))
    low = _band_edge(command, w0, -step, 0.0, level)
    high = _band_edge(command, w0, step, 11.0 * w0, level)
    return (high - low) / w0
