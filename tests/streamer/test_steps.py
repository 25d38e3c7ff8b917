"""Jobs of steps: the forms a step takes, and the refusals, each one line at the key path
(through the command line too: exit 2, nothing moved)."""

from __future__ import annotations

import json

import pytest

from cfstream.errors import ConfigError
from cfstream.streamer.cli.main import main
from cfstream.streamer.jobs import parse_job_text

THERE_AND_BACK = ("steps: [{axis: trolley, distance: 12}, {dwell: 2.0}, "
                  "{axis: trolley, target: 0}]")


def test_a_job_of_steps_holds_moves_groups_and_dwells(crane_config):
    job = parse_job_text(THERE_AND_BACK + "\nname: out-and-home", crane_config, "j.yaml")
    assert job.name == "out-and-home" and job.moves == () and job.axes == ("trolley",)
    move, dwell, home = job.steps
    assert [m.distance for m in move.moves] == [12.0] and move.key == "steps[0]"
    assert dwell.moves == () and dwell.dwell == 2.0 and dwell.key == "steps[1]"
    assert home.moves[0].target == 0.0 and home.moves[0].key == "steps[2]"
    group = parse_job_text("steps: [{moves: [{axis: trolley, distance: 1}]}]", crane_config,
                           "g.yaml").steps[0]
    assert group.moves[0].key == "steps[0].moves[0]"
    assert group.moves[0].accel == crane_config.axes["trolley"].a_max  # the axis's default


@pytest.mark.parametrize(("text", "message"), [
    ("steps: []", "steps: must be a non-empty list, got an empty list"),
    ("steps: [{steps: [{dwell: 1}]}]",
     "steps[0].steps: a step cannot hold steps (one level of steps only)"),
    ("steps: [{dwell: 1}, {axis: trolley, distance: 1, dwell: 2}]",
     "steps[1].dwell: a step is exactly one of a move (axis), a moves group or a dwell; this "
     "one mixes axis and dwell"),
    ("steps: [{moves: [{axis: trolley, distance: 1}], axis: trolley}]",
     "steps[0].moves: a step is exactly one of a move (axis), a moves group or a dwell; this "
     "one mixes axis and moves"),
    ("steps: [{axis: crab, distance: 1}]",
     "steps[0].axis: unknown axis 'crab'; configured: trolley"),
    ("steps: [{moves: [{axis: crab, distance: 1}]}]",
     "steps[0].moves[0].axis: unknown axis 'crab'; configured: trolley"),
    ("steps: [{dwell: .nan}]", "steps[0].dwell: must be finite, got nan"),
    ("steps: [{axis: trolley, distance: .inf}]", "steps[0].distance: must be finite, got inf"),
    ("steps: [{dwell: 0}]", "steps[0].dwell: must be > 0, got 0"),
    ("steps: [{}]", "steps[0]: give a move (axis: ...), a moves group (moves: [...]) or a "
                    "dwell (dwell: S)"),
    ("steps: [{dwell: 1}]\naxis: trolley", "axis: unknown key (known here: name, steps)"),
])
def test_bad_steps_are_refused_at_their_key_path(crane_config, text, message):
    with pytest.raises(ConfigError) as info:
        parse_job_text(text, crane_config, "j.yaml")
    assert str(info.value) == f"{message} (j.yaml)"


@pytest.mark.parametrize("verb", ["run", "plan", "simulate"])
def test_the_command_line_refuses_them_in_one_line(tmp_path, capsys, repo_root, verb):
    job = tmp_path / "nested.yaml"
    job.write_text("steps: [{steps: [{dwell: 1}]}]\n")
    assert main([verb, str(job), "--config", str(repo_root / "config.yaml")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "steps[0].steps: a step cannot hold steps" in err[0]


@pytest.mark.parametrize("flag", [["--distance", "3"], ["--accel", "0.5"]])
def test_a_flag_that_changes_one_move_is_refused_for_a_job_of_steps(tmp_path, capsys,
                                                                    repo_root, flag):
    job = tmp_path / "steps.yaml"
    job.write_text(THERE_AND_BACK + "\n")
    for verb in ("run", "plan", "simulate"):
        assert main([verb, str(job), "--config", str(repo_root / "config.yaml"), *flag]) == 2
        err = capsys.readouterr().err
        assert f"{flag[0]}: changes one move; a job of steps is changed in its file" in err


def _json_of(capsys, *argv):
    assert main(list(argv)) == 0
    return json.loads(capsys.readouterr().out)


def test_plan_shows_every_step_from_where_the_one_before_leaves_the_axis(repo_root, capsys):
    job = repo_root / "examples/jobs/trolley-there-and-back.yaml"
    plan = _json_of(capsys, "plan", str(job), "--json")
    out, dwell, home = plan["steps"]
    assert plan["axis"] == "trolley"
    assert (out["start"], out["target"], out["plan"]["distance"]) == (0.0, 4.0, 4.0)
    assert dwell["kind"] == "dwell" and dwell["dwell"] == 2.0 and dwell["plan"] is None
    assert (home["start"], home["target"], home["plan"]["distance"]) == (4.0, 0.0, -4.0)


def test_simulate_carries_the_crane_from_step_to_step(repo_root, capsys):
    job = repo_root / "examples/jobs/trolley-there-and-back.yaml"
    simulation = _json_of(capsys, "simulate", str(job), "--json")
    out, dwell, home = simulation["steps"]
    assert out["position"] == pytest.approx(4.0, abs=1e-5)
    assert dwell["position"] == out["position"]  # at rest: nothing moved
    assert dwell["residual_vibration"] == pytest.approx(out["residual_vibration"])  # undamped
    assert home["position"] == pytest.approx(0.0, abs=1e-5)
    assert simulation["duration"] == pytest.approx(sum(s["duration"] for s in simulation["steps"]))
    assert simulation["residual_vibration"] < 1e-4 and simulation["model"] == "linear"
    assert abs(simulation["final_position_error"]) < 1e-5
    nonlinear = _json_of(capsys, "simulate", str(job), "--json", "--nonlinear")
    assert nonlinear["model"] == "nonlinear" and nonlinear["residual_vibration"] < 1e-4


@pytest.mark.parametrize("flag", [["--plant", "three-mass"], ["--continuous"],
                                  ["--period", "0.01"]])
def test_simulate_refuses_what_a_job_of_steps_is_not_run_with(repo_root, capsys, flag):
    job = repo_root / "examples/jobs/trolley-there-and-back.yaml"
    assert main(["simulate", str(job), *flag]) == 2
    assert f"{flag[0]}: a job of steps is simulated on the crane" in capsys.readouterr().err
