"""A crane of one's own: described once, the empty hook, the hoist per job, damping."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from cfstream.sim.crane import CraneParams, crane_modes
from cfstream.streamer.cli.main import main

ROOT = Path(__file__).resolve().parents[3]
MY_CRANE = str(ROOT / "examples" / "config-my-crane.yaml")
OUT = str(ROOT / "examples" / "jobs" / "my-crane-out.yaml")
OWN = CraneParams(6.0, 1.5, 200.0, 500.0)


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out = capsys.readouterr()
    return code, out.out, out.err


def test_the_plant_carries_the_axis_crane(capsys):
    code, out, err = run(capsys, "simulate", OUT, "--config", MY_CRANE, "--json")
    assert code == 0 and err == ""
    assert json.loads(out)["plant_modes"] == pytest.approx(crane_modes(OWN))
    code, out, err = run(capsys, "run", OUT, "--config", MY_CRANE, "--speed", "fast", "--json")
    data = json.loads(out)
    assert code == 0 and data["warnings"] == []
    assert data["residual_vibration"] < 1e-4  # not the 17 cm of the paper's crane


def test_plan_simulate_and_run_say_when_the_plant_differs(capsys, tmp_path):
    text = Path(MY_CRANE).read_text().replace(
        "accel_limit: 0.4       # m/s^2, the drive's own",
        "crane: {cable_length: 3.8}\n      accel_limit: 0.4       # m/s^2, the drive's own")
    config = tmp_path / "c.yaml"
    config.write_text(text)
    for verb, extra in (("plan", ()), ("simulate", ()), ("run", ("--speed", "fast"))):
        code, out, err = run(capsys, verb, OUT, "--config", config, *extra)
        assert code == 0
        said = [line for line in (out + err).splitlines()
                if "1.17217, 5.21905" in line and "plant" in line]
        assert len(said) == 1, (verb, out, err)


def test_the_empty_hook_is_one_mode_end_to_end(capsys, tmp_path):
    job = tmp_path / "hook.yaml"
    job.write_text("axis: trolley\ndistance: 3.0\npayload_mass: 0\n")
    code, out, _ = run(capsys, "plan", job, "--config", MY_CRANE, "--json")
    assert code == 0
    assert json.loads(out)["modes"] == pytest.approx([(9.81 / 6.0) ** 0.5])
    code, out, err = run(capsys, "simulate", job, "--config", MY_CRANE, "--nonlinear", "--json")
    assert code == 0 and err == ""
    assert json.loads(out)["residual_vibration"] < 2e-4
    code, out, _ = run(capsys, "run", job, "--config", MY_CRANE, "--speed", "fast", "--json")
    assert code == 0 and json.loads(out)["residual_vibration"] < 2e-4


def test_the_hoist_per_job_and_its_range(capsys, tmp_path):
    job = tmp_path / "j.yaml"
    job.write_text("axis: trolley\ndistance: 3.0\ncable_length: 4.0\n")
    code, out, _ = run(capsys, "plan", job, "--config", MY_CRANE, "--json")
    assert code == 0
    modes = crane_modes(CraneParams(4.0, 1.5, 200.0, 500.0))
    assert json.loads(out)["modes"] == pytest.approx(modes)
    job.write_text("axis: trolley\ndistance: 3.0\ncable_length: 9.5\n")
    code, out, err = run(capsys, "plan", job, "--config", MY_CRANE)
    assert code == 2 and out == "" and "cable_length" in err and "max_length" in err
    job.write_text("axis: trolley\ndistance: 3.0\npayload_mass: -1\n")
    code, _, err = run(capsys, "run", job, "--config", MY_CRANE, "--speed", "fast")
    assert code == 2 and "payload_mass" in err and len(err.splitlines()) == 1


def test_plan_for_one_hoist_simulate_another(capsys):
    code, out, _ = run(capsys, "plan", OUT, "--config", MY_CRANE, "--cable-length", "5",
                       "--json")
    assert code == 0
    assert json.loads(out)["modes"] == pytest.approx(crane_modes(CraneParams(5.0, 1.5, 200.0,
                                                                             500.0)))
    code, out, err = run(capsys, "simulate", OUT, "--config", MY_CRANE, "--cable-length",
                         "5.5", "--json")
    assert code == 0 and "designed for" in err
    assert json.loads(out)["residual_vibration"] > 1e-3
    code, _, err = run(capsys, "plan", OUT, "--config", MY_CRANE, "--payload-mass", "5000")
    assert code == 2 and "--payload-mass" in err and "max_payload" in err


def test_damping_is_planned_for_and_its_residual_reported(capsys):
    code, out, _ = run(capsys, "plan", OUT, "--config", MY_CRANE, "--damping", "0.02",
                       "--json")
    data = json.loads(out)
    assert code == 0 and data["damping_ratios"] == [0.02, 0.02]
    # equal on-off pulses cannot cancel a damped mode: some percent of a step's vibration
    assert all(0.01 < v < 0.2 for v in data["residual"])
    code, out, _ = run(capsys, "plan", OUT, "--config", MY_CRANE, "--json")
    assert max(json.loads(out)["residual"]) < 1e-9


def test_simulate_a_job_of_steps_hangs_each_steps_hoist(capsys, tmp_path):
    """plan, simulate and run agree per step: each step's cable_length and payload_mass
    re-hang the simulated crane, as run re-hangs the plant drive."""
    job = tmp_path / "day.yaml"
    job.write_text("name: day\nsteps:\n  - {axis: trolley, distance: 6.0}\n"
                   "  - {dwell: 1.0}\n"
                   "  - {axis: trolley, target: 0.0, payload_mass: 0, cable_length: 4.0}\n")
    code, out, err = run(capsys, "simulate", job, "--config", MY_CRANE, "--json")
    assert code == 0 and err == ""
    steps = json.loads(out)["steps"]
    hung = [crane_modes(OWN)] * 2 + [crane_modes(CraneParams(4.0, 1.5, 200.0, 0.0))]
    for step, modes in zip(steps, hung, strict=True):
        assert step["plant_modes"] == pytest.approx(modes)
    # each step planned for the crane it moves: the empty hook's one-mode plan leaves nothing
    # (on the loaded 6 m crane it would leave centimetres)
    assert all(s["residual_vibration"] < 1e-4 for s in steps), steps
    code, out, _ = run(capsys, "run", job, "--config", MY_CRANE, "--speed", "fast", "--json")
    assert code == 0
    assert json.loads(out)["residual_vibration"] == pytest.approx(steps[-1]["residual_vibration"],
                                                                   abs=2e-5)


def test_a_stop_in_a_step_of_another_hoist_shapes_that_cranes_modes(capsys, tmp_path):
    """simulate --stop-at in a step that re-hangs the crane (here the empty hook at 4 m)
    stops shaped for the modes that step is planned for, as run does: it leaves what run
    leaves (the loaded 6 m crane's two modes left 24 cm of sway on the one-mode hook)."""
    job = tmp_path / "day.yaml"
    job.write_text("name: day\nsteps:\n  - {axis: trolley, distance: 6.0}\n"
                   "  - {dwell: 1.0}\n"
                   "  - {axis: trolley, target: 0.0, payload_mass: 0, cable_length: 4.0}\n")
    code, out, err = run(capsys, "simulate", job, "--config", MY_CRANE, "--json",
                         "--stop-at", 30)
    simulated = json.loads(out)
    assert code == 130 and err == "" and simulated["stop"]["kind"] == "shaped"
    assert simulated["stop"]["step"] == 3
    assert simulated["residual_vibration"] < 1e-3
    code, out, _ = run(capsys, "run", job, "--config", MY_CRANE, "--speed", "fast", "--json",
                       "--stop-at", 30)
    assert code == 130
    assert json.loads(out)["residual_vibration"] == pytest.approx(
        simulated["residual_vibration"], abs=2e-5)
