"""The drive contract (cfstream.drivers.base) held by both built-in drives: every lifecycle
transition, what each state refuses, and the optional abilities each one declares.

The CAN drive runs over python-can's virtual bus against its in-process emulator."""

from __future__ import annotations

import math

import pytest
from can_support import PERIOD, PLANT, can_settings, hand_driven, unique_channel

from cfstream.drivers.base import (
    Drive,
    DriveState,
    Feedback,
    SupportsHold,
    SupportsPositionAtRest,
    SupportsResidual,
    SupportsRestorePosition,
    SupportsTrafficLog,
    SupportsVirtualTime,
)
from cfstream.drivers.can import CanDrive
from cfstream.drivers.emulator import Fault
from cfstream.drivers.plant import PlantDrive
from cfstream.errors import ConfigError, DriveError
from cfstream.streamer.loop.axes import open_drives

ABILITIES = (SupportsHold, SupportsResidual, SupportsPositionAtRest, SupportsRestorePosition,
             SupportsTrafficLog, SupportsVirtualTime)


def plant_drive(**settings: object) -> PlantDrive:
    return PlantDrive.from_settings({**PLANT, **settings}, period=PERIOD, key="drive")


def can_drive(**overrides: object) -> CanDrive:
    """A CAN drive and its in-process emulator on a channel of its own; an SDO may wait 2 s
    for its answer (the emulator's threads share a loaded machine with other work), and a
    read waits for its tick's answer (written and read by hand: can_support.hand_driven)."""
    return hand_driven(can_settings(unique_channel(), sdo_timeout=2.0, **overrides))


@pytest.fixture(params=["plant", "can"])
def drive(request):
    """A freshly built drive of each kind, closed after the test."""
    built = plant_drive() if request.param == "plant" else can_drive()
    yield built
    built.close()


def moves(drive: Drive) -> Feedback:
    """One setpoint written and its feedback read: the drive follows setpoints."""
    drive.write(0.01)
    feedback = drive.read()
    assert isinstance(feedback, Feedback)
    return feedback


def test_a_new_drive_is_opened_and_takes_no_setpoint_and_gives_no_feedback(drive):
    assert drive.state is DriveState.OPENED and not drive.enabled
    with pytest.raises(DriveError, match="setpoint written while opened"):
        drive.write(0.0)
    with pytest.raises(DriveError, match="feedback read while opened"):
        drive.read()


def test_connect_makes_it_ready_its_position_readable_and_nothing_powered(drive):
    drive.connect()
    assert drive.state is DriveState.READY
    assert drive.position_at_rest() == pytest.approx(0.0, abs=1e-5)
    drive.connect()  # once ready, harmless
    assert drive.state is DriveState.READY
    with pytest.raises(DriveError, match="setpoint written while ready"):
        drive.write(0.0)
    with pytest.raises(DriveError, match="feedback read while ready"):
        drive.read()


def test_enable_from_opened_connects_first_then_follows_setpoints(drive):
    drive.enable()
    assert drive.state is DriveState.ENABLED and drive.enabled
    assert moves(drive).velocity >= 0.0


def test_enable_twice_enables_again_and_the_drive_still_follows(drive):
    drive.connect()
    drive.enable()
    moves(drive)
    drive.enable()
    assert drive.state is DriveState.ENABLED and drive.fault is None
    moves(drive)


def test_disable_refuses_setpoints_keeps_feedback_and_enable_comes_back(drive):
    drive.enable()
    moves(drive)
    drive.disable()
    assert drive.state is DriveState.DISABLED and not drive.enabled
    with pytest.raises(DriveError, match="setpoint written while disabled"):
        drive.write(0.0)
    assert isinstance(drive.read(), Feedback)  # where the axis stopped
    assert math.isfinite(drive.position_at_rest())
    drive.disable()  # idempotent
    assert drive.state is DriveState.DISABLED
    drive.enable()
    assert drive.state is DriveState.ENABLED
    moves(drive)


@pytest.mark.parametrize("enabled", [False, True])
def test_close_ends_every_state_in_closed_and_refuses_all_but_close(drive, enabled):
    if enabled:
        drive.enable()
    drive.close()
    assert drive.state is DriveState.CLOSED and not drive.enabled
    drive.close()  # idempotent
    for call, what in [(drive.connect, "connect"), (drive.enable, "connect"),
                       (lambda: drive.write(0.0), "setpoint written"),
                       (drive.read, "feedback read")]:
        with pytest.raises(DriveError, match=f"{what} while closed"):
            call()


