"""The crane behind the drive model, advanced one held velocity setpoint at a time: what the
streamer's in-process plant driver calls once per period.

Linear model: the modal closed form of cfstream.sim.modal (exact for any step, split where the drive
switches); the rotation exp(lambda dt) of a full step is cached per dt. Nonlinear model: RK4
of cfstream.sim.nonlinear on each drive segment.
"""

from __future__ import annotations

import cmath
import math
from dataclasses import dataclass

import numpy as np

from cfstream.sim.crane import CraneParams, crane_linear_model, crane_mode_shapes
from cfstream.sim.drive_model import DriveLoop, DriveModel
from cfstream.sim.modal import advance_mode, oscillation_amplitude
from cfstream.sim.nonlinear import CraneDynamics


class CraneStepper:
    """The crane behind the drive model, advanced one held setpoint at a time."""

    def __init__(self, params: CraneParams, drive: DriveModel, *, nonlinear: bool = False,
                 position: float = 0.0) -> None:
        self.drive = drive
        self.nonlinear = nonlinear
        self._loop = DriveLoop(drive, position=position)
        self._hang(params)

    def _hang(self, params: CraneParams) -> None:
        """Carry the crane ``params``, hanging at rest."""
        self.params = params
        self._model = crane_linear_model(params)
        self._modes = tuple(zip(self._model.frequencies, self._model.poles, strict=True))
        self._eta = [0.0] * len(self._modes)
        self._deta = [0.0] * len(self._modes)
        self._rotations: dict[float, tuple[complex, ...]] = {}
        # a partial step: advance_mode's exp
        self._no_rotations: tuple[complex | None, ...] = (None,) * len(self._modes)
        self._decay_rate = self.drive.decay_rate
        self._dynamics = CraneDynamics(params) if self.nonlinear else None
        self._angles: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)

    # -- read-only state ------------------------------------------------------------------------

    @property
    def position(self) -> float:
        """Trolley position (m)."""
        return self._loop.position

    @property
    def velocity(self) -> float:
        """Trolley velocity (m/s)."""
        return self._loop.velocity

    @property
    def time(self) -> float:
        """Seconds since construction."""
        return self._loop.time

    @property
    def settled(self) -> bool:
        """Whether the drive loop has settled (sim.drive_model.DriveLoop.settled): holding the
        last setpoint, the trolley's acceleration stays 0 or a pure exponential decay."""
        return self._loop.settled

    @property
    def deflection(self) -> float:
        """The hook's horizontal offset from the trolley (m)."""
        if self._dynamics is not None:
            return self.params.cable_length * math.sin(self._angles[0])
        total = 0.0  # a plain loop: read once per streamer cycle, a generator costs more
        for gain, eta in zip(self._model.deflection_gains, self._eta, strict=True):
            total += gain * eta
        return total

    def state(self) -> tuple[float, float, float]:
        """(position, velocity, deflection): what a drive feeds back, read in one call (the
        plant drive samples it every period)."""
        return self._loop.position, self._loop.velocity, self.deflection

    def modal_state(self) -> tuple[np.ndarray, np.ndarray]:
        """(eta, eta') of the linear modes; for the nonlinear model, the angles and rates
        projected onto them (the small-swing modal content)."""
        if self._dynamics is None:
            return np.array(self._eta), np.array(self._deta)
        _, shapes = crane_mode_shapes(self.params)
        th1, th2, w1, w2 = self._angles
        inverse = np.linalg.inv(shapes)
        if self.params.single:  # one coordinate, theta1
            return inverse @ np.array([th1]), inverse @ np.array([w1])
        return inverse @ np.array([th1, th2]), inverse @ np.array([w1, w2])

    def residual_sway(self) -> float:
        """Amplitude (m) of the hook's free oscillation left if the trolley stays at rest from
        now: sim.modal.oscillation_amplitude of the modal state (the largest hook offset the
        free swing reaches; it decays if the model is damped)."""
        eta, deta = self.modal_state()
        return float(oscillation_amplitude(self._model, eta, deta, self._model.deflection_gains))

    def displace(self, hook: float) -> None:
        """Start the load swinging, as something unseen would (a gust, a snag let go): the
        cable turned so the hook stands ``hook`` m from under the trolley, the rigging
        hanging with it, everything at rest."""
        theta = math.asin(hook / self.params.cable_length)
        self._angles = (theta, 0.0, 0.0, 0.0)
        _, shapes = crane_mode_shapes(self.params)
        self._eta = [float(x) for x in np.linalg.solve(shapes, [theta, 0.0])]
        self._deta = [0.0] * len(self._modes)

    # -- stepping -------------------------------------------------------------------------------

    def rehang(self, params: CraneParams) -> None:
        """Carry another crane from now (the hoist moved, a load was picked or set down),
        hanging at rest where the trolley is: the hoist is changed with the crane at rest. The
        same crane again changes nothing (its swing goes on)."""
        if params != self.params:
            self._hang(params)

    def advance(self, velocity_setpoint: float, dt: float) -> None:
        """Hold ``velocity_setpoint`` (m/s) for ``dt`` s through the drive model."""
        segments = self._loop.advance(velocity_setpoint, dt)
        if self._dynamics is not None:
            lag = self.drive.lag
            for seg in segments:
                self._angles = self._dynamics.integrate(self._angles, seg.duration, seg.accel,
                                                        seg.decay_accel, lag)
            return
        # Loop invariants bound to locals: this runs once per streamer cycle.
        rate, zeta, modes = self._decay_rate, self._model.damping_ratio, self._modes
        eta, deta = self._eta, self._deta
        for duration, accel, decay_accel, _, _, _ in segments:
            if duration != dt:
                rotations = self._no_rotations
            else:  # the cache's hit inline: one method call less per period
                rotations = self._rotations.get(dt) or self._rotations_for(dt)
            for j, (w, pole) in enumerate(modes):
                eta[j], deta[j] = advance_mode(eta[j], deta[j], duration, accel, decay_accel,
                                               rate, w, zeta, pole, cmath.exp, rotations[j])

    def _rotations_for(self, dt: float) -> tuple[complex, ...]:
        """exp(lambda_j dt) of every mode for a step length not cached yet; the cache keeps
        the last few."""
        rotations = self._rotations[dt] = tuple(cmath.exp(p * dt) for _, p in self._modes)
        if len(self._rotations) > 8:
            self._rotations.pop(next(iter(self._rotations)))
        return rotations


