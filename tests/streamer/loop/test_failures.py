"""Failures of the loop itself end in a controlled stop: a drive call raising DriveError, an
unexpected exception, or KeyboardInterrupt mid-move ramps every axis to zero at <= a_max on the
tick period, then disables the drives (never disabled at speed, never left moving)."""

from __future__ import annotations

import contextlib

import numpy as np
import pytest

from cfstream.drivers.plant import PlantDrive
from cfstream.errors import DriveError
from cfstream.streamer.jobs import parse_job_text
from cfstream.streamer.loop.axes import open_drives
from cfstream.streamer.loop.runner import run_job
from cfstream.streamer.loop.watchdog import LIMIT_TOLERANCE

TS, A_MAX, V_MAX = 0.035, 0.678, 0.339
DEMO = "axis: trolley\ndistance: 4.0\n"
FAIL_AT = 150  # cycle of the failure: at full speed (the plateau starts near 0.5 s)


class Recording:
    """Wraps the plant drive: records every setpoint it takes (and whether it was enabled
    then); ``read`` or ``write`` raises ``error`` once, in cycle ``at`` (a write that raises
    is not taken)."""

    def __init__(self, drive: PlantDrive, where: str, error: BaseException,
                 at: int = FAIL_AT) -> None:
        self.drive, self.where, self.error, self.at = drive, where, error, at
        self.writes: list[tuple[float, bool]] = []
        self.reads = 0
        self.disabled_at: int | None = None
        self.failed = False
        original_read, original_write = drive.read, drive.write
        original_disable = drive.disable

        def read():
            self.reads += 1
            if self.where == "read" and self.reads == self.at + 1:
                raise self.error
            return original_read()

        def write(velocity):
            if self.where == "write" and not self.failed and len(self.writes) == self.at:
                self.failed = True
                raise self.error
            enabled = drive.enabled
            original_write(velocity)
            self.writes.append((velocity, enabled))

        def disable():
            if self.disabled_at is None and drive.enabled:
                self.disabled_at = len(self.writes)
            original_disable()

        drive.read, drive.write, drive.disable = read, write, disable

    def assert_controlled_stop(self, at_speed: bool = True) -> None:
        v = np.array([velocity for velocity, _ in self.writes])
        if at_speed:
            assert np.abs(v[self.at - 1]) > 0.9 * V_MAX  # the failure came at full speed
        steps = np.abs(np.diff(v, prepend=0.0))
        assert steps.max() <= A_MAX * TS * (1 + LIMIT_TOLERANCE)
        assert v[-1] == 0.0
        assert all(enabled for _, enabled in self.writes)  # never written when off
        assert self.disabled_at == len(self.writes)  # disabled after the last (zero) setpoint
        assert abs(self.drive.stepper.velocity) < 1e-12  # the trolley stands still
        assert not self.drive.enabled
        if at_speed:
            assert len(v) - self.at >= V_MAX / (A_MAX * TS) - 1  # a ramp, not a cut


@contextlib.contextmanager
def moving_with(crane_config, where: str, error: BaseException, at: int = FAIL_AT):
    """The demo job, the open drives, and the trolley's drive failing as asked."""
    with open_drives(crane_config) as drives:
        yield (parse_job_text(DEMO, crane_config, "demo"), drives,
               Recording(drives["trolley"], where, error, at))


def test_a_setpoint_the_drive_refused_is_not_where_the_stop_starts(crane_config):
    """Refused while decelerating at a_max (cycle 339 of the demo): the drive still holds
    the setpoint before, so the stop ramps from that one; from the refused one it would
    have stepped by 2 a_max Ts."""
    with moving_with(crane_config, "write", DriveError("bus off"), at=339) as (
            job, drives, recording):
        result = run_job(job, crane_config, drives, speed="fast")
    assert result.status == "tripped"
    recording.assert_controlled_stop(at_speed=False)


@pytest.mark.parametrize("where", ["read", "write"])
def test_a_drive_error_anywhere_in_the_loop_trips_with_a_controlled_stop(crane_config, where):
    with moving_with(crane_config, where, DriveError("bus off")) as (job, drives, recording):
        result = run_job(job, crane_config, drives, speed="fast")
    assert result.status == "tripped" and "bus off" in result.reason
    recording.assert_controlled_stop()


@pytest.mark.parametrize("error", [RuntimeError("a bug"), KeyboardInterrupt()],
                         ids=["exception", "keyboard-interrupt"])
@pytest.mark.parametrize("where", ["read", "write"])
def test_anything_else_raised_in_the_loop_stops_the_axes_then_propagates(crane_config, where,
                                                                          error):
    with moving_with(crane_config, where, error) as (job, drives, recording), \
            pytest.raises(type(error)):
        run_job(job, crane_config, drives, speed="fast")
    recording.assert_controlled_stop()


def test_a_second_interrupt_during_the_stop_does_not_cut_it_short(crane_config):
    with moving_with(crane_config, "write", KeyboardInterrupt()) as (job, drives, recording):
        drive = recording.drive
        write = drive.write
        interrupts = iter([True, False, True])  # Ctrl-C again during the ramp, twice

        def impatient(velocity):
            write(velocity)
            if len(recording.writes) > FAIL_AT + 1 and next(interrupts, False):
                raise KeyboardInterrupt

        drive.write = impatient
        with pytest.raises(KeyboardInterrupt):
            run_job(job, crane_config, drives, speed="fast")
    recording.assert_controlled_stop()
