"""The simulate command: JSON contract, the job file through the config, exit 2 on bad input."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from cfstream.streamer.cli.main import main
from cfstream.streamer.config import load_config

ROOT = Path(__file__).resolve().parents[3]
# The paper's crane modes to full precision (cfstream.sim.crane.crane_modes), so the plant matches.
CRANE = ("--modes", "1.4515276115850166", "2.606511621512725", "--accel", "0.678",
         "--distance", "4", "--velocity-limit", "0.339")
BENCHMARK = ("--plant", "three-mass", "--modes", str(math.sqrt(2)), str(4.4 * math.sqrt(2)),
             "--accel", "0.5", "--distance", "20", "--fuel", "5")


def run(capsys, *argv):
    code = main(list(argv))
    out = capsys.readouterr()
    return code, out.out, out.err


def test_crane_json_has_the_contract_keys_and_sampling(capsys):
    code, out, _ = run(capsys, "simulate", *CRANE, "--json")
    assert code == 0
    data = json.loads(out)
    for key in ("duration", "max_deflection", "residual_vibration", "final_position_error"):
        assert isinstance(data[key], float)
    assert data["sampling"]["period"] == 0.035  # the paper's period by default
    assert 0.04 < data["max_deflection"] < 0.07  # about 5.5 cm of hook offset
    assert data["residual_vibration_continuous"] < 1e-12 < data["residual_vibration"] < 1e-4
    assert abs(data["final_position_error"]) < 1e-5


def test_job_file_through_the_config(capsys, monkeypatch):
    monkeypatch.chdir(ROOT)  # the job's default config is ./config.yaml
    code, out, _ = run(capsys, "simulate", "examples/jobs/trolley-4m-bcb.yaml", "--json")
    assert code == 0
    data = json.loads(out)
    assert data["profile"] == "bang-coast-bang"
    assert data["residual_vibration"] > 0.2  # the baseline leaves ~27 cm of swing
    drive = load_config(ROOT / "config.yaml").axes["trolley"].drive
    assert data["sampling"]["accel_limit"] == drive["accel_limit"]


def test_continuous_three_mass_closed_form_leaves_no_residual(capsys):
    code, out, _ = run(capsys, "simulate", *BENCHMARK, "--json")
    assert code == 0
    data = json.loads(out)
    assert data["sampling"] is None
    assert data["residual_vibration"] < 1e-12
    assert data["duration"] == pytest.approx(20.3611, abs=1e-4)


def test_payload_change_shows_up_in_the_residual(capsys):
    code, out, _ = run(capsys, "simulate", *CRANE, "--payload-mass", "10", "--continuous",
                       "--json")
    assert code == 0
    assert 0.005 < json.loads(out)["residual_vibration"] < 0.02


def test_plot_writes_a_png(capsys, tmp_path):
    pytest.importorskip("matplotlib")
    path = tmp_path / "move.png"
    code, _, _ = run(capsys, "simulate", *CRANE, "--plot", str(path))
    assert code == 0
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_plot_that_cannot_be_written_exits_2_naming_plot(capsys, tmp_path):
    pytest.importorskip("matplotlib")
    code, out, err = run(capsys, "simulate", *CRANE, "--plot", str(tmp_path / "no" / "x.png"))
    assert code == 2 and out == ""
    assert len(err.strip().splitlines()) == 1 and "--plot: cannot write" in err


@pytest.mark.parametrize(
    ("argv", "names"),
    [
        ((*CRANE, "--period", "0"), "--period"),
        ((*CRANE, "--payload-mass", "-3"), "--payload-mass"),
        ((*BENCHMARK[:-2], "--fuel", "50"), "fuel"),
        ((*BENCHMARK, "--plant-modes", "1", "1.5"), "--plant-modes: no real springs"),
        ((*BENCHMARK[:3], "1", "1.2", *BENCHMARK[5:]), "--modes: no real springs"),
        ((*CRANE, "--period", "1e-7"), "--period: 1e-07 s gives"),
        ((*BENCHMARK[:3], "1", "1e6", *BENCHMARK[5:]), "modes: max deflection needs"),
        (("--plant", "three-mass", "--modes", "1.4", "--accel", "0.5", "--distance", "2",
          "--fuel", "1"), "--modes"),
        (("--accel", "0.5", "--fuel", "1", "--modes", "1", "2"), "--distance"),
    ],
)
def test_bad_input_exits_2_with_one_line_naming_the_parameter(capsys, argv, names):
    code, out, err = run(capsys, "simulate", *argv)
    assert code == 2
    assert out == ""
    assert len(err.strip().splitlines()) == 1
    assert names in err
    assert "Traceback" not in err


def test_nonlinear_crane_agrees_with_the_linear_model_on_a_small_swing(capsys):
    """5 cm of hook offset on a 3.8 m cable is under 1 degree: the nonlinear pendulum
    (stepped with RK4) and the exact linear model must tell the same story."""
    _, out, _ = run(capsys, "simulate", *CRANE, "--json")
    linear = json.loads(out)
    code, out, _ = run(capsys, "simulate", *CRANE, "--json", "--nonlinear")
    assert code == 0
    nonlinear = json.loads(out)
    assert (linear["model"], nonlinear["model"]) == ("linear", "nonlinear")
    assert nonlinear["max_deflection"] == pytest.approx(linear["max_deflection"], rel=2e-3)
    assert nonlinear["residual_vibration"] == pytest.approx(linear["residual_vibration"],
                                                            rel=0.05, abs=1e-5)
    assert 0.0 <= nonlinear["duration"] - linear["duration"] <= 0.035  # period resolution
    assert nonlinear["final_position_error"] == pytest.approx(
        linear["final_position_error"], abs=1e-9)  # the same trolley motion


def test_the_config_plant_nonlinear_setting_is_honoured(capsys, tmp_path):
    config = (ROOT / "config.yaml").read_text().replace(
        "accel_limit: 0.678", "accel_limit: 0.678\n      nonlinear: true")
    assert "nonlinear: true" in config
    (tmp_path / "config.yaml").write_text(config)
    code, out, _ = run(capsys, "simulate", *CRANE, "--config", str(tmp_path / "config.yaml"),
                       "--json")
    assert code == 0 and json.loads(out)["model"] == "nonlinear"
    # where the nonlinear model cannot answer (continuous input), the linear one does: the
    # config gave no flag to drop, so nothing is refused
    code, out, _ = run(capsys, "simulate", *CRANE, "--config", str(tmp_path / "config.yaml"),
                       "--json", "--continuous")
    assert code == 0 and json.loads(out)["model"] == "linear"


@pytest.mark.parametrize(("argv", "names"), [
    ((*CRANE, "--continuous"), "--nonlinear: is stepped through the sampled setpoints"),
    (BENCHMARK, "--nonlinear: only the crane"),
])
def test_nonlinear_refuses_what_it_cannot_do(capsys, argv, names):
    code, out, err = run(capsys, "simulate", *argv, "--nonlinear")
    assert (code, out) == (2, "")
    assert len(err.strip().splitlines()) == 1 and names in err


@pytest.mark.parametrize("plot, says", [
    ("move.txt", "unknown figure format 'txt'"),
    ("move", "no figure format"),
    (".", "is a directory"),
    ("missing-dir/move.png", "no directory"),
])
def test_an_unwritable_plot_is_refused_before_any_work(capsys, tmp_path, monkeypatch, plot, says):
    pytest.importorskip("matplotlib", reason="the [plot] extra is not installed")
    monkeypatch.chdir(tmp_path)
    code, out, err = run(capsys, "simulate", *CRANE, "--plot", plot)
    assert code == 2 and out == "" and len(err.splitlines()) == 1
    assert err.startswith("cfstream simulate: --plot:") and says in err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("argv, key", [
    ((*CRANE, "--plant-modes", "1", "2"), "--plant-modes"),
    ((*BENCHMARK, "--payload-mass", "10"), "--payload-mass"),
])
def test_a_flag_of_the_other_plant_is_refused_not_ignored(capsys, argv, key):
    code, _, err = run(capsys, "simulate", *argv)
    assert code == 2 and err.startswith(f"cfstream simulate: {key}:")


@pytest.mark.parametrize("command", ["simulate", "run"])
def test_a_bad_drive_setting_names_its_key_path_and_the_config_file(capsys, tmp_path, command):
    """The driver checks its section and knows the key path; the file is added as the
    config's own errors carry it, whichever command reads the section."""
    config = tmp_path / "config.yaml"
    config.write_text((ROOT / "config.yaml").read_text().replace("lag: 0.0 ", "lag: -1.0 "))
    job = ROOT / "examples" / "jobs" / "trolley-4m.yaml"
    fast = ["--speed", "fast"] if command == "run" else []
    code, out, err = run(capsys, command, str(job), "--config", str(config), *fast)
    assert code == 2 and out == ""
    (line,) = err.strip().splitlines()
    assert "axes.trolley.drive.lag:" in line and line.endswith(f"({config})")


