"""Streaming a move: the fast-mode demo, bit-identical repeats, every trip cause ending in a
controlled stop within a_max, cancellation, plan-time refusal, the CSV log, two axes on one
tick, and a short real-time run."""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import threading

import numpy as np
import pytest
import yaml
from loop_support import Inject

from cfstream.streamer.cli.main import main
from cfstream.streamer.config import parse_config
from cfstream.streamer.jobs import parse_job_text
from cfstream.streamer.loop.axes import open_drives
from cfstream.streamer.loop.clock import VirtualClock
from cfstream.streamer.loop.runner import prepare, run_job, run_prepared
from cfstream.streamer.loop.watchdog import LIMIT_TOLERANCE

TS, A_MAX = 0.035, 0.678
DEMO = "axis: trolley\ndistance: 4.0\n"


def run_cli(capsys, *argv):
    code = main(list(argv))
    out = capsys.readouterr()
    return code, out.out, out.err


def config_from(repo_root, **drive):
    """The default config with some drive settings changed."""
    tree = yaml.safe_load((repo_root / "config.yaml").read_text())
    tree["axes"]["trolley"]["drive"].update(drive)
    return parse_config(tree, "test-config")


def assert_controlled_stop(result, drive):
    """Every setpoint sent moved by at most a_max Ts, the last was 0 and the drive is off."""
    record = result.record
    sent = record.v_cmd[: record.cycles, 0]
    sent = sent[~np.isnan(sent)]
    steps = np.abs(np.diff(sent, prepend=0.0))
    assert steps.max() <= A_MAX * TS * (1 + LIMIT_TOLERANCE)
    assert sent[-1] == 0.0
    velocity = record.velocity[: record.cycles, 0]
    velocity = velocity[~np.isnan(velocity)]
    assert np.abs(np.diff(velocity)).max() <= A_MAX * TS * (1 + 1e-9)  # the trolley itself
    assert abs(drive.stepper.velocity) < 1e-12
    assert not drive.enabled


@pytest.mark.parametrize(("job", "limit"), [("trolley-4m", "<"), ("trolley-4m-bcb", ">")])
def test_fast_demo_leaves_no_sway_while_bang_coast_bang_swings(repo_root, capsys, job, limit):
    code, out, _ = run_cli(capsys, "run", str(repo_root / "examples" / "jobs" / f"{job}.yaml"),
                           "--config", str(repo_root / "config.yaml"), "--speed", "fast",
                           "--json")
    data = json.loads(out)
    assert code == 0 and data["status"] == "done"
    assert abs(data["final_position_error"]) < 1e-3
    if limit == "<":
        assert data["residual_vibration"] < 0.01
        assert data["max_deflection"] < 0.07  # the paper's CF average: 6 cm
    else:
        assert data["residual_vibration"] > 0.10
    assert set(data["timing"]) >= {"late_p50_us", "late_p99_us", "late_max_us", "missed"}
    assert data["timing"]["missed"] == 0
    assert data["duration"] >= data["planned_duration"]


def test_two_runs_stream_bit_identical_setpoints(crane_config):
    job = parse_job_text(DEMO, crane_config, "demo")
    first, second = prepare(job, crane_config), prepare(job, crane_config)
    assert first.axes[0].setpoints.tobytes() == second.axes[0].setpoints.tobytes()
    sent = []
    for _ in range(2):
        with open_drives(crane_config) as drives:
            result = run_job(job, crane_config, drives, speed="fast")
        sent.append(result.record.v_cmd[: result.record.cycles - 1, 0].tobytes())
    assert sent[0] == sent[1]
    assert sent[0] == first.axes[0].setpoints.tobytes()


