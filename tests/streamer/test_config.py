"""Config and job schemas: every error names its key path, unknown keys are refused, YAML is
loaded safely and size-limited, and the CLI reports each as one line with exit code 2."""

from __future__ import annotations

import copy
import math
import re
from pathlib import Path

import numpy as np
import pytest
import yaml

from cfstream.errors import ConfigError
from cfstream.streamer.cli.main import main
from cfstream.streamer.config import load_config, parse_config
from cfstream.streamer.jobs import parse_job_text
from cfstream.textfile import MAX_FILE_BYTES
from cfstream.yamlfile import parse_yaml

BASE = {
    "period": 0.035,
    "axes": {"trolley": {"limits": {"v_max": 0.339, "a_max": 0.678},
                         "modes": [1.45, 2.61],
                         "drive": {"kind": "plant", "accel_limit": 0.678}}},
}


def with_change(path: str, value):
    """BASE with the dotted ``path`` set to ``value`` (a missing last key is added)."""
    tree = copy.deepcopy(BASE)
    *parents, last = path.split(".")
    node = tree
    for name in parents:
        node = node.setdefault(name, {})
    node[last] = value
    return tree


def test_default_config_has_the_papers_crane(crane_config):
    trolley = crane_config.axes["trolley"]
    assert crane_config.period == 0.035
    assert (trolley.v_max, trolley.a_max) == (0.339, 0.678)
    # derived from the geometry; the paper rounds them to 1.45 and 2.61 rad/s
    np.testing.assert_allclose(trolley.modes, (1.45, 2.61), atol=0.005)
    assert trolley.drive["kind"] == "plant"
    assert not any(vars(crane_config.realtime)[k] for k in ("sched_fifo", "mlockall", "hold_gc"))


def test_the_deployed_config_is_config_yaml_with_sched_fifo_the_unit_grants():
    """deploy/config.yaml (what docs/daemon.md installs) differs from config.yaml in its
    ``realtime:`` only, asks for SCHED_FIFO, and deploy/cfstream.service's LimitRTPRIO
    grants that priority to the daemon's user."""
    repo = Path(__file__).resolve().parents[2]
    deployed = yaml.safe_load((repo / "deploy" / "config.yaml").read_text())
    default = yaml.safe_load((repo / "config.yaml").read_text())
    assert {k: v for k, v in deployed.items() if k != "realtime"} == {
        k: v for k, v in default.items() if k != "realtime"}
    realtime = load_config(repo / "deploy" / "config.yaml").realtime
    assert realtime.sched_fifo
    unit = (repo / "deploy" / "cfstream.service").read_text()
    granted = re.search(r"^LimitRTPRIO=(\d+)$", unit, re.MULTILINE)
    assert granted is not None and int(granted.group(1)) >= realtime.priority


