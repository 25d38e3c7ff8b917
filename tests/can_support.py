"""Shared pieces of the CAN tests: drive settings, a bus sniffer, frame filters.

Each test gets its own virtual channel, so tests never hear each other's frames.
"""

from __future__ import annotations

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

import drivers
from drivers.can_config import SHIPPED_EDS
from drivers.cia402 import FAULT_INJECTION, FAULT_INJECTION_DELAY
from drivers.emulator import FAULT_CODES, Fault
from streamer.config import Config, parse_config
from streamer.runner import JobResult

#: the tick period of the CAN tests (s): short, the I/O on the virtual bus is real-time
PERIOD = 0.01
NODE_ID = 5
COUNTS_PER_METRE = 100_000
PLANT = {"accel_limit": 0.678}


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
        "sway_sensor": True,
        "emulator": {"in_process": True, "plant": dict(PLANT)},
    }
    settings.update(overrides)
    return settings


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

    def until(self, can_id: int, data: bytes | None = None, timeout: float = 2.0
              ) -> list[can.Message]:
        """The frames once one with ``can_id`` (and ``data``) has arrived: the sniffer hears
        the bus a little after the sender returns."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            frames = self.snapshot()
            if any(f.arbitration_id == can_id and (data is None or bytes(f.data) == data)
                   for f in frames):
                return frames
            time.sleep(0.002)
        raise AssertionError(f"no frame 0x{can_id:03X} {data!r} within {timeout} s")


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


def ids(frames: list[can.Message]) -> list[int]:
    return [f.arbitration_id for f in frames]


REPO = Path(__file__).resolve().parents[1]
CAN_VIRTUAL_CONFIG = REPO / "examples" / "config-can-virtual.yaml"
TROLLEY_JOB = REPO / "examples" / "jobs" / "trolley-4m.yaml"


def can_config(channel: str, **drive_overrides: Any) -> Config:
    """examples/config-can-virtual.yaml on its own virtual channel, drive keys overridden."""
    tree = yaml.safe_load(CAN_VIRTUAL_CONFIG.read_text())
    drive = tree["axes"]["trolley"]["drive"]
    drive.update(channel=channel, **drive_overrides)
    return parse_config(tree, str(CAN_VIRTUAL_CONFIG))


def assert_controlled_stop(result: JobResult, config: Config) -> None:
    """The move tripped and ended at rest, every setpoint step within a_max Ts: the watchdog's
    ramp, not a jump to zero."""
    assert result.status == "tripped", result.reason
    axis = config.axes["trolley"]
    v = result.record.v_cmd[:result.record.cycles, 0]
    v = v[~np.isnan(v)]  # the last cycle only reads
    assert v[-1] == 0.0
    assert np.all(np.abs(np.diff(v, prepend=0.0)) <= axis.a_max * config.period * (1 + 1e-9))
    assert result.axes["trolley"].position < result.axes["trolley"].target - 0.5


def inject_over_bus(bus: can.BusABC, node_id: int, fault: Fault, after_syncs: int) -> None:
    """Arm ``fault`` in an emulator anywhere on ``bus`` by SDO, as a second master would."""
    network = canopen.Network(bus)
    network.NOTIFIER_CYCLE = 0.02
    node = network.add_node(node_id, str(Path(drivers.__file__).with_name(SHIPPED_EDS)))
    network.connect()
    try:
        node.sdo[FAULT_INJECTION_DELAY].raw = after_syncs
        node.sdo[FAULT_INJECTION].raw = FAULT_CODES[fault]
    finally:
        network.notifier.stop()
