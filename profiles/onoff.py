"""The on-off command type and its exact (closed-form) evaluation.

An on-off command is piecewise-constant acceleration: level ``levels[i]`` in {-1, 0, +1} times
``alpha`` holds from ``switch_times[i]`` to ``switch_times[i+1]``; the last level is 0 (rest).
Velocity is piecewise linear and position piecewise quadratic, so everything here is evaluated
exactly from segment start values; nothing is integrated numerically.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import Self

import numpy as np
from numpy.typing import NDArray

from cfstream.errors import PlanError

#: Two switch times closer than this (relative to the command's duration) are one switch.
#: Merging them removes zero-length segments that appear when two pulses exactly touch.
MERGE_TOLERANCE = 1e-12

#: The acceleration levels of an on-off command (times alpha).
LEVELS = frozenset((-1, 0, 1))


def _ascending_from_zero(times: Sequence[float]) -> bool:
    """Whether ``times`` start at 0 and ascend strictly to a finite last one: then all are
    finite (and a NaN anywhere fails a comparison)."""
    if times[0] != 0.0 or not math.isfinite(times[-1]):
        return False
    previous = 0.0
    for time in times[1:]:
        if not previous < time:
            return False
        previous = time
    return True


@dataclass(frozen=True)
class OnOffCommand:
    """Rest-to-rest on-off acceleration command.

    Parameters
    ----------
    switch_times : tuple of float
        Times (s) at which the acceleration level changes; ascending, the first is 0.
    levels : tuple of int (float in a subclass)
        Acceleration level after each switch: -1, 0 or +1. The last is 0.
    alpha : float
        Acceleration magnitude (m/s^2, or force-to-mass ratio) of an "on" level.

    Examples
    --------
    >>> c = OnOffCommand((0.0, 1.0, 3.0, 4.0), (1, 0, -1, 0), 0.5)
    >>> c.duration, c.fuel, c.peak_velocity, c.distance
    (4.0, 2.0, 0.5, 1.5)
    """

    switch_times: tuple[float, ...]
    levels: tuple[float, ...]
    alpha: float

    def _known_levels(self) -> bool:
        """Whether every level is an on-off one (-1, 0, +1): the check a subclass with other
        levels (cfstream.profiles.shapers.ShapedCommand) replaces."""
        try:
            return LEVELS.issuperset(self.levels)
        except TypeError:  # an unhashable level (a list, say) is no level either
            return False

    def __post_init__(self) -> None:
        # Plain Python, one loop per tuple: a command has tens of switches and every planned
        # command passes here, so numpy's per-call overhead, or chains of generators (which
        # cost more than the checks they run), would dominate the planner's hot path. The
        # numpy segment table is built on first use.
        t, levels = self.switch_times, self.levels
        if len(t) != len(levels) or len(t) < 2:
            raise PlanError("command", "needs matching switch times and levels (at least 2)")
        if not _ascending_from_zero(t):
            raise PlanError("command", "switch times must be finite, strictly ascending from 0")
        if not self._known_levels() or levels[-1] != 0:
            raise PlanError("command", "levels must be -1, 0 or +1 and end at 0")
        if not (math.isfinite(self.alpha) and self.alpha > 0):
            raise PlanError("alpha", "must be a positive finite number")

    @cached_property
    def _segments(
        self,
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Per segment: start time, acceleration, and velocity and position at its start."""
        t = np.asarray(self.switch_times, dtype=float)
        a = self.alpha * np.asarray(self.levels, dtype=float)
        dt = np.diff(t)
        v0 = np.concatenate(([0.0], np.cumsum(a[:-1] * dt)))
        x0 = np.concatenate(([0.0], np.cumsum(v0[:-1] * dt + 0.5 * a[:-1] * dt * dt)))
        return t, a, v0, x0

    # -- construction -------------------------------------------------------------------------

    @classmethod
    def from_pulses(
        cls, starts: Iterable[float], widths: Iterable[float], signs: Iterable[int], alpha: float
    ) -> OnOffCommand:
        """Build a command from rectangular pulses (start, width, sign +1/-1), in any order.

        Pulses may touch (one ends where the next starts: the switches merge) but must not
        overlap: an on-off actuator has one level at a time.
        """
        pulses = sorted(zip(map(float, starts), map(float, widths), map(int, signs),
                            strict=True))
        end = max(start + width for start, width, _ in pulses)
        return cls(*_merged_switches(pulses, end), float(alpha))

    @classmethod
    def from_pulse_train(
        cls, starts: Sequence[float], width: float, signs: Sequence[int], alpha: float
    ) -> OnOffCommand:
        """:meth:`from_pulses` for pulses of one ``width`` whose ``starts`` (float) already
        ascend, as a pulse train's do when built in order (cfstream.profiles.pulse_train).

        The planner builds one of these per command: knowing the order saves sorting, and
        with one width the last pulse ends last. A start before the previous pulse's end (by
        more than the merge tolerance) is refused as an overlap, as it is there.
        """
        end = starts[-1] + width
        pulses = zip(starts, [width] * len(starts), signs, strict=True)
        return cls(*_merged_switches(pulses, end), float(alpha))

    def mirrored(self) -> Self:
        """The same command with every level negated (the move in the other direction)."""
        return type(self)(self.switch_times, tuple(-lv for lv in self.levels), self.alpha)

    # -- scalar properties --------------------------------------------------------------------

    @property
    def duration(self) -> float:
        """Time of the last switch (s): the command is at rest from then on."""
        return float(self.switch_times[-1])

    @property
    def fuel(self) -> float:
        """Total on-time (s): the time spent at a non-zero level, each weighted by its |level|
        (the integral of |a| / alpha; for -1/0/+1 levels the plain on-time)."""
        t, levels = self.switch_times, self.levels
        return math.fsum(abs(levels[i]) * (t[i + 1] - t[i]) for i in range(len(t) - 1)
                         if levels[i] != 0)

    @cached_property
    def peak_velocity(self) -> float:
        """Largest |velocity| (m/s); attained at a switch, velocity being piecewise linear."""
        return float(np.max(np.abs(self._segments[2])))

    @property
    def final_velocity(self) -> float:
        """Velocity at the end of the command (0 up to rounding for a rest-to-rest command)."""
        return float(self._segments[2][-1])

    @property
    def distance(self) -> float:
        """Position at the end of the command (m)."""
        return float(self._segments[3][-1])

    def steps(self) -> tuple[np.ndarray, np.ndarray]:
        """The equivalent sequence of acceleration steps: amplitudes A_i (level changes) and
        times t_i, so that a(t) = alpha * sum_i A_i H(t - t_i). Zero-amplitude steps are dropped.
        """
        levels = np.asarray(self.levels, dtype=float)
        amplitudes = np.diff(np.concatenate(([0.0], levels)))
        keep = amplitudes != 0
        return amplitudes[keep], np.asarray(self.switch_times, dtype=float)[keep]

    # -- evaluation over arrays of t ---------------------------------------------------------

    def _locate(self, t: np.ndarray | float) -> tuple[NDArray[np.intp], NDArray[np.float64]]:
        times = self._segments[0]
        # Before the start: rest at 0. After the end the level is 0, so the last segment's
        # polynomial holds on (constant velocity, which is 0 for a rest-to-rest command).
        tc = np.maximum(np.asarray(t, dtype=float), 0.0)
        seg = np.clip(np.searchsorted(times, tc, side="right") - 1, 0, len(times) - 1)
        return seg, tc - times[seg]

    def acceleration(self, t: np.ndarray | float) -> np.ndarray:
        """Acceleration at times t (0 before the start and after the end)."""
        t = np.asarray(t, dtype=float)
        seg, _ = self._locate(t)
        a = self._segments[1][seg]
        return np.where((t < 0.0) | (t >= self.duration), 0.0, a)

    def velocity(self, t: np.ndarray | float) -> np.ndarray:
        """Velocity at times t, exact (piecewise linear)."""
        seg, tau = self._locate(t)
        _, a, v0, _ = self._segments
        return v0[seg] + a[seg] * tau

    def position(self, t: np.ndarray | float) -> np.ndarray:
        """Position at times t, exact (piecewise quadratic); 0 before the start."""
        seg, tau = self._locate(t)
        _, a, v0, x0 = self._segments
        return x0[seg] + v0[seg] * tau + 0.5 * a[seg] * tau * tau


def _merged_switches(
    pulses: Iterable[tuple[float, float, int]], end: float
) -> tuple[tuple[float, ...], tuple[int, ...]]:
    """Switch times and levels of pulses (start, width, sign) taken in ascending start order,
    ``end`` the latest pulse end (it scales the merge tolerance)."""
    tol = MERGE_TOLERANCE * max(end, 1.0)
    # One pass; the last entry is always the previous pulse's end (level 0), or t = 0.
    times: list[float] = [0.0]
    levels: list[int] = [0]
    for start, width, sign in pulses:
        previous = times[-1]
        if start < previous - tol:
            raise PlanError("command", "pulses overlap")
        if start - previous > tol:
            times.append(start)
            levels.append(sign)
        elif len(levels) > 1 and levels[-2] == sign:  # touches a pulse of its sign: extend
            times.pop()
            levels.pop()
        else:  # touches the previous switch: switch straight to this level there
            levels[-1] = sign
        times.append(start + width)
        levels.append(0)
    if levels[0] == 0:  # a command starting with a coast: impossible
        raise PlanError("command", "first pulse must start at t = 0")
    return tuple(times), tuple(levels)