class Hooks(Drive):
    """A drive that only records which of its hooks the base called."""

    kind = "hooks"

    def __init__(self) -> None:
        self.calls: list[str] = []

    @classmethod
    def from_settings(cls, settings, *, period, key):
        return cls()

    def _connect(self):
        self.calls.append("connect")

    def _enable(self):
        self.calls.append(f"enable ({self.state.value})")

    def _disable(self):
        self.calls.append(f"disable ({self.state.value})")

    def _write(self, velocity):
        self.calls.append("write")

    def _read(self):
        return None

    def _close(self):
        self.calls.append(f"close ({self.state.value})")

    @property
    def fault(self):
        return None


def test_the_base_calls_each_hook_once_in_its_state():
    """Connect once; enable again on an enabled drive by disabling it first; disable only an
    enabled one, which sees itself disabled already (its threads stop judging the motion);
    close once, after disabling."""
    drive = Hooks()
    drive.enable()
    drive.enable()
    drive.write(0.0)
    drive.disable()
    drive.disable()
    drive.close()
    drive.close()
    assert drive.calls == ["connect", "enable (ready)", "disable (disabled)", "enable (disabled)",
                           "write", "disable (disabled)", "close (closed)"]
    never_enabled = Hooks()
    never_enabled.close()
    assert never_enabled.calls == ["close (closed)"]


def test_stopping_a_moving_can_drive_is_not_a_fault(caplog):
    """The quick stop takes the drive out of OPERATION ENABLED: judged as a fault only if the
    bus reader still thought the drive enabled."""
    with can_drive() as drive:
        drive.enable()
        for _ in range(20):
            moves(drive)
        drive.disable()
        assert drive.fault is None
    assert "left OPERATION ENABLED" not in caplog.text


def test_the_context_manager_closes(drive):
    with drive as entered:
        assert entered is drive
        drive.enable()
    assert drive.state is DriveState.CLOSED


def test_a_refused_enable_leaves_nothing_enabled():
    with plant_drive() as plant:
        plant.connect()
        plant.inject_fault("overtemperature")
        with pytest.raises(DriveError, match="cannot enable: overtemperature"):
            plant.enable()
        assert plant.state is DriveState.READY
        plant.inject_fault(None)
        plant.enable()
        plant.inject_fault("overtemperature")
        with pytest.raises(DriveError, match="cannot enable"):
            plant.enable()  # a re-enable: disabled first, then refused
        assert plant.state is DriveState.DISABLED
    settings = can_settings(unique_channel(), sdo_timeout=0.05)
    del settings["emulator"]  # nobody answers at the node id
    with CanDrive.from_settings(settings, period=PERIOD, key="drive") as nobody:
        with pytest.raises(DriveError, match="no drive answers"):
            nobody.enable()
        assert nobody.state is DriveState.READY  # connected, never enabled


def test_a_can_re_enable_clears_a_latched_fault():
    with can_drive(fault_reset=True) as drive:
        drive.enable()
        drive.emulator.schedule(Fault.FAULT_BIT, 1)
        drive.write(0.0)
        drive.read()
        assert "drive fault" in drive.fault
        drive.enable()
        assert drive.state is DriveState.ENABLED and drive.fault is None
        moves(drive)


def test_the_plant_declares_what_a_simulated_drive_can():
    with plant_drive() as plant:
        assert [isinstance(plant, a) for a in ABILITIES] == [True, True, True, True, False,
                                                             False]
        assert plant.reports_sway
        plant.enable()
        assert moves(plant).deflection is not None
        assert plant.residual_sway() >= 0.0
        plant.restore_position(2.5)
        assert plant.position_at_rest() == 2.5 and plant.read().position == 2.5


@pytest.mark.parametrize("sway_sensor", [True, False])
def test_the_can_drive_declares_a_bus_and_its_emulated_plant(sway_sensor):
    with can_drive(sway_sensor=sway_sensor) as drive:
        assert [isinstance(drive, a) for a in ABILITIES] == [False, True, True, False, True,
                                                             True]
        assert drive.reports_sway is sway_sensor
        assert drive.residual_sway() is None  # no emulator running yet
        drive.enable()
        assert (moves(drive).deflection is not None) is sway_sensor
        assert drive.residual_sway() >= 0.0  # the in-process emulator's plant


def test_a_real_can_drive_knows_no_residual():
    settings = can_settings(unique_channel())
    del settings["emulator"]
    with CanDrive.from_settings(settings, period=PERIOD, key="drive") as drive:
        assert drive.residual_sway() is None


def test_a_drive_without_a_bus_refuses_a_traffic_log(crane_config, tmp_path):
    with (pytest.raises(ConfigError, match="the plant drive has no bus to record") as info,
          open_drives(crane_config, traffic_log=str(tmp_path / "bus.asc"))):
        pass
    assert info.value.key == "--log-can"
    assert not (tmp_path / "bus.asc").exists()
