"""The CAN driver frame by frame, captured by a third node on the virtual bus.

Expected frames are written out from CiA 301/402 in can_support (COB-IDs of the predefined
connection set, expedited SDO download layout, little-endian PDO payloads), not taken from the
driver's code.
"""

from __future__ import annotations

import itertools
import struct

import pytest
from can_support import (
    COUNTS_PER_METRE,
    DOWNLOAD_SIZES,
    HEARTBEAT,
    MASTER_IDS,
    NMT,
    NMT_STOP,
    NODE_ID,
    PERIOD,
    RPDO1,
    SDO_REQUEST,
    SYNC,
    TPDO1,
    TPDO2,
    UPLOAD_REQUEST,
    can_settings,
    expected_enable_writes,
    hand_driven,
    ids,
    sdo_downloads,
    sniffer,
    unique_channel,
)
from numpy.testing import assert_allclose


@pytest.fixture
def bus():
    channel = unique_channel()
    with sniffer(channel) as capture:
        drive = hand_driven(can_settings(channel))
        try:
            yield drive, capture
        finally:
            drive.close()


def test_enable_sequence_in_order(bus):
    drive, capture = bus
    drive.enable()
    frames = capture.until(SDO_REQUEST, bytes([0x2B, 0x40, 0x60, 0, 0x0F, 0, 0, 0]))
    master = [f for f in frames if f.arbitration_id in MASTER_IDS]
    assert master[0].arbitration_id == NMT and bytes(master[0].data) == bytes([0x80, NODE_ID])
    assert sdo_downloads(frames) == expected_enable_writes(heartbeat_ms=20, period=PERIOD)
    # NMT start after the configuration and before the first controlword
    order = [(f.arbitration_id, bytes(f.data[:4])) for f in master]
    start = order.index((NMT, bytes([0x01, NODE_ID])))
    writes = [i for i, f in enumerate(master) if f.arbitration_id == SDO_REQUEST
              and f.data[0] in DOWNLOAD_SIZES]
    first_controlword = next(i for i in writes if master[i].data[1:3] == b"\x40\x60")
    assert writes[-1 - 3] < start < first_controlword
    # a heartbeat was heard between setting 0x1017 and configuring the mode
    i_heartbeat_set = frames.index(next(f for f in frames if f.arbitration_id == SDO_REQUEST))
    i_mode = frames.index(next(f for f in frames if f.arbitration_id == SDO_REQUEST
                               and f.data[1:3] == b"\x60\x60"))
    assert HEARTBEAT in ids(frames[i_heartbeat_set:i_mode])
    # each controlword is followed by a statusword read before the next one
    for a, b in zip(writes[-3:], writes[-2:], strict=False):
        between = master[a + 1:b]
        assert any(f.data[0] == UPLOAD_REQUEST and f.data[1:3] == b"\x41\x60" for f in between)
    # no PDO or SYNC during the enable: nothing can move before OPERATION ENABLED
    assert not {RPDO1, SYNC} & set(ids(frames))


SETPOINTS = [0.05] * 30 + [-0.02] * 20 + [0.0] * 10


def test_every_tick_is_one_rpdo_then_one_sync_and_feedback_scales(bus):
    drive, capture = bus
    drive.enable()
    start = len(capture.snapshot())
    feedback = []
    for v in SETPOINTS:
        drive.write(v)
        feedback.append(drive.read())
    drive.disable()
    frames = capture.until(NMT, NMT_STOP)[start:]
    ticks = [f for f in frames if f.arbitration_id in (RPDO1, SYNC)]
    motion = ticks[:2 * len(SETPOINTS)]
    assert ids(motion) == [RPDO1, SYNC] * len(SETPOINTS)
    for rpdo, v in zip(motion[::2], SETPOINTS, strict=True):
        assert rpdo.dlc == 6
        controlword, target = struct.unpack("<Hi", rpdo.data)
        assert controlword == 0x000F  # enable operation
        assert target == round(v * COUNTS_PER_METRE)
    assert all(s.dlc == 0 for s in motion[1::2])
    # each SYNC is answered by TPDO1 and TPDO2 before the next RPDO
    per_tick = [f.arbitration_id for f in frames if f.arbitration_id in (RPDO1, SYNC, TPDO1,
                                                                          TPDO2)]
    first_tick = per_tick[:4 * len(SETPOINTS)]
    assert [x for i, x in enumerate(first_tick) if i % 4 < 2] == [RPDO1, SYNC] * len(SETPOINTS)
    assert sorted(first_tick[2:4]) == [TPDO1, TPDO2]
    # feedback = TPDO payloads / scale
    status = [f for f in frames if f.arbitration_id == TPDO1][:len(SETPOINTS)]
    position = [f for f in frames if f.arbitration_id == TPDO2][:len(SETPOINTS)]
    assert all(fb is not None for fb in feedback)
    for fb, s, p in zip(feedback, status, position, strict=True):
        word, velocity = struct.unpack("<Hi", s.data)
        counts, deflection_um = struct.unpack("<ii", p.data)
        assert word & 0x6F == 0x27 and fb.status == word  # OPERATION ENABLED
        assert_allclose(fb.velocity, velocity / COUNTS_PER_METRE)
        assert_allclose(fb.position, counts / COUNTS_PER_METRE)
        assert_allclose(fb.deflection, deflection_um * 1e-6)
    # at steady velocity the drive reports the setpoint and moves v Ts per tick
    assert struct.unpack("<Hi", status[29].data)[1] == 5000
    steps = [struct.unpack_from("<i", p.data)[0] for p in position[25:30]]
    step = round(0.05 * PERIOD * COUNTS_PER_METRE)
    assert {b - a for a, b in itertools.pairwise(steps)} == {step}
    assert struct.unpack("<Hi", status[49].data)[1] == -2000


