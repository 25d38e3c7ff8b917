"""``--log-can``: python-can's own loggers by suffix, readable by python-can's own readers."""

from __future__ import annotations

import struct

import can
import pytest
import yaml
from can_support import (
    CAN_VIRTUAL_CONFIG,
    MASTER_IDS,
    MULTICAST_LIKE_BACKEND,
    NODE_ID,
    PERIOD,
    TROLLEY_JOB,
    can_settings,
    hand_driven,
    ids,
    sniffer,
    unique_channel,
)

from cfstream.drivers.can import CanDrive
from cfstream.errors import ConfigError
from cfstream.streamer.cli.main import main

SETPOINTS = (0.02, 0.04, 0.04) + (0.0,) * 8  # at rest again after 0.04 / 0.678 s


@pytest.mark.parametrize("suffix", [".asc", ".blf", ".log", ".trc", ".log.gz"])
def test_recorded_traffic_holds_both_directions(tmp_path, suffix):
    path = tmp_path / f"traffic{suffix}"
    with hand_driven(can_settings(unique_channel())) as drive:
        drive.record_traffic(str(path))
        drive.enable()
        for v in SETPOINTS:
            drive.write(v)
            drive.read()  # paces the ticks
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
    with hand_driven(can_settings(channel)) as drive:
        drive.record_traffic(str(path))
        drive.enable()
        for v in SETPOINTS:
            drive.write(v)
            drive.read()  # paces the ticks
    rpdos = [struct.unpack("<Hi", f.data) for f in can.LogReader(str(path))
             if f.arbitration_id == 0x200 + NODE_ID]
    assert rpdos[:len(SETPOINTS)] == [(0x0F, round(v * 100_000)) for v in SETPOINTS]


def _udp_multicast_config(tmp_path, channel):
    """examples/config-can-virtual.yaml as ``interface: udp_multicast`` on ``channel``."""
    tree = yaml.safe_load(CAN_VIRTUAL_CONFIG.read_text())
    tree["axes"]["trolley"]["drive"].update(interface="udp_multicast", channel=channel)
    path = tmp_path / "config.yaml"
    path.write_text(yaml.safe_dump(tree))
    return path


def test_an_interface_that_cannot_hand_back_our_frames_is_refused_naming_log_can(
        tmp_path, monkeypatch, capsys):
    # udp_multicast raises "receiving own messages is not yet implemented" for
    # receive_own_messages=True; the bus itself is fine (the in-process emulator is on it)
    monkeypatch.setitem(can.interfaces.BACKENDS, "udp_multicast", MULTICAST_LIKE_BACKEND)
    channel = unique_channel()
    config = _udp_multicast_config(tmp_path, channel)
    with sniffer(channel) as capture:
        code = main(["run", str(TROLLEY_JOB), "--config", str(config), "--speed", "fast",
                     "--log-can", str(tmp_path / "bus.asc")])
        frames = capture.snapshot()
    out, err = capsys.readouterr()
    assert code == 2 and out == ""
    [line] = err.splitlines()
    assert line.startswith("cfstream run: --log-can: the traffic log records the frames we send")
    assert "udp_multicast:" in line and "receiving own messages is not yet implemented" in line
    assert "would miss our half of the traffic" in line
    assert not set(ids(frames)) & MASTER_IDS  # refused before the master said anything


def test_an_interface_that_does_not_load_is_still_the_bus_error_with_log_can(
        tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(can.interfaces.BACKENDS, "udp_multicast",
                        ("can_support", "UnloadableBus"))
    config = _udp_multicast_config(tmp_path, unique_channel())
    code = main(["run", str(TROLLEY_JOB), "--config", str(config), "--speed", "fast",
                 "--log-can", str(tmp_path / "bus.asc")])
    out, err = capsys.readouterr()
    assert code == 1 and out == ""
    [line] = err.splitlines()
    assert "cannot open the bus: msgpack not installed" in line and "--log-can" not in line


def test_the_refusal_comes_when_the_log_is_asked_for_before_any_drive_is_enabled(
        tmp_path, monkeypatch):
    # open_drives asks every drive for its log before it enables the first one
    monkeypatch.setitem(can.interfaces.BACKENDS, "udp_multicast", MULTICAST_LIKE_BACKEND)
    settings = can_settings(unique_channel(), interface="udp_multicast")
    with (CanDrive.from_settings(settings, period=PERIOD, key="drive") as drive,
          pytest.raises(ConfigError, match=r"^--log-can: ")):
        drive.record_traffic(str(tmp_path / "bus.asc"))
