"""Jobs of steps on one drive session, and never starting a move into sway: position and sway
carried from step to step on the crane plant, one result per step, a trip in step 2 of 3, the
cancelling motion before a move that would start into sway, the refusal when none can calm
it, sway_exceeded after a move that ends swaying, and one CSV log of every run."""

from __future__ import annotations

import csv
import json
import threading

import numpy as np
import pytest
import yaml

from cfstream.errors import SwayError
from cfstream.streamer.cli.main import main
from cfstream.streamer.cli.run import format_summary
from cfstream.streamer.config import parse_config
from cfstream.streamer.jobs import parse_job_text
from cfstream.streamer.loop.axes import open_drives
from cfstream.streamer.loop.sequence import prepare_sequence, run_job, sway_refusal
from cfstream.streamer.loop.sway import SwayTracker

THERE_AND_BACK = ("steps: [{axis: trolley, distance: 2.0}, {dwell: 1.0}, "
                  "{axis: trolley, target: 0.0}]")


def _config(repo_root, modes=None):
    tree = yaml.safe_load((repo_root / "config.yaml").read_text())
    if modes is not None:  # design modes that are not the plant's: moves end swaying
        tree["axes"]["trolley"]["modes"] = modes
    return parse_config(tree, "test-config")


def _stop_when(event, after):
    """A progress callback that sets ``event`` once the job is ``after`` done."""
    def progress(p):
        if p.fraction >= after:
            event.set()
    return progress


def test_there_and_back_is_one_job_ending_home_and_calm(crane_config):
    job = parse_job_text(THERE_AND_BACK, crane_config, "tb.yaml")
    with open_drives(crane_config) as drives:
        result = run_job(job, crane_config, drives, speed="fast")
    assert result.status == "done" and not result.sway_exceeded
    trolley = result.axes["trolley"]
    assert trolley.start == 0.0 and trolley.target == 0.0
    assert abs(trolley.position) < 1e-5 and abs(result.final_position_error) < 1e-5
    assert result.residual_vibration < 1e-4  # m: a hundredth of a millimetre
    steps = result.steps
    assert [s["status"] for s in steps] == ["done"] * 3
    assert [s["kind"] for s in steps] == ["move", "dwell", "move"]
    assert steps[0]["axes"]["trolley"]["position"] == pytest.approx(2.0, abs=1e-5)
    assert steps[1]["axes"]["trolley"]["start"] == pytest.approx(2.0, abs=1e-5)  # carried
    assert steps[1]["duration"] >= 1.0
    assert steps[2]["axes"]["trolley"]["start"] == pytest.approx(2.0, abs=1e-5)
    assert result.duration == pytest.approx(sum(s["duration"] for s in steps))
    # one cycle per tick of each run, and the final one that reads the axes at rest
    assert result.timing["cycles"] == pytest.approx(
        sum(s["duration"] / crane_config.period + 1 for s in steps))


def test_a_standalone_home_job_starts_at_the_configured_position(repo_root, capsys):
    """Each standalone run opens the plant afresh at its configured position: a home job
    alone has nothing to do; a job of steps carries the position from out to home."""
    assert main(["run", str(repo_root / "examples/jobs/trolley-home.yaml"), "--speed", "fast",
                 "--json", "--config", str(repo_root / "config.yaml")]) == 0
    alone = json.loads(capsys.readouterr().out)
    assert alone["duration"] < 1.0 and alone["axes"]["trolley"]["start"] == 0.0
    assert main(["run", str(repo_root / "examples/jobs/trolley-there-and-back.yaml"),
                 "--speed", "fast", "--json", "--config", str(repo_root / "config.yaml")]) == 0
    both = json.loads(capsys.readouterr().out)
    assert both["steps"][-1]["axes"]["trolley"]["start"] == pytest.approx(4.0, abs=1e-5)
    assert abs(both["axes"]["trolley"]["position"]) < 1e-5


def test_a_trip_in_step_2_of_3_ends_the_job_there(crane_config):
    job = parse_job_text("steps: [{axis: trolley, distance: 1.0}, {axis: trolley, distance: 1.0},"
                         " {axis: trolley, distance: -2.0}]", crane_config, "trip.yaml")
    ticks = [p.ticks for p in prepare_sequence(job, crane_config).prepared]
    halfway = (ticks[0] + ticks[1] / 2) / sum(ticks)
    with open_drives(crane_config) as drives:
        def progress(p):
            if p.fraction >= halfway:
                drives["trolley"].inject_fault("overheated")
        result = run_job(job, crane_config, drives, speed="fast", progress=progress)
    assert result.status == "tripped"
    assert result.reason.startswith("step 2 of 3 (steps[1]): ") and "overheated" in result.reason
    first, second, third = result.steps
    assert first["status"] == "done" and first["reached"] == 1.0
    assert second["status"] == "tripped" and 0.4 < second["reached"] < 0.6
    assert third == {"step": 3, "key": "steps[2]", "kind": "move", "status": "not-run",
                     "reason": None, "reached": 0.0}
    position = result.axes["trolley"].position
    assert 1.0 < position < 2.0  # where the stop in step 2 left it, not the job's target 0
    summary = format_summary(result)
    assert summary.startswith("trip: tripped, still swaying (step 2 of 3 (steps[1]): ")
    assert f"step 2  steps[1]   move: tripped at {100 * second['reached']:.0f} %" in summary
    assert "step 3  steps[2]   move: not-run" in summary
    assert result.axes["trolley"].target == pytest.approx(0.0, abs=1e-5)


