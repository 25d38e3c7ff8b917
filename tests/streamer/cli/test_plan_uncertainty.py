"""plan with an uncertainty: the worst residual beside the nominal one, auto's candidates, and
bad uncertainties refused with exit code 2 and one line naming the key."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from cfstream.profiles.planner import plan
from cfstream.profiles.uncertainty import worst_residual
from cfstream.sim.crane import CraneParams, crane_modes
from cfstream.streamer.cli.main import main
from cfstream.streamer.config import load_config
from cfstream.streamer.jobs import parse_job_text

CONFIG = """\
period: {period}
axes:
  trolley:
    limits: {{v_max: 0.339, a_max: 0.678}}
    modes: {modes}
    drive: {{kind: plant, accel_limit: 0.678}}
    residual_tolerance: 0.0044
    uncertainty: {uncertainty}
"""
BOX = "{cable_length: [3.42, 4.18], payload_mass: [5, 30]}"


def _plan(tmp_path, capsys, *argv, period=0.035, modes="{crane: {}}", uncertainty=BOX):
    config = tmp_path / "config.yaml"
    config.write_text(CONFIG.format(period=period, modes=modes, uncertainty=uncertainty))
    code = main(["plan", "--config", str(config), "--distance", "4", *argv])
    out = capsys.readouterr()
    return code, out.out, out.err


def test_json_reports_the_worst_residual_beside_the_nominal(tmp_path, capsys):
    code, out, _ = _plan(tmp_path, capsys, "--profile", "zvd", "--json")
    assert code == 0
    summary = json.loads(out)
    assert summary["nominal_residual"] < 1e-4 < summary["worst_residual"]
    assert summary["worst_residual"] == pytest.approx(0.0044, abs=1e-4)  # the figure
    assert summary["residual_tolerance"] == 0.0044


def test_the_table_shows_residual_against_frequency_error(tmp_path, capsys):
    code, out, _ = _plan(tmp_path, capsys, "--profile", "zv")
    assert code == 0
    assert "freq. error   residual (cm)" in out
    assert "-10%" in out and "+20%" in out


def test_auto_lists_its_candidates_and_picks_within_the_tolerance(tmp_path, capsys):
    code, out, _ = _plan(tmp_path, capsys, "--profile", "auto", "--json")
    assert code == 0
    summary = json.loads(out)
    names = [c["profile"] for c in summary["candidates"]]
    assert {"closed-form", "zv", "zvd", "ei", "ei2", "si", "robust"} <= set(names)
    assert summary["worst_residual"] <= 0.0044
    faster = [c for c in summary["candidates"] if c["duration"] is not None
              and c["duration"] < summary["duration"] and c["worst_residual"] <= 0.0044]
    assert not faster


@pytest.mark.parametrize(("uncertainty", "modes", "period", "key"), [
    ("{cable_length: [4.18, 3.42]}", "{crane: {}}", 0.035, "uncertainty.cable_length"),
    ("{payload_mass: [-5, 30]}", "{crane: {}}", 0.035, "uncertainty.payload_mass"),
    ("{payload_mass: [5, 5]}", "{crane: {}}", 0.035, "uncertainty.payload_mass"),
    ("{}", "{crane: {}}", 0.035, "uncertainty"),
    ("{cable_length: [3, 4]}", "[1.45, 2.61]", 0.035, "uncertainty"),
    ("{cable_length: [0.2, 4]}", "{crane: {}}", 0.5, "uncertainty"),
    ("{modes_percent: 150}", "[1.45, 2.61]", 0.035, "uncertainty.modes_percent"),
])
def test_bad_uncertainty_exits_2_with_one_line(tmp_path, capsys, uncertainty, modes, period,
                                               key):
    code, out, err = _plan(tmp_path, capsys, uncertainty=uncertainty, modes=modes,
                           period=period)
    assert code == 2 and not out
    assert len(err.strip().splitlines()) == 1
    assert f"axes.trolley.{key}" in err


def test_above_nyquist_names_the_frequency(tmp_path, capsys):
    code, _, err = _plan(tmp_path, capsys, uncertainty="{cable_length: [0.2, 4]}", period=0.5)
    assert code == 2 and "Nyquist" in err


def test_a_tolerance_no_family_meets_is_refused_naming_the_best(tmp_path, capsys):
    code, out, err = _plan(tmp_path, capsys, "--profile", "auto", "--residual-tolerance",
                           "1e-9")
    assert code == 2 and not out
    assert len(err.strip().splitlines()) == 1
    assert "residual_tolerance" in err and "best reachable worst-case residual is" in err


def test_modes_percent_on_the_command_line(tmp_path, capsys):
    code, out, _ = _plan(tmp_path, capsys, "--profile", "zvd", "--modes-percent", "10",
                         "--json")
    assert code == 0
    assert json.loads(out)["uncertainty"] == "modes +-10 %"


def _config(tmp_path, modes="{crane: {}}", uncertainty=BOX):
    path = tmp_path / "config.yaml"
    path.write_text(CONFIG.format(period=0.035, modes=modes, uncertainty=uncertainty))
    return load_config(path)


def test_an_empty_hook_crane_has_a_box_of_single_pendulums(tmp_path, capsys):
    """payload_mass 0: every plant of the box is the crane model's single pendulum (one
    mode, sqrt(g / l) over the cable range), and the robust profile designs on it."""
    config = _config(tmp_path, "{crane: {payload_mass: 0}}", "{cable_length: [3.42, 4.18]}")
    unc = config.axes["trolley"].uncertainty
    w, gains = unc.grid(5)
    assert w.shape == gains.shape == (5, 1)
    assert_allclose(w[:, 0], np.sqrt(9.81 / np.linspace(3.42, 4.18, 5)))
    assert_allclose(unc.nominal[0], [[math.sqrt(9.81 / 3.8)]])
    code, out, err = _plan(tmp_path, capsys, "--profile", "robust", "--json",
                           modes="{crane: {payload_mass: 0}}",
                           uncertainty="{cable_length: [3.42, 4.18]}")
    assert code == 0, err
    summary = json.loads(out)
    assert summary["modes"] == pytest.approx([math.sqrt(9.81 / 3.8)])
    assert summary["worst_residual"] <= 0.0044


def test_a_jobs_hoist_rebuilds_the_axis_uncertainty_around_its_crane(tmp_path):
    """The axis's box is around the configured crane; a job hanging the hook elsewhere (or
    emptying it) gets the box around the crane it hangs, through the same crane model."""
    config = _config(tmp_path, uncertainty="{payload_mass: [5, 30]}")
    longer = parse_job_text("axis: trolley\ndistance: 4\ncable_length: 6\n", config, "j.yaml")
    move = longer.moves[0]
    assert_allclose(move.uncertainty.nominal[0][0], crane_modes(CraneParams(cable_length=6.0)))
    w, _ = move.uncertainty.grid(2)
    assert_allclose(w, [crane_modes(CraneParams(cable_length=6.0, payload_mass=m))
                        for m in (5.0, 30.0)])
    config = _config(tmp_path, uncertainty="{cable_length: [3.42, 4.18]}")
    empty = parse_job_text("axis: trolley\ndistance: 4\npayload_mass: 0\n", config, "j.yaml")
    w, _ = empty.moves[0].uncertainty.grid(3)
    assert_allclose(w[:, 0], np.sqrt(9.81 / np.linspace(3.42, 4.18, 3)))


def test_plan_cable_length_rebuilds_the_uncertainty(tmp_path, capsys):
    """plan --cable-length re-hangs the crane, and the worst residual is over the box
    around it: the same as a job giving that cable length."""
    _, here, _ = _plan(tmp_path, capsys, "--profile", "zvd", "--json", "--cable-length", "6",
                       uncertainty="{payload_mass: [5, 30]}")
    config = _config(tmp_path, uncertainty="{payload_mass: [5, 30]}")
    move = parse_job_text("axis: trolley\ndistance: 4\ncable_length: 6\nprofile: zvd\n",
                          config, "j.yaml").moves[0]
    expected = plan("zvd", move.request())
    summary = json.loads(here)
    assert summary["modes"] == pytest.approx(list(expected.modes))
    assert summary["worst_residual"] == pytest.approx(
        worst_residual(expected.command, move.uncertainty))
