"""The daemon's read-only views for an operator's page: the running move's plan, the last
move's figures and its cycle log (streamer/daemon/views.py)."""

from __future__ import annotations

import csv
import io
from types import SimpleNamespace

import numpy as np
import pytest
from daemon_support import SHORT_JOB, DaemonProcess, wait_until

from cfstream.streamer.daemon import views
from cfstream.streamer.daemon.telemetry import Totals
from cfstream.streamer.jobs import parse_job_text
from cfstream.streamer.loop.axes import open_drives
from cfstream.streamer.loop.sequence import run_job


def test_nothing_kept_before_a_move_and_a_bad_job_is_named():
    totals = Totals()
    for view in (views.last_move, views.cycle_log):
        refused = view(totals, {})
        assert not refused["ok"] and refused["key"] == "job"
        assert "no move has ended" in refused["error"]
        assert view(totals, {"job": 7})["key"] == "job"
    assert views.plan(None, None) == {"ok": True, "job": None, "period": None, "stride": 1,
                                      "axes": {}}


def test_the_last_moves_figures_and_cycle_log(tmp_path):
    daemon = DaemonProcess(tmp_path).start()
    try:
        job = daemon.submit(SHORT_JOB.format(distance=0.5))["job"]
        end = daemon.wait_terminal(job)
        move = daemon.request("move")
        assert move["ok"] and move["job"] == job
        result = move["result"]
        assert result["status"] == "done" and result["duration"] == pytest.approx(end["duration"])
        assert result["timing"]["cycles"] > 0 and result["timing"]["missed"] == 0
        assert result["max_deflection"] == pytest.approx(end["max_deflection"])
        logged = daemon.request("cycle_log", job=job)
        rows = list(csv.DictReader(io.StringIO(logged["csv"])))
        assert len(rows) == result["timing"]["cycles"]
        assert float(rows[-1]["position"]) == pytest.approx(0.5, abs=0.01)
        other = daemon.request("cycle_log", job="000999")
        assert not other["ok"] and other["key"] == "job" and job in other["error"]
    finally:
        daemon.close()


def test_the_running_moves_plan(tmp_path):
    daemon = DaemonProcess(tmp_path, speed="realtime").start()
    try:
        idle = daemon.request("plan")
        assert idle["job"] is None and idle["axes"] == {}
        job = daemon.submit(SHORT_JOB.format(distance=1.0))["job"]
        plan = wait_until(lambda: (p := daemon.request("plan"))["job"] and p, 30, "a plan")
        assert plan["job"] == job and plan["stride"] == 1 and plan["period"] == 0.035
        velocity = plan["axes"]["trolley"]["velocity"]
        assert 0 < len(velocity) <= views.MAX_PLAN_POINTS and velocity[-1] == 0.0
        # the planned velocity integrates to the distance
        assert sum(velocity) * plan["period"] == pytest.approx(1.0, abs=1e-6)
        assert max(velocity) <= 0.339 + 1e-9
        live = daemon.request("telemetry")["axes"]["trolley"]
        assert live["command"] is not None
        daemon.request("cancel")
        daemon.wait_terminal(job)
    finally:
        daemon.close()


def test_a_long_plan_is_thinned_and_a_big_cycle_log_refused(monkeypatch):
    axis = SimpleNamespace(name="trolley", start=1.0, target=2.0,
                           setpoints=np.linspace(0.0, 1.0, 5001))
    prepared = SimpleNamespace(axes=(axis,), ticks=5001, period=0.035, planned_duration=175.0)
    plan = views.plan("000003", SimpleNamespace(prepared=prepared, plan_start=12.5))
    assert plan["start_t"] == 12.5 and plan["duration"] == 175.0
    velocity = plan["axes"]["trolley"]["velocity"]
    assert plan["stride"] == 3 and len(velocity) == 1667 <= views.MAX_PLAN_POINTS
    assert velocity[1] == axis.setpoints[3]
    totals = Totals()
    record = SimpleNamespace(axes=("trolley",))
    totals.last_result = ("000003", SimpleNamespace(runs=(("", record),), record=record))
    monkeypatch.setattr(views, "cycle_log_text", lambda runs, axes: "x" * 20_000_000)
    refused = views.cycle_log(totals, {"job": "000003"})
    assert not refused["ok"] and "more than one reply carries" in refused["error"]


def test_a_job_of_steps_plans_each_step_at_its_start_and_logs_every_run(crane_config):
    job = parse_job_text("steps: [{axis: trolley, distance: 2.0}, {dwell: 1.0}, "
                         "{axis: trolley, target: 0.0}]", crane_config, "tb.yaml")
    reports = []
    with open_drives(crane_config) as drives:
        result = run_job(job, crane_config, drives, speed="fast", progress=reports.append)
    plans = {p.plan_start: views.plan("000001", p) for p in reports if p.prepared is not None}
    first, *later = sorted(plans)
    assert first == 0.0 and later and all(start > result.steps[0]["duration"]
                                          for start in later)
    home = plans[later[-1]]["axes"]["trolley"]
    assert home["start"] == pytest.approx(2.0, abs=1e-5) and home["target"] == 0.0
    totals = Totals()
    totals.last_result = ("000001", result)
    rows = list(csv.DictReader(io.StringIO(views.cycle_log(totals, {})["csv"])))
    # every run logged, a run's final feedback once: it is the next run's first sample
    assert len(rows) == result.timing["cycles"] - (len(result.runs) - 1)
    assert [r["step"] for r in rows[::len(rows) - 1]] == ["1", "3"]
    assert sorted({r["step"] for r in rows}) == ["1", "2", "3"]
