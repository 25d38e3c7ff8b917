"""The daemon's intake: jobs from the spool and the socket, nothing lost, odd input refused."""

from __future__ import annotations

import json
import os
import time
from types import SimpleNamespace

import pytest
from daemon_support import (
    SHORT_JOB,
    DaemonProcess,
    journalled,
    queued_file,
    raw_exchange,
    wait_until,
)

from cfstream.streamer.cli.main import main
from cfstream.streamer.config import load_config
from cfstream.streamer.daemon.intake import Intake
from cfstream.streamer.daemon.journal import TERMINAL_EVENTS
from cfstream.streamer.daemon.protocol import MAX_REQUEST_BYTES


@pytest.fixture
def daemon(tmp_path):
    running = DaemonProcess(tmp_path).start()
    yield running
    running.close()


def test_jobs_from_the_spool_and_the_socket_reach_done(daemon, capsys):
    daemon.drop("spooled.yaml", SHORT_JOB.format(distance=0.2))
    daemon.wait_event("000001", "accepted")  # incoming/ is scanned every 0.2 s: a submit
    # meanwhile, served in the pass of the loop it arrives in, would come first
    job_file = daemon.root / "socketed.yaml"
    job_file.write_text("name: socketed\n" + SHORT_JOB.format(distance=-0.1))
    assert main(["submit", str(job_file), "--state-dir", str(daemon.state_dir)]) == 0
    assert "accepted" in capsys.readouterr().out
    wait_until(lambda: len([r for r in daemon.journal() if r["event"] == "done"]) == 2, 20)
    done = sorted(p.name for p in (daemon.state_dir / "done").iterdir())
    assert done == ["000001-spooled.yaml", "000001-spooled.yaml.result.json",
                    "000002-socketed.yaml", "000002-socketed.yaml.result.json"]
    result = json.loads((daemon.state_dir / "done" / done[1]).read_text())
    assert result["status"] == "done" and abs(result["final_position_error"]) < 1e-3
    assert main(["status", "--json", "--state-dir", str(daemon.state_dir)]) == 0
    status = json.loads(capsys.readouterr().out)
    assert status["state"] == "idle" and status["queue"] == []
    assert status["positions"]["trolley"] == pytest.approx(0.1, abs=2e-3)
    assert [r["event"] for r in status["last_results"]] == ["done", "done"]
    assert main(["status", "--state-dir", str(daemon.state_dir)]) == 0
    table = capsys.readouterr().out
    assert "state      idle" in table and "000002 socketed done" in table