@dataclass(frozen=True)
class SteppedMove:
    """What a sequence of setpoints did to the crane, stepped period by period."""

    duration: float  #: s from the first setpoint until the drive loop settled
    max_deflection: float  #: m, the largest |hook offset| seen at the sample points
    residual_sway: float  #: m, CraneStepper.residual_sway once the drive has settled
    position: float  #: m, where the trolley ended


#: Multiples of the drive lag waited after the loop settles: its exponential tail has then
#: fallen to e^-10 (5e-5) of the error it started from.
TAIL_LAGS = 10.0


def step_setpoints(stepper: CraneStepper, setpoints: np.ndarray, period: float,
                   samples_per_period: int = 4) -> SteppedMove:
    """Hold each setpoint for ``period`` s (as the streamer's drive does), then the last one
    until the drive loop has settled and TAIL_LAGS lags more; the deflection is sampled
    ``samples_per_period`` times a period (at 35 ms and 4 samples, a 2.4 s swing's peak is
    missed by under 0.02 %). For the nonlinear model, which has no closed-form response."""
    step = period / samples_per_period
    peak = 0.0

    def hold(velocity: float, periods: int = 1) -> None:
        nonlocal peak
        for _ in range(periods * samples_per_period):
            stepper.advance(velocity, step)
            peak = max(peak, abs(stepper.deflection))

    for velocity in setpoints:
        hold(float(velocity))
    last = float(setpoints[-1])
    while not stepper.settled:
        hold(last)
    duration = stepper.time
    hold(last, math.ceil(TAIL_LAGS * stepper.drive.lag / period))
    return SteppedMove(duration, peak, stepper.residual_sway(), stepper.position)
