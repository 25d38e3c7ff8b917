"""The 4 m trolley move through the streamer's runner over the virtual bus, against the drive
emulator, compared with the same move on the in-process plant driver."""

from __future__ import annotations

import json

import pytest
from can_support import CAN_VIRTUAL_CONFIG, REPO, TROLLEY_JOB, can_config, unique_channel

from streamer.axes import open_drives
from streamer.cli import main
from streamer.config import load_config
from streamer.jobs import load_job
from streamer.runner import run_job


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