def test_malformed_jobs_and_requests_are_refused_and_harm_nothing(daemon, capsys):
    daemon.drop("typo.yaml", "axis: trolley\ndistanse: 1.0\n")
    end = daemon.wait_terminal("000001")
    assert end["event"] == "rejected" and "distanse" in end["reason"]
    error = (daemon.state_dir / "failed" / "000001-typo.yaml.error").read_text()
    assert error.startswith("rejected: ") and "distanse" in error
    assert daemon.events_of("000001") == ["rejected"]  # never accepted, never started

    bad = daemon.root / "fast.yaml"
    bad.write_text("axis: trolley\ndistance: 3.0\nvelocity_limit: 9.0\n")
    assert main(["submit", str(bad), "--state-dir", str(daemon.state_dir)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "rejected" in err
    assert daemon.events_of("000002") == ["rejected"]
    assert (daemon.state_dir / "failed" / "000002-fast.yaml.error").exists()
    assert not [r for r in daemon.journal() if r["event"] == "started"]

    # malformed or oversized requests on the control socket: refused, nothing harmed
    sock = str(daemon.state_dir / "control.sock")
    assert b"larger than" in raw_exchange(sock, b"{" + b" " * (2 * MAX_REQUEST_BYTES))
    assert b"not JSON" in raw_exchange(sock, b"\x00garbage\n")
    assert b"unknown op" in raw_exchange(sock, b'{"op": "format-disk"}\n')
    assert b"'text'" in raw_exchange(sock, b'{"op": "submit", "text": 42}\n')
    assert b"'job'" in raw_exchange(sock, b'{"op": "cancel", "job": ["x"]}\n')
    job = daemon.submit(SHORT_JOB.format(distance=0.1))["job"]  # and the daemon goes on
    assert daemon.wait_terminal(job)["event"] == "done"
    assert "Traceback" not in daemon.log()


def test_names_up_to_name_max_bytes_are_run_and_filed_shortened(daemon):
    """232-255 byte names crashed the daemon while filing the job (249 and more while
    queueing it): the names it makes (and their temporaries) passed NAME_MAX."""
    names = ["a" * 226 + ".yaml", "b" * 250 + ".yaml", "c" * 251 + ".yml",
             os.fsdecode(b"\xff" * 250 + b".yaml")]  # not UTF-8 either
    for name in names:
        daemon.drop(name, SHORT_JOB.format(distance=0.1))
    for job in ("000001", "000002", "000003", "000004"):
        assert daemon.wait_terminal(job)["event"] == "done"
    done = sorted(os.listdir(os.fsencode(daemon.state_dir / "done")))
    assert len(done) == 8 and max(len(name) for name in done) <= 255
    assert done[0] == b"000001-" + b"a" * 226 + b".yaml"  # a name that fits is kept
    assert done[2] == b"000002-" + b"b" * 225 + b"~.yaml"
    assert done[4] == b"000003-" + b"c" * 226 + b"~.yml"
    assert done[6] == b"000004-" + b"\xff" * 225 + b"~.yaml"
    assert daemon.request("status")["state"] == "idle"
    assert "Traceback" not in daemon.log()


def test_200_jobs_at_once_each_reach_exactly_one_terminal_state_in_order(daemon):
    daemon.request("stop")  # hold the queue while they all arrive
    names = []
    for i in range(200):
        name = f"job-{i:03d}.yaml"
        text = (SHORT_JOB.format(distance=0.01 * (1 + i % 3)) if i % 7
                else "axis: trolley\ndistance: 0\n")  # every 7th is invalid
        staging = daemon.root / f".{name}"
        staging.write_text(text)
        os.rename(staging, daemon.state_dir / "incoming" / name)
        names.append(name)
    wait_until(lambda: len(daemon.journal()) >= 201 and not os.listdir(
        daemon.state_dir / "incoming"), 30, "all 200 arrivals recorded")
    assert daemon.request("resume")["released"]
    wait_until(lambda: sum(r["event"] in TERMINAL_EVENTS for r in daemon.journal()) >= 200,
               60, "200 terminal events")
    time.sleep(0.3)
    records = [r for r in daemon.journal() if "job" in r]
    jobs = sorted({r["job"] for r in records})
    assert len(jobs) == 200
    for job in jobs:
        assert sum(r["event"] in TERMINAL_EVENTS for r in records if r["job"] == job) == 1
    first_events = {}
    for r in records:
        first_events.setdefault(r["job"], r)
    assert list(first_events) == jobs  # ids given in arrival order ...
    for job, first in first_events.items():  # ... which is the order they were renamed in
        name = names[int(job) - 1]
        assert first.get("file", "").endswith(name) or first.get("name") == name
    rejected = {r["job"] for r in records if r["event"] == "rejected"}
    assert rejected == {f"{i + 1:06d}" for i in range(0, 200, 7)}
    starts = [r["job"] for r in records if r["event"] == "started"]
    assert starts == [job for job in jobs if job not in rejected]  # run in arrival order
    for job in starts:  # each ended before the next started
        events = [r["event"] for r in records if r["job"] == job]
        assert events[0] == "accepted" and events[-1] == "done"
    order = [r["job"] for r in records if r["event"] in ("started", "done")]
    assert order == [job for job in starts for _ in range(2)]
    assert len(os.listdir(daemon.state_dir / "done")) == 2 * len(starts)
    assert len(os.listdir(daemon.state_dir / "failed")) == 2 * len(rejected)


def test_a_reload_validates_the_queue_again_and_rejects_what_no_longer_fits(
        state, repo_root, tmp_path):
    """Jobs accepted under the old config are validated under the new one (in-process)."""
    machine = SimpleNamespace(config=load_config(repo_root / "config.yaml"))
    intake = Intake(state, machine)
    for name in ("first.yaml", "second.yaml"):
        stored = queued_file(state, name)
        intake.admit(stored.path, name, job_id=stored.job_id)
    before = list(state.queue)
    intake.revalidate_queue()  # the same config: both still fit
    assert [item.job_id for item in state.queue] == ["000001", "000002"]
    assert all(a.job is not b.job for a, b in zip(before, state.queue, strict=True))
    renamed = tmp_path / "renamed.yaml"
    renamed.write_text((repo_root / "config.yaml").read_text().replace(
        "  trolley:\n    limits:", "  bridge:\n    limits:"))
    machine.config = load_config(renamed)
    intake.revalidate_queue()
    assert state.queue == []
    ends = [r for r in journalled(state) if r["event"] == "rejected"]
    assert [r["job"] for r in ends] == ["000001", "000002"]
    assert all(r["reason"].startswith("invalid under the reloaded configuration: ")
               for r in ends)
    assert sorted(os.listdir(state.spool.failed)) == [
        "000001-first.yaml", "000001-first.yaml.error",
        "000002-second.yaml", "000002-second.yaml.error"]
