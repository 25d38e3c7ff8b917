"""The public API (cfstream.api, re-exported lazily by cfstream): its examples, that it gives
what the command line gives, that its errors name its parameters, and that ``import cfstream``
stays cheap."""

from __future__ import annotations

import ast
import dataclasses
import doctest
import inspect
import json
import subprocess
import sys
from pathlib import Path

import pytest

import cfstream
import cfstream.api
import cfstream.streamer.loop.session
from cfstream.errors import ConfigError, InputError, ModelError, PlanError
from cfstream.streamer.cli.main import main
from cfstream.streamer.loop.axes import open_drives

ROOT = Path(__file__).resolve().parents[1]
JOB = ROOT / "examples" / "jobs" / "trolley-4m.yaml"
CRANE = {"distance": 4.0, "accel": 0.678, "modes": (1.4515276115850166, 2.606511621512725),
         "velocity_limit": 0.339}
CRANE_FLAGS = ["--distance", "4", "--accel", "0.678", "--modes", "1.4515276115850166",
               "2.606511621512725", "--velocity-limit", "0.339"]


def cli_json(capsys, *argv: str) -> dict:
    assert main([*argv, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


@pytest.mark.parametrize("module", [cfstream, cfstream.api], ids=lambda m: m.__name__)
def test_the_examples_run(module, monkeypatch):
    monkeypatch.chdir(ROOT)  # they name config.yaml and examples/jobs/ from the repository
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS, report=True)
    assert result.attempted >= (3 if module is cfstream else 25)
    assert result.failed == 0


def test_every_public_function_has_an_example():
    for name in cfstream.api.__all__:
        value = getattr(cfstream.api, name)
        if callable(value) and not isinstance(value, type):
            assert ">>> " in (value.__doc__ or ""), name


def test_the_package_exports_the_api_and_type_checkers_see_every_name():
    assert set(cfstream.__all__) == {*cfstream.api.__all__, "__version__"}
    for name in cfstream.api.__all__:
        assert getattr(cfstream, name) is getattr(cfstream.api, name)
        assert name in dir(cfstream)
    tree = ast.parse(Path(cfstream.__file__).read_text())
    guarded = next(node for node in tree.body if isinstance(node, ast.If)
                   and ast.unparse(node.test) == "TYPE_CHECKING")
    seen = {alias.name for node in guarded.body for alias in node.names}
    assert seen == set(cfstream.api.__all__)
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        cfstream.nope  # noqa: B018


def test_import_cfstream_loads_no_library_and_no_api(tmp_path):
    script = ("import json, sys\nimport cfstream\ncfstream.__version__\n"
              "print(json.dumps(sorted(sys.modules)))")
    done = subprocess.run([sys.executable, "-c", script], cwd=tmp_path, capture_output=True,
                          text=True, timeout=60, check=True)
    modules = set(json.loads(done.stdout))
    assert "cfstream" in modules
    assert not {name for name in modules if name.startswith("cfstream.")}
    assert not {"numpy", "scipy", "yaml", "can", "canopen", "pydantic"} & modules


def test_plan_is_what_cfstream_plan_prints(capsys):
    assert cfstream.plan(**CRANE).summary() == cli_json(capsys, "plan", *CRANE_FLAGS)
    # robust modes are the robust design's, over an uncertainty this call cannot give: the
    # API refuses them as the command line does without one
    with pytest.raises(PlanError, match="uncertainty") as refused:
        cfstream.plan(**CRANE, profile="multi-mode", robust_modes=CRANE["modes"][:1])
    assert main(["plan", *CRANE_FLAGS, "--profile", "multi-mode", "--robust",
                 "1.4515276115850166"]) == 2
    assert capsys.readouterr().err.strip() == f"cfstream plan: robust: {refused.value.reason}"


def test_auto_is_the_default_profile_and_without_an_uncertainty_is_closed_form(capsys):
    assert inspect.signature(cfstream.plan).parameters["profile"].default == "auto"
    default = cli_json(capsys, "plan", *CRANE_FLAGS)
    assert default == cli_json(capsys, "plan", *CRANE_FLAGS, "--profile", "closed-form")
    assert default["profile"] == "closed-form"


def test_plan_move_plans_a_jobs_move_from_its_start(crane_config):
    job = cfstream.load_job(ROOT / "examples" / "jobs" / "trolley-home.yaml", crane_config)
    (move,) = job.moves
    assert move.target is not None
    assert cfstream.plan_move(move, start=move.target + 2.0).command.distance == -2.0


@pytest.mark.parametrize("options, flags", [
    ({}, []),
    ({"continuous": True}, ["--continuous"]),
    ({"nonlinear": True}, ["--nonlinear"]),
    ({"payload_mass": 10.0, "period": 0.01}, ["--payload-mass", "10", "--period", "0.01"]),
    ({"plant": "three-mass", "sampler": "end", "period": 0.05},
     ["--plant", "three-mass", "--sampler", "end", "--period", "0.05"]),
])
def test_simulate_is_what_cfstream_simulate_prints(capsys, options, flags):
    result = cfstream.simulate(cfstream.plan(**CRANE), **options)
    assert result.summary() == cli_json(capsys, "simulate", *CRANE_FLAGS, *flags)
    assert result.residual_vibration == result.summary()["residual_vibration"]


def test_simulate_takes_the_crane_from_the_configs_axis(capsys, crane_config):
    job = cfstream.load_job(JOB, crane_config)
    plan = cfstream.plan_move(job.moves[0])
    result = cfstream.simulate(plan, config=crane_config)
    assert result == cfstream.simulate(plan, config=crane_config, axis="trolley")
    assert result.summary() == cli_json(capsys, "simulate", str(JOB), "--config",
                                        str(ROOT / "config.yaml"))
    assert result.sampling.drive.accel_limit == crane_config.axes["trolley"].drive["accel_limit"]


@pytest.mark.parametrize("options, error, key, says", [
    ({"period": 0.0}, PlanError, "period", "must be"),
    ({"period": 0.1, "continuous": True}, PlanError, "period", "drop continuous"),
    ({"payload_mass": -3.0}, ModelError, "payload_mass", ""),
    ({"plant": "three-mass", "payload_mass": 3.0}, PlanError, "payload_mass", "plant_modes"),
    ({"plant_modes": (1.0, 2.0)}, PlanError, "plant_modes", "(plant three-mass)"),
    ({"plant": "three-mass", "plant_modes": (1.0, 1.5)}, ModelError, "plant_modes", "springs"),
    ({"continuous": True, "nonlinear": True}, PlanError, "nonlinear", "drop continuous"),
    ({"plant": "barge"}, PlanError, "plant", "known: crane, three-mass"),
    ({"sampler": "median"}, PlanError, "sampler", "known: "),
    ({"plot": "/no/such/dir/move.png"}, ConfigError, "plot", "no directory"),
])
def test_simulate_errors_name_the_parameter(options, error, key, says):
    with pytest.raises(error) as caught:
        cfstream.simulate(cfstream.plan(**CRANE), **options)
    assert caught.value.key == key and says in caught.value.reason


def test_simulate_names_the_configs_axis_it_cannot_choose(crane_config):
    plan = cfstream.plan(**CRANE)
    with pytest.raises(ConfigError) as caught:
        cfstream.simulate(plan, config=crane_config, axis="hoist")
    assert caught.value.key == "axis" and "configured: trolley" in caught.value.reason
    two = dataclasses.replace(crane_config, axes={**crane_config.axes,
                                                  "hoist": crane_config.axes["trolley"]})
    with pytest.raises(ConfigError, match="axis: the config has 2 axes; name one"):
        cfstream.simulate(plan, config=two)


def test_run_job_is_what_cfstream_run_prints(capsys, crane_config):
    result = cfstream.run_job(cfstream.load_job(JOB, crane_config), crane_config, speed="fast")
    printed = cli_json(capsys, "run", str(JOB), "--config", str(ROOT / "config.yaml"),
                       "--speed", "fast")
    assert result.status == "done"
    assert result.to_dict() == printed


def test_run_job_on_given_drives_leaves_them_open(crane_config):
    job = cfstream.load_job(JOB, crane_config)
    seen = []
    with open_drives(crane_config) as drives:
        result = cfstream.run_job(job, crane_config, speed="fast", drives=drives,
                                  progress=seen.append)
        again = cfstream.run_job(job, crane_config, speed="fast", drives=drives)
        assert drives["trolley"].read().position == pytest.approx(8.0, abs=1e-5)
    assert (result.status, again.status) == ("done", "done")
    assert seen and seen[-1].fraction <= 1.0
    with pytest.raises(InputError) as caught:
        cfstream.run_job(job, crane_config, speed="fast", drives=drives, traffic_log="bus.log")
    assert caught.value.key == "traffic_log"


@pytest.mark.parametrize("bad", ["plan", "log"])
def test_run_job_refuses_before_opening_a_drive(crane_config, monkeypatch, tmp_path, bad):
    opened = []
    monkeypatch.setattr(cfstream.streamer.loop.session, "open_drives",
                        lambda *a, **k: opened.append(a))
    job = cfstream.load_job(JOB, crane_config)
    log = str(tmp_path / "cycles.csv")
    if bad == "plan":  # an acceleration beyond the axis's a_max
        job = dataclasses.replace(job, moves=(dataclasses.replace(job.moves[0], accel=1.0),))
    else:
        log = str(tmp_path / "missing" / "cycles.csv")
    with pytest.raises(InputError) as caught:
        cfstream.run_job(job, crane_config, speed="fast", log_path=log)
    assert opened == []
    assert ("a_max" in str(caught.value)) if bad == "plan" else caught.value.key == "log_path"
