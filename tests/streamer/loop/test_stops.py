"""Stopping a running move: the operator's stop is shaped (no sway left) at any instant, each
cause gets the stop the config names, the fallbacks to the ramp say why, and --stop-at's
input is checked."""

from __future__ import annotations

import json
import logging
import math
import threading

import numpy as np
import pytest
import yaml
from loop_support import Inject

import cfstream.streamer.loop.stopping
from cfstream.profiles.stop import NoShapedStop
from cfstream.streamer.cli.main import main
from cfstream.streamer.config import parse_config
from cfstream.streamer.jobs import parse_job_text
from cfstream.streamer.loop.axes import open_drives
from cfstream.streamer.loop.runner import prepare, run_job, run_prepared
from cfstream.streamer.loop.watchdog import LIMIT_TOLERANCE

TS, V_MAX, A_MAX = 0.035, 0.339, 0.678
MOVE = "axis: trolley\ndistance: 4.0\nvelocity_limit: 0.339\n"  # the paper's, 15.3 s
#: what a stop may leave: the issue's target for the paper's crane
SWAY_TARGET = 0.002


def config_with(repo_root, stops=None, **drive):
    tree = yaml.safe_load((repo_root / "config.yaml").read_text())
    tree["axes"]["trolley"]["drive"].update(drive)
    if stops is not None:
        tree["stops"] = stops
    return parse_config(tree, "test-config")


def sent_setpoints(result):
    sent = result.record.v_cmd[: result.record.cycles, 0]
    return sent[~np.isnan(sent)]


def assert_within_limits(result):
    sent = sent_setpoints(result)
    assert np.abs(sent).max() <= V_MAX * (1 + LIMIT_TOLERANCE)
    assert np.abs(np.diff(sent, prepend=0.0)).max() <= A_MAX * TS * (1 + LIMIT_TOLERANCE)
    assert sent[-1] == 0.0


@pytest.mark.parametrize("stop_at", [0.0, 0.5, 2.0, 5.0, 9.0, 13.5, 15.0])
def test_a_stop_at_any_instant_leaves_no_sway(crane_config, stop_at):
    job = parse_job_text(MOVE, crane_config, "paper")
    with open_drives(crane_config) as drives:
        result = run_job(job, crane_config, drives, speed="fast", stop_at=stop_at)
        assert abs(drives["trolley"].stepper.velocity) < 1e-12
    assert result.status == "cancelled" and result.reason == "cancelled"
    stop = result.stop
    assert (stop.kind, stop.asked, stop.cause, stop.reason) == ("shaped", "shaped",
                                                                "operator", None)
    assert stop.requested_at == pytest.approx(math.ceil(stop_at / TS - 1e-9) * TS)
    assert 0.0 <= stop.at_rest_at - stop.requested_at <= 4.0
    assert result.residual_vibration < SWAY_TARGET
    assert_within_limits(result)


def test_the_ramp_named_by_the_config_leaves_the_sway_the_shaped_stop_cancels(repo_root):
    config = config_with(repo_root, stops={"operator": "ramp"})
    job = parse_job_text(MOVE, config, "paper")
    with open_drives(config) as drives:
        result = run_job(job, config, drives, speed="fast", stop_at=7.0)
    assert result.status == "cancelled"
    assert (result.stop.kind, result.stop.asked, result.stop.plan_ms) == ("ramp", "ramp", None)
    assert result.stop.at_rest_at - result.stop.requested_at == pytest.approx(14 * TS)
    assert result.residual_vibration > 50 * SWAY_TARGET  # 20 cm


def test_a_cancel_mid_move_is_shaped_and_the_drive_stays_enabled(crane_config):
    job = parse_job_text(MOVE, crane_config, "paper")
    cancel = threading.Event()
    with open_drives(crane_config) as drives:
        result = run_job(job, crane_config, drives, speed="fast", cancel=cancel,
                         on_cycle=Inject(200, cancel.set))
        assert drives["trolley"].enabled
    assert result.stop.kind == "shaped" and result.residual_vibration < SWAY_TARGET
    assert result.to_dict()["stop"]["kind"] == "shaped"


def test_a_second_request_turns_the_shaped_stop_into_the_ramp(crane_config):
    job = parse_job_text(MOVE, crane_config, "paper")
    with open_drives(crane_config) as drives:
        cancel, hurry = threading.Event(), threading.Event()
        result = run_job(job, crane_config, drives, speed="fast", cancel=cancel, hurry=hurry,
                         on_cycle=Inject(200, cancel.set))
        cancel, hurry = threading.Event(), threading.Event()
        hurried = run_job(job, crane_config, drives, speed="fast", cancel=cancel,
                          hurry=hurry, on_cycle=_twice(200, cancel.set, 205, hurry.set))
    assert result.stop.kind == "shaped"
    assert hurried.status == "cancelled"
    assert (hurried.stop.kind, hurried.stop.asked) == ("ramp", "shaped")
    assert "a second stop request" in hurried.stop.reason
    assert hurried.stop.at_rest_at < result.stop.at_rest_at
    assert_within_limits(hurried)


