"""The 4 m trolley move through the streamer's runner over the virtual bus, against the drive
emulator, compared with the same move on the in-process plant driver."""

from __future__ import annotations

import json

import pytest
from can_support import CAN_VIRTUAL_CONFIG, REPO, TROLLEY_JOB, can_config, unique_channel

from cfstream.errors import DriveError
from cfstream.streamer.cli.main import main
from cfstream.streamer.config import load_config
from cfstream.streamer.jobs import load_job
from cfstream.streamer.loop.axes import open_drives
from cfstream.streamer.loop.runner import run_job


def run(config, **kwargs):
    job = load_job(TROLLEY_JOB, config)
    with open_drives(config, **kwargs) as drives:
        return run_job(job, config, drives, speed="fast"), drives


def test_the_can_move_matches_the_plant_move():
    plant, _ = run(load_config(REPO / "config.yaml"))
    over_can, drives = run(can_config(unique_channel()))
    assert plant.status == over_can.status == "done"
    a, b = plant.axes["trolley"], over_can.axes["trolley"]
    assert abs(a.position - b.position) <= 1e-3
    assert abs(a.max_deflection - b.max_deflection) <= 2e-3
    assert abs(a.residual_vibration - b.residual_vibration) <= 2e-3
    assert abs(over_can.final_position_error) <= 1e-3
    assert over_can.timing["missed"] == 0
    # the ticks the drive saw are the streamer's ticks: one SYNC per cycle, none lost
    assert drives["trolley"].tx_dropped == 0


def test_cfstream_run_with_the_can_virtual_example(capsys, tmp_path):
    log = tmp_path / "bus.log"
    code = main(["run", str(TROLLEY_JOB), "--config", str(CAN_VIRTUAL_CONFIG), "--speed", "fast",
                 "--json", "--log-can", str(log)])
    out = capsys.readouterr().out
    assert code == 0
    result = json.loads(out)
    assert result["status"] == "done"
    assert result["final_position_error"] == pytest.approx(0.0, abs=1e-3)
    # candump format, one frame per line: "(timestamp) channel COBID#DATA"
    lines = log.read_text().splitlines()
    syncs = [line for line in lines if line.split()[2] == "080#"]
    rpdos = [line for line in lines if line.split()[2].startswith("205#")]
    assert len(syncs) == len(rpdos) >= 400


def write_can_config(tmp_path, **plant):
    """examples/config-can-virtual.yaml on a channel of its own, the emulated plant changed."""
    import yaml

    tree = yaml.safe_load(CAN_VIRTUAL_CONFIG.read_text())
    drive = tree["axes"]["trolley"]["drive"]
    drive["channel"] = unique_channel()
    drive["emulator"]["plant"].update(plant)
    path = tmp_path / "config.yaml"
    path.write_text(yaml.safe_dump(tree))
    return path


def test_a_refused_target_job_never_powers_the_drive(capsys, tmp_path):
    """The target is planned from the position read by SDO before the drive is enabled: a
    job refused at plan time leaves the drive unpowered (no controlword, no setpoint)."""
    config = write_can_config(tmp_path)
    job = tmp_path / "far.yaml"
    job.write_text("axis: trolley\ntarget: 40.0\nvelocity_limit: 0.5\n")  # beyond v_max
    log = tmp_path / "bus.log"
    code = main(["run", str(job), "--config", str(config), "--speed", "fast",
                 "--log-can", str(log)])
    err = capsys.readouterr().err
    assert code == 2 and "v_max" in err and "nothing moved" in err
    frames = [line.split()[2] for line in log.read_text().splitlines()]
    assert any(f.startswith("605#40646000") for f in frames)  # the position, read by SDO
    assert not any(f.startswith("605#2B406000") for f in frames)  # no controlword written
    assert not any(f.startswith("205#") for f in frames)  # no setpoint sent


def test_a_target_move_over_can_starts_where_the_drive_is(capsys, tmp_path):
    config = write_can_config(tmp_path, position=1.0)
    with open_drives(load_config(config), enable=False) as drives:  # read before enabling
        assert drives["trolley"].position_at_rest() == pytest.approx(1.0, abs=1e-5)
        drives["trolley"].enable()  # PRE-OPERATIONAL now would stop a move: refused
        with pytest.raises(DriveError, match="position_at_rest while enabled"):
            drives["trolley"].position_at_rest()
    job = tmp_path / "back.yaml"
    job.write_text("axis: trolley\ntarget: 0.5\n")
    code = main(["run", str(job), "--config", str(config), "--speed", "fast", "--json"])
    axis = json.loads(capsys.readouterr().out)["axes"]["trolley"]
    assert code == 0 and axis["start"] == pytest.approx(1.0, abs=1e-5)
    assert axis["position"] == pytest.approx(0.5, abs=1e-3)