@pytest.mark.parametrize("cause", ["setpoint", "stall", "fault", "feedback", "following"])
def test_each_trip_cause_ends_in_a_controlled_stop(repo_root, crane_config, cause):
    # following error: a drive that cannot accelerate as fast as the command asks
    config = config_from(repo_root, accel_limit=0.2) if cause == "following" else crane_config
    job = parse_job_text(DEMO, config, "demo")
    prepared = prepare(job, config)
    clock = VirtualClock()
    with open_drives(config) as drives:
        drive = drives["trolley"]
        hook = None
        if cause == "setpoint":  # memory corruption after the plan-time check
            bad = prepared.axes[0].setpoints.copy()
            bad[150] = 5.0
            prepared = dataclasses.replace(
                prepared, axes=(dataclasses.replace(prepared.axes[0], setpoints=bad),))
        elif cause == "stall":
            hook = Inject(150, lambda: clock.advance(int(8 * TS * 1e9)))
        elif cause == "fault":
            hook = Inject(150, lambda: drive.inject_fault("overcurrent"))
        elif cause == "feedback":
            hook = Inject(150, drive.drop_feedback)
        result = run_prepared(prepared, config, drives, speed="fast", clock=clock,
                              on_cycle=hook)
        assert result.status == "tripped"
        expected = {"setpoint": "v_max", "stall": "deadlines missed",
                    "fault": "drive fault: overcurrent", "feedback": "no feedback",
                    "following": "following error"}[cause]
        assert expected in result.reason
        assert_controlled_stop(result, drive)
        assert result.record.cycles < prepared.ticks
        if cause != "following":  # the stop began at tick 150 at full speed: several ticks
            sent = result.record.v_cmd[: result.record.cycles, 0]
            assert np.count_nonzero(sent[151:] > 0) >= 0.3 / (A_MAX * TS)


def test_after_lost_feedback_the_position_is_the_last_reported_and_the_error_unknown(
        crane_config):
    """The axis goes on moving through the stop after its feedback is lost: the last position
    it reported is no final position, and the summary says so."""
    from cfstream.streamer.cli.run import format_summary

    prepared = prepare(parse_job_text(DEMO, crane_config, "demo"), crane_config)
    with open_drives(crane_config) as drives:
        drive = drives["trolley"]
        result = run_prepared(prepared, crane_config, drives, speed="fast",
                              on_cycle=Inject(150, drive.drop_feedback))
        moved_on = drive.stepper.position
    axis = result.axes["trolley"]
    assert result.status == "tripped" and axis.final_position_error is None
    assert result.final_position_error is None
    assert axis.position_time == pytest.approx(149 * TS) and axis.position < moved_on - 0.05
    assert f"(its last feedback, at {149 * TS:.3f} s)" in format_summary(result)
    assert "error unknown" in format_summary(result)


def test_following_error_trips_through_the_cli_with_exit_3(repo_root, tmp_path, capsys):
    tree = yaml.safe_load((repo_root / "config.yaml").read_text())
    tree["axes"]["trolley"]["drive"]["accel_limit"] = 0.2  # the drive cannot keep up
    (tmp_path / "config.yaml").write_text(yaml.safe_dump(tree))
    code, out, err = run_cli(capsys, "run", str(repo_root / "examples/jobs/trolley-4m.yaml"),
                             "--config", str(tmp_path / "config.yaml"), "--speed", "fast",
                             "--json", "--log", str(tmp_path / "cycles.csv"))
    assert code == 3
    data = json.loads(out)
    assert data["status"] == "tripped" and "following error" in data["reason"]
    assert err.strip().startswith("cfstream run: tripped: axis trolley: following error")
    with open(tmp_path / "cycles.csv") as stream:
        v = [float(row["v_cmd"]) for row in csv.DictReader(stream) if row["v_cmd"]]
    assert np.abs(np.diff(v, prepend=0.0)).max() <= A_MAX * TS * (1 + LIMIT_TOLERANCE)
    assert v[-1] == 0.0


def test_cancel_ends_in_a_controlled_stop_with_status_cancelled(crane_config):
    job = parse_job_text(DEMO, crane_config, "demo")
    cancel = threading.Event()
    with open_drives(crane_config) as drives:
        result = run_job(job, crane_config, drives, speed="fast", cancel=cancel,
                         on_cycle=Inject(100, cancel.set))
        assert result.status == "cancelled"
        assert abs(drives["trolley"].stepper.velocity) < 1e-12
        assert drives["trolley"].enabled  # an operator's stop, not a fault
    sent = result.record.v_cmd[: result.record.cycles, 0]
    sent = sent[~np.isnan(sent)]
    assert np.abs(np.diff(sent)).max() <= A_MAX * TS * (1 + LIMIT_TOLERANCE)
    assert 0.5 < result.axes["trolley"].position < 3.5


