"""The ``plant`` drive: the crane of sim/ behind its drive model, simulated in-process.

Each written setpoint is held for exactly one period Ts (the plant's clock is the count of
setpoints, not the wall clock; when the streamer skips overrun ticks it calls :meth:`hold`,
so the last setpoint is held through them as a real drive would), and the feedback is the
trolley's position and velocity and the hook's deflection at the end of that period, taken
once when the period has been simulated (as a drive samples its feedback at the end of a
cycle; :meth:`PlantDrive.read` then hands out that sample, so the streamer's read at the start
of the next cycle does not walk the crane model again while its caches are cold). Two
small fault hooks let tests exercise the watchdog: :meth:`PlantDrive.inject_fault` (a reported
fault; the simulated drive keeps following setpoints, so the controlled stop stays observable)
and :meth:`PlantDrive.drop_feedback`.

Settings (the ``drive:`` section of an axis, ``kind: plant``): :class:`PlantSection`, listed
in docs/reference/config.md.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from cfstream.drivers.base import Drive, Feedback
from cfstream.drivers.plant_settings import PlantSection
from cfstream.errors import DriveError
from cfstream.schema import validate
from cfstream.sim.crane import hung
from cfstream.sim.stepper import CraneStepper


class PlantDrive(Drive):
    """A simulated trolley drive carrying the paper's double-pendulum crane."""

    kind = "plant"

    def __init__(self, stepper: CraneStepper, period: float) -> None:
        self.stepper = stepper
        self.crane = stepper.params  # as configured; a move's hoist re-hangs it (hang)
        self.period = float(period)
        self._fault: str | None = None
        self._feedback_dropped = False
        self._setpoint = 0.0
        self._feedback = self._sample()

    @classmethod
    def from_settings(cls, settings: Mapping[str, Any], *, period: float,
                      key: str) -> PlantDrive:
        plant = validate(PlantSection, settings, key=key)
        return cls(plant.stepper(), period)

    # -- the Drive hooks ----------------------------------------------------------------------

    def _enable(self) -> None:
        if self._fault is not None:
            raise DriveError(f"plant drive cannot enable: {self._fault}")

    def _disable(self) -> None:
        """Nothing to switch off: the simulated drive just takes no more setpoints."""

    def _write(self, velocity: float) -> None:
        """Hold ``velocity`` for one period through the drive model and the crane."""
        self._setpoint = float(velocity)
        self.stepper.advance(self._setpoint, self.period)
        self._feedback = self._sample()

    def _read(self) -> Feedback | None:
        return None if self._feedback_dropped else self._feedback

    def _sample(self) -> Feedback:
        """The crane's state now: trolley position and velocity, hook deflection."""
        return Feedback(*self.stepper.state())

    @property
    def fault(self) -> str | None:
        return self._fault

    @property
    def reports_sway(self) -> bool:
        """Always: the simulated hook's deflection is known."""
        return True

    # -- optional abilities (cfstream.drivers.base.Supports*) ---------------------------------

    def hold(self, ticks: int) -> None:
        """Keep the last setpoint for ``ticks`` more periods: ticks the streamer skipped."""
        if self.enabled and ticks > 0:
            self.stepper.advance(self._setpoint, ticks * self.period)
            self._feedback = self._sample()

    def hang(self, cable_length: float | None, payload_mass: float | None) -> None:
        """Carry the configured crane at this cable length and payload (None: as configured)."""
        self.stepper.rehang(hung(self.crane, cable_length, payload_mass))

    def residual_sway(self) -> float:
        """Amplitude (m) of the hook's swing left if the trolley stays at rest from now."""
        return self.stepper.residual_sway()

    def position_at_rest(self) -> float:
        """Where the simulated trolley stands, enabled or not."""
        return self.stepper.position

    def restore_position(self, position: float) -> None:
        """Continue from ``position`` (m), at rest: the simulated crane restarts with the
        daemon, the journal remembers where the trolley was."""
        s = self.stepper
        self.stepper = CraneStepper(s.params, s.drive, nonlinear=s.nonlinear,
                                    position=position)
        self._feedback = self._sample()

    # -- fault hooks for tests ----------------------------------------------------------------

    def inject_fault(self, reason: str | None) -> None:
        """Raise (``reason``) or clear (None) a drive fault."""
        self._fault = reason

    def drop_feedback(self, dropped: bool = True) -> None:
        """Make :meth:`read` return None (feedback lost) until called with False."""
        self._feedback_dropped = dropped

