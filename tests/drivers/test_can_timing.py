"""How long the CAN drive's read waits for a tick's TPDOs: in real time a share of the tick
(``feedback_wait``; a later answer is lost feedback), on virtual time (``--speed fast``) as long
as the node is given to show it is alive (``heartbeat_timeout``), so that a drive in another
process the OS schedules late does not trip a fast run; after a tick whose TPDOs are missing, a
share of the tick again."""

from __future__ import annotations

import time

import can
import numpy as np
from can_support import (
    PERIOD,
    TPDO1,
    TPDO2,
    can_config,
    can_settings,
    hand_driven,
    unique_channel,
)

from cfstream.drivers.can import CanDrive
from cfstream.drivers.emulator import Fault
from cfstream.streamer.jobs import parse_job_text
from cfstream.streamer.loop.axes import open_drives
from cfstream.streamer.loop.runner import run_job


class _LateAnswers:
    """Delay the first ``count`` TPDOs the emulator sends on ``bus`` by ``delay`` s each, as a
    drive in another process answers when the OS schedules it late."""

    def __init__(self, bus: can.BusABC, delay: float, count: int = 10**6) -> None:
        self._send, self.delay, self.count = bus.send, delay, count
        bus.send = self

    def __call__(self, msg: can.Message, timeout: float | None = None) -> None:
        if msg.arbitration_id in (TPDO1, TPDO2) and self.count > 0:
            self.count -= 1
            time.sleep(self.delay)
        self._send(msg, timeout)


def test_on_virtual_time_an_answer_later_than_feedback_wait_is_waited_for():
    with hand_driven(can_settings(unique_channel())) as drive:  # heartbeat_timeout 1 s
        drive.enable()
        _LateAnswers(drive.emulator.network.bus, 0.05)  # 0.1 s per tick, feedback_wait 9 ms
        feedback = []
        for _ in range(5):  # 0.02 m/s is reached in the third at 0.678 m/s^2
            drive.write(0.02)
            feedback.append(drive.read())
        assert None not in feedback
        assert feedback[-1].velocity == 0.02  # each tick's own answer, read in that tick
        assert drive.fault is None


def test_in_real_time_an_answer_later_than_feedback_wait_is_lost_feedback():
    settings = can_settings(unique_channel())
    with CanDrive.from_settings(settings, period=PERIOD, key="drive") as drive:
        drive.enable()
        _LateAnswers(drive.emulator.network.bus, 0.5)
        drive.write(0.01)
        assert drive.read() is None  # its answer comes 0.5 s after the SYNC, not in 9 ms


def test_on_virtual_time_a_node_that_stopped_answering_costs_one_long_wait_not_one_per_tick():
    with hand_driven(can_settings(unique_channel())) as drive:
        drive.enable()
        drive.emulator.schedule(Fault.TPDO, 1)  # the next SYNC is the first left unanswered
        waits = []
        for _ in range(3):
            drive.write(0.0)
            started = time.monotonic()
            missing = drive.read() is None
            waits.append((missing, time.monotonic() - started))
    timeout = drive.settings.heartbeat_timeout
    assert [missing for missing, _ in waits] == [True, True, True]
    assert waits[0][1] >= timeout  # waited for as long as the node is given to be alive
    assert waits[1][1] + waits[2][1] < timeout  # then a share of the tick each (9 ms)


def test_a_fast_run_waits_for_a_drive_that_answers_later_than_feedback_wait():
    config = can_config(unique_channel())  # feedback_wait: half the 35 ms period
    job = parse_job_text("axis: trolley\ndistance: 0.02\n", config, "short")
    with open_drives(config) as drives:
        # the first 5 ticks' answers come 60 ms after their SYNC
        _LateAnswers(drives["trolley"].emulator.network.bus, 0.03, count=10)
        result = run_job(job, config, drives, speed="fast")
    assert result.status == "done", result.reason
    record = result.record
    assert not np.isnan(record.position[:record.cycles, 0]).any()  # every tick's feedback
    assert abs(result.final_position_error) < 1e-3
