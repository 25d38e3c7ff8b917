"""The CAN suite over SocketCAN vcan0, the drive emulator in its own process
(``cfstream emulate``): the full move with its bus capture checked frame by frame, each
injected fault ending in a controlled stop, and a missing node.

Order matters only for the first test: it compares with the plant run, so it wants the
emulated trolley at rest (later tests start wherever the trolley stopped).
"""

from __future__ import annotations

import struct
import time

import can
import numpy as np
import pytest
from can_support import (
    COUNTS_PER_METRE,
    NMT,
    NODE_ID,
    RPDO1,
    SYNC,
    TPDO1,
    TPDO2,
    TROLLEY_JOB,
    assert_controlled_stop,
    expected_enable_writes,
    heartbeat_alone,
    inject_over_bus,
    sdo_downloads,
)
from vcan_support import CHANNEL, REPO, vcan_config_tree

from cfstream.drivers.can import CanDrive
from cfstream.drivers.emulator import INJECTED_EMCY_CODE, Fault
from cfstream.errors import DriveError
from cfstream.streamer.config import Config, load_config, parse_config
from cfstream.streamer.jobs import load_job
from cfstream.streamer.loop.axes import open_drives
from cfstream.streamer.loop.runner import run_job

FAULT_AT_SYNC = 20
BOOT_UP = bytes([0x00])


@pytest.fixture
def bus(emulator):
    """A raw socket on vcan0; the emulated node reset (faults cleared) and booted."""
    with can.Bus(interface="socketcan", channel=CHANNEL) as raw:
        raw.send(can.Message(arbitration_id=NMT, data=[0x81, NODE_ID], is_extended_id=False))
        deadline = time.monotonic() + 60.0  # a software-emulated VM on a loaded machine
        while time.monotonic() < deadline:
            msg = raw.recv(timeout=1.0)
            if msg is not None and msg.arbitration_id == 0x700 + NODE_ID and bytes(
                    msg.data) == BOOT_UP:
                break
        else:
            pytest.fail("the emulated node did not boot after NMT reset node")
        yield raw


def config(tree: dict | None = None) -> Config:
    return parse_config(tree or vcan_config_tree(), "tests/vcan config")


def test_the_move_over_vcan_matches_the_plant_and_its_capture_frame_by_frame(bus, tmp_path):
    cfg, log = config(), tmp_path / "capture.log"
    job = load_job(TROLLEY_JOB, cfg)
    with open_drives(cfg, traffic_log=str(log)) as drives:
        result = run_job(job, cfg, drives, speed="fast")
    plant_cfg = load_config(REPO / "config.yaml")
    with open_drives(plant_cfg) as drives:
        plant = run_job(load_job(TROLLEY_JOB, plant_cfg), plant_cfg, drives, speed="fast")
    assert result.status == "done", result.reason
    moved = result.axes["trolley"].position - result.axes["trolley"].start
    assert abs(moved - plant.axes["trolley"].position) <= 1e-3
    assert abs(result.max_deflection - plant.max_deflection) <= 2e-3

    frames = list(can.LogReader(str(log)))  # candump format, written by python-can
    # the enable sequence, then at the end (at rest) disable operation
    assert sdo_downloads(frames) == [*expected_enable_writes(50, cfg.period), (0x6040, 0, 0x07)]
    first = next(i for i, f in enumerate(frames) if f.arbitration_id == RPDO1)
    cyclic = [f for f in frames[first:] if f.arbitration_id in (RPDO1, SYNC, TPDO1, TPDO2)]
    written = result.record.v_cmd[:result.record.cycles, 0]
    written = written[~np.isnan(written)]
    ticks = len(written)
    # The streamer's side is strict: per tick exactly one RPDO, then one SYNC. The emulator,
    # its own process in a software-emulated VM, may answer a SYNC after the next tick's RPDO
    # under load, so its TPDOs are matched to the SYNCs in order (the n-th TPDO1/TPDO2 answers
    # the n-th SYNC) and need only come after the SYNC they answer.
    commands = [f.arbitration_id for f in cyclic if f.arbitration_id in (RPDO1, SYNC)]
    assert commands == [RPDO1, SYNC] * ticks
    syncs = [i for i, f in enumerate(cyclic) if f.arbitration_id == SYNC]
    rpdos = [f for f in cyclic if f.arbitration_id == RPDO1]
    for cob_id in (TPDO1, TPDO2):
        answers = [i for i, f in enumerate(cyclic) if f.arbitration_id == cob_id]
        assert len(answers) == ticks
        assert all(a > s for a, s in zip(answers, syncs, strict=True))
    positions = [f for f in cyclic if f.arbitration_id == TPDO2]
    for k in range(ticks):
        rpdo, sync = rpdos[k], cyclic[syncs[k]]
        assert struct.unpack("<Hi", rpdo.data) == (0x0F, round(written[k] * COUNTS_PER_METRE))
        assert sync.dlc == 0
        counts = struct.unpack_from("<i", positions[k].data)[0]
        read_back = result.record.position[k + 1, 0]  # in the next cycle; NaN if it was late
        assert np.isnan(read_back) or read_back == counts / COUNTS_PER_METRE
    assert np.count_nonzero(np.isnan(result.record.position[1:ticks + 1, 0])) <= ticks // 20
    nmt = [bytes(f.data) for f in frames if f.arbitration_id == NMT]
    assert nmt[0] == bytes([0x80, NODE_ID]) and nmt[1] == bytes([0x01, NODE_ID])


