"""Each fault the emulator injects mid-move ends in the watchdog's controlled stop; a missing
drive is a clear error at enable with nothing moved; a full transmit queue is retried, counted,
then a fault."""

from __future__ import annotations

import logging
import time

import can
import numpy as np
import pytest
from can_support import (
    NODE_ID,
    PERIOD,
    PLANT,
    TROLLEY_JOB,
    assert_controlled_stop,
    can_config,
    can_settings,
    can_tree,
    hand_driven,
    heartbeat_alone,
    ids,
    inject_over_bus,
    sniffer,
    unique_channel,
)

from cfstream.drivers.can import CanDrive
from cfstream.drivers.can_config import parse_can_settings
from cfstream.drivers.cia402 import State
from cfstream.drivers.emulator import INJECTED_EMCY_CODE, Fault, emulator_for, plant_stepper
from cfstream.errors import DriveError
from cfstream.streamer.config import Config, parse_config
from cfstream.streamer.jobs import load_job
from cfstream.streamer.loop.axes import open_drives
from cfstream.streamer.loop.runner import prepare, run_job

#: the move is 0.0-15.3 s; faults strike at 0.7 s (SYNC 20), at full acceleration
FAULT_AT_SYNC = 20


def run_with_fault(fault: Fault, speed: str, config: Config | None = None):
    config = config or can_config(unique_channel())
    job = load_job(TROLLEY_JOB, config)
    with open_drives(config) as drives:
        drive = drives["trolley"]
        drive.emulator.schedule(fault, FAULT_AT_SYNC)
        result = run_job(job, config, drives, speed=speed)
        emulator_state = drive.emulator.state
    return config, result, emulator_state


@pytest.mark.parametrize(("fault", "reason"), [
    (Fault.EMCY, f"EMCY 0x{INJECTED_EMCY_CODE:04X}"),
    (Fault.FAULT_BIT, "drive fault (statusword 0x"),
    (Fault.TPDO, "no feedback for 3 ticks"),
])
def test_injected_fault_ends_in_a_controlled_stop(fault, reason, caplog):
    with caplog.at_level(logging.ERROR, logger="cfstream.drivers.can"):
        config, result, emulator_state = run_with_fault(fault, "fast")
    assert_controlled_stop(result, config)
    assert reason in result.reason
    assert emulator_state is not State.OPERATION_ENABLED  # disabled after the trip
    if fault is Fault.EMCY:  # the code is logged, once
        assert caplog.text.count(f"EMCY 0x{INJECTED_EMCY_CODE:04X}") == 1


def test_lost_heartbeat_ends_in_a_controlled_stop():
    # heartbeats are real time: run the move in real time, the fault strikes early, and
    # nothing else may trip it on a loaded machine (heartbeat_alone)
    tree = can_tree(unique_channel(), heartbeat_period=0.02, heartbeat_timeout=0.07)
    config, result, _ = run_with_fault(Fault.HEARTBEAT, "realtime",
                                       parse_config(heartbeat_alone(tree), "heartbeat test"))
    assert_controlled_stop(result, config)
    assert "no heartbeat" in result.reason


def test_no_drive_at_the_node_id_is_a_clear_error_and_nothing_moves():
    channel = unique_channel()
    settings = can_settings(channel, emulator=None, sdo_timeout=0.05)
    del settings["emulator"]
    drive = CanDrive.from_settings(settings, period=PERIOD, key="drive")
    with sniffer(channel) as capture, pytest.raises(DriveError) as info:
        try:
            drive.enable()
        finally:
            drive.close()
    assert f"CAN node {NODE_ID}" in str(info.value)
    assert "no drive answers at this node id" in str(info.value)
    assert "no heartbeat" in str(info.value)
    sent = set(ids(capture.snapshot()))
    assert not sent & {0x080, 0x200 + NODE_ID}  # no SYNC, no RPDO
    assert all(f.data[0] != 0x01 for f in capture.snapshot() if f.arbitration_id == 0)  # no start


class _FullQueue:
    """Wrap a bus so that its next ``failures`` sends fail like a full SocketCAN queue."""

    def __init__(self, bus: can.BusABC, failures: int) -> None:
        self._send, self.failures = bus.send, failures
        bus.send = self

    def __call__(self, msg: can.Message, timeout: float | None = None) -> None:
        if self.failures > 0:
            self.failures -= 1
            raise can.CanOperationError("Failed to transmit: [Errno 105] No buffer space")
        self._send(msg, timeout)


