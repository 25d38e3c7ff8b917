"""Settings of a CAN drive (the ``drive:`` mapping of an axis with ``kind: can``), validated.

One schema (:class:`CanSection`, listed in docs/reference/config.md) for the CAN driver and the
drive emulator, so both ends of the bus read the same node id, scale and bus from one config.
Every error names its key path (``axes.x.drive.scale``) and unknown keys are refused, so a typo
never silently falls back to a default. Times are in s; where a default follows from the
streamer's period Ts (feedback_wait Ts/2, tx_retry_time Ts/4, feedback_timeout 5 Ts), the period
reaches the checks as the validation's context. :class:`CanSettings` is what the driver uses.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, TypeVar

import can
from pydantic import AfterValidator, BeforeValidator, Field, ValidationInfo, model_validator

from cfstream.bounds import TIMEOUT
from cfstream.drivers.cia402 import MODES
from cfstream.drivers.plant_settings import PlantSection
from cfstream.errors import DriveError
from cfstream.schema import (
    MAX_WHOLE,
    NOT_NULL,
    OneOf,
    Section,
    Text,
    context,
    describe,
    problem,
    setting,
    validate,
)

#: the EDS shipped with the package: the emulator's object dictionary, and the master's view
#: of any drive that implements the CiA 402 objects it maps (override with ``eds:``)
SHIPPED_EDS = "cia402_drive.eds"
#: the gear form of ``scale``, as an alternative to counts_per_metre
GEAR_KEYS = ("gear_ratio", "wheel_diameter", "counts_per_rev")


@dataclass(frozen=True)
class Scale:
    """Conversion between SI (m, m/s) and the drive's integer units.

    ``velocity_per_mps``: drive velocity units (0x60FF, 0x606C) per m/s;
    ``counts_per_metre``: position actual (0x6064) counts per metre; ``velocity_unit`` names the
    velocity unit for messages ("counts/s" or "rpm").
    """

    velocity_per_mps: float
    counts_per_metre: float
    velocity_unit: str


@dataclass(frozen=True)
class CanSettings:
    """A validated CAN drive section (SI units; times in s)."""

    interface: str
    channel: str | int
    bitrate: int
    node_id: int
    mode: int
    scale: Scale
    heartbeat_period: float
    heartbeat_timeout: float
    feedback_wait: float
    feedback_timeout: float
    sdo_timeout: float
    state_timeout: float
    tx_retry_time: float
    tx_drop_limit: int
    fault_reset: bool
    sway_sensor: bool
    eds: str
    emulator: EmulatorSection | None
    period: float

    @property
    def heartbeat_ms(self) -> int:
        """Producer heartbeat time for 0x1017 (ms)."""
        return round(self.heartbeat_period * 1000.0)

    @property
    def cycle_period_us(self) -> int:
        """Communication cycle period for 0x1006 (us)."""
        return round(self.period * 1e6)

    @property
    def bus_name(self) -> str:
        """``virtual:demo``: the interface and channel, as configured."""
        return f"{self.interface}:{self.channel}"

    def describe(self) -> str:
        """``CAN node 5 on virtual:demo`` for messages."""
        return f"CAN node {self.node_id} on {self.bus_name}"

    def open_bus(self, *, receive_own_messages: bool = False) -> can.BusABC:
        """A python-can connection to this drive's bus; DriveError if it cannot be opened.

        With ``receive_own_messages`` the frames sent through the connection come back through
        it too; an interface that cannot do that (udp_multicast) is :class:`OwnFramesRefused`.
        python-can raises NotImplementedError for that as for an interface it cannot load at
        all (a missing module), so the bus is then opened once more without it to tell which.
        """
        try:
            return self._bus(receive_own_messages)
        except NotImplementedError as exc:  # CanInterfaceNotImplementedError among them
            if not receive_own_messages:
                raise self._unopened(exc) from None
            self.open_bus().shutdown()  # DriveError if the bus does not open without either
            raise OwnFramesRefused(str(exc)) from None
        except (can.CanError, OSError, ValueError) as exc:
            raise self._unopened(exc) from None

    def _bus(self, receive_own_messages: bool) -> can.BusABC:
        return can.Bus(interface=self.interface, channel=self.channel, bitrate=self.bitrate,
                       receive_own_messages=receive_own_messages)

    def _unopened(self, exc: Exception) -> DriveError:
        return DriveError(f"{self.describe()}: cannot open the bus: {exc}")


class OwnFramesRefused(DriveError):
    """The bus opens, but its interface cannot hand back the frames sent through it
    (python-can's ``receive_own_messages``); the message is python-can's reason, which the
    CAN driver words as a ``--log-can`` refusal."""


class ScaleSection(Section):
    """Either ``counts_per_metre`` alone (velocity in counts/s), or the gear form, velocity in
    motor rpm: rpm per m/s = 60 gear_ratio / (pi wheel_diameter)."""

    counts_per_metre: Annotated[float | None, NOT_NULL] = setting(
        "position (0x6064) counts per metre; velocity (0x60FF, 0x606C) in counts/s", None,
        unit="counts/m", gt=0, le=1e9)
    gear_ratio: Annotated[float | None, NOT_NULL] = setting(
        "motor revolutions per wheel revolution", None, gt=0, le=1e4)
    wheel_diameter: Annotated[float | None, NOT_NULL] = setting(
        "diameter of the wheel that drives the axis", None, unit="m", gt=0,
        le=100)
    counts_per_rev: Annotated[float | None, NOT_NULL] = setting(
        "encoder counts per motor revolution", None, unit="counts", gt=0,
        le=2**31)

    @model_validator(mode="after")
    def _one_form(self) -> ScaleSection:
        given = self.model_fields_set
        if "counts_per_metre" in given:
            extra = [name for name in GEAR_KEYS if name in given]
            if extra:
                raise problem("give either counts_per_metre or "
                              "gear_ratio/wheel_diameter/counts_per_rev", extra[0])
        else:
            missing = [name for name in GEAR_KEYS if name not in given]
            if missing:
                raise problem("is required (or give counts_per_metre)", missing[0])
        return self

    def scale(self) -> Scale:
        """The conversion these settings describe."""
        if self.counts_per_metre is not None:
            return Scale(self.counts_per_metre, self.counts_per_metre, "counts/s")
        ratio, diameter, per_rev = (float(getattr(self, name)) for name in GEAR_KEYS)
        wheel_revs_per_metre = 1.0 / (math.pi * diameter)
        return Scale(60.0 * ratio * wheel_revs_per_metre,
                     per_rev * ratio * wheel_revs_per_metre, "rpm")


class EmulatorSection(Section):
    """Where the CiA 402 drive emulator for this axis runs (drivers/emulator.py), and the plant
    behind it."""

    in_process: bool = setting("true: the CAN driver starts the emulator itself, on its own "
                               "connection to the bus (python-can's virtual bus); false: "
                               "`cfstream emulate` runs it as a separate process", False)
    plant: PlantSection = setting("the crane plant behind the emulated drive: the plant "
                                  "drive's keys")


def _interface(name: str) -> str:
    if name not in can.interfaces.VALID_INTERFACES:
        raise problem(f"unknown python-can interface {name!r}; known: "
                      f"{', '.join(sorted(can.interfaces.VALID_INTERFACES))}")
    return name


def _channel(value: Any) -> Any:
    """Text or a whole number, refused here as one error (the union would word one per type)."""
    if isinstance(value, bool) or not isinstance(value, str | int) or value == "" or (
            isinstance(value, int) and abs(value) > MAX_WHOLE):
        raise problem(f"must be non-empty text or a whole number (e.g. vcan0, or a virtual bus "
                      f"name), got {describe(value)}")
    return value


#: A time (s) whose default follows from the period or the heartbeat: left out, not null.
DerivedSeconds = Annotated[float | None, NOT_NULL]


class CanSection(Section):
    """``kind: can``: a CiA 402 drive on a CAN bus, through python-can and canopen."""

    interface: Annotated[Text, AfterValidator(_interface)] = setting(
        "python-can interface: socketcan, virtual, pcan, kvaser, ...")
    channel: Annotated[str | Annotated[int, Field(ge=-MAX_WHOLE, le=MAX_WHOLE)],
                       BeforeValidator(_channel)] = setting(
        "interface channel (vcan0, can0), or the virtual bus's name")
    bitrate: int = setting("passed to interfaces that set it (SocketCAN: `ip link`)",
                             1_000_000, unit="bit/s", ge=10_000, le=8_000_000)
    protocol: Annotated[str, OneOf(["cia402"])] = setting("the drive's protocol", "cia402")
    node_id: int = setting("the drive's CANopen node id", ge=1, le=127)
    mode: Annotated[str, OneOf(MODES)] = setting(
        "csv: cyclic synchronous velocity (0x6060 = 9); pv: profile velocity (3)", "csv")
    scale: ScaleSection = setting("SI to drive units")
    heartbeat_period: float = setting("the drive's heartbeat, written to 0x1017 (in ms)", 0.1,
                                      unit="s", ge=0.001, le=65.535)
    heartbeat_timeout: DerivedSeconds = setting(
        "without a heartbeat for this long: a drive fault; with --speed fast also the longest "
        "a tick waits for the drive's TPDOs", None, unit="s", **TIMEOUT.field(),
        derived="3 heartbeat_period")
    feedback_wait: DerivedSeconds = setting(
        "in real time, the longest a tick waits for the drive's TPDOs (< period)", None,
        unit="s", **TIMEOUT.field(), derived="period / 2")
    feedback_timeout: DerivedSeconds = setting(
        "ticks in a row without TPDOs for this long: a fault (>= period)", None, unit="s",
        **TIMEOUT.field(), derived="5 period")
    sdo_timeout: float = setting("per SDO response", 0.3, unit="s", **TIMEOUT.field())
    state_timeout: float = setting("per state-machine step at enable and disable", 0.5,
                                   unit="s", **TIMEOUT.field())
    tx_retry_time: DerivedSeconds = setting(
        "a full transmit queue is retried within a tick for this long (< period)", None,
        unit="s", **TIMEOUT.field(), derived="period / 4")
    tx_drop_limit: int = setting("ticks in a row whose frames could not be sent: a fault",
                                   3, ge=1, le=1000)
    fault_reset: bool = setting("reset a drive found in FAULT at enable", False)
    sway_sensor: bool = setting("TPDO2 also carries 0x2000, the hook's deflection (um)", False)
    eds: Annotated[str | None, NOT_NULL] = setting(
        "path of the drive's EDS file", None, min_length=1,
        derived=f"the {SHIPPED_EDS} shipped in cfstream/drivers")
    emulator: EmulatorSection | None = setting("a drive emulator instead of a drive (none: a "
                                               "real drive answers)", None)

    @model_validator(mode="after")
    def _timing(self, info: ValidationInfo) -> CanSection:
        period: float = context(info, "period")
        if self.heartbeat_timeout is not None and self.heartbeat_timeout <= self.heartbeat_period:
            raise problem(f"must exceed heartbeat_period ({self.heartbeat_period:g} s)",
                          "heartbeat_timeout")
        if self.feedback_wait is not None and self.feedback_wait >= period:
            raise problem(f"must be shorter than the period ({period:g} s)", "feedback_wait")
        if self.tx_retry_time is not None and self.tx_retry_time >= period:
            # a send retried past the tick would overrun the loop
            raise problem(f"must be shorter than the period ({period:g} s)", "tx_retry_time")
        if self.feedback_timeout is not None and self.feedback_timeout < period:
            raise problem(f"must be at least the period ({period:g} s)", "feedback_timeout")
        return self

    def settings(self, period: float) -> CanSettings:
        """The settings the driver uses, the defaults that follow from ``period`` filled in."""
        return CanSettings(
            interface=self.interface, channel=self.channel, bitrate=self.bitrate,
            node_id=self.node_id, mode=MODES[self.mode], scale=self.scale.scale(),
            heartbeat_period=self.heartbeat_period,
            heartbeat_timeout=_given(self.heartbeat_timeout, 3.0 * self.heartbeat_period),
            feedback_wait=_given(self.feedback_wait, 0.5 * period),
            feedback_timeout=_given(self.feedback_timeout, 5.0 * period),
            sdo_timeout=self.sdo_timeout, state_timeout=self.state_timeout,
            tx_retry_time=_given(self.tx_retry_time, 0.25 * period),
            tx_drop_limit=self.tx_drop_limit, fault_reset=self.fault_reset,
            sway_sensor=self.sway_sensor,
            eds=_given(self.eds, str(Path(__file__).with_name(SHIPPED_EDS))),
            emulator=self.emulator, period=period)


T = TypeVar("T")


def _given(value: T | None, default: T) -> T:
    return default if value is None else value


def parse_can_settings(settings: Mapping[str, Any], *, period: float, key: str) -> CanSettings:
    """Validate a ``kind: can`` drive section; ``period`` is the streamer's tick (s)."""
    return validate(CanSection, settings, key=key, context={"period": period}).settings(period)