@pytest.mark.parametrize(("flags", "key"), [
    (("--velocity-limit", "0.5"), "axes.trolley.limits.v_max"),
    (("--accel", "1.0"), "axes.trolley.limits.a_max"),
    # 11 h of coasting (1.1e6 ticks): refused before it is sampled
    (("--distance", "40", "--fuel", "3e-3"), "distance"),
    # pulses too short for the command's length in double precision: refused by the planner
    (("--fuel", "1e-5"), "fuel"),
])
def test_plan_time_refusal_exits_2_and_nothing_moves(repo_root, tmp_path, capsys, flags, key):
    log = tmp_path / "cycles.csv"
    code, out, err = run_cli(capsys, "run", str(repo_root / "examples/jobs/trolley-4m.yaml"),
                             "--config", str(repo_root / "config.yaml"), "--speed", "fast",
                             "--log", str(log), *flags)
    assert code == 2 and out == ""
    assert len(err.strip().splitlines()) == 1
    assert f"cfstream run: {key}:" in err
    assert "nothing moved" in err or key == "fuel"  # the planner's refusals precede motion
    assert not log.exists()


def test_refused_job_never_writes_to_the_drive(crane_config):
    job = parse_job_text(DEMO + "accel: 1.0\n", crane_config, "demo")
    with open_drives(crane_config) as drives:
        with pytest.raises(Exception, match="a_max"):
            run_job(job, crane_config, drives, speed="fast")
        assert drives["trolley"].stepper.time == 0.0


def test_the_csv_log_has_every_cycle(repo_root, tmp_path, capsys):
    log = tmp_path / "cycles.csv"
    code, _, _ = run_cli(capsys, "run", str(repo_root / "examples/jobs/trolley-4m.yaml"),
                         "--config", str(repo_root / "config.yaml"), "--speed", "fast",
                         "--log", str(log))
    assert code == 0
    with open(log) as stream:
        rows = list(csv.DictReader(stream))
    assert list(rows[0]) == ["k", "t", "planned_send", "actual_send", "v_cmd", "position",
                             "velocity", "deflection"]
    k = np.array([int(r["k"]) for r in rows])
    np.testing.assert_array_equal(k, np.arange(len(rows)))
    np.testing.assert_allclose([float(r["t"]) for r in rows], k * TS, rtol=1e-15)
    np.testing.assert_allclose([float(r["actual_send"]) for r in rows],
                               [float(r["planned_send"]) for r in rows])  # virtual time
    v = np.array([float(r["v_cmd"]) for r in rows[:-1]])
    assert rows[-1]["v_cmd"] == ""  # the last cycle only reads the feedback at rest
    np.testing.assert_allclose(v.sum() * TS, 4.0, rtol=1e-12)
    assert float(rows[0]["position"]) == 0.0
    assert abs(float(rows[-1]["position"]) - 4.0) < 1e-3
    # feedback of cycle c is the state after setpoint c-1 was held: velocity follows v_cmd
    np.testing.assert_allclose([float(r["velocity"]) for r in rows[1:]], v, atol=1e-12)
    assert max(abs(float(r["deflection"])) for r in rows) < 0.07


def test_two_axes_move_on_the_same_tick(repo_root, capsys, tmp_path):
    log = tmp_path / "cycles.csv"
    code, out, _ = run_cli(capsys, "run", str(repo_root / "examples/jobs/two-axis.yaml"),
                           "--config", str(repo_root / "examples/config-two-axis.yaml"),
                           "--speed", "fast", "--json", "--log", str(log))
    data = json.loads(out)
    assert code == 0 and data["status"] == "done"
    assert data["axes"]["trolley"]["target"] == pytest.approx(3.0)
    assert data["axes"]["bridge"]["target"] == pytest.approx(-2.0)
    assert abs(data["final_position_error"]) < 1e-3 and data["residual_vibration"] < 0.01
    with open(log) as stream:
        header = next(csv.reader(stream))
    assert "trolley.v_cmd" in header and "bridge.deflection" in header


@pytest.mark.parametrize(("start", "target"), [(2.5, 0.5), (1.5, 0.0)])
def test_a_target_move_starts_from_the_drives_position(repo_root, start, target):
    config = config_from(repo_root, position=start)
    job = parse_job_text(f"axis: trolley\ntarget: {target}\n", config, "home")
    with open_drives(config) as drives:
        result = run_job(job, config, drives, speed="fast")
    axis = result.axes["trolley"]
    # the target as given: 1.5 plus the planned -1.5 m is -2.2e-16, not the home position
    assert (axis.start, axis.target) == (start, target)
    assert math.copysign(1.0, axis.target) == 1.0
    assert abs(axis.position - target) < 1e-3 and result.status == "done"


