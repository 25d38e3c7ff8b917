"""Each axis's sway across moves: what the streamed setpoints left in its modes, corrected
by what its drive measures where it can.

A :class:`SwayTracker` lives as long as the drives do (one ``cfstream run``: a job and its
steps; the daemon: every job between two reloads). It holds each axis's modal state, the
shaped stop's :class:`~cfstream.profiles.stop.SwayState` in the axis's modes (damped as its
config says). It is the one source of truth of the sway: each run of the loop starts its
in-loop tracking (:class:`~cfstream.streamer.loop.stopping.Stops`, which a shaped stop plans
from) from :meth:`SwayTracker.current` and hands its end state back (:meth:`carry`). Before a
move it answers how much the load sways and plans the small motion that cancels it: the
shaped stop from rest (:func:`~cfstream.profiles.stop.shaped_stop` with v0 = 0).

Where the drive reports the hook's deflection (:attr:`~cfstream.drivers.base.Drive.
reports_sway`) and the axis's modes come from a crane (their deflection gains known), the
loop corrects the state by each reading (:class:`~cfstream.profiles.observer.SwayObserver`,
its gain designed here once per axis); otherwise the model alone tells. Where the drive
reports the residual sway (SupportsResidual), the measured amplitude decides whether the axis
sways.

The estimate is sum_j |c_j| over the modes (unit input gain): for a crane, whose hook
offset is sum_j g_j eta_j with |g_j| <= 1 (the paper's: -0.733, -0.267), it bounds the hook's
swing from above.

A simulated drive (SupportsHold: its clock is the count of setpoints) does not swing between
runs, nor does anything on virtual time; a real axis swings on, so its modes are turned by the
wall-clock time since its last setpoint before they are read.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from cfstream.drivers.base import Drive, SupportsHold, SupportsResidual
from cfstream.profiles.observer import SwayObserver
from cfstream.profiles.stop import ShapedStop, StopModes, SwayState, shaped_stop
from cfstream.streamer.config import AxisConfig, Config


@dataclass(frozen=True)
class AxisSway:
    """How much one axis sways now (m): the model's ``estimate``, the drive's ``measured``
    (None where it cannot tell) and the ``tolerance`` it is held to."""

    axis: str
    estimate: float
    measured: float | None
    tolerance: float

    @property
    def amplitude(self) -> float:
        """The measured amplitude where there is one, else the estimate."""
        return self.estimate if self.measured is None else self.measured

    @property
    def exceeded(self) -> bool:
        """Whether the axis sways more than its tolerance."""
        return self.amplitude > self.tolerance

    def describe(self) -> str:
        """``trolley sways 1.234 cm (measured), above its residual_tolerance 0.500 cm``."""
        how = "estimated" if self.measured is None else "measured"
        return (f"{self.axis} sways {self.amplitude * 100:.3f} cm ({how}), above its "
                f"residual_tolerance {self.tolerance * 100:.3f} cm")


class _Axis:
    """One axis's modal state, and since when it has swung freely on the wall clock."""

    def __init__(self, config: AxisConfig, period: float) -> None:
        self.config = config
        self.state = SwayState(axis_modes(config, period))
        self.free_since_ns: int | None = None
        self._observer: SwayObserver | None = None

    def observer(self) -> SwayObserver | None:
        """The observer of this axis's modes (its gain designed on first use), None when
        the deflection gains of its modes are unknown."""
        if self._observer is None and self.config.sway_gains is not None:
            self._observer = SwayObserver(self.state.modes, self.config.sway_gains)
        return self._observer

    def amplitude(self) -> float:
        """sum_j |c_j| (m): the largest swing the modes reach together."""
        return float(self.state.amplitudes().sum())


def axis_modes(config: AxisConfig, period: float) -> StopModes:
    """The modes of an axis as its sway is tracked and stopped: its config's, damped as it
    says."""
    return StopModes(config.modes, config.damping_ratio, period)


class SwayTracker:
    """The sway state of every axis of ``config`` (see the module's docstring)."""

    def __init__(self, config: Config, observe: bool = True) -> None:
        """``observe``: correct the model by the drives' deflection readings where they have
        them (False: the model alone, as a peer to compare against)."""
        self.period = config.period
        self.observe = observe
        self._axes = {name: _Axis(axis, config.period) for name, axis in config.axes.items()}

    def reconfigured(self, config: Config) -> SwayTracker:
        """A tracker for a new config that keeps the state of each axis whose modes and
        period are unchanged (a reload does not calm the load)."""
        new = SwayTracker(config, self.observe)
        if config.period == self.period:
            for name, axis in new._axes.items():
                old = self._axes.get(name)
                if old is not None and old.state.modes == axis.state.modes:
                    new._axes[name] = old
                    old.config = axis.config
        return new

    def carry(self, name: str, state: SwayState, drive: Drive, virtual: bool) -> None:
        """Axis ``name``'s modal state at the end of a run of the loop (``state``, from the
        tracking in the loop: the modes this tracker's), on ``drive``; ``virtual``: the run
        was on virtual time."""
        axis = self._axes[name]
        axis.state = SwayState(state.modes, state.current(), 0.0)
        real = not virtual and not isinstance(drive, SupportsHold)
        axis.free_since_ns = time.monotonic_ns() if real else None

    def observer(self, name: str, drive: Drive) -> SwayObserver | None:
        """The observer that corrects axis ``name``'s state by ``drive``'s deflection
        readings; None when the drive reports none or the modes' gains are unknown."""
        return self._axes[name].observer() if self.observe and drive.reports_sway else None

    def state(self, name: str, drive: Drive) -> AxisSway:
        """How much axis ``name`` sways now."""
        axis = self._axes[name]
        self._turn(axis)
        measured = drive.residual_sway() if isinstance(drive, SupportsResidual) else None
        return AxisSway(name, axis.amplitude(), measured, axis.config.residual_tolerance)

    def current(self, name: str) -> SwayState:
        """Axis ``name``'s modal state now (a copy: the shaped stop of a run starts from it)."""
        axis = self._axes[name]
        self._turn(axis)
        return SwayState(axis.state.modes, axis.state.current(), axis.state.velocity)

    def cancel(self, name: str) -> ShapedStop | None:
        """The setpoints that bring axis ``name``'s modes to rest from where they are, within
        its limits: the shaped stop from rest; None when there are none (within the stop's
        horizon: a few periods of the slowest mode)."""
        axis = self._axes[name]
        self._turn(axis)
        stop = shaped_stop(axis.state.modes, axis.state.current(), 0.0, axis.config.v_max,
                           axis.config.a_max)
        return stop if isinstance(stop, ShapedStop) else None

    def _turn(self, axis: _Axis) -> None:
        """A real axis at rest has swung on since its last setpoint: its phasors turn by the
        wall-clock time since (exp(lambda t), the free motion of each mode)."""
        if axis.free_since_ns is not None:
            now = time.monotonic_ns()
            modes, seconds = axis.state.modes, (now - axis.free_since_ns) / 1e9
            axis.state = SwayState(modes, axis.state.current() * np.exp(modes.poles * seconds),
                                   axis.state.velocity)
            axis.free_since_ns = now