@pytest.mark.parametrize(
    ("path", "value", "key", "words"),
    [
        ("axes.trolley.limits.v_max", 0, "axes.trolley.limits.v_max", "must be >= 1e-06"),
        ("axes.trolley.limits.a_max", "fast", "axes.trolley.limits.a_max", "number"),
        ("axes.trolley.limits.v_max", True, "axes.trolley.limits.v_max", "number"),
        ("axes.trolley.limits.v_maxx", 1.0, "axes.trolley.limits.v_maxx", "unknown key"),
        ("axes.trolley.modes", [1.45, -2], "axes.trolley.modes[1]", "must be >= 0.001"),
        ("axes.trolley.modes", {"hz": [0.2], "crane": {}}, "axes.trolley.modes", "exactly one"),
        ("axes.trolley.modes", {"crane": {"cable_length": -1}},
         "axes.trolley.modes.crane.cable_length", "must be >= 0.01, got -1"),
        ("axes.trolley.modes", {"crane": {"hook": 5}}, "axes.trolley.modes.crane.hook",
         "unknown key"),
        ("axes.trolley.drive.kind", "teleport", "axes.trolley.drive.kind", "one of"),
        ("period", -0.01, "period", "must be >= 0.0001, got -0.01"),
        ("period", 1e-6, "period", "must be >= 0.0001"),
        ("axes.trolley.modes", [1.45, 100.0], "axes.trolley.modes[1]", "Nyquist"),
        ("axes.trolley.modes", {"hz": [0.2, 15.0]}, "axes.trolley.modes.hz[1]", "Nyquist"),
        ("period", float("nan"), "period", "finite"),
        ("realtime.priority", 120, "realtime.priority", "<= 99"),
        ("realtime.sched_fifo", "yes", "realtime.sched_fifo", "true or false"),
        ("realtime.cpu_affinity", [0, -1], "realtime.cpu_affinity[1]", ">= 0"),
        ("realtime.cpu_dma_latency", -1, "realtime.cpu_dma_latency", ">= 0"),
        ("realtime.cpu_dma_latency", 2**31, "realtime.cpu_dma_latency", "<= 2000000000"),
        ("realtime.cpu_dma_latency", 0.5, "realtime.cpu_dma_latency", "whole number"),
        ("realtime.cpu_dma_latency", False, "realtime.cpu_dma_latency", "whole number"),
        ("watchdog.missed_limit", 60, "watchdog.missed_limit", "< missed_window"),
        ("extra", 1, "extra", "unknown key"),
        # B7: an unbounded v_max sized the stop buffers (1e7: 19.8 GB, 1e20: OverflowError)
        ("axes.trolley.limits.v_max", 1e7, "axes.trolley.limits.v_max", "must be <= 20"),
        ("axes.trolley.limits.v_max", 1e20, "axes.trolley.limits.v_max", "must be <= 20"),
        ("axes.trolley.limits.following_error", 1e9, "axes.trolley.limits.following_error",
         "<= 100"),
        # B11: crane values the eigensolver could not take
        ("axes.trolley.modes", {"crane": {"payload_mass": 1e100}},
         "axes.trolley.modes.crane.payload_mass", "must be <= 1e+07"),
        ("axes.trolley.modes", {"crane": {"cable_length": 1e-300}},
         "axes.trolley.modes.crane.cable_length", "must be >= 0.01"),
        ("axes.trolley.modes", {"hz": [1e-300]}, "axes.trolley.modes.hz[0]", ">= 0.0001"),
        ("axes.trolley.modes", [5e-324, 2.61], "axes.trolley.modes[0]", ">= 0.001"),
        # 0 is an empty hook or a load at the hook; just above it the model is ill-conditioned
        ("axes.trolley.modes", {"crane": {"payload_mass": 1e-300}},
         "axes.trolley.modes.crane.payload_mass", "must be 0 or in [0.001, 1e+07] kg"),
        ("axes.trolley.modes", {"crane": {"rigging_length": 1e-300}},
         "axes.trolley.modes.crane.rigging_length", "must be 0 or in [0.01, 1000] m"),
        ("axes.trolley.residual_tolerance", 1e300, "axes.trolley.residual_tolerance",
         "<= 10"),
        ("axes.trolley.hoist", {"max_length": 1e300}, "axes.trolley.hoist.max_length",
         "<= 1000"),
        ("axes.trolley.hoist", {"min_length": 1e-300}, "axes.trolley.hoist.min_length",
         ">= 0.01"),
        ("axes.trolley.hoist", {"max_payload": 1e300}, "axes.trolley.hoist.max_payload",
         "<= 1e+07"),
        ("axes.trolley.uncertainty", {"cable_length": [3.0, 1e300]},
         "axes.trolley.uncertainty.cable_length[1]", "<= 1000"),
        ("axes.trolley.uncertainty", {"payload_mass": [1e-300, 30.0]},
         "axes.trolley.uncertainty.payload_mass[0]", ">= 0.001"),
    ],
)
def test_config_errors_name_the_key_path(path, value, key, words):
    with pytest.raises(ConfigError) as info:
        parse_config(with_change(path, value), "test.yaml")
    assert info.value.key == key
    assert words in str(info.value)
    assert "test.yaml" in str(info.value)


@pytest.mark.parametrize("key", ["payload_mass", "rigging_length"])
def test_zero_is_the_single_pendulum_below_the_sane_range(key):
    # 0 is an empty hook or a load at the hook (one mode); the range's low bound is for the
    # rest: 1e-300 was ill-conditioned for the eigensolver (B11)
    config = parse_config(with_change("axes.trolley.modes", {"crane": {key: 0}}), "test.yaml")
    assert len(config.axes["trolley"].modes) == 1


