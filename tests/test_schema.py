"""The one validator (cfstream.schema): strict types, refused nulls and keys, the error
formatter's key paths and wording, every error carried, and a YAML reader without pydantic."""

from __future__ import annotations

import subprocess
import sys
from typing import Annotated

import pytest
from pydantic import ValidationError

from cfstream.drivers.plant import PlantDrive
from cfstream.errors import ConfigError
from cfstream.schema import NOT_NULL, Section, setting, validate
from cfstream.streamer.config import parse_config
from cfstream.streamer.jobs import parse_job_text

CONFIG = {"period": 0.035,
          "axes": {"trolley": {"limits": {"v_max": 0.339, "a_max": 0.678}, "modes": [1.45],
                               "drive": {"kind": "plant", "accel_limit": 0.678}}}}


@pytest.fixture(scope="module")
def config():
    return parse_config(CONFIG, "c.yaml")


def refusal(call) -> ConfigError:
    with pytest.raises(ConfigError) as info:
        call()
    return info.value


class Example(Section):
    """A section with one key of each kind the formatter words."""

    count: int = setting("a count", 1, ge=1, le=10)
    rate: float = setting("a rate", 1.0, unit="1/s", gt=0)
    on: bool = setting("a flag", False)
    gap: Annotated[float | None, NOT_NULL] = setting("optional, never null", None)


@pytest.mark.parametrize(("tree", "message"), [
    ({"count": "3"}, "count: must be a whole number, got text '3'"),
    ({"count": 2.0}, "count: must be a whole number, got 2.0"),
    ({"count": True}, "count: must be a whole number, got boolean True"),
    ({"count": 11}, "count: must be <= 10, got 11"),
    ({"rate": "1"}, "rate: must be a number, got text '1'"),
    ({"rate": False}, "rate: must be a number, got boolean False"),
    ({"rate": 0}, "rate: must be > 0, got 0"),
    ({"rate": float("inf")}, "rate: must be finite, got inf"),
    ({"rate": -(10**400)}, "rate: must be finite, got an integer of 401 digits"),
    ({"on": 1}, "on: must be true or false, got 1"),
    ({"gap": None}, "gap: must be a number, got nothing"),
    ({"gapp": 1}, "gapp: unknown key (known here: count, gap, on, rate)"),
    ({1: 2}, "1: keys must be text"),
    ([1], "f.yaml: must be a mapping, got a list"),
])
def test_the_formatter_words_each_error_with_its_key_path_and_file(tree, message):
    error = refusal(lambda: validate(Example, tree, source="f.yaml"))
    assert str(error) == (message if message.startswith("f.yaml") else f"{message} (f.yaml)")


def test_a_section_of_null_or_nothing_takes_every_default_and_is_frozen():
    assert validate(Example, None) == validate(Example, {}) == Example()
    assert validate(Example, {"gap": 0.5}).gap == 0.5
    with pytest.raises(ValidationError):
        Example().count = 2  # type: ignore[misc]


def test_the_key_given_is_the_prefix_and_the_file_is_named_only_when_known():
    error = refusal(lambda: validate(Example, {"rate": -1}, key="axes.x.drive"))
    assert (error.key, str(error)) == ("axes.x.drive.rate", "axes.x.drive.rate: must be > 0, "
                                                            "got -1")


def test_every_error_is_carried_and_a_typo_comes_first(config):
    error = refusal(lambda: parse_job_text("axis: trolley\ndistance: 0\nfuel: -1\nsped: 3\n",
                                           config, "job.yaml"))
    assert str(error) == ("sped: unknown key (known here: accel, axis, cable_length, distance, "
                          "fuel, fuel_policy, modes, name, payload_mass, profile, "
                          "residual_tolerance, robust, target, uncertainty, velocity_limit) "
                          "(job.yaml)")
    assert [str(other) for other in error.others] == [
        "distance: must not be zero, got 0.0 (job.yaml)",
        "fuel: must be >= 1e-09, got -1 (job.yaml)"]


def test_a_key_left_out_is_not_a_key_given_as_null(config):
    error = refusal(lambda: parse_job_text("axis: trolley\ndistance:\ntarget: 2\n", config, "j"))
    assert str(error) == "distance: must be a number, got nothing (j)"


def test_a_drivers_error_names_the_file_once_the_config_adds_it():
    config = parse_config({**CONFIG, "axes": {"trolley": {
        **CONFIG["axes"]["trolley"], "drive": {"kind": "plant", "lag": -1, "dead_time": -1}}}},
        "c.yaml")
    drive = config.axes["trolley"].drive
    settings = {key: value for key, value in drive.items() if key != "kind"}
    error = refusal(lambda: PlantDrive.from_settings(settings, period=0.035,
                                                     key="axes.trolley.drive"))
    assert str(error) == "axes.trolley.drive.accel_limit: is required"
    with pytest.raises(ConfigError) as info, config.naming_the_file():
        raise error
    assert str(info.value) == "axes.trolley.drive.accel_limit: is required (c.yaml)"
    assert [str(o) for o in info.value.others] == [
        "axes.trolley.drive.lag: must be >= 0, got -1 (c.yaml)",
        "axes.trolley.drive.dead_time: must be >= 0, got -1 (c.yaml)"]


def test_a_rule_of_the_simulation_is_reported_at_its_key():
    error = refusal(lambda: PlantDrive.from_settings({"accel_limit": 1.0, "lag": 1e-9},
                                                     period=0.035, key="drive"))
    assert error.key == "drive.lag" and "at least" in error.reason


@pytest.mark.parametrize("module", ["cfstream.yamlfile", "cfstream.streamer.cli.submit"])
def test_reading_a_file_imports_no_pydantic(module):
    """The client verbs read job files and must start fast: the reader stays apart."""
    code = f"import sys, {module}; print('pydantic' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    assert out.strip() == "False"
