"""Settings of a CAN drive (the ``drive:`` mapping of an axis with ``kind: can``), validated.

One parser for the CAN driver and the drive emulator, so both ends of the bus read the same
node id, scale and bus from one config. Every error names its key path (``axes.x.drive.scale``)
and unknown keys are rejected, so a typo never silently falls back to a default. Keys, with
defaults (Ts is the streamer's period)::

    interface: socketcan          # any of python-can's interfaces (required)
    channel: vcan0                # interface channel, or the virtual bus's name (required)
    bitrate: 1000000              # bit/s, passed to interfaces that set it
    protocol: cia402              # the only one
    node_id: 5                    # 1-127 (required)
    mode: csv                     # csv: cyclic synchronous velocity (9); pv: profile velocity (3)
    scale:                        # required, one of:
      counts_per_metre: 100000    #   velocity in counts/s, position in counts
      # gear_ratio: 12.5          #   or velocity in motor rpm: motor revs per wheel rev,
      # wheel_diameter: 0.25      #   m, and encoder counts per motor rev for the position;
      # counts_per_rev: 4096      #   rpm per m/s = 60 gear_ratio / (pi wheel_diameter)
    heartbeat_period: 0.1         # s, written to 0x1017
    heartbeat_timeout: 0.3        # s without a heartbeat = fault (3 heartbeat periods)
    feedback_wait: Ts/2           # s, the longest read() waits for a tick's TPDOs
    feedback_timeout: 5 Ts        # s of ticks in a row without TPDOs = fault
    sdo_timeout: 0.3              # s per SDO response
    state_timeout: 0.5            # s per state-machine step at enable and disable
    tx_retry_time: Ts/4           # s a full transmit queue is retried within a tick (< Ts)
    tx_drop_limit: 3              # ticks in a row that could not be sent = fault
    fault_reset: false            # reset a drive found in FAULT at enable
    sway_sensor: false            # TPDO2 also carries 0x2000, the hook deflection (um)
    eds: <drivers/cia402_drive.eds>   # the drive's EDS
    emulator:                     # only for the drive emulator (drivers/emulator.py)
      in_process: false           # true: the driver starts it itself, on its own connection
      plant: {accel_limit: 0.678} # the plant drive's keys (crane, accel_limit, lag, ...)
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can
from cfstream.drivers.cia402 import MODES
from cfstream.profiles.validate import finite_real, shown

from cfstream.errors import ConfigError, DriveError

#: the EDS shipped with the package: the emulator's object dictionary, and the master's view
#: of any drive that implements the CiA 402 objects it maps (override with ``eds:``)
SHIPPED_EDS = "cia402_drive.eds"

_KEYS = ("interface", "channel", "bitrate", "protocol", "node_id", "mode", "scale",
         "heartbeat_period", "heartbeat_timeout", "feedback_wait", "feedback_timeout",
         "sdo_timeout", "state_timeout", "tx_retry_time", "tx_drop_limit", "fault_reset",
         "sway_sensor", "eds", "emulator")
_SCALE_KEYS = ("counts_per_metre", "gear_ratio", "wheel_diameter", "counts_per_rev")
_EMULATOR_KEYS = ("in_process", "plant")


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

    @staticmethod
    def from_settings(settings: object, key: str) -> Scale:
        """Either ``counts_per_metre`` alone (velocity in counts/s), or ``gear_ratio`` (motor
        revolutions per wheel revolution) + ``wheel_diameter`` (m) + ``counts_per_rev``
        (encoder counts per motor revolution), velocity in motor rpm:
        rpm per m/s = 60 gear_ratio / (pi wheel_diameter)."""
        if not isinstance(settings, Mapping):
            raise ConfigError(key, "is required: give counts_per_metre, or gear_ratio, "
                                   "wheel_diameter and counts_per_rev")
        _reject_unknown(settings, _SCALE_KEYS, key)
        gear_keys = ("gear_ratio", "wheel_diameter", "counts_per_rev")
        if "counts_per_metre" in settings:
            extra = [name for name in gear_keys if name in settings]
            if extra:
                raise ConfigError(f"{key}.{extra[0]}", "give either counts_per_metre or "
                                                       "gear_ratio/wheel_diameter/counts_per_rev")
            counts = _positive(settings, "counts_per_metre", key)
            return Scale(counts, counts, "counts/s")
        missing = [name for name in gear_keys if name not in settings]
        if missing:
            raise ConfigError(f"{key}.{missing[0]}", "is required (or give counts_per_metre)")
        ratio, diameter, per_rev = (_positive(settings, name, key) for name in gear_keys)
        wheel_revs_per_metre = 1.0 / (math.pi * diameter)
        return Scale(60.0 * ratio * wheel_revs_per_metre,
                     per_rev * ratio * wheel_revs_per_metre, "rpm")


@dataclass(frozen=True)
class EmulatorSettings:
    """Where the CiA 402 drive emulator for this axis runs, and the plant behind it.

    ``in_process``: the CAN driver starts the emulator itself on its own bus connection
    (python-can's virtual bus); otherwise ``cfstream emulate`` runs it as a separate process.
    ``plant``: the crane plant, same keys as the plant drive's settings.
    """

    in_process: bool
    plant: Mapping[str, Any]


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
    emulator: EmulatorSettings | None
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


def parse_can_settings(settings: Mapping[str, Any], *, period: float, key: str) -> CanSettings:
    """Validate a ``kind: can`` drive section; ``period`` is the streamer's tick (s)."""
    _reject_unknown(settings, _KEYS, key)
    interface = settings.get("interface")
    if interface not in can.interfaces.VALID_INTERFACES:
        raise ConfigError(f"{key}.interface",
                          f"unknown python-can interface {interface!r}; known: "
                          f"{', '.join(sorted(can.interfaces.VALID_INTERFACES))}")
    channel = settings.get("channel")
    if not isinstance(channel, str | int) or isinstance(channel, bool) or channel == "":
        raise ConfigError(f"{key}.channel", "is required (e.g. vcan0, or a virtual bus name)")
    protocol = settings.get("protocol", "cia402")
    if protocol != "cia402":
        raise ConfigError(f"{key}.protocol", f"unknown protocol {protocol!r}; known: cia402")
    mode_name = settings.get("mode", "csv")
    if mode_name not in MODES:
        raise ConfigError(f"{key}.mode", f"must be one of {', '.join(MODES)}, got {mode_name!r}")
    if "node_id" not in settings:
        raise ConfigError(f"{key}.node_id", "is required (1-127)")
    node_id = _integer(settings, "node_id", key, 1, 127)
    heartbeat_period = _positive(settings, "heartbeat_period", key, 0.1)
    heartbeat_timeout = _positive(settings, "heartbeat_timeout", key, 3.0 * heartbeat_period)
    if heartbeat_timeout <= heartbeat_period:
        raise ConfigError(f"{key}.heartbeat_timeout",
                          f"must exceed heartbeat_period ({heartbeat_period:g} s)")
    if not 0.001 <= heartbeat_period <= 65.535:
        raise ConfigError(f"{key}.heartbeat_period", "must be 0.001-65.535 s (0x1017 in ms)")
    feedback_wait = _positive(settings, "feedback_wait", key, 0.5 * period)
    if feedback_wait >= period:
        raise ConfigError(f"{key}.feedback_wait", f"must be shorter than the period ({period:g} s)")
    tx_retry_time = _positive(settings, "tx_retry_time", key, 0.25 * period)
    if tx_retry_time >= period:  # a send retried past the tick would overrun the loop
        raise ConfigError(f"{key}.tx_retry_time", f"must be shorter than the period ({period:g} s)")
    feedback_timeout = _positive(settings, "feedback_timeout", key, 5.0 * period)
    if feedback_timeout < period:
        raise ConfigError(f"{key}.feedback_timeout", f"must be at least the period ({period:g} s)")
    return CanSettings(
        interface=interface,
        channel=channel,
        bitrate=_integer(settings, "bitrate", key, 10_000, 8_000_000, 1_000_000),
        node_id=node_id,
        mode=MODES[mode_name],
        scale=Scale.from_settings(settings.get("scale"), f"{key}.scale"),
        heartbeat_period=heartbeat_period,
        heartbeat_timeout=heartbeat_timeout,
        feedback_wait=feedback_wait,
        feedback_timeout=feedback_timeout,
        sdo_timeout=_positive(settings, "sdo_timeout", key, 0.3),
        state_timeout=_positive(settings, "state_timeout", key, 0.5),
        tx_retry_time=tx_retry_time,
        tx_drop_limit=_integer(settings, "tx_drop_limit", key, 1, 1000, 3),
        fault_reset=_boolean(settings, "fault_reset", key, False),
        sway_sensor=_boolean(settings, "sway_sensor", key, False),
        eds=_eds_path(settings, key),
        emulator=_emulator(settings.get("emulator"), f"{key}.emulator"),
        period=period,
    )


def _emulator(settings: object, key: str) -> EmulatorSettings | None:
    if settings is None:
        return None
    if not isinstance(settings, Mapping):
        raise ConfigError(key, "must be a mapping (in_process, plant)")
    _reject_unknown(settings, _EMULATOR_KEYS, key)
    plant = settings.get("plant", {})
    if not isinstance(plant, Mapping):
        raise ConfigError(f"{key}.plant", "must be a mapping (the plant drive's keys)")
    return EmulatorSettings(_boolean(settings, "in_process", key, False), dict(plant))


def _eds_path(settings: Mapping[str, Any], key: str) -> str:
    if "eds" not in settings:
        return str(Path(__file__).with_name(SHIPPED_EDS))
    path = settings["eds"]
    if not isinstance(path, str) or not path:
        raise ConfigError(f"{key}.eds", "must be the path of the drive's EDS file")
    return path


def _reject_unknown(settings: Mapping[str, Any], known: tuple[str, ...], key: str) -> None:
    for name in settings:
        if name not in known:
            raise ConfigError(f"{key}.{name}", f"unknown key; known: {', '.join(known)}")


def _positive(settings: Mapping[str, Any], name: str, key: str,
              default: float | None = None) -> float:
    value = settings.get(name, default)
    number = finite_real(value)
    if number is None or number <= 0.0:
        raise ConfigError(f"{key}.{name}", f"must be a positive finite number, got "
                                           f"{shown(value)}")
    return number


def _integer(settings: Mapping[str, Any], name: str, key: str, low: int, high: int,
             default: int | None = None) -> int:
    value = settings.get(name, default)
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise ConfigError(f"{key}.{name}", f"must be an integer in {low}-{high}, got {value!r}")
    return value


def _boolean(settings: Mapping[str, Any], name: str, key: str, default: bool) -> bool:
    value = settings.get(name, default)
    if not isinstance(value, bool):
        raise ConfigError(f"{key}.{name}", f"must be true or false, got {value!r}")
    return value
