"""Classical input shapers (ZV, ZVD, EI, two-hump EI) and shaped trapezoids.

A shaper is a sequence of positive impulses A_i at times t_i with sum A_i = 1. Convolved with
a reference acceleration it leaves a mode w with the residual of the reference times

    V_s(w) = |sum_i A_i exp(j w t_i)|        (undamped; the damped form is below)

which is the residual "as a fraction of the unshaped response": the standard scale on which
ZV, ZVD and EI are known (5 % insensitivity 0.064, 0.288 and 0.40 of the mode frequency).

The reference here is the fastest trapezoid within v_max and a_max (bang-coast-bang under the
``budget`` policy). Positive unit-sum impulses keep the convolved acceleration a weighted mean
of the trapezoid's (so |a| <= a_max) and the velocity likewise (|v| <= v_max); the levels are
fractions of alpha, which :class:`ShapedCommand` allows.

Damping: a mode w with damping ratio zeta decays between impulses, so the impulse at t_i is
weighted by exp(-zeta w t_i) and the times are multiples of the damped half period pi / w_d.
That makes the damped residual zero exactly where the undamped one is (it gives the textbook
ZV and ZVD with K = exp(-zeta pi / sqrt(1 - zeta^2))); for EI and two-hump EI it keeps their
humps at the same frequency ratios, the usual first-order design.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from cfstream.errors import PlanError
from cfstream.profiles.onoff import MERGE_TOLERANCE, OnOffCommand
from cfstream.profiles.residual import magnitudes, magnitudes_on_grid
from cfstream.profiles.validate import positive

#: The tolerable vibration of EI and two-hump EI (fraction of the unshaped response).
EI_TOLERANCE = 0.05


class ShapedCommand(OnOffCommand):
    """A piecewise-constant acceleration command whose levels are fractions of alpha in
    [-1, 1]: a trapezoid convolved with a positive unit-sum shaper. Evaluated exactly as an
    on-off command is (velocity piecewise linear, position piecewise quadratic)."""

    def _known_levels(self) -> bool:
        return all(isinstance(lv, int | float) and math.isfinite(lv) and abs(lv) <= 1.0
                   for lv in self.levels)


@dataclass(frozen=True)
class Shaper:
    """Positive impulses ``amplitudes`` (sum 1) at ascending ``times`` (s, the first 0)."""

    name: str
    amplitudes: tuple[float, ...]
    times: tuple[float, ...]

    @property
    def duration(self) -> float:
        """Time of the last impulse (s): what the shaper adds to a move."""
        return self.times[-1]

    def residual(self, w: np.ndarray | float) -> np.ndarray:
        """V_s(w), undamped: the shaped residual as a fraction of the unshaped one (half the
        phases for a shaper symmetric in time, as every undamped one here is)."""
        return magnitudes(np.asarray(self.amplitudes), np.asarray(self.times),
                          np.asarray(w, dtype=float))


def _damped(name: str, weights: Sequence[float], halves: Sequence[float], w: float,
            zeta: float) -> Shaper:
    """Undamped ``weights`` at ``halves`` half periods, for mode ``w`` (rad/s) with damping
    ``zeta``: times in damped half periods, each weight times exp(-zeta w t) (module doc)."""
    w = positive("modes", w)
    if not 0.0 <= zeta < 1.0:
        raise PlanError("damping", f"must be in [0, 1), got {zeta!r}")
    half = math.pi / (w * math.sqrt(1.0 - zeta * zeta))
    times = [h * half for h in halves]
    raw = [a * math.exp(-zeta * w * t) for a, t in zip(weights, times, strict=True)]
    total = math.fsum(raw)
    return Shaper(name, tuple(a / total for a in raw), tuple(times))


def zv(w: float, zeta: float = 0.0) -> Shaper:
    """Zero vibration: two impulses half a period apart."""
    return _damped("zv", (1.0, 1.0), (0.0, 1.0), w, zeta)


def zvd(w: float, zeta: float = 0.0) -> Shaper:
    """Zero vibration and derivative: ZV convolved with itself, one period long."""
    return _damped("zvd", (1.0, 2.0, 1.0), (0.0, 1.0, 2.0), w, zeta)


def ei(w: float, zeta: float = 0.0, tolerance: float = EI_TOLERANCE) -> Shaper:
    """Extra insensitive (Singer and Seering): V = ``tolerance`` at w, zero either side."""
    v = tolerance
    return _damped("ei", ((1 + v) / 4, (1 - v) / 2, (1 + v) / 4), (0.0, 1.0, 2.0), w, zeta)


def ei2(w: float, zeta: float = 0.0, tolerance: float = EI_TOLERANCE) -> Shaper:
    """Two-hump EI (Singhose): four impulses over 1.5 periods, V <= ``tolerance`` between
    three zeros, humps of exactly ``tolerance``."""
    v = tolerance
    x = (v * v * (math.sqrt(1.0 - v * v) + 1.0)) ** (1.0 / 3.0)
    a1 = (3.0 * x * x + 2.0 * x + 3.0 * v * v) / (16.0 * x)
    return _damped("ei2", (a1, 0.5 - a1, 0.5 - a1, a1), (0.0, 1.0, 2.0, 3.0), w, zeta)


#: name -> the shaper of one mode (w, zeta).
CLASSICAL = {"zv": zv, "zvd": zvd, "ei": ei, "ei2": ei2}


def convolve(shapers: Sequence[Shaper], name: str) -> Shaper:
    """The shaper whose transform is the product of ``shapers``' (one per mode, say)."""
    amplitudes, times = np.ones(1), np.zeros(1)
    for s in shapers:
        amplitudes = np.multiply.outer(amplitudes, s.amplitudes).ravel()
        times = np.add.outer(times, s.times).ravel()
    return Shaper(name, *_merged(amplitudes, times))