def _twice(first, action, second, then):
    hooks = (Inject(first, action), Inject(second, then))

    def both():
        for hook in hooks:
            hook()
    return both


@pytest.mark.parametrize(("stops", "kind"), [(None, "ramp"), ({"drive_fault": "shaped"},
                                                               "shaped")])
def test_a_drive_fault_gets_the_stop_the_config_names(repo_root, stops, kind):
    config = config_with(repo_root, stops=stops)
    job = parse_job_text(MOVE, config, "paper")
    with open_drives(config) as drives:
        drive = drives["trolley"]
        result = run_job(job, config, drives, speed="fast",
                         on_cycle=Inject(200, lambda: drive.inject_fault("overcurrent")))
    assert result.status == "tripped" and "overcurrent" in result.reason
    assert (result.stop.kind, result.stop.cause) == (kind, "drive_fault")
    assert_within_limits(result)


def test_a_trip_during_the_shaped_stop_ramps_from_there(crane_config):
    job = parse_job_text(MOVE, crane_config, "paper")
    with open_drives(crane_config) as drives:
        drive = drives["trolley"]
        result = run_job(job, crane_config, drives, speed="fast", stop_at=7.0,
                         on_cycle=Inject(210, lambda: drive.inject_fault("overcurrent")))
        assert not drive.enabled
    assert result.status == "tripped" and "overcurrent" in result.reason
    assert (result.stop.kind, result.stop.asked, result.stop.cause) == ("ramp", "shaped",
                                                                        "operator")
    assert "during the shaped stop" in result.stop.reason
    assert_within_limits(result)


def test_a_trip_during_the_shaped_stop_whose_cause_is_shaped_too_keeps_it(repo_root):
    config = config_with(repo_root, stops={"drive_fault": "shaped"})
    job = parse_job_text(MOVE, config, "paper")
    with open_drives(config) as drives:
        drive = drives["trolley"]
        result = run_job(job, config, drives, speed="fast", stop_at=7.0,
                         on_cycle=Inject(210, lambda: drive.inject_fault("overcurrent")))
    assert result.status == "tripped" and "overcurrent" in result.reason
    assert (result.stop.kind, result.stop.cause, result.stop.reason) == ("shaped", "operator",
                                                                         None)
    assert result.residual_vibration < SWAY_TARGET


def test_no_shaped_stop_falls_back_to_the_ramp_and_says_so(crane_config, monkeypatch, caplog):
    monkeypatch.setattr(cfstream.streamer.loop.stopping, "shaped_stop",
                        lambda *a, **k: NoShapedStop("a mode too slow"))
    job = parse_job_text(MOVE, crane_config, "paper")
    with open_drives(crane_config) as drives, caplog.at_level(logging.WARNING):
        result = run_job(job, crane_config, drives, speed="fast", stop_at=7.0)
    assert (result.stop.kind, result.stop.asked) == ("ramp", "shaped")
    assert result.stop.reason == "no shaped stop: axis trolley: a mode too slow"
    assert "the shaped stop was a ramp instead: no shaped stop" in caplog.text
    assert_within_limits(result)


def test_skipped_ticks_during_the_shaped_stop_plan_it_again(crane_config):
    from cfstream.streamer.loop.clock import VirtualClock

    clock = VirtualClock()
    job = parse_job_text(MOVE, crane_config, "paper")
    prepared = prepare(job, crane_config)
    with open_drives(crane_config) as drives:
        result = run_prepared(prepared, crane_config, drives, speed="fast", clock=clock,
                              stop_at=7.0,
                              on_cycle=Inject(215, lambda: clock.advance(int(3.5 * TS * 1e9))))
    assert result.timing["missed"] == 2
    assert result.stop.kind == "shaped" and result.residual_vibration < SWAY_TARGET


def run_cli(capsys, *argv):
    code = main(list(argv))
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.mark.parametrize("command", ["run", "simulate"])
def test_stop_at_on_the_command_line_is_exit_130_with_the_stop_in_the_json(
        repo_root, capsys, command):
    speed = ["--speed", "fast"] if command == "run" else []
    code, out, _ = run_cli(capsys, command, str(repo_root / "examples/jobs/trolley-4m.yaml"),
                           "--config", str(repo_root / "config.yaml"), *speed,
                           "--stop-at", "6", "--json")
    data = json.loads(out)
    assert code == 130 and data["status"] == "cancelled"
    assert {"kind", "requested_at", "at_rest_at", "reason"} <= set(data["stop"])
    assert data["stop"]["kind"] == "shaped" and data["stop"]["reason"] is None
    assert data["stop"]["requested_at"] == pytest.approx(172 * TS)
    assert data["residual_vibration"] < SWAY_TARGET