@pytest.mark.parametrize(("argv", "words"), [
    # B11: LinAlgError from the eigensolver (payload 1e100 kg), ValueError (1e-300)
    ((*CRANE, "--payload-mass", "1e100"), "--payload-mass: must be 0 or in [0.001, 1e+07] kg"),
    ((*CRANE, "--payload-mass", "1e-300"), "--payload-mass: must be 0 or in [0.001, 1e+07] kg"),
    ((*CRANE, "--period", "1e300"), "--period: must be <= 1 s"),
    ((*BENCHMARK, "--plant-modes", "5e-324", "3"), "--plant-modes: must be in [0.001"),
])
def test_numbers_out_of_their_sane_range_are_one_line(capsys, argv, words):
    code, out, err = run(capsys, "simulate", *argv)
    assert (code, out) == (2, "")
    assert err.startswith(f"cfstream simulate: {words}") and len(err.splitlines()) == 1


def test_a_job_with_a_hostile_payload_is_refused_in_one_line(capsys, tmp_path):
    config = tmp_path / "config.yaml"
    config.write_text((ROOT / "config.yaml").read_text().replace("payload_mass: 15.0",
                                                                  "payload_mass: 1e300"))
    code, out, err = run(capsys, "simulate", str(ROOT / "examples/jobs/trolley-4m.yaml"),
                         "--config", str(config))
    assert (code, out) == (2, "")
    assert "crane.payload_mass: must be <= 1e+07, got 1e+300" in err
    assert len(err.splitlines()) == 1
