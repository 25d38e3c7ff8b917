"""Bad CAN drive configuration: one ConfigError naming the key path, before any bus opens."""

from __future__ import annotations

import math

import can
import pytest
from can_support import PERIOD, can_settings, unique_channel
from numpy.testing import assert_allclose

from cfstream.drivers.can import CanDrive
from cfstream.drivers.registry import create_drive
from cfstream.errors import ConfigError

KEY = "axes.trolley.drive"


def build(**overrides):
    settings = {**can_settings(unique_channel()), **overrides}
    return CanDrive.from_settings(settings, period=PERIOD, key=KEY)


def error_of(**overrides) -> ConfigError:
    with pytest.raises(ConfigError) as info:
        build(**overrides)
    return info.value


def test_unknown_interface_lists_python_cans_interfaces():
    error = error_of(interface="socketcan-typo")
    assert error.key == f"{KEY}.interface"
    assert "socketcan-typo" in str(error)
    for name in can.interfaces.VALID_INTERFACES:
        assert name in error.reason


@pytest.mark.parametrize("scale", [None, {}, {"counts_per_metre": 0}, {"counts_per_metre": -5},
                                   {"counts_per_metre": math.nan},
                                   {"gear_ratio": 0, "wheel_diameter": 0.2, "counts_per_rev": 1},
                                   {"gear_ratio": 10, "wheel_diameter": 0.2}])
def test_scale_missing_or_zero_is_refused(scale):
    error = error_of(scale=scale)
    assert error.key.startswith(f"{KEY}.scale")


def test_gear_scale_gives_motor_rpm_per_metre_per_second():
    drive = build(scale={"gear_ratio": 12.0, "wheel_diameter": 0.25, "counts_per_rev": 4096})
    wheel_rev_per_metre = 1.0 / (math.pi * 0.25)
    # 1 m/s = wheel_rev_per_metre wheel rev/s = 12 x that motor rev/s = x 60 rpm
    assert_allclose(drive.settings.scale.velocity_per_mps, 12.0 * 60.0 * wheel_rev_per_metre)
    assert_allclose(drive.settings.scale.counts_per_metre, 4096 * 12.0 * wheel_rev_per_metre)
    assert drive.settings.scale.velocity_unit == "rpm"


@pytest.mark.parametrize(("overrides", "key"), [
    ({"node_id": 0}, "node_id"),
    ({"node_id": 128}, "node_id"),
    ({"node_id": True}, "node_id"),
    ({"mode": "torque"}, "mode"),
    ({"protocol": "ds301"}, "protocol"),
    ({"channel": ""}, "channel"),
    ({"heartbeat_timeout": 0.01}, "heartbeat_timeout"),
    ({"feedback_wait": PERIOD}, "feedback_wait"),
    ({"tx_retry_time": PERIOD}, "tx_retry_time"),
    ({"feedback_timeout": PERIOD / 2}, "feedback_timeout"),
    ({"sdo_timeout": 0}, "sdo_timeout"),
    ({"fault_reset": "yes"}, "fault_reset"),
    ({"bitrate": 5}, "bitrate"),
    ({"node": 5}, "node"),
    ({"emulator": {"in_process": True, "plant": {}}}, "emulator.plant.accel_limit"),
    ({"emulator": {"in_process": True, "plant": {"accel_limit": 1, "crane": {"mass": 1}}}},
     "emulator.plant.crane.mass"),
    ({"emulator": {"where": "here"}}, "emulator.where"),
])
def test_bad_keys_name_their_path(overrides, key):
    assert error_of(**overrides).key == f"{KEY}.{key}"


def test_the_registry_builds_a_can_drive_without_touching_the_bus():
    settings = {"kind": "can", **can_settings("never-opened")}
    drive = create_drive(settings, period=PERIOD, key=KEY)
    assert isinstance(drive, CanDrive)
    assert drive.emulator is None  # started at enable, not at construction
    drive.close()  # closing a never-enabled drive is a no-op


def test_log_can_with_an_unknown_suffix_is_a_config_error(tmp_path):
    with pytest.raises(ConfigError) as info:
        build().record_traffic(str(tmp_path / "traffic.unknown"))
    assert info.value.key == "--log-can"
