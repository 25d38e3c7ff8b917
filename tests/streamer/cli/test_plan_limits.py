"""plan and simulate of a job refuse what run refuses: the same plan-time limit check, the
same one line naming the limit, exit 2 (a simulation that passes must not hide a job that
run would refuse)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from cfstream.streamer.cli.main import main

ROOT = Path(__file__).resolve().parents[3]
CONFIG = str(ROOT / "config.yaml")  # trolley: v_max 0.339 m/s, a_max 0.678 m/s^2

JOBS = {
    "fast": "axis: trolley\ndistance: 4.0\nvelocity_limit: 5\n",  # peak 1.06 m/s
    "hard": "axis: trolley\ndistance: 4.0\naccel: 2.0\n",  # a_max broken, v_max kept
    "fast-step": "steps:\n  - {axis: trolley, distance: 4.0, velocity_limit: 5}\n",
    "fast-group": "moves:\n  - {axis: trolley, distance: 4.0, velocity_limit: 5}\n",
}
LIMIT = {"fast": "v_max", "hard": "a_max", "fast-step": "v_max", "fast-group": "v_max"}


def refusal(capsys, command: str, job: Path) -> tuple[int, str, str]:
    extra = ("--speed", "fast") if command == "run" else ()
    code = main([command, str(job), "--config", CONFIG, *extra])
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.mark.parametrize("name", sorted(JOBS))
def test_plan_and_simulate_refuse_what_run_refuses_with_the_same_line(capsys, tmp_path, name):
    job = tmp_path / f"{name}.yaml"
    job.write_text(JOBS[name])
    lines = {}
    for command in ("run", "plan", "simulate"):
        code, out, err = refusal(capsys, command, job)
        assert (code, out) == (2, ""), (command, err)
        assert len(err.strip().splitlines()) == 1
        prefix = f"cfstream {command}: "
        assert err.startswith(prefix + f"axes.trolley.limits.{LIMIT[name]}: ")
        lines[command] = err[len(prefix):]
    assert lines["plan"] == lines["run"] == lines["simulate"]


def test_a_job_within_the_limits_is_still_planned(capsys):
    code = main(["plan", str(ROOT / "examples/jobs/trolley-4m.yaml"), "--config", CONFIG])
    assert code == 0 and "peak velocity  0.339" in capsys.readouterr().out


def test_a_flag_that_breaks_the_limit_is_refused_too(capsys):
    code = main(["plan", str(ROOT / "examples/jobs/trolley-4m.yaml"), "--config", CONFIG,
                 "--velocity-limit", "5"])
    err = capsys.readouterr().err
    assert code == 2 and err.startswith("cfstream plan: axes.trolley.limits.v_max: ")


def test_the_refused_move_does_break_the_limit(capsys):
    """The same move planned without a job (the config's axis and the flags, which plan does
    not check) peaks above the trolley's v_max: the refusals above are the limit's."""
    code = main(["plan", "--json", "--config", CONFIG, "--distance", "4.0",
                 "--velocity-limit", "5"])
    peak = json.loads(capsys.readouterr().out)["peak_velocity"]
    assert code == 0 and peak > 0.339 * 3
