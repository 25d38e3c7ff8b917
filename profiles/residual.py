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
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from cfstream.profiles.onoff import OnOffCommand

#: The paper's tolerable vibration level for insensitivity (fraction of a step's).
TOLERANCE = 0.05

#: Frequencies evaluated by the first vectorized chunk while scanning for an insensitivity band
#: edge; each further chunk doubles, up to _MAX_SCAN_CHUNK (an edge is usually in the first).
_SCAN_CHUNK = 512
_MAX_SCAN_CHUNK = 65536

#: At most this many grid frequencies per band edge. A command lasting more than about 4000
#: periods of the mode would need more at the usual resolution (V oscillates on the scale
#: 1 / duration in w); the grid is coarsened instead, to a step of 11 w0 / _MAX_SCAN_POINTS
#: (1.05e-5 w0), which bounds the scan's cost. An edge is then where this grid first sees V
#: above the level; an excursion narrower than the step may go unseen.
_MAX_SCAN_POINTS = 2**20


def residual(command: OnOffCommand, w: np.ndarray | float) -> np.ndarray:
    """V(w) for one frequency or an array of frequencies (rad/s), vectorized.

    >>> c = OnOffCommand((0.0, 1.0), (1, 0), 1.0)  # a unit pulse: steps +1 at 0, -1 at 1
    >>> float(residual(c, 2.0 * np.pi)) < 1e-12, round(float(residual(c, np.pi)), 12)
    (True, 2.0)
    """
    return _magnitudes(*command.steps(), np.asarray(w, dtype=float))


#: How far a shaped trapezoid's deceleration steps may differ from its acceleration steps
#: negated, for :func:`residual_many` (levels are cumulative sums of the shaper's impulses).
SHAPED_ROUNDING = 1e-12


#: The phase half-width (rad) from which a grid point's coast factor is taken at its largest
#: around it (residual_many's ``spread``): neighbouring points 0.6 rad apart in phase or more
#: (the randomized run, bench/fuzz_robust.py, found sway above the tolerance between points
#: from 0.64 rad). Below it a crest between two points is at most 1 - cos(0.3), 4.5 %, above
#: the larger of their factors, which the robust design's margin and finer grid cover (that
#: run finds none above the tolerance there); above it, a long move over a wide box, the
#: grid's own values said nothing (4.4 times the tolerance found between them).
UNSAMPLED = 0.3