def _merged(amplitudes: np.ndarray, times: np.ndarray) -> tuple[tuple[float, ...],
                                                                 tuple[float, ...]]:
    """Impulses sorted by time, those closer than the merge tolerance summed into one."""
    order = np.argsort(times, kind="stable")
    tol = MERGE_TOLERANCE * max(float(times.max()), 1.0)
    out_t: list[float] = []
    out_a: list[float] = []
    for t, a in zip(times[order], amplitudes[order], strict=True):
        if out_t and t - out_t[-1] <= tol:
            out_a[-1] += float(a)
        else:
            out_t.append(float(t))
            out_a.append(float(a))
    return tuple(out_a), tuple(out_t)


def shaped(reference: OnOffCommand, shaper: Shaper) -> ShapedCommand:
    """``reference`` convolved with ``shaper``: steps A_i B_j at t_i + tau_j, merged, summed
    into levels. Levels within rounding of 0 or of +-1 are made exactly that."""
    steps, step_times = reference.steps()
    amplitudes = np.multiply.outer(steps, shaper.amplitudes).ravel()
    times = np.add.outer(step_times, shaper.times).ravel()
    merged_a, merged_t = _merged(amplitudes, times)
    levels = np.cumsum(merged_a)
    tol = 1e-12
    levels[np.abs(levels) < tol] = 0.0
    levels = np.clip(levels, -1.0, 1.0)
    levels[-1] = 0.0
    keep = np.concatenate(([True], np.diff(levels) != 0.0))
    switch_times = tuple(float(t) for t in np.asarray(merged_t)[keep])
    return ShapedCommand(switch_times, tuple(float(lv) for lv in levels[keep]),
                         reference.alpha)


def insensitivity(shaper: Shaper, w0: float, level: float = EI_TOLERANCE) -> float:
    """Width of the band around ``w0`` where V_s <= ``level``, over ``w0``: the standard
    scale (0 when V_s(w0) > level). Scanned on a grid of 1e-5 w0 over (0, 3 w0), evaluated
    blockwise (residual.magnitudes_on_grid: 2 sqrt(n) exponentials per impulse, not n)."""
    ratios = np.arange(1, 300_001) * 1e-5
    # A design's own level (EI's V(w0) = 5 %) counts as within it, rounding aside.
    v = magnitudes_on_grid(np.asarray(shaper.amplitudes), np.asarray(shaper.times),
                           1e-5 * w0, 1e-5 * w0, ratios.size)
    above = v > level * (1.0 + 1e-9)
    centre = 100_000 - 1
    if above[centre]:
        return 0.0
    low = np.flatnonzero(above[:centre])
    high = np.flatnonzero(above[centre:])
    lo = ratios[low[-1]] if low.size else 0.0
    hi = ratios[centre + high[0]] if high.size else ratios[-1]
    return float(hi - lo)