def test_run_and_simulate_stop_the_same_setpoints(repo_root, capsys):
    runs = {}
    for command in ("run", "simulate"):
        speed = ["--speed", "fast"] if command == "run" else []
        _, out, _ = run_cli(capsys, command, str(repo_root / "examples/jobs/trolley-4m.yaml"),
                            "--config", str(repo_root / "config.yaml"), *speed,
                            "--stop-at", "4.2", "--json")
        runs[command] = json.loads(out)["stop"]
    for key in ("kind", "requested_at", "at_rest_at"):
        assert runs["run"][key] == pytest.approx(runs["simulate"][key])


@pytest.mark.parametrize("command", ["run", "simulate"])
@pytest.mark.parametrize(("value", "words"), [
    ("-1", "must be a finite number of seconds >= 0"), ("nan", "must be a finite number"),
    ("inf", "must be a finite number"), ("15.3", "beyond the move's planned duration 15.294"),
])
def test_a_bad_stop_at_is_exit_2_in_one_line_and_nothing_moves(repo_root, capsys,
                                                                command, value, words):
    speed = ["--speed", "fast"] if command == "run" else []
    code, out, err = run_cli(capsys, command, str(repo_root / "examples/jobs/trolley-4m.yaml"),
                             "--config", str(repo_root / "config.yaml"), *speed,
                             f"--stop-at={value}")
    assert code == 2 and out == ""
    assert err.startswith(f"cfstream {command}: --stop-at: ") and words in err
    assert err.count("\n") == 1


def test_stop_at_counts_the_whole_job_of_steps(repo_root, capsys):
    """There and back (15.33 s out, a 2 s dwell, 15.33 s home): 25 s is in the third step,
    stopped shaped there; the times are the job's."""
    code, out, _ = run_cli(capsys, "run",
                           str(repo_root / "examples/jobs/trolley-there-and-back.yaml"),
                           "--config", str(repo_root / "config.yaml"), "--speed", "fast",
                           "--stop-at", "25", "--json")
    data = json.loads(out)
    assert code == 130 and data["status"] == "cancelled"
    assert [s["status"] for s in data["steps"]] == ["done", "done", "cancelled"]
    assert data["stop"]["kind"] == "shaped"
    assert 25.0 <= data["stop"]["requested_at"] < 25.0 + TS
    assert data["stop"]["at_rest_at"] - data["stop"]["requested_at"] <= 4.0
    assert data["residual_vibration"] < SWAY_TARGET


@pytest.mark.parametrize(("stop_at", "statuses"), [
    (7.0, ["cancelled", "not-run", "not-run"]), (16.0, ["done", "cancelled", "not-run"]),
    (25.0, ["done", "done", "cancelled"])])
def test_simulate_stops_a_job_of_steps_where_run_does(repo_root, capsys, stop_at, statuses):
    """There and back stopped in its move out, its dwell, its move home: simulate stops the
    same step at the same time as run --speed fast, leaves the trolley where run does, and
    does not run the steps after."""
    runs = {}
    for command in ("run", "simulate"):
        speed = ["--speed", "fast"] if command == "run" else []
        code, out, _ = run_cli(capsys, command,
                               str(repo_root / "examples/jobs/trolley-there-and-back.yaml"),
                               "--config", str(repo_root / "config.yaml"), *speed,
                               "--stop-at", str(stop_at), "--json")
        assert code == 130
        runs[command] = json.loads(out)
    run, simulated = runs["run"], runs["simulate"]
    assert [s["status"] for s in run["steps"]] == statuses
    assert [s["status"] for s in simulated["steps"]] == statuses
    assert simulated["status"] == "cancelled" and simulated["stop"]["kind"] == "shaped"
    assert simulated["stop"]["step"] == statuses.index("cancelled") + 1
    assert simulated["stop"]["requested_at"] == pytest.approx(run["stop"]["requested_at"],
                                                              abs=1e-9)
    # run's stop plans from the plant's deflection readings too (the observer), simulate's
    # from the model: in the dwell, where the load is calm to 0.001 cm, run's may take a few
    # ticks to cancel what the readings suggest, simulate's is at rest at once
    assert abs(simulated["stop"]["at_rest_at"] - run["stop"]["at_rest_at"]) <= 1.0
    stopped = simulated["steps"][statuses.index("cancelled")]
    assert stopped["position"] == pytest.approx(run["axes"]["trolley"]["position"], abs=1e-4)
    assert simulated["residual_vibration"] < SWAY_TARGET
