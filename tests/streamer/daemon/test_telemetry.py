"""The daemon's ``telemetry`` request: the compact picture gateways poll, and its totals."""

from __future__ import annotations

import math

import pytest
from daemon_support import SHORT_JOB, DaemonProcess

from cfstream.streamer.config import WatchdogLimits
from cfstream.streamer.daemon.telemetry import LATENESS_BOUNDS_S, trip_cause
from cfstream.streamer.loop.watchdog import AxisLimits, Watchdog


@pytest.fixture
def daemon(tmp_path):
    process = DaemonProcess(tmp_path).start()
    yield process
    process.close()


def test_telemetry_between_moves_and_after_one(daemon):
    idle = daemon.request("telemetry")
    assert idle["ok"] and idle["state"] == "idle" and idle["queue"] == 0
    trolley = idle["axes"]["trolley"]
    assert trolley["state"] == "Standstill" and trolley["velocity"] == 0.0
    assert trolley["limits"]["v_max"] > 0 and len(trolley["modes"]) == 2
    assert idle["totals"]["lateness"]["count"] == 0 and idle["ends"] == []

    job = daemon.submit(SHORT_JOB.format(distance=0.5))["job"]
    end = daemon.wait_terminal(job)
    after = daemon.request("telemetry")
    assert end["event"] == "done"
    assert after["ends"][-1]["job"] == job and after["ends"][-1]["event"] == "done"
    assert after["totals"]["jobs"] == {"done": 1}
    lateness = after["totals"]["lateness"]
    assert lateness["bounds_s"] == list(LATENESS_BOUNDS_S)
    assert sum(lateness["counts"]) == lateness["count"] > 0
    assert after["last_move"]["job"] == job and after["last_move"]["status"] == "done"
    assert math.isclose(after["last_move"]["duration"], end["duration"])
    assert after["axes"]["trolley"]["position"] == pytest.approx(0.5, abs=0.01)
    # at rest: the sway tracker's amplitude, measured by the plant as the run's residual
    assert after["axes"]["trolley"]["sway"] == pytest.approx(
        after["last_move"]["residual_sway"], rel=1e-6)


def test_each_watchdog_reason_has_its_cause():
    dog = Watchdog([AxisLimits("x", 1.0, 1.0, 0.01, "axes.x")],
                   WatchdogLimits(missed_limit=1, missed_window=10, feedback_timeout=1), 0.01)
    assert trip_cause(dog.check_setpoint(0, math.nan, 0.0, 1)) == "setpoint_not_finite"
    assert trip_cause(dog.check_setpoint(0, 5.0, 5.0, 1)) == "velocity_limit"
    assert trip_cause(dog.check_setpoint(0, 0.5, 0.0, 1)) == "acceleration_limit"
    assert trip_cause(dog.check_feedback(0, None, "overcurrent", 0.0)) == "drive_fault"
    assert trip_cause(dog.check_feedback(0, None, None, 0.0)) == "feedback_lost"
    dog.check_ticks(5, 1)
    assert trip_cause(dog.check_ticks(8, 2)) == "missed_deadlines"
    assert trip_cause("drive error: bus off") == "drive_error"
    assert trip_cause("something new") == "other"
