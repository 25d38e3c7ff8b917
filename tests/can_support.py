"""Shared pieces of the CAN tests: drive settings, a bus sniffer, frame filters.

Each test gets its own virtual channel, so tests never hear each other's frames.
"""

from __future__ import annotations

import struct
import threading
import time
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import can
import canopen
import numpy as np
import yaml
from can.interfaces.virtual import VirtualBus

import cfstream.drivers
from cfstream.drivers.can import CanDrive
from cfstream.drivers.can_config import SHIPPED_EDS
from cfstream.drivers.cia402 import FAULT_INJECTION, FAULT_INJECTION_DELAY
from cfstream.drivers.emulator import FAULT_CODES, Fault
from cfstream.streamer.config import Config, parse_config
from cfstream.streamer.loop.runner import JobResult

#: the tick period of the CAN tests (s): short, the I/O on the virtual bus is real-time
PERIOD = 0.01
NODE_ID = 5
COUNTS_PER_METRE = 100_000
PLANT = {"accel_limit": 0.678}

# COB-IDs of the predefined connection set (CiA 301) for NODE_ID
NMT, SYNC = 0x000, 0x080
RPDO1, TPDO1, TPDO2 = 0x200 + NODE_ID, 0x180 + NODE_ID, 0x280 + NODE_ID
SDO_REQUEST, SDO_RESPONSE, HEARTBEAT = 0x600 + NODE_ID, 0x580 + NODE_ID, 0x700 + NODE_ID
MASTER_IDS = {NMT, SYNC, RPDO1, SDO_REQUEST}
NMT_STOP = bytes([0x02, NODE_ID])
# Expedited SDO download: command byte 0x23/0x27/0x2B/0x2F for 4/3/2/1 data bytes.
DOWNLOAD_SIZES = {0x23: 4, 0x27: 3, 0x2B: 2, 0x2F: 1}
UPLOAD_REQUEST = 0x40


def sdo_downloads(frames: list[can.Message]) -> list[tuple[int, int, int]]:
    """(index, subindex, value) of every expedited SDO download request, in order."""
    out = []
    for f in frames:
        if f.arbitration_id == SDO_REQUEST and f.data[0] in DOWNLOAD_SIZES:
            size = DOWNLOAD_SIZES[f.data[0]]
            index, sub = struct.unpack_from("<HB", f.data, 1)
            out.append((index, sub, int.from_bytes(f.data[4:4 + size], "little")))
    return out


def pdo_mapping_writes(com: int, mapping: int, cob_id: int, entries: list[int]
                       ) -> list[tuple[int, int, int]]:
    """What CiA 301 prescribes to (re)map a PDO: disable it (bit 31), transmission type 1,
    clear the map, write the entries, set their count, enable it at its COB-ID."""
    return ([(com, 1, 0x8000_0000 | cob_id), (com, 2, 1), (mapping, 0, 0)]
            + [(mapping, i + 1, e) for i, e in enumerate(entries)]
            + [(mapping, 0, len(entries)), (com, 1, cob_id)])


def expected_enable_writes(heartbeat_ms: int, period: float) -> list[tuple[int, int, int]]:
    """The SDO downloads of an enable in csv mode with a sway sensor, in order."""
    return [
        (0x1017, 0, heartbeat_ms),                 # heartbeat producer time, ms
        (0x6060, 0, 9),                            # cyclic synchronous velocity
        (0x1006, 0, round(period * 1e6)),          # communication cycle period, us
        (0x60FF, 0, 0),                            # target velocity 0 before enabling
        *pdo_mapping_writes(0x1400, 0x1600, RPDO1, [0x6040_0010, 0x60FF_0020]),
        *pdo_mapping_writes(0x1800, 0x1A00, TPDO1, [0x6041_0010, 0x606C_0020]),
        *pdo_mapping_writes(0x1801, 0x1A01, TPDO2, [0x6064_0020, 0x2000_0020]),
        (0x6040, 0, 0x06), (0x6040, 0, 0x07), (0x6040, 0, 0x0F),  # shutdown, on, enable
    ]


def unique_channel() -> str:
    return f"cfstream-test-{uuid.uuid4().hex[:8]}"


def can_settings(channel: str, **overrides: Any) -> dict[str, Any]:
    """A ``kind: can`` drive section with the emulator in-process on ``channel``."""
    settings: dict[str, Any] = {
        "interface": "virtual",
        "channel": channel,
        "node_id": NODE_ID,
        "scale": {"counts_per_metre": COUNTS_PER_METRE},
        "heartbeat_period": 0.02,
        # the test machine is shared: a heartbeat a loaded machine delays is no fault here
        # (the tests of the lost heartbeat set their own timeout)
        "heartbeat_timeout": 1.0,
        "feedback_wait": 0.9 * PERIOD,  # the test machine is shared: allow for load
        "sway_sensor": True,
        "emulator": {"in_process": True, "plant": dict(PLANT)},
    }
    settings.update(overrides)
    return settings


def hand_driven(settings: dict[str, Any], period: float = PERIOD) -> CanDrive:
    """A CAN drive for a test that writes and reads its ticks itself, with no clock: on
    virtual time, so that each read waits for its tick's TPDOs (up to heartbeat_timeout)
    instead of a wall-clock share of a tick, which a loaded machine may not give the
    emulator's thread. How long a read waits in real time is test_can_timing's."""
    drive = CanDrive.from_settings(settings, period=period, key="drive")
    drive.use_virtual_time(True)
    return drive


