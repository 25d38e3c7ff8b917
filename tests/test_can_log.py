"""``--log-can``: python-can's own loggers by suffix, readable by python-can's own readers."""

from __future__ import annotations

import struct

import can
import pytest
from can_support import NODE_ID, PERIOD, can_settings, unique_channel

from drivers.can import CanDrive

SETPOINTS = (0.02, 0.04, 0.04) + (0.0,) * 8  # at rest again after 0.04 / 0.678 s


@pytest.mark.parametrize("suffix", [".asc", ".blf", ".log"])
def test_recorded_traffic_holds_both_directions(tmp_path, suffix):
    path = tmp_path / f"traffic{suffix}"
    with CanDrive.from_settings(can_settings(unique_channel()), period=PERIOD,
                                key="drive") as drive:
        drive.record_traffic(str(path))
        drive.enable()
        for v in SETPOINTS:
            drive.write(v)
            assert drive.read() is not None
    frames = list(can.LogReader(str(path)))
    cob_ids = [f.arbitration_id for f in frames]
    rpdos = [struct.unpack("<Hi", f.data) for f in frames if f.arbitration_id == 0x200 + NODE_ID]
    assert rpdos[:len(SETPOINTS)] == [(0x0F, round(v * 100_000)) for v in SETPOINTS]
    assert cob_ids.count(0x080) == len(SETPOINTS)  # the stop needed no SYNC: at rest
    for answer in (0x180 + NODE_ID, 0x280 + NODE_ID, 0x580 + NODE_ID, 0x700 + NODE_ID):
        assert answer in cob_ids  # the drive's frames too
    nmt = [bytes(f.data) for f in frames if f.arbitration_id == 0]
    assert nmt == [bytes([0x80, NODE_ID]), bytes([0x01, NODE_ID]), bytes([0x02, NODE_ID])]


def test_blf_records_a_bus_whose_name_ends_in_a_large_number(tmp_path):
    # python-can's BLF writer turns the name's trailing digits into a 16-bit channel number;
    # 1234567 does not fit, which used to end the recording at its first frame.
    path = tmp_path / "traffic.blf"
    channel = f"{unique_channel()}-1234567"
    with CanDrive.from_settings(can_settings(channel), period=PERIOD, key="drive") as drive:
        drive.record_traffic(str(path))
        drive.enable()
        for v in SETPOINTS:
            drive.write(v)
            assert drive.read() is not None
    rpdos = [struct.unpack("<Hi", f.data) for f in can.LogReader(str(path))
             if f.arbitration_id == 0x200 + NODE_ID]
    assert rpdos[:len(SETPOINTS)] == [(0x0F, round(v * 100_000)) for v in SETPOINTS]