def residual_many(command: OnOffCommand, w: np.ndarray,
                  spread: np.ndarray | None = None) -> np.ndarray:
    """:func:`residual` at many frequencies, for the worst case over an uncertainty grid: a
    command that decelerates with its acceleration phase negated d later (every profile
    here, shaped or not) has V(w) = |S(w)| |1 - exp(j w d)| = 2 |S(w)| |sin(w d / 2)|, S over
    the acceleration phase's steps alone, which halves the phases to evaluate. The same
    values to rounding (tested); any other command is evaluated directly.

    With ``spread`` (rad/s, one per frequency: the frequencies are grid points standing for
    the plants around them), a long move's coast factor |sin(w d / 2)|, which swings from 0
    to 1 and back within 2 pi / d in w, is taken at its largest within w +- spread
    (:func:`coast_bound`) where neighbouring points are 0.6 rad or more apart in its phase
    (half-widths of UNSAMPLED): there the grid's own values say little of the plants
    between its points.
    |S| varies on the scale of the acceleration phase alone, which the grids resolve."""
    envelope = _acceleration_envelope(command, SHAPED_ROUNDING)
    if envelope is None:
        return residual(command, w)
    w = np.asarray(w, dtype=float)
    _, times = command.steps()
    shift = float(times[len(times) // 2] - times[0])
    half = envelope.scale * magnitudes(envelope.amplitudes, envelope.times, w)
    phase = 0.5 * w * shift
    coast = np.abs(np.sin(phase))
    if spread is not None:
        width = 0.5 * spread * shift
        unsampled = width >= UNSAMPLED
        if np.any(unsampled):
            coast[unsampled] = coast_bound(phase[unsampled], width[unsampled])
    result: np.ndarray = half * coast
    return result


def coast_bound(phase: np.ndarray, width: np.ndarray) -> np.ndarray:
    """The largest |sin x| for x within ``phase`` +- ``width`` (rad, elementwise): 1 where
    that interval holds a crest (pi / 2 + k pi), else the larger of its ends'."""
    crest = np.abs(np.mod(phase, math.pi) - 0.5 * math.pi) <= width
    ends = np.maximum(np.abs(np.sin(phase - width)), np.abs(np.sin(phase + width)))
    bound: np.ndarray = np.where(crest, 1.0, ends)
    return bound


def damped_residual(command: OnOffCommand, w: float, zeta: float) -> float:
    """V of a mode w (rad/s, undamped) with damping ratio ``zeta``, at the command's end: the
    shaper literature's residual vibration,

        V = exp(-zeta w t_N) |sum_i A_i exp((zeta w + j w_d) t_i)|,  w_d = w sqrt(1 - zeta^2)

    (t_N the last step), 1 for one unit step; :func:`residual` at zeta = 0. Equal on-off
    pulses cannot cancel a damped mode exactly: this is what the damping leaves.

    >>> c = OnOffCommand((0.0, 1.0), (1, 0), 1.0)
    >>> round(damped_residual(c, 2.0 * np.pi, 0.0), 12), round(damped_residual(c, 1.0, 0.5), 4)
    (0.0, 0.7629)
    """
    amplitudes, times = command.steps()
    if not times.size:
        return 0.0
    wd = w * math.sqrt(1.0 - zeta * zeta)
    shifted = times - times[-1]  # exp(zeta w (t_i - t_N)) <= 1: no overflow on long moves
    return float(abs(np.sum(amplitudes * np.exp(complex(zeta * w, wd) * shifted))))


def _magnitudes(amplitudes: np.ndarray, times: np.ndarray, w: np.ndarray | float) -> np.ndarray:
    """|sum_i A_i exp(j w t_i)| at each frequency of ``w`` (directly, one phase per step)."""
    phase = np.multiply.outer(w, times)
    magnitudes: np.ndarray = np.hypot(np.cos(phase) @ amplitudes, np.sin(phase) @ amplitudes)
    return magnitudes


#: How far steps may be from mirror symmetry (amplitudes, relative to the largest; times,
#: relative to the span) for :func:`magnitudes` to take them as mirrored: rounding only.
MIRROR_ROUNDING = 1e-13


def magnitudes(amplitudes: np.ndarray, times: np.ndarray, w: np.ndarray) -> np.ndarray:
    """|sum_i A_i exp(j w t_i)| at each frequency of ``w``, with half the phases, and real
    ones, when the steps mirror about their centre c (t_(n-1-i) = 2 c - t_i and A_(n-1-i) =
    +-A_i, as a symmetric shaper and a shaped trapezoid's acceleration phase do): the sum is
    then exp(j w c) times 2 sum_(i < n/2) A_i cos(w (t_i - c)) (plus the middle step) or
    2 j sum_(i < n/2) A_i sin(w (t_i - c)): one cosine or sine per pair of steps where the
    direct sum takes both for each step. Other steps are summed directly; the same values to
    rounding (tested)."""
    sign = _mirror(amplitudes, times)
    if sign is None:
        return _magnitudes(amplitudes, times, w)
    half = len(times) // 2
    phase = np.multiply.outer(w, times[:half] - 0.5 * (times[0] + times[-1]))
    if sign > 0.0:
        total = np.cos(phase) @ (2.0 * amplitudes[:half])
        if len(times) % 2:
            total = total + amplitudes[half]
    else:  # the middle step of an odd count is its own negative: 0
        total = np.sin(phase) @ (2.0 * amplitudes[:half])
    result: np.ndarray = np.abs(total)
    return result


def _mirror(amplitudes: np.ndarray, times: np.ndarray) -> float | None:
    """+1 (-1) when the steps mirror about their centre with equal (opposite) amplitudes,
    to MIRROR_ROUNDING; None otherwise."""
    if len(times) < 2:
        return None
    span = float(times[-1] - times[0])
    if np.max(np.abs(times + times[::-1] - (times[0] + times[-1]))) > MIRROR_ROUNDING * span:
        return None
    largest = float(np.max(np.abs(amplitudes)))
    for sign in (1.0, -1.0):
        if np.max(np.abs(amplitudes - sign * amplitudes[::-1])) <= MIRROR_ROUNDING * largest:
            return sign
    return None


def residual_on_grid(command: OnOffCommand, w_first: float, w_step: float,
                     count: int) -> np.ndarray:
    """V(w) at the ``count`` evenly spaced frequencies w_first + k w_step.

    The same values as :func:`residual`, with about 2 sqrt(count) complex exponentials per
    step instead of count: writing k = b B + j, exp(j w_k t) = exp(j (w_first + j dw) t) *
    exp(j b B dw t), so the sums over the steps for every k form one (count/B x n) @ (n x B)
    matrix product. Each term is one product of two directly computed exponentials, so the
    rounding is that of the direct evaluation (no recurrence accumulates error).
    """
    return magnitudes_on_grid(*command.steps(), w_first, w_step, count)


def magnitudes_on_grid(amplitudes: np.ndarray, times: np.ndarray, w_first: float,
                        w_step: float, count: int) -> NDArray[np.float64]:
    """|sum_i A_i exp(j w t_i)| on the grid of :func:`residual_on_grid`."""
    block = max(1, math.isqrt(count))
    blocks = -(-count // block)
    inner = np.exp(1j * np.multiply.outer(w_first + w_step * np.arange(block), times))
    outer = np.exp(1j * np.multiply.outer(w_step * block * np.arange(blocks), times))
    sums: NDArray[np.complex128] = outer @ (inner * amplitudes).T
    return np.abs(sums.ravel()[:count])


def sensitivity_curve(
    command: OnOffCommand, w0: float, ratio_span: tuple[float, float] = (0.5, 1.5),
    points: int = 1000,
) -> tuple[np.ndarray, np.ndarray]:
    """(w / w0, V(w)) over ``points`` evenly spaced normalized frequencies in ``ratio_span``.

    >>> from cfstream.profiles.closed_form import closed_form_single_mode
    >>> c = closed_form_single_mode(1.0, 1.0, 1.0, 5.0).command
    >>> ratios, v = sensitivity_curve(c, 1.0, points=5)
    >>> ratios.tolist(), bool(v[2] < 1e-12)
    ([0.5, 0.75, 1.0, 1.25, 1.5], True)
    """
    ratios = np.linspace(ratio_span[0], ratio_span[1], points)
    step = (ratio_span[1] - ratio_span[0]) / (points - 1) if points > 1 else 0.0
    return ratios, residual_on_grid(command, ratio_span[0] * w0, step * w0, points)


@dataclass(frozen=True)
class _Magnitude:
    """scale * |sum_i A_i exp(j w t_i)| over some steps: V itself, or a bound on it."""

    amplitudes: np.ndarray
    times: np.ndarray
    scale: float = 1.0

    def at(self, w: float) -> float:
        return self.scale * float(_magnitudes(self.amplitudes, self.times, w))

    def on_grid(self, w_first: float, w_step: float, count: int) -> np.ndarray:
        return self.scale * magnitudes_on_grid(self.amplitudes, self.times, w_first, w_step,
                                                count)

    def grid_step(self, w0: float) -> float:
        """Well below the scale 1 / (time span) on which it varies in w."""
        span = float(self.times[-1] - self.times[0]) if len(self.times) else 0.0
        return min(0.01 * w0, 0.25 / max(span, 1e-9))


def _acceleration_envelope(command: OnOffCommand, rounding: float = 0.0) -> _Magnitude | None:
    """2 |S(w)|, S the acceleration phase's step transform, when the command is that phase
    followed by its negative t9 later (every pulse-train closed form and bang-coast-bang;
    a shaped trapezoid's steps to ``rounding``, their levels being sums): then V(w) = |S(w)|
    |1 - exp(j w t9)| <= 2 |S(w)|, and V reaches the bound within every 2 pi / t9 in w. None
    for a command of another shape."""
    amplitudes, times = command.steps()
    half = len(times) // 2
    if len(times) != 2 * half or half == 0:
        return None
    shift = times[half:] - times[:half]
    if (np.max(np.abs(amplitudes[half:] + amplitudes[:half])) > rounding
            or np.ptp(shift) > 1e-12 * command.duration or shift[0] <= times[half - 1]):
        return None
    return _Magnitude(amplitudes[:half], times[:half], 2.0)


def _band_edge(v: _Magnitude, w0: float, step: float, limit: float,
               level: float) -> float | None:
    """The first frequency from ``w0`` toward ``limit`` (in steps of signed ``step``) where
    ``v`` rises above ``level``, refined by Brent's method; None if it stays below up to
    ``limit``; ``w0`` itself if it is above already."""
    if v.at(w0) > level:
        return w0
    start, chunk = w0, _SCAN_CHUNK
    while (limit - start) * step > 0.0:
        count = min(chunk, math.ceil((limit - start) / step))
        above = np.flatnonzero(v.on_grid(start + step, step, count) > level)
        if above.size:
            outer = start + step * (above[0] + 1)
            inner = outer - step
            # scipy.optimize is imported here, not at the top: it takes half a second, which
            # every cfstream command (cfstream status included) would pay at start.
            from scipy.optimize import brentq

            return brentq(lambda w: v.at(w) - level, min(inner, outer), max(inner, outer),
                          xtol=1e-12 * w0)
        start += step * count
        chunk = min(2 * chunk, _MAX_SCAN_CHUNK)
    return None


def insensitivity(command: OnOffCommand, w0: float, level: float = TOLERANCE) -> float:
    """Width of the contiguous frequency band around ``w0`` where V <= ``level``, divided by
    ``w0`` (0 when V(w0) > level): the paper's "5 % insensitivity" (Fig. 10).

    The band is searched between 0 and 11 w0, scanned outward on a grid, vectorized, and each
    edge refined by Brent's method. The grid step is well below the scale on which V varies
    (1 / duration in w), but at most _MAX_SCAN_POINTS per edge. Two upper bounds on V skip
    most of the scan when the command is long:

    * below w = level / U (U the fuel) V <= w U <= level, since each on-segment of width h
      adds |1 - exp(j w h)| = 2 |sin(w h / 2)| <= w h to V: nothing there is scanned;
    * for a command that decelerates with its acceleration phase negated (every profile
      here), V <= 2 |S(w)| (_acceleration_envelope), which varies only on the scale of the
      acceleration phase: V is scanned from where that bound first exceeds the level, and
      crosses within about one 2 pi / t9 of it.

    >>> from cfstream.profiles.closed_form import closed_form_single_mode
    >>> c = closed_form_single_mode(1.0, 1.0, 1.0, 5.0).command
    >>> 0.0 < insensitivity(c, 1.0) < 0.5
    True
    """
    v = _Magnitude(*command.steps())
    if v.at(w0) > level:
        return 0.0
    top = 11.0 * w0
    below_level = level / command.fuel  # V <= level on [0, below_level]
    envelope = _acceleration_envelope(command)

    coarsest = top / _MAX_SCAN_POINTS

    def edge(start: float, limit: float) -> float | None:
        sign = 1.0 if limit > start else -1.0
        if envelope is not None:
            bound_edge = _band_edge(envelope, start,
                                    sign * max(envelope.grid_step(w0), coarsest), limit, level)
            if bound_edge is None:
                return None
            start = bound_edge
        # V at its own resolution for _MAX_SCAN_POINTS steps (the crossing right after the
        # envelope's is within them), then on the coarsened grid.
        step = sign * v.grid_step(w0)
        window = start + step * _MAX_SCAN_POINTS
        window = min(window, limit) if sign > 0 else max(window, limit)
        found = _band_edge(v, start, step, window, level)
        if found is not None or window == limit or abs(step) >= coarsest:
            return found
        return _band_edge(v, window, sign * coarsest, limit, level)

    low = edge(w0, below_level) if w0 > below_level else None
    high = edge(max(w0, below_level), top) if below_level < top else None
    return ((top if high is None else high) - (0.0 if low is None else low)) / w0
