"""cfstream identify on the command line: a run's own log, --excite on the plant and the CAN
emulator, --json, --plot, --write-config, and what is refused (exit 2, one line)."""

from __future__ import annotations

import json
import os
import shutil
import threading
from pathlib import Path

import numpy as np
import pytest
from identify_support import OWN as DAMPED
from identify_support import record

from cfstream.outfile import check_writable
from cfstream.sim.crane import CraneParams, crane_modes
from cfstream.streamer.cli import identify as identify_cli
from cfstream.streamer.cli.main import main
from cfstream.streamer.config import load_config

ROOT = Path(__file__).resolve().parents[3]
MY_CRANE = str(ROOT / "examples" / "config-my-crane.yaml")
OWN = crane_modes(CraneParams(6.0, 1.5, 200.0, 500.0))


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.fixture(scope="module")
def bcb_log(tmp_path_factory):
    """The log of the paper crane's bang-coast-bang move, run fast on the plant."""
    path = tmp_path_factory.mktemp("log") / "bcb.csv"
    assert main(["run", str(ROOT / "examples/jobs/trolley-4m-bcb.yaml"), "--config",
                 str(ROOT / "config.yaml"), "--speed", "fast", "--log", str(path)]) == 0
    return path


def test_a_runs_own_log_gives_the_plants_modes(capsys, bcb_log):
    code, out, err = run(capsys, "identify", bcb_log, "--json")
    assert code == 0, err
    data = json.loads(out)
    assert data["modes"] == sorted(data["modes"])
    assert data["modes"] == pytest.approx(crane_modes(CraneParams()), rel=1e-4)
    assert set(data) >= {"modes", "damping_ratios", "uncertainty", "fit_rms"}
    assert len(data["uncertainty"]["modes"]) == 2
    code, out, _ = run(capsys, "identify", bcb_log)
    assert code == 0 and "rad/s" in out and "Hz" in out and "damping" in out


def test_plot_and_write_config_keep_the_comments(capsys, bcb_log, tmp_path):
    config = tmp_path / "c.yaml"
    shutil.copy(ROOT / "config.yaml", config)
    before = config.read_text()
    figure = tmp_path / "id.png"
    code, _out, err = run(capsys, "identify", bcb_log, "--plot", figure, "--write-config",
                         config, "--axis", "trolley")
    assert code == 0, err
    assert figure.stat().st_size > 10_000
    after = config.read_text()
    kept = [line for line in before.splitlines() if line.lstrip().startswith("#")]
    assert all(line in after for line in kept)  # every comment line is still there
    axis = load_config(config).axes["trolley"]  # cfstream's own strict loader reads it
    assert axis.modes == pytest.approx(crane_modes(CraneParams()), rel=1e-4)
    assert axis.plant_modes() == pytest.approx(crane_modes(CraneParams()))  # crane kept
    assert "measured by cfstream identify" in after


def test_write_config_keeps_the_files_permissions_and_leaves_no_temporary(capsys, bcb_log,
                                                                          tmp_path):
    config = tmp_path / "c.yaml"
    shutil.copy(ROOT / "config.yaml", config)
    config.chmod(0o600)  # whoever may not read it before may not after
    code, _, err = run(capsys, "identify", bcb_log, "--write-config", config, "--axis",
                       "trolley")
    assert code == 0, err
    assert config.stat().st_mode & 0o777 == 0o600
    assert os.listdir(tmp_path) == ["c.yaml"]


def test_a_figure_swapped_for_a_fifo_after_the_check_is_replaced_not_blocked(
        capsys, bcb_log, tmp_path, monkeypatch):
    # B8's class: plot_identification opened the path itself (a FIFO blocked it)
    figure = tmp_path / "id.png"

    def check_then_swap(path, option):
        check_writable(path, option)
        os.mkfifo(path)

    monkeypatch.setattr(identify_cli, "check_writable", check_then_swap)
    outcome = []
    worker = threading.Thread(daemon=True, target=lambda: outcome.append(
        run(capsys, "identify", bcb_log, "--plot", figure)))
    worker.start()
    worker.join(120)
    assert not worker.is_alive(), "blocked on the FIFO"
    assert outcome[0][0] == 0
    assert figure.is_file() and figure.read_bytes()[:4] == b"\x89PNG"


