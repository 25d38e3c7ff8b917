"""Reading job files: default job names that are valid."""

from __future__ import annotations

import pytest

from profiles.errors import ConfigError
from streamer.config import parse_config
from streamer.jobs import load_job, parse_job_text
from streamer.schema import parse_yaml

CONFIG_TEXT = """\
period: 0.035
axes:
  trolley:
    limits: {v_max: 0.339, a_max: 0.678}
    modes: [1.45, 2.61]
    drive: {kind: plant, accel_limit: 0.678}
"""


@pytest.fixture(scope="module")
def config():
    return parse_config(parse_yaml(CONFIG_TEXT, "c"), "c")


def refusal(call) -> ConfigError:
    with pytest.raises(ConfigError) as info:
        call()
    return info.value


# -- default job names ------------------------------------------------------------------------

@pytest.mark.parametrize(
    ("file_name", "name"),
    [
        ("trolley-4m.yaml", "trolley-4m"),
        ("my job!.yaml", "my-job-"),
        (".hidden.yaml", "hidden"),
        ("__x.y z.yml", "x.y-z"),
        ("ü-bahn.yaml", "bahn"),
        ("a" * 100 + ".yaml", "a" * 64),
        ("!!!.yaml", "job"),
    ],
)
def test_the_default_name_is_a_valid_one_made_from_the_stem(tmp_path, config, file_name, name):
    path = tmp_path / file_name
    path.write_text("axis: trolley\ndistance: 1\n")
    assert load_job(path, config).name == name


def test_a_job_from_no_file_is_called_job(config):
    assert parse_job_text("axis: trolley\ndistance: 1\n", config, "<submitted>").name == "job"


def test_an_explicit_bad_name_is_still_refused(tmp_path, config):
    path = tmp_path / "fine.yaml"
    path.write_text("name: my job!\naxis: trolley\ndistance: 1\n")
    error = refusal(lambda: load_job(path, config))
    assert error.key == "name" and "letters" in str(error)