def test_a_relative_job_prepared_once_starts_where_the_drive_is(repo_root, tmp_path, capsys):
    """cfstream run plans a relative job before opening the drives; moved to the measured
    start it is the job prepared from there (same setpoints, start and target)."""
    config = config_from(repo_root, position=1.25)
    job = parse_job_text("axis: trolley\ndistance: -0.5\n", config, "back")
    moved = prepare(job, config).starting_from({"trolley": 1.25})
    direct = prepare(job, config, {"trolley": 1.25})
    (a,), (b,) = moved.axes, direct.axes
    assert (a.start, a.target) == (b.start, b.target)
    assert a.start == 1.25 and a.target == pytest.approx(0.75, abs=1e-12)
    assert np.array_equal(a.setpoints, b.setpoints)
    with pytest.raises(ValueError, match="target move"):
        prepare(parse_job_text("axis: trolley\ntarget: 0.5\n", config, "t"),
                config).starting_from({"trolley": 1.25})
    config_file = tmp_path / "config.yaml"
    tree = yaml.safe_load((repo_root / "config.yaml").read_text())
    tree["axes"]["trolley"]["drive"]["position"] = 1.25
    config_file.write_text(yaml.safe_dump(tree))
    job_file = tmp_path / "back.yaml"
    job_file.write_text("axis: trolley\ndistance: -0.5\n")
    code, out, _ = run_cli(capsys, "run", str(job_file), "--config", str(config_file),
                           "--speed", "fast", "--json")
    axis = json.loads(out)["axes"]["trolley"]
    assert code == 0 and axis["start"] == 1.25
    assert axis["target"] == pytest.approx(0.75, abs=1e-12)
    assert abs(axis["position"] - 0.75) < 1e-3


def test_realtime_smoke(crane_config, monkeypatch):
    """A short real move on the wall clock: it takes at least its planned time, ends done.

    The missed-deadline limit is relaxed: a shared CI machine may stall the test for longer
    than the default watchdog accepts, and this test is about the clock, not the watchdog.
    """
    config = dataclasses.replace(crane_config, watchdog=dataclasses.replace(
        crane_config.watchdog, missed_limit=49, missed_window=50))
    text = "axis: trolley\ndistance: 0.05\nprofile: bang-coast-bang\nfuel: 0.4\n"
    job = parse_job_text(text, config, "short")
    progress, virtual = [], []
    with open_drives(config) as drives:
        # the plant answers at once and has no such ability: the test gives it one
        monkeypatch.setattr(drives["trolley"], "use_virtual_time", virtual.append,
                            raising=False)
        result = run_job(job, config, drives, speed="realtime", progress=progress.append)
        run_job(job, config, drives, speed="fast")
    assert virtual == [False, True]  # each drive is told which clock runs the move
    assert result.status == "done", result.reason
    assert result.duration >= result.planned_duration
    assert result.duration < result.planned_duration + 2.0
    # a tick skipped by a loaded machine during an acceleration costs the drive a little
    # ground (~2 mm at most, measured); 1 mm is kept by the fast-mode tests
    assert abs(result.final_position_error) < 5e-3
    assert result.timing["cycles"] + result.timing["missed"] >= result.planned_duration / TS
    assert result.timing["late_max_us"] >= result.timing["late_p99_us"] >= 0.0
    assert progress and 0.0 <= progress[-1].fraction <= 1.0


def test_a_lagging_drive_is_followed_until_it_reports_rest(repo_root):
    config = config_from(repo_root, lag=0.1)  # following error v_max * lag = 3.4 cm < 5 cm
    job = parse_job_text(DEMO, config, "demo")
    with open_drives(config) as drives:
        result = run_job(job, config, drives, speed="fast")
        assert abs(drives["trolley"].stepper.velocity) <= 1e-3
    prepared = prepare(job, config)
    assert result.timing["cycles"] > prepared.ticks + 1  # zeros sent while the loop settled
    assert result.status == "done" and abs(result.final_position_error) < 1e-3


def test_log_can_on_the_plant_is_invalid_input(repo_root, capsys, tmp_path):
    code, out, err = run_cli(capsys, "run", str(repo_root / "examples/jobs/trolley-4m.yaml"),
                             "--config", str(repo_root / "config.yaml"), "--speed", "fast",
                             "--log-can", str(tmp_path / "bus.log"))
    assert code == 2 and out == "" and "--log-can" in err