def test_a_stop_longer_than_its_bound_is_refused_before_anything_is_allocated():
    # each in its range, together a 5.4e6-tick stop: the loop would size its records for it
    tree = with_change("axes.trolley.limits.v_max", 19.0)
    tree["axes"]["trolley"]["limits"]["a_max"] = 1e-4
    with pytest.raises(ConfigError) as info:
        parse_config(tree, "test.yaml")
    assert info.value.key == "axes.trolley.limits.v_max"
    assert "takes 5428572 ticks of 0.035 s, more than 100000" in str(info.value)
    tree["axes"]["trolley"]["limits"]["a_max"] = 1.0  # 543 ticks
    assert parse_config(tree, "test.yaml").axes["trolley"].v_max == 19.0


@pytest.mark.parametrize(("value", "expected"), [(None, None), (0, 0), (20, 20)])
def test_cpu_dma_latency_is_off_unless_given(value, expected):
    tree = with_change("realtime.cpu_dma_latency", value)
    assert parse_config(tree, "t").realtime.cpu_dma_latency == expected
    assert parse_config(BASE, "t").realtime.cpu_dma_latency is None


def test_modes_in_hz_are_converted_to_rad_s():
    config = parse_config(with_change("axes.trolley.modes", {"hz": [0.25, 0.5]}), "t")
    np.testing.assert_allclose(config.axes["trolley"].modes, (math.pi / 2, math.pi))


def test_missing_axes_and_limits_are_named():
    with pytest.raises(ConfigError, match="axes: is required"):
        parse_config({"period": 0.035}, "t")
    tree = with_change("axes.trolley.limits", {"v_max": 1.0})
    with pytest.raises(ConfigError) as info:
        parse_config(tree, "t")
    assert info.value.key == "axes.trolley.limits.a_max"


@pytest.fixture(scope="module")
def config():
    return parse_config(BASE, "base")


@pytest.mark.parametrize(
    ("text", "key", "words"),
    [
        ("axis: trolley\ndistance: 0\n", "distance", "zero"),
        ("axis: trolley\n", "distance", "exactly one of distance, target"),
        ("axis: trolley\ndistance: 1\ntarget: 2\n", "target", "exactly one"),
        ("axis: hoist\ndistance: 1\n", "axis", "unknown axis"),
        ("axis: trolley\ndistance: 1\nprofile: zigzag\n", "profile", "one of"),
        ("axis: trolley\ndistance: 1\nfuel: 1\nvelocity_limit: 0.3\n", "velocity_limit",
         "at most one"),
        ("axis: trolley\ndistance: 1\nfuel: -1\n", "fuel", "must be >= 1e-09"),
        ("axis: trolley\ndistance: 1\nmodes: [1.0, .nan]\n", "modes[1]", "finite"),
        ("axis: trolley\ndistance: 1\nspeed: 3\n", "speed", "unknown key"),
        ("name: ../../etc\naxis: trolley\ndistance: 1\n", "name", "letters"),
        ("moves:\n  - {axis: trolley, distance: 1}\n  - {axis: trolley, distnce: 2}\n",
         "moves[1].distnce", "unknown key"),
        ("moves:\n  - {axis: trolley, distance: 1}\n  - {axis: trolley, distance: 2}\n",
         "moves[1].axis", "twice"),
        ("moves: []\n", "moves", "non-empty list"),
        ("- 1\n- 2\n", "job.yaml", "must be a mapping"),
        ("axis: [trolley\n", "job.yaml", "line 2"),
        ("!!python/object/apply:os.system ['true']\n", "job.yaml", "constructor"),
        ("axis: trolley\ndistance: 4\ndistance: 400\n", "job.yaml",
         "duplicate key 'distance' (first given at line 2) at line 3"),
        ("moves:\n  - {axis: trolley, distance: 1, distance: 2}\n", "job.yaml",
         "duplicate key 'distance'"),
        ("axis: trolley\ndistance: 1\nmodes: [1.45, 1e3]\n", "modes[1]", "Nyquist"),
        ("axis: trolley\ndistance: 1e9\n", "distance", "<= 100000"),
        ("axis: trolley\ntarget: -1e300\n", "target", ">= -100000"),
        ("axis: trolley\ndistance: 1\nvelocity_limit: 1e12\n", "velocity_limit", "<= 20"),
        ("axis: trolley\ndistance: 1\naccel: 1e-300\n", "accel", ">= 0.0001"),
        ("axis: trolley\ndistance: 1\nfuel: 1e300\n", "fuel", "<= 100000"),
        ("axis: trolley\ndistance: 1\nmodes: [5e-324, 2.61]\n", "modes[0]", ">= 0.001"),
        ("axis: trolley\ndistance: 1\ncable_length: 1e300\n", "cable_length", "<= 1000"),
        ("axis: trolley\ndistance: 1\npayload_mass: 1e300\n", "payload_mass", "<= 1e+07"),
        ("axis: trolley\ndistance: 1\nresidual_tolerance: 1e300\n", "residual_tolerance",
         "<= 10"),
        ("axis: trolley\ndistance: 1\naccel: 1e-3x\n", "accel", "got text"),
        ("axis: trolley\ndistance: " + "[" * 5000 + "]" * 5000 + "\n", "job.yaml",
         "nested too deeply"),
    ],
)
def test_job_errors_name_the_key_path(config, text, key, words):
    with pytest.raises(ConfigError) as info:
        parse_job_text(text, config, "job.yaml")
    assert info.value.key == key
    assert words in str(info.value)