def test_disable_at_rest_disables_operation_then_stops_the_node(bus):
    drive, capture = bus
    drive.enable()
    drive.write(0.0)
    drive.read()
    # start after the setpoint frame the sniffer has heard (it hears the bus a little late)
    frames = capture.until(RPDO1, struct.pack("<Hi", 0x000F, 0))
    mark = max(i for i, f in enumerate(frames) if f.arbitration_id == RPDO1) + 1
    drive.disable()
    frames = capture.until(NMT, NMT_STOP)[mark:]
    assert sdo_downloads(frames) == [(0x6040, 0, 0x07)]  # disable operation
    last = [f for f in frames if f.arbitration_id == NMT][-1]
    assert bytes(last.data) == bytes([0x02, NODE_ID])  # NMT stop
    assert RPDO1 not in ids(frames)
    drive.disable()  # idempotent: nothing more on the bus
    assert len([f for f in capture.snapshot()[mark:] if f.arbitration_id in MASTER_IDS]) == len(
        [f for f in frames if f.arbitration_id in MASTER_IDS])


def test_disable_while_moving_quick_stops_with_sync_until_the_drive_is_down(bus):
    drive, capture = bus
    drive.enable()
    for _ in range(20):
        drive.write(0.1)
        drive.read()
    # The sniffer hears the bus a little after the sender returns: start after the 20th
    # setpoint frame it has heard, not after whatever it happens to hold now.
    moving = struct.pack("<Hi", 0x000F, round(0.1 * COUNTS_PER_METRE))
    frames = capture.until(RPDO1, moving, count=20)
    mark = [i for i, f in enumerate(frames) if f.arbitration_id == RPDO1][19] + 1
    drive.disable()
    frames = capture.until(NMT, NMT_STOP)[mark:]
    rpdos = [struct.unpack("<Hi", f.data) for f in frames if f.arbitration_id == RPDO1]
    assert rpdos and all(r == (0x0002, 0) for r in rpdos)  # quick stop, target 0
    # the drive ramps down at its 0.678 m/s^2 limit: 0.1 m/s takes ceil(0.1/0.678/Ts) ticks
    assert len(rpdos) == pytest.approx(0.1 / 0.678 / PERIOD, abs=1.5)
    words = [struct.unpack_from("<H", f.data)[0] for f in frames if f.arbitration_id == TPDO1]
    assert words[-1] & 0x4F == 0x40  # SWITCH ON DISABLED after the quick stop
    assert bytes([f for f in frames if f.arbitration_id == NMT][-1].data) == bytes([2, NODE_ID])
    assert_allclose(drive.emulator.stepper.velocity, 0.0, atol=1e-12)


def test_profile_velocity_mode_is_configured_and_followed():
    channel = unique_channel()
    with (sniffer(channel) as capture,
          hand_driven(can_settings(channel, mode="pv")) as drive):
        drive.enable()
        for _ in range(10):  # 0.02 m/s is reached within a period at 0.678 m/s^2
            drive.write(0.02)
            feedback = drive.read()
        frames = capture.until(RPDO1)
    assert (0x6060, 0, 3) in sdo_downloads(frames)
    assert feedback.velocity == 0.02