def test_write_config_into_a_fifo_is_refused_before_the_test_move(capsys, tmp_path,
                                                                   monkeypatch):
    fifo = tmp_path / "c.yaml"
    os.mkfifo(fifo)
    moved = []
    monkeypatch.setattr("cfstream.streamer.loop.excite.excite",
                        lambda *a, **k: moved.append(a))
    code, out, err = run(capsys, "identify", "--excite", "--config", MY_CRANE, "--axis",
                         "trolley", "--travel", "0.5", "--speed", "fast", "--write-config",
                         fifo)
    assert (code, out, moved) == (2, "", [])
    assert len(err.splitlines()) == 1 and f"{fifo}" in err and "is a FIFO" in err


def test_excite_on_the_plant(capsys):
    code, out, err = run(capsys, "identify", "--excite", "--config", MY_CRANE, "--axis",
                         "trolley", "--travel", "0.5", "--record", "40", "--speed", "fast",
                         "--json")
    assert code == 0, err
    assert json.loads(out)["modes"] == pytest.approx(OWN, rel=1e-3)


@pytest.mark.slow
def test_excite_through_the_can_emulator(capsys):
    config = str(ROOT / "examples" / "config-can-virtual.yaml")
    code, out, err = run(capsys, "identify", "--excite", "--config", config, "--axis",
                         "trolley", "--travel", "0.3", "--record", "30", "--speed", "fast",
                         "--json")
    assert code == 0, err
    assert json.loads(out)["modes"] == pytest.approx(crane_modes(CraneParams()), rel=1e-3)


def test_excite_refuses_a_drive_without_sway_feedback(capsys, tmp_path):
    text = (ROOT / "examples" / "config-can-virtual.yaml").read_text()
    config = tmp_path / "c.yaml"
    config.write_text(text.replace("sway_sensor: true", "sway_sensor: false"))
    code, out, err = run(capsys, "identify", "--excite", "--config", config, "--axis",
                         "trolley", "--travel", "0.3", "--speed", "fast")
    assert code == 2 and out == ""
    assert len(err.splitlines()) == 1 and "reports no sway" in err


@pytest.mark.parametrize(("argv", "words"), [
    (["--excite", "--axis", "trolley"], "--travel: is required"),
    (["--excite", "--config", MY_CRANE, "--axis", "trolley", "--travel", "1e300"],
     "--travel: must be in [-100000, 100000] m"),
    (["--excite", "--config", MY_CRANE, "--axis", "trolley", "--travel", "0.5", "--record",
      "1e12"], "--record: must be in (0, 3600] s"),
    ([], "LOG.csv"),
    (["log.csv", "--write-config", "c.yaml"], "--axis"),
])
def test_bad_command_lines(capsys, argv, words):
    code, _, err = run(capsys, "identify", *argv)
    assert code == 2 and words in err and len(err.splitlines()) == 1


def test_a_log_with_no_sway_sensor_is_refused(capsys, tmp_path, bcb_log):
    lines = bcb_log.read_text().splitlines()
    header = lines[0].split(",")
    column = header.index("deflection")
    blank = [lines[0]] + [",".join("" if i == column else c for i, c in enumerate(r.split(",")))
                          for r in lines[1:]]
    log = tmp_path / "no-sway.csv"
    log.write_text("\n".join(blank) + "\n")
    code, _, err = run(capsys, "identify", log)
    assert code == 2 and "deflection" in err and "sway sensor" in err


def test_a_mode_the_record_holds_too_little_of_is_said(capsys, tmp_path):
    """Any CSV (its own column names): the own crane's plain 0.5 m test move with 1 mm of
    sensor noise; identify names the weakly swung mode and the test move that would carry
    it, in the table and in --json."""
    t, x, v, y = record(DAMPED, 60.0, nonlinear=True)
    y = y + np.random.default_rng(0).normal(0.0, 1e-3, y.size)
    log = tmp_path / "camera.csv"
    log.write_text("time,trolley,speed,hook\n" + "".join(
        f"{a:.17g},{b:.17g},{c:.17g},{d:.17g}\n" for a, b, c, d in zip(t, x, v, y, strict=True)))
    columns = ("--time-column", "time", "--motion-column", "trolley", "--sway-column", "hook",
               "--velocity-column", "speed", "--mode-count", "2")
    code, out, err = run(capsys, "identify", log, *columns)
    assert code == 0, err
    notes = [line for line in out.splitlines() if line.startswith("note")]
    assert len(notes) == 1 and "mode 2" in notes[0] and "0.24 m/s" in notes[0]
    assert "assumed    at rest at the start" in out
    code, out, _ = run(capsys, "identify", log, *columns, "--json")
    data = json.loads(out)
    assert code == 0 and len(data["notes"]) == 1 and "at rest at the start" in data["assumed"]
