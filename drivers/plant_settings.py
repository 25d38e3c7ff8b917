"""Settings of the ``plant`` drive, and of the crane it simulates (also the config's
``modes: {crane: ...}`` and the CAN emulator's ``plant:``): one schema for the three places a
crane is described, so all of them read the same words. A plant that names no crane of its own
carries its axis's (:func:`with_crane`): the crane is written once.

Defaults and bounds are those of :class:`cfstream.sim.crane.CraneParams` and
:class:`cfstream.sim.drive_model.DriveModel`; a rule the schema cannot state (a lag shorter
than the model can integrate) is the model's own, reported at its key.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from pydantic import model_validator

from cfstream.bounds import ACCEL, DELAY, GRAVITY, LENGTH, MASS, PAYLOAD, POSITION, RIGGING
from cfstream.errors import ModelError
from cfstream.schema import Section, problem, setting
from cfstream.sim.crane import CraneParams, crane_modes
from cfstream.sim.drive_model import DriveModel
from cfstream.sim.stepper import CraneStepper


class CraneSection(Section):
    """The double pendulum under the trolley: geometry and masses; the paper's by default."""

    cable_length: float = setting("trolley pivot to hook (l1)", CraneParams.cable_length,
                                  unit="m", **LENGTH.field())
    rigging_length: float = setting("hook to payload (l2); 0: the load hangs at the hook "
                                    "(a single pendulum), else at least 1 cm",
                                    CraneParams.rigging_length, unit="m", **RIGGING.field())
    hook_mass: float = setting("hook mass (m1)", CraneParams.hook_mass, unit="kg",
                               **MASS.field())
    payload_mass: float = setting("payload mass (m2); 0: an empty hook (a single pendulum, "
                                  "one mode), else at least 1 g", CraneParams.payload_mass,
                                  unit="kg", **PAYLOAD.field())
    gravity: float = setting("gravitational acceleration", CraneParams.gravity, unit="m/s^2",
                             **GRAVITY.field())
    damping_ratio: float = setting("modal damping of every mode", CraneParams.damping_ratio,
                                   ge=0, lt=1)

    @model_validator(mode="after")
    def _crane_accepts(self) -> CraneSection:
        """What the schema's bounds cannot state, CraneParams refuses (a payload between 0
        and 1 g: ill-conditioned, cfstream.bounds), reported at its key."""
        try:
            self.params()
        except ModelError as exc:
            raise problem(exc.reason, exc.key) from None
        return self

    def params(self) -> CraneParams:
        """The crane as the simulation takes it."""
        return CraneParams(**self.model_dump())

    def modes(self) -> tuple[float, ...]:
        """Its pendulum frequencies (rad/s, ascending): two, or one for a single pendulum."""
        return crane_modes(self.params())


class PlantSection(Section):
    """``kind: plant``: the crane simulated in-process behind its drive's velocity loop, each
    setpoint held for one period."""

    crane: CraneSection = setting("the crane carried (any subset of its keys)",
                                  CraneSection())
    accel_limit: float = setting("the drive's acceleration limit: a skipped tick is caught up "
                                 "at this rate", unit="m/s^2", **ACCEL.field())
    lag: float = setting("velocity-loop time constant (0: an ideal rate-limited follower)",
                         DriveModel.lag, unit="s", **DELAY.field())
    dead_time: float = setting("transport delay of the setpoint", DriveModel.dead_time,
                               unit="s", **DELAY.field())
    nonlinear: bool = setting("simulate the full nonlinear pendulum (RK4; slower)", False)
    position: float = setting("where the trolley starts", 0.0, unit="m", **POSITION.field())

    @model_validator(mode="after")
    def _drive_model_accepts(self) -> PlantSection:
        try:
            self.drive_model()
        except ModelError as exc:
            raise problem(exc.reason, exc.key) from None
        return self

    def drive_model(self) -> DriveModel:
        """The drive's velocity loop as the simulation takes it."""
        return DriveModel(accel_limit=self.accel_limit, lag=self.lag, dead_time=self.dead_time)

    def stepper(self) -> CraneStepper:
        """The plant these settings describe, at rest at ``position``, ready to step."""
        return CraneStepper(self.crane.params(), self.drive_model(), nonlinear=self.nonlinear,
                            position=self.position)


#: Where a drive section keeps the plant it simulates: the plant drive at its top level, a drive
#: emulating one (CAN, drivers/can_config.py) under ``emulator: {plant: ...}``, a third-party
#: drive under ``plant:``.
def plant_path(settings: Mapping[str, Any]) -> tuple[str, ...] | None:
    """The key path, inside a drive section, of the plant settings it simulates (``()`` for
    ``kind: plant``); None for a drive that simulates nothing (a real drive)."""
    if settings.get("kind") == "plant":
        return ()
    emulator = settings.get("emulator")
    if isinstance(emulator, Mapping) and isinstance(emulator.get("plant"), Mapping):
        return ("emulator", "plant")
    return ("plant",) if isinstance(settings.get("plant"), Mapping) else None


def plant_settings(settings: Mapping[str, Any]) -> Mapping[str, Any] | None:
    """The plant settings of a drive section (:func:`plant_path`), ``kind`` left out; None
    for a real drive."""
    path = plant_path(settings)
    if path is None:
        return None
    found: Mapping[str, Any] = settings
    for key in path:
        found = found[key]
    return {k: v for k, v in found.items() if not (path == () and k == "kind")}


def with_crane(settings: Mapping[str, Any], crane: Mapping[str, Any]) -> dict[str, Any]:
    """The drive section ``settings`` whose simulated plant carries ``crane`` (the axis's
    ``modes: {crane: ...}``) unless it names a crane of its own: the crane is described once,
    and the plant simulates what the commands are designed for. A real drive is returned as
    it is."""
    path = plant_path(settings)
    out = dict(settings)
    if path is None:
        return out
    node = out
    for key in path:
        node[key] = dict(node[key])
        node = node[key]
    node.setdefault("crane", dict(crane))
    return out