def run_with_fault(bus: can.BusABC, fault: Fault, speed: str, cfg: Config):
    inject_over_bus(bus, NODE_ID, fault, FAULT_AT_SYNC)
    with open_drives(cfg) as drives:
        return run_job(load_job(TROLLEY_JOB, cfg), cfg, drives, speed=speed)


@pytest.mark.parametrize(("fault", "reason"), [
    (Fault.EMCY, f"EMCY 0x{INJECTED_EMCY_CODE:04X}"),
    (Fault.FAULT_BIT, "drive fault (statusword 0x"),
    (Fault.TPDO, "no feedback for 3 ticks"),
])
def test_injected_fault_ends_in_a_controlled_stop(bus, fault, reason):
    cfg = config()
    result = run_with_fault(bus, fault, "fast", cfg)
    assert_controlled_stop(result, cfg)
    assert reason in result.reason


def test_lost_heartbeat_ends_in_a_controlled_stop(bus):
    # heartbeats are real time: the move runs in real time, where nothing but the heartbeat
    # may trip it however the VM is scheduled (heartbeat_alone)
    cfg = config(heartbeat_alone(vcan_config_tree()))
    result = run_with_fault(bus, Fault.HEARTBEAT, "realtime", cfg)
    assert_controlled_stop(result, cfg)
    assert "no heartbeat" in result.reason


def test_no_drive_at_the_node_id_is_a_clear_error_and_nothing_moves(bus):
    settings = dict(vcan_config_tree()["axes"]["trolley"]["drive"], node_id=NODE_ID + 4,
                    sdo_timeout=0.2)
    del settings["kind"]
    drive = CanDrive.from_settings(settings, period=0.035, key="drive")
    with pytest.raises(DriveError, match="no drive answers at this node id"), drive:
        drive.enable()
    seen, deadline = [], time.monotonic() + 0.5  # the frames so far, and any stragglers
    while time.monotonic() < deadline:
        if (msg := bus.recv(timeout=0.05)) is not None:
            seen.append(msg)
    assert {m.arbitration_id for m in seen} & {SYNC, 0x200 + NODE_ID + 4} == set()
    assert [bytes(m.data) for m in seen if m.arbitration_id == NMT] == [bytes([0x80,
                                                                            NODE_ID + 4])]