def test_exponent_numbers_are_numbers_and_merge_keys_may_be_overridden(config):
    job = parse_job_text("axis: trolley\ndistance: 4e0\nvelocity_limit: 2E-1\n", config, "j")
    assert (job.moves[0].distance, job.moves[0].velocity_limit) == (4.0, 0.2)
    tree = parse_yaml("base: &b {v_max: 1, a_max: 2}\nlimits: {<<: *b, v_max: 0.5}\n", "m")
    assert tree["limits"] == {"v_max": 0.5, "a_max": 2}


def test_job_defaults_come_from_the_axis(config):
    job = parse_job_text("axis: trolley\ntarget: -2.5\n", config, "jobs/back.yaml")
    (move,) = job.moves
    assert job.name == "back"
    assert (move.velocity_limit, move.fuel, move.accel) == (0.339, None, 0.678)
    assert move.modes == (1.45, 2.61)
    assert move.distance_from(1.0) == -3.5


def test_oversized_text_and_alias_bombs_are_refused():
    with pytest.raises(ConfigError, match="larger than"):
        parse_yaml("#" * (MAX_FILE_BYTES + 1), "big.yaml")
    bomb = ["a: &a [x, x, x, x, x, x, x, x, x, x]"]
    for i, name in enumerate("bcdefgh"):
        bomb.append(f"{name}: &{name} [{', '.join(['*' + 'abcdefgh'[i]] * 10)}]")
    with pytest.raises(ConfigError, match="expands"):
        parse_yaml("\n".join(bomb), "bomb.yaml")


def test_cli_reports_a_config_error_in_one_line_and_moves_nothing(tmp_path, capsys):
    bad = with_change("axes.trolley.limits.v_max", -1)
    (tmp_path / "config.yaml").write_text(yaml.safe_dump(bad))
    (tmp_path / "job.yaml").write_text("axis: trolley\ndistance: 1\n")
    log = tmp_path / "cycles.csv"
    code = main(["run", str(tmp_path / "job.yaml"), "--config", str(tmp_path / "config.yaml"),
                 "--speed", "fast", "--log", str(log)])
    out = capsys.readouterr()
    assert code == 2
    assert out.out == ""
    assert len(out.err.strip().splitlines()) == 1
    assert "axes.trolley.limits.v_max: must be >= 1e-06" in out.err
    assert not log.exists()


def test_cli_names_a_bad_drive_setting(tmp_path, capsys):
    bad = with_change("axes.trolley.drive.lag", -0.5)
    (tmp_path / "config.yaml").write_text(yaml.safe_dump(bad))
    (tmp_path / "job.yaml").write_text("axis: trolley\ndistance: 1\n")
    code = main(["run", str(tmp_path / "job.yaml"), "--config", str(tmp_path / "config.yaml"),
                 "--speed", "fast"])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1
    # key path and file, as the config's own errors name them
    assert err.startswith("cfstream run: axes.trolley.drive.lag: ")
    assert err.strip().endswith(f"({tmp_path / 'config.yaml'})")


def test_plan_takes_job_and_flags_override(repo_root, capsys, monkeypatch):
    monkeypatch.chdir(repo_root)
    code = main(["plan", "examples/jobs/trolley-4m.yaml", "--distance", "2", "--json"])
    data = yaml.safe_load(capsys.readouterr().out)
    assert code == 0
    assert data["profile"] == "closed-form"
    assert data["distance"] == pytest.approx(2.0)
    assert data["peak_velocity"] <= 0.339 + 1e-12
    code = main(["plan", "examples/jobs/trolley-4m-bcb.yaml", "--json"])
    assert code == 0 and yaml.safe_load(capsys.readouterr().out)["profile"] == "bang-coast-bang"