class Capture(can.Listener):
    """Every frame seen on the bus, in order of arrival."""

    def __init__(self) -> None:
        self.frames: list[can.Message] = []
        self._lock = threading.Lock()

    def on_message_received(self, msg: can.Message) -> None:
        with self._lock:
            self.frames.append(msg)

    def snapshot(self) -> list[can.Message]:
        with self._lock:
            return list(self.frames)

    def until(self, can_id: int, data: bytes | None = None, timeout: float = 10.0,
              count: int = 1) -> list[can.Message]:
        """The frames once ``count`` with ``can_id`` (and ``data``) have arrived: the sniffer
        hears the bus a little after the sender returns."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            frames = self.snapshot()
            if sum(f.arbitration_id == can_id and (data is None or bytes(f.data) == data)
                   for f in frames) >= count:
                return frames
            time.sleep(0.002)
        raise AssertionError(f"no {count} frames 0x{can_id:03X} {data!r} within {timeout} s")


@contextmanager
def sniffer(channel: str) -> Iterator[Capture]:
    """A third virtual bus on ``channel`` that only listens."""
    bus = can.Bus(interface="virtual", channel=channel)
    capture = Capture()
    notifier = can.Notifier(bus, [capture], timeout=0.02)
    try:
        yield capture
    finally:
        notifier.stop()
        bus.shutdown()


class MulticastLikeBus(VirtualBus):
    """python-can's udp_multicast as far as cfstream can tell, over the virtual bus (no network,
    no msgpack): it refuses ``receive_own_messages=True`` with python-can's own error."""

    def __init__(self, channel: Any = None, receive_own_messages: bool = False,
                 **kwargs: Any) -> None:
        if receive_own_messages:
            raise can.CanInterfaceNotImplementedError(
                "receiving own messages is not yet implemented")
        super().__init__(channel, **kwargs)


class UnloadableBus(VirtualBus):
    """An interface python-can cannot load at all (udp_multicast without msgpack)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        raise can.CanInterfaceNotImplementedError("msgpack not installed")


#: ``interface: udp_multicast`` served by :class:`MulticastLikeBus`: the value for
#: ``can.interfaces.BACKENDS["udp_multicast"]`` (monkeypatch.setitem), e.g. in a subprocess
MULTICAST_LIKE_BACKEND = ("can_support", "MulticastLikeBus")


def ids(frames: list[can.Message]) -> list[int]:
    return [f.arbitration_id for f in frames]


REPO = Path(__file__).resolve().parents[1]
CAN_VIRTUAL_CONFIG = REPO / "examples" / "config-can-virtual.yaml"
TROLLEY_JOB = REPO / "examples" / "jobs" / "trolley-4m.yaml"


def can_tree(channel: str, **drive_overrides: Any) -> dict[str, Any]:
    """examples/config-can-virtual.yaml on its own virtual channel, drive keys overridden, as
    a tree (parse_config's input)."""
    tree = yaml.safe_load(CAN_VIRTUAL_CONFIG.read_text())
    drive = tree["axes"]["trolley"]["drive"]
    drive.update(channel=channel, **drive_overrides)
    return tree


def can_config(channel: str, **drive_overrides: Any) -> Config:
    """:func:`can_tree`, parsed."""
    return parse_config(can_tree(channel, **drive_overrides), str(CAN_VIRTUAL_CONFIG))


def heartbeat_alone(tree: dict[str, Any]) -> dict[str, Any]:
    """Config ``tree`` (a trolley on a CAN drive) for a test of the lost heartbeat, which runs
    in real time (heartbeats are). There a loaded machine may delay the drive's TPDOs, or the
    loop's ticks, past the watchdog's lost-feedback and missed-deadline limits before the
    heartbeat's own timeout runs out, and the move would trip for another reason; so may the
    following error, as the emulated trolley moves only at SYNCs and a skipped tick sends
    none while the commanded position goes on. Those limits are moved out of the way (1000
    ticks, 100 m; each has its own tests), so that nothing but the heartbeat can trip the
    move, whatever the scheduling."""
    ticks = 1000
    tree["watchdog"] = {"missed_limit": ticks - 1, "missed_window": ticks,
                        "feedback_timeout": ticks}
    axis = tree["axes"]["trolley"]
    axis["limits"]["following_error"] = 100.0
    axis["drive"]["feedback_timeout"] = ticks * tree["period"]
    return tree


def assert_controlled_stop(result: JobResult, config: Config) -> None:
    """The move tripped and ended at rest, every setpoint step within a_max Ts per tick: the
    watchdog's ramp, not a jump to zero. (Per tick: in real time a cycle after ticks a loaded
    machine made the loop skip moves on by the ticks it covers, as the watchdog allows; on
    virtual time every cycle is one tick.)"""
    assert result.status == "tripped", result.reason
    axis = config.axes["trolley"]
    record = result.record
    v, ticks = record.v_cmd[:record.cycles, 0], record.schedule.tick[:record.cycles]
    sent = ~np.isnan(v)  # the last cycle only reads
    v, ticks = v[sent], ticks[sent]
    assert v[-1] == 0.0
    covered = np.diff(ticks, prepend=ticks[0] - 1)
    assert np.all(np.abs(np.diff(v, prepend=0.0))
                  <= axis.a_max * config.period * covered * (1 + 1e-9))
    assert result.axes["trolley"].position < result.axes["trolley"].target - 0.5


def inject_over_bus(bus: can.BusABC, node_id: int, fault: Fault, after_syncs: int) -> None:
    """Arm ``fault`` in an emulator anywhere on ``bus`` by SDO, as a second master would."""
    network = canopen.Network(bus)
    network.NOTIFIER_CYCLE = 0.02
    node = network.add_node(node_id, str(Path(cfstream.drivers.__file__).with_name(SHIPPED_EDS)))
    network.connect()
    try:
        node.sdo[FAULT_INJECTION_DELAY].raw = after_syncs
        node.sdo[FAULT_INJECTION].raw = FAULT_CODES[fault]
    finally:
        network.notifier.stop()
