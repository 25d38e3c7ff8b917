"""The config and job reference (docs/reference/) is what the schema gives, describes every key,
and its JSON Schema accepts the shipped configs and jobs and refuses what the loader refuses."""

from __future__ import annotations

import json
import subprocess
import sys

import jsonschema
import pytest
import yaml

from cfstream.drivers.registry import DRIVERS
from cfstream.schema import MAX_WHOLE, validate
from cfstream.streamer.opcua_config import GatewayFile
from cfstream.streamer.reference import (
    DRIVE_SETTINGS,
    documents,
    main,
    settings_schema,
    stale,
)


def test_the_committed_reference_is_what_the_schema_gives(repo_root):
    assert stale(repo_root / "docs" / "reference") == [], (
        "docs/reference is stale: run python -m cfstream.streamer.reference")


def test_check_fails_on_a_stale_file_and_passes_once_written(tmp_path, capsys):
    assert main(["--check", "--output", str(tmp_path)]) == 1  # nothing written yet
    assert len(capsys.readouterr().err.splitlines()) == len(documents())
    assert main(["--output", str(tmp_path)]) == 0
    assert main(["--check", "--output", str(tmp_path)]) == 0
    (tmp_path / "jobs.md").write_text((tmp_path / "jobs.md").read_text() + "edited\n")
    assert main(["--check", "--output", str(tmp_path)]) == 1
    assert capsys.readouterr().err.strip().splitlines() == [
        f"{tmp_path / 'jobs.md'} is stale: run python -m cfstream.streamer.reference"]


def test_every_built_in_driver_is_documented():
    assert set(DRIVE_SETTINGS) == set(DRIVERS)


def properties(schema):
    """(section, key, property) of every key of every section of ``schema``."""
    for name, section in {"(top)": schema, **schema.get("$defs", {})}.items():
        for key, prop in section.get("properties", {}).items():
            yield name, key, prop


@pytest.mark.parametrize("name", ["config.schema.json", "job.schema.json"])
def test_every_key_is_described_and_every_whole_number_bounded(name):
    schema = json.loads(documents()[name])
    for section, key, prop in properties(schema):
        assert prop.get("description"), f"{section}.{key} has no description"
        for kind in [prop, prop.get("items", {}), *prop.get("anyOf", [])]:
            if kind.get("type") == "integer":
                assert kind["minimum"] >= -MAX_WHOLE and kind["maximum"] <= MAX_WHOLE, (
                    f"{section}.{key} is an unbounded whole number")


#: Every schema of a file cfstream reads, and how many number keys it has at least.
SCHEMAS = {"config.schema.json": 10, "job.schema.json": 10, "opcua": 3}


def schema_of(name):
    """The JSON Schema ``name`` (a generated file, or the OPC UA gateway's settings)."""
    return settings_schema(GatewayFile) if name == "opcua" else json.loads(documents()[name])


@pytest.mark.parametrize("name", SCHEMAS)
def test_every_number_has_a_sane_range_on_both_sides(name):
    """The class of B7/B11: a physical parameter without an upper bound reached the
    arithmetic (v_max 1e7 sized a 19.8 GB buffer). Every number key states both bounds."""
    numbers = 0
    for section, key, prop in properties(schema_of(name)):
        for kind in [prop, prop.get("items", {}), *prop.get("anyOf", [])]:
            if kind.get("type") == "number":
                numbers += 1
                assert {"minimum", "exclusiveMinimum"} & set(kind), f"{section}.{key}: no low"
                assert {"maximum", "exclusiveMaximum"} & set(kind), f"{section}.{key}: no high"
    assert numbers >= SCHEMAS[name]


def test_units_and_derived_defaults_reach_the_reference():
    config = documents()["config.md"]
    assert ("| `v_max` | number | m/s | required | >= 1e-06, <= 20.0 | velocity limit |" in config)
    assert "| `feedback_wait` | number | s | period / 2 | > 0.0, <= 60.0 |" in config
    jobs = documents()["jobs.md"]
    assert "| `accel` | number | m/s^2 | the axis's a_max | >= 0.0001, <= 100.0 |" in jobs


def validator(name):
    return jsonschema.Draft202012Validator(json.loads(documents()[name]))


def shipped(repo_root, pattern):
    files = sorted(repo_root.glob(pattern))
    assert files
    return [(path.name, yaml.safe_load(path.read_text())) for path in files]


def test_the_shipped_configs_and_jobs_satisfy_the_json_schema(repo_root):
    configs = shipped(repo_root, "config.yaml") + shipped(repo_root, "examples/*.yaml")
    for name, tree in configs:
        assert not list(validator("config.schema.json").iter_errors(tree)), name
    for name, tree in shipped(repo_root, "examples/jobs/*.yaml"):
        assert not list(validator("job.schema.json").iter_errors(tree)), name
    [(_, gateway)] = shipped(repo_root, "examples/opcua/opcua.yaml")
    validate(GatewayFile, gateway)  # the OPC UA gateway's example settings


@pytest.mark.parametrize(("tree", "where"), [
    ({"period": 0.035, "axes": {"x": {}}, "perod": 1}, "perod"),
    ({"period": 0.035, "axes": {}}, "axes"),
    ({"period": 0.035, "axes": {"x": {"limits": {"v_max": 1, "a_max": 1}, "modes": [1.0],
                                      "drive": {"kind": "plant", "accel_limit": -1}}}},
     "accel_limit"),
    ({"period": 0.035, "axes": {"x": {"limits": {"v_max": 1, "a_max": 1}, "modes": {"hz": []},
                                      "drive": {"kind": "can", "interface": "virtual",
                                                "channel": "c", "node_id": 5,
                                                "scale": {"counts_per_metre": 1}}}}}, "hz"),
    ({"period": 0.035, "axes": {"x": {"limits": {"v_max": 1, "a_max": 1}, "modes": [1.0],
                                      "drive": {"kind": "can", "node_id": 500}}}}, "node_id"),
])
def test_the_json_schema_refuses_what_the_loader_refuses(tree, where):
    errors = list(validator("config.schema.json").iter_errors(tree))
    assert errors and any(where in str(e) for e in errors), errors


def test_a_job_key_of_the_other_form_is_refused_by_the_json_schema():
    job = {"moves": [{"axis": "x", "distance": 1}], "distance": 2}
    assert list(validator("job.schema.json").iter_errors(job))


def test_nothing_at_run_time_imports_the_generator():
    """Every module of the package imported (but the generator and ``python -m cfstream``):
    none of them brings the generator in."""
    code = ("import importlib, pkgutil, sys\n"
            "for top in ('cfstream', 'cfstream.profiles', 'cfstream.sim', 'cfstream.drivers',\n"
            "            'cfstream.streamer'):\n"
            "    path = importlib.import_module(top).__path__\n"
            "    for m in pkgutil.walk_packages(path, top + '.'):\n"
            "        if m.name not in ('cfstream.__main__', 'cfstream.streamer.reference'):\n"
            "            importlib.import_module(m.name)\n"
            "print(len(sys.modules), 'cfstream.streamer.reference' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.split()
    assert int(out[0]) > 100 and out[1] == "False"
