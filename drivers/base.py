"""The drive abstraction: what the streamer needs of anything that moves an axis.

A drive is a context manager (leaving it disables the drive) with five operations: enable,
disable, write one velocity setpoint per tick, read the latest feedback, and report a fault.
Implementations register by name in ``DRIVERS`` and are imported only when used, so a missing
optional dependency of one backend never breaks another (the python-can registry pattern).
"""

from __future__ import annotations

import importlib
from abc import ABC, abstractmethod
from collections.abc import Mapping
from typing import Any, NamedTuple

from cfstream.errors import ConfigError


class Feedback(NamedTuple):
    """What a drive reports back after a tick (immutable).

    A NamedTuple rather than a frozen dataclass: one is built every cycle, and a tuple is
    built in a third of the time.

    ``deflection`` is the hook's horizontal offset from the trolley (m) where the drive can
    know it (a simulated plant); None for a real drive without a sway sensor.
    ``status`` is the drive's raw status (e.g. a CiA 402 statusword), 0 when it has none.
    """

    position: float
    velocity: float
    deflection: float | None = None
    status: int = 0


class Drive(ABC):
    """One axis drive. Setpoints are velocities in m/s; feedback is in SI units."""

    #: registry name of the implementation (set by subclasses)
    kind: str = ""

    @classmethod
    @abstractmethod
    def from_settings(cls, settings: Mapping[str, Any], *, period: float, key: str) -> Drive:
        """Build the drive from its config section (a plain mapping, ``kind`` removed).

        The class validates its own settings: an unknown or bad key raises ConfigError naming
        ``f"{key}.{name}"``. ``period`` is the streamer's tick period in s.
        """

    @abstractmethod
    def enable(self) -> None:
        """Bring the drive to the state where it follows setpoints; raise DriveError if not."""

    @abstractmethod
    def disable(self) -> None:
        """Stop following setpoints and remove power from the motion (idempotent)."""

    @abstractmethod
    def write(self, velocity: float) -> None:
        """Send one velocity setpoint (m/s); called once per tick, never blocks on I/O."""

    @abstractmethod
    def read(self) -> Feedback | None:
        """The feedback for the last tick, or None when none has arrived (lost feedback)."""

    @property
    @abstractmethod
    def fault(self) -> str | None:
        """A description of the drive's active fault, or None."""

    def restore_position(self, position: float) -> None:
        """The axis's last known position (m), from the daemon's journal after a restart.

        A real drive measures its own position and ignores this (the default); a simulated
        one, which starts from scratch in each process, continues from there, at rest.
        """
        del position  # measured by the drive itself

    def position_at_rest(self) -> float | None:
        """The axis position (m) read before :meth:`enable`, so that a target move can be
        planned, and refused, while the drive is still unpowered; None (the default) when the
        drive can tell it only once enabled."""
        return None

    def record_traffic(self, path: str) -> None:
        """Record the drive's bus traffic to ``path`` (``--log-can``); only bus drives can."""
        raise ConfigError("--log-can", f"the {self.kind or 'selected'} drive has no bus to record")

    def close(self) -> None:
        """Release the drive's resources (bus, threads). Default: disable."""
        self.disable()

    def __enter__(self) -> Drive:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


#: name -> (module, class). New backends plug in here without touching the streamer.
DRIVERS: dict[str, tuple[str, str]] = {
    "plant": ("cfstream.drivers.plant", "PlantDrive"),
    "can": ("cfstream.drivers.can", "CanDrive"),
}


def create_drive(settings: Mapping[str, Any], *, period: float, key: str) -> Drive:
    """Instantiate the drive named by ``settings['kind']`` from its config section."""
    kind = settings.get("kind", "plant")
    if kind not in DRIVERS:
        raise ConfigError(f"{key}.kind", f"unknown drive {kind!r}; known: {', '.join(DRIVERS)}")
    module_name, class_name = DRIVERS[kind]
    cls = getattr(importlib.import_module(module_name), class_name)
    rest = {name: value for name, value in settings.items() if name != "kind"}
    return cls.from_settings(rest, period=period, key=key)