def test_a_move_never_starts_into_sway(ramp_stop_config):
    """A cancel mid-move stopped by the ramp (as a trip is) leaves the load swinging; the
    next move first calms it, from the state the tracker kept, and says so (amplitudes,
    position change)."""
    job = parse_job_text("axis: trolley\ndistance: 4.0\n", ramp_stop_config, "4m.yaml")
    sway = SwayTracker(ramp_stop_config)
    with open_drives(ramp_stop_config) as drives:
        stop = threading.Event()
        stopped = run_job(job, ramp_stop_config, drives, speed="fast", cancel=stop,
                          progress=_stop_when(stop, 0.4), sway=sway)
        assert stopped.status == "cancelled" and stopped.sway_exceeded
        assert stopped.residual_vibration > 0.1  # the ramp stop: 20 cm
        start = drives["trolley"].position_at_rest()
        result = run_job(job, ramp_stop_config, drives, speed="fast", sway=sway)
    cancel = result.sway_cancel["axes"]["trolley"]
    assert result.sway_cancel["status"] == "done"
    assert cancel["amplitude_before"] == pytest.approx(stopped.residual_vibration)
    assert cancel["amplitude_after"] < ramp_stop_config.axes["trolley"].residual_tolerance / 10
    assert result.axes["trolley"].start == pytest.approx(start + cancel["position_change"])
    assert result.status == "done" and not result.sway_exceeded
    assert result.residual_vibration < 1e-3
    assert result.axes["trolley"].final_position_error == pytest.approx(0.0, abs=1e-5)


def test_sway_no_motion_can_calm_refuses_the_move_and_names_it(repo_root):
    """Design modes that are not the plant's: the move ends swaying (sway_exceeded, still
    done), and the next one may not start: the setpoints streamed do not explain the sway
    the plant measures, so no cancelling motion can be planned (nothing moves)."""
    config = _config(repo_root, modes=[1.2, 2.2])
    job = parse_job_text("axis: trolley\ndistance: 1.0\n", config, "1m.yaml")
    sway = SwayTracker(config)
    with open_drives(config) as drives:
        first = run_job(job, config, drives, speed="fast", sway=sway)
        assert first.status == "done" and first.sway_exceeded
        assert first.axes["trolley"].sway_exceeded
        assert first.residual_vibration > config.axes["trolley"].residual_tolerance
        reason = sway_refusal(job, config, drives, sway)
        assert reason.startswith(f"trolley sways {first.residual_vibration * 100:.3f} cm "
                                 "(measured), above its residual_tolerance 0.500 cm")
        position = drives["trolley"].position_at_rest()
        with pytest.raises(SwayError, match="no cancelling motion can be planned"):
            run_job(job, config, drives, speed="fast", sway=sway)
        assert drives["trolley"].position_at_rest() == position  # nothing moved


def test_between_steps_the_refusal_ends_the_job_tripped(repo_root):
    config = _config(repo_root, modes=[1.2, 2.2])
    job = parse_job_text("steps: [{axis: trolley, distance: 1.0}, {dwell: 0.5},"
                         " {axis: trolley, distance: 1.0}]", config, "s.yaml")
    with open_drives(config) as drives:
        result = run_job(job, config, drives, speed="fast")
    assert result.status == "tripped" and result.sway_exceeded
    assert result.reason.startswith("step 3 of 3 (steps[2]): not started: trolley sways ")
    assert [s["status"] for s in result.steps] == ["done", "done", "tripped"]
    assert result.steps[0]["sway_exceeded"] and result.steps[2]["reached"] == 0.0


def test_the_log_of_a_job_of_steps_holds_every_run(crane_config, tmp_path):
    job = parse_job_text(THERE_AND_BACK, crane_config, "tb.yaml")
    log = tmp_path / "steps.csv"
    with open_drives(crane_config) as drives:
        result = run_job(job, crane_config, drives, speed="fast", log_path=str(log))
    rows = list(csv.DictReader(log.open()))
    assert [r["step"] for r in rows[:1]] == ["1"] and rows[-1]["step"] == "3"
    k = np.array([int(r["k"]) for r in rows])
    assert np.all(np.diff(k) > 0)  # counted on across the runs
    # each instant once, t its time on the one clock (virtual: exactly the schedule's); a
    # run's final feedback is the next run's first sample, written once
    planned = np.array([float(r["planned_send"]) for r in rows])
    assert np.all(np.diff(planned) > 0)
    np.testing.assert_allclose([float(r["t"]) for r in rows], planned, atol=1e-9)
    assert len(rows) == result.timing["cycles"] - (len(result.runs) - 1)
    assert float(rows[-1]["position"]) == pytest.approx(result.axes["trolley"].position)
