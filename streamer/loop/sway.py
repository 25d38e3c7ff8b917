"""Each axis's sway across moves: what the streamed setpoints left in its design modes, and
what its drive measures where it can.

A :class:`SwayTracker` lives as long as the drives do (one ``cfstream run``: a job and its
steps; the daemon: every job between two reloads). After each run of the loop it takes in the
setpoints streamed (the cycle record) through the axis's modal model, the shaped stop's
:class:`~cfstream.profiles.stop.SwayState` (its design modes, undamped: an estimate that
never decays by itself errs on the side of cancelling); before a move it answers how much the
load sways and plans the small motion that cancels it: the shaped stop from rest
(:func:`~cfstream.profiles.stop.shaped_stop` with v0 = 0). Where the drive reports the sway
(SupportsResidual), the measured amplitude decides whether the axis sways; the phase, which a
cancel needs, is always the model's.

The estimate is sum_j |c_j| over the design modes (unit input gain): for a crane, whose hook
offset is sum_j g_j eta_j with |g_j| <= 1 (the paper's: -0.733, -0.267), it bounds the hook's
swing from above.

A simulated drive (SupportsHold: its clock is the count of setpoints) does not swing between
runs, nor does anything on virtual time; a real axis swings on, so its modes are turned by the
wall-clock time since its last setpoint before they are read.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from cfstream.drivers.base import Drive, SupportsHold, SupportsResidual
from cfstream.profiles.stop import ShapedStop, StopModes, SwayState, shaped_stop
from cfstream.streamer.config import AxisConfig, Config
from cfstream.streamer.loop.cycle_log import CycleRecord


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
        self.state = SwayState(StopModes(config.modes, 0.0, period))
        self.free_since_ns: int | None = None

    def amplitude(self) -> float:
        """sum_j |c_j| (m): the largest swing the modes reach together."""
        return float(self.state.amplitudes().sum())


class SwayTracker:
    """The sway state of every axis of ``config`` (see the module's docstring)."""

    def __init__(self, config: Config) -> None:
        self.period = config.period
        self._axes = {name: _Axis(axis, config.period) for name, axis in config.axes.items()}

    def reconfigured(self, config: Config) -> SwayTracker:
        """A tracker for a new config that keeps the state of each axis whose modes and
        period are unchanged (a reload does not calm the load)."""
        new = SwayTracker(config)
        if config.period == self.period:
            for name, axis in new._axes.items():
                old = self._axes.get(name)
                if old is not None and old.config.modes == axis.config.modes:
                    new._axes[name] = old
                    old.config = axis.config
        return new

    def observe(self, record: CycleRecord, drives: Mapping[str, Drive], virtual: bool) -> None:
        """Take in the setpoints of one run of the loop (``record``; the drives it streamed
        to, by axis); ``virtual``: it ran on virtual time. Each setpoint is held until the
        next cycle's tick (through skipped ticks too), the last until the final cycle's."""
        n = record.cycles
        if n == 0:
            return
        ticks = record.schedule.tick[:n].tolist()
        for i, name in enumerate(record.axes):
            axis = self._axes[name]
            self._turn(axis)
            sent = record.v_cmd[:n, i].tolist()
            for c in range(n - 1):  # the final cycle only reads
                if not math.isnan(sent[c]):
                    axis.state.send(sent[c], ticks[c + 1] - ticks[c])
            real = not virtual and not isinstance(drives[name], SupportsHold)
            axis.free_since_ns = time.monotonic_ns() if real else None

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