def test_summary_and_progress_lines(crane_config):
    from cfstream.streamer.cli.progress import format_progress
    from cfstream.streamer.cli.run import format_summary

    job = parse_job_text(DEMO, crane_config, "demo")
    seen = []
    with open_drives(crane_config) as drives:
        result = run_job(job, crane_config, drives, speed="fast", progress=seen.append)
    summary = format_summary(result)
    assert summary.startswith("demo: done")
    assert "planned 15.294 s" in summary and "missed cycles   0 of" in summary
    line = format_progress(seen[len(seen) // 2])
    assert " / 15.29 s" in line and "trolley" in line and "sway" in line
    assert "\n" not in line


@pytest.mark.parametrize("signame", ["SIGINT", "SIGTERM", "SIGHUP"])
def test_ctrl_c_during_a_move_asks_for_a_controlled_stop(crane_config, signame):
    import os
    import signal

    from cfstream.streamer.cli.run import _signals_cancel

    signum = getattr(signal, signame)
    # Python's own disposition, whatever the test runner inherited: under nohup, or started in
    # the background by a shell, SIGHUP or SIGINT arrive ignored, and stay so (next test).
    inherited = signal.signal(signum, signal.default_int_handler if signum == signal.SIGINT
                              else signal.SIG_DFL)
    try:
        before = signal.getsignal(signum)
        cancel = threading.Event()
        job = parse_job_text(DEMO, crane_config, "demo")
        interrupt = Inject(100, lambda: os.kill(os.getpid(), signum))
        with open_drives(crane_config) as drives, _signals_cancel(cancel):
            result = run_job(job, crane_config, drives, speed="fast", cancel=cancel,
                             on_cycle=interrupt)
            assert abs(drives["trolley"].stepper.velocity) < 1e-12
        assert cancel.is_set() and result.status == "cancelled"
        assert signal.getsignal(signum) is before
    finally:
        signal.signal(signum, inherited)


def test_a_signal_started_ignored_stays_ignored(crane_config):
    """Under nohup SIGHUP is ignored: closing the terminal must not cancel the move."""
    import os
    import signal

    from cfstream.streamer.cli.run import _signals_cancel

    cancel = threading.Event()
    before = signal.signal(signal.SIGHUP, signal.SIG_IGN)
    try:
        with _signals_cancel(cancel):
            assert signal.getsignal(signal.SIGHUP) is signal.SIG_IGN
            assert signal.getsignal(signal.SIGTERM) is not signal.SIG_IGN
            os.kill(os.getpid(), signal.SIGHUP)
        assert not cancel.is_set() and signal.getsignal(signal.SIGHUP) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGHUP, before)


def test_a_refused_relative_job_never_opens_a_drive(repo_root, monkeypatch, capsys):
    import cfstream.streamer.loop.session

    opened = []
    monkeypatch.setattr(cfstream.streamer.loop.session, "open_drives",
                        lambda *a, **k: opened.append(a))
    code, out, err = run_cli(capsys, "run", str(repo_root / "examples/jobs/trolley-4m.yaml"),
                             "--config", str(repo_root / "config.yaml"), "--speed", "fast",
                             "--accel", "1.0")
    assert code == 2 and out == "" and "a_max" in err and opened == []


def test_an_unwritable_log_is_refused_before_the_move(repo_root, tmp_path, capsys):
    code, out, err = run_cli(capsys, "run", str(repo_root / "examples/jobs/trolley-4m.yaml"),
                             "--config", str(repo_root / "config.yaml"), "--speed", "fast",
                             "--log", str(tmp_path / "missing-dir" / "cycles.csv"))
    assert code == 2 and out == "" and err.startswith("cfstream run: --log: cannot write")


@pytest.mark.parametrize("job", ["trolley-4m.yaml", "trolley-home.yaml"])  # distance, target
def test_a_missing_can_drive_is_exit_1_in_one_line(repo_root, tmp_path, capsys, job):
    """canopen logs the SDO abort itself; on the command line only cfstream's line shows. A
    target move asks the drive its position first: the same diagnosis."""
    tree = yaml.safe_load((repo_root / "examples/config-can-virtual.yaml").read_text())
    drive = tree["axes"]["trolley"]["drive"]
    drive["emulator"]["in_process"] = False
    drive["channel"] = f"nobody-{tmp_path.name}"
    config = tmp_path / "config.yaml"
    config.write_text(yaml.safe_dump(tree))
    code, out, err = run_cli(capsys, "run", str(repo_root / "examples/jobs" / job),
                             "--config", str(config), "--speed", "fast")
    assert code == 1 and out == ""
    [line] = err.splitlines()
    assert line.startswith("cfstream run: error: CAN node 5") and "no drive answers" in line