def test_a_full_transmit_queue_is_retried_then_counted_then_a_fault():
    channel = unique_channel()
    # 3 failures take 0.6 ms of retrying; 80 ms of retry time (under a 100 ms period) leaves
    # room for a loaded machine, whose 0.2 ms pauses between retries may each take many ms
    # (with 2 ms, and then 8 ms under a 10 ms period, it now and then dropped the tick)
    settings = can_settings(channel, tx_retry_time=0.08, tx_drop_limit=2)
    with hand_driven(settings, period=0.1) as drive:
        drive.enable()
        full = _FullQueue(drive._network.bus, failures=3)  # shorter than the retry time
        drive.write(0.01)
        assert drive.read() is not None and drive.tx_dropped == 0 and drive.fault is None
        full.failures = 10**6  # the queue stays full
        drive.write(0.01)
        assert drive.tx_dropped == 1 and drive.fault is None
        drive.write(0.01)
        assert drive.tx_dropped == 2
        assert "transmit queue full: 2 ticks in a row" in drive.fault
        full.failures = 0


def test_a_fault_armed_by_sdo_from_another_master_strikes_after_its_delay():
    config = can_config(unique_channel())
    channel = config.axes["trolley"].drive["channel"]
    job = load_job(TROLLEY_JOB, config)
    with open_drives(config) as drives, can.Bus(interface="virtual", channel=channel) as bus:
        inject_over_bus(bus, NODE_ID, Fault.FAULT_BIT, FAULT_AT_SYNC)
        result = run_job(job, config, drives, speed="fast")
    assert_controlled_stop(result, config)
    assert "drive fault (statusword 0x" in result.reason
    # the fault struck at the 20th SYNC; its TPDO is read in the next cycle, which already
    # sends the first setpoint of the stop ramp instead of the plan's
    planned = prepare(job, config).axes[0].setpoints
    sent = result.record.v_cmd[:result.record.cycles, 0]
    first_change = int(np.flatnonzero(sent[:len(planned)] != planned[:len(sent)])[0])
    assert first_change == FAULT_AT_SYNC


def test_a_drive_in_fault_is_reset_at_enable_only_when_asked():
    channel = unique_channel()
    with_emulator = can_settings(channel)
    plain = {name: value for name, value in with_emulator.items() if name != "emulator"}
    settings = parse_can_settings(with_emulator, period=PERIOD, key="drive")
    with emulator_for(settings, plant_stepper(PLANT, period=PERIOD, key="plant")) as emulator:
        with hand_driven(plain) as drive:
            drive.enable()
            emulator.schedule(Fault.FAULT_BIT, 1)
            drive.write(0.0)
            drive.read()
            assert "drive fault (statusword 0x0208)" in drive.fault
        assert emulator.state is State.FAULT
        with (CanDrive.from_settings(plain, period=PERIOD, key="drive") as again,
              pytest.raises(DriveError, match="set fault_reset: true")):
            again.enable()
        assert emulator.state is State.FAULT
        with hand_driven({**plain, "fault_reset": True}) as resetting:
            resetting.enable()
            assert emulator.state is State.OPERATION_ENABLED
            resetting.write(0.01)
            assert resetting.read() is not None and resetting.fault is None


def _ticks_answered(drive: CanDrive, ticks: int) -> list[bool]:
    """Whether each of ``ticks`` ticks, one per period, had its feedback."""
    answered = []
    for _ in range(ticks):
        drive.write(0.0)
        answered.append(drive.read() is not None)
        time.sleep(PERIOD)
    return answered


def _ticks_until_fault(drive: CanDrive, most: int = 1000) -> str:
    """Tick, one per period, until the drive reports a fault (at most ``most`` ticks, 10 s
    and more: a deadline far beyond the fault's own timeout); the fault."""
    for _ in range(most):
        drive.write(0.0)
        drive.read()
        if drive.fault is not None:
            return drive.fault
        time.sleep(PERIOD)
    raise AssertionError(f"no fault within {most} ticks")


@pytest.mark.parametrize(("fault", "detected"), [(Fault.TPDO, "no TPDO for"),
                                                 (Fault.HEARTBEAT, "no heartbeat for")])
def test_a_struck_communication_fault_ends_when_a_master_starts_over(fault, detected):
    # One emulator serves many master sessions (cfstream emulate): a fault struck in one
    # session must not trip the next; one armed before a session still strikes in it.
    with_emulator = can_settings(unique_channel())
    plain = {name: value for name, value in with_emulator.items() if name != "emulator"}
    settings = parse_can_settings(with_emulator, period=PERIOD, key="drive")
    with emulator_for(settings, plant_stepper(PLANT, period=PERIOD, key="plant")) as emulator:
        with hand_driven(plain) as first:
            first.enable()
            emulator.schedule(fault, 1)
            assert detected in _ticks_until_fault(first)
        with hand_driven(plain) as second:
            second.enable()
            assert all(_ticks_answered(second, 10)) and second.fault is None
        emulator.schedule(Fault.TPDO, 3)  # armed between sessions
        with hand_driven(plain) as third:
            third.enable()
            assert _ticks_answered(third, 3) == [True, True, False]
