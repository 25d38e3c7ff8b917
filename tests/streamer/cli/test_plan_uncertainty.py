"""plan with an uncertainty: the worst residual beside the nominal one, auto's candidates, and
bad uncertainties refused with exit code 2 and one line naming the key."""

from __future__ import annotations

import json

import pytest

from cfstream.streamer.cli.main import main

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
