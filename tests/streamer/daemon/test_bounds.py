"""Bounded resources (issue 19, B5 and B6): the queue has a limit, failed/ is pruned, and a
flood of idle control connections neither locks out `cfstream stop` nor floods the log."""

from __future__ import annotations

import os
import resource
import socket
import statistics
import time
from pathlib import Path

import pytest
import yaml
from daemon_support import REPO, SHORT_JOB, journalled, queued_file, requests_on

from cfstream.errors import ConfigError
from cfstream.streamer.config import DaemonLimits, parse_config
from cfstream.streamer.daemon.connections import ClosedLog, Connections
from cfstream.streamer.daemon.intake import Intake

JOB = SHORT_JOB.format(distance=0.1)


def _submit(requests, name="job.yaml"):
    return requests.handle({"op": "submit", "text": JOB, "name": name})


def test_a_submit_beyond_the_queue_limit_is_refused_naming_it(state):
    state.limits = DaemonLimits(queue_limit=2)
    requests = requests_on(state)
    assert _submit(requests)["ok"] and _submit(requests)["ok"]
    refused = _submit(requests)
    assert refused["ok"] is False and "daemon.queue_limit" in refused["error"], refused
    assert "2 jobs" in refused["error"] and "\n" not in refused["error"]
    assert len(state.queue) == 2 and len(os.listdir(state.spool.queue)) == 2
    assert os.listdir(state.spool.failed) == []  # a refusal files nothing
    state.current = state.queue.pop(0)  # the running job counts as well
    assert _submit(requests)["ok"] is False


def test_files_in_incoming_wait_while_the_queue_is_full(state, caplog):
    state.limits = DaemonLimits(queue_limit=1)
    machine = type("M", (), {"config": parse_config(_config_tree(), "c")})()
    intake = Intake(state, machine)
    intake.validate = lambda path, text=None: queued_file(state).job  # type: ignore[method-assign]
    for name in ("a.yaml", "b.yaml"):
        Path(state.spool.incoming, name).write_text(JOB)
        time.sleep(0.01)  # arrival order is the change time
    intake.admit_arrivals()
    intake.admit_arrivals()
    assert len(state.queue) == 1
    assert os.listdir(state.spool.incoming) == ["b.yaml"]
    assert sum("queue full" in r.message for r in caplog.records) == 1


def test_failed_keeps_the_newest_jobs_only(state):
    state.limits = DaemonLimits(failed_keep=3)
    for _ in range(5):
        item = queued_file(state)
        state.reject(item.job_id, item.name, item.path, "invalid")
    names = sorted(os.listdir(state.spool.failed))
    assert {name.partition("-")[0] for name in names} == {"000003", "000004", "000005"}
    assert len(names) == 6  # each job with its .error
    assert [r["event"] for r in journalled(state)] == ["rejected"] * 5


def _config_tree(**daemon):
    tree = yaml.safe_load((REPO / "config.yaml").read_text())
    if daemon:
        tree["daemon"] = daemon
    return tree


@pytest.mark.parametrize(("daemon", "key"), [
    ({"queue_limit": 0}, "daemon.queue_limit"),
    ({"failed_keep": -1}, "daemon.failed_keep"),
    ({"request_timeout": 0}, "daemon.request_timeout"),
    ({"connections": 8, "connections_per_user": 9}, "daemon.connections_per_user"),
    ({"queue_limt": 5}, "daemon.queue_limt"),
])
def test_the_daemon_bounds_are_checked_at_load(daemon, key):
    with pytest.raises(ConfigError) as refused:
        parse_config(_config_tree(**daemon), "c.yaml")
    assert refused.value.key == key


def test_the_default_bounds():
    limits = parse_config(_config_tree(), "c.yaml").daemon
    assert limits == DaemonLimits()
    assert 100 <= limits.queue_limit < 1000


class _Conn:
    def __init__(self, uid, deadline):
        self.uid, self.deadline = uid, deadline


def test_the_book_finds_a_users_oldest_the_busiest_user_and_the_due():
    book = Connections()
    conns = [_Conn(uid, deadline) for uid, deadline in
             [(1, 5.0), (2, 1.0), (1, 2.0), (1, 9.0), (3, 0.5)]]
    for conn in conns:
        book.add(conn)
    assert book.held_by(1) == 3 and book.total == 5
    assert book.oldest(1) is conns[0] and book.oldest() is conns[0]  # uid 1 holds most
    assert book.oldest(2) is conns[1] and book.oldest(7) is None
    book.remove(conns[1])
    assert book.due(3.0) == [conns[4], conns[2]]  # in deadline order; removed ones skipped
    conns[0].deadline = 20.0
    book.reschedule(conns[0])
    assert book.due(10.0) == [conns[3]]
    assert book.due(30.0) == [conns[0]]


def test_closed_connections_are_counted_not_logged_one_line_each(caplog):
    closed = ClosedLog(period_s=60)
    for n in range(500):
        closed.note("closed idle", n % 2, "closed a connection")
    closed.flush()  # the period is not over: nothing more yet
    assert len(caplog.records) == 1
    closed.flush(time.monotonic() + 61)
    assert len(caplog.records) == 2
    assert "500 closed idle (uid 0: 250, uid 1: 250)" in caplog.records[-1].message


def _raise_open_files(needed: int) -> None:
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    if soft < needed:
        if hard != resource.RLIM_INFINITY and hard < needed:
            pytest.skip(f"needs {needed} open files, the hard limit is {hard}")
        resource.setrlimit(resource.RLIMIT_NOFILE, (needed, hard))


def test_stop_is_answered_at_once_with_1000_idle_connections_open(daemons):
    """B6: with 300 idle connections `cfstream stop` failed after 10.3 s; with 32, each
    request took 5 s. Here 1 000 are opened (the daemon holds at most its limits, and
    closes the oldest beyond), and stop is answered at once, three times; the log gets a few lines,
    not one per connection. The 1 s target is measured by bench/flood_control.py; the bound
    here leaves room for a loaded machine."""
    _raise_open_files(1200)
    daemon = daemons().start()
    path = str(daemon.state_dir / "control.sock")
    idle = []
    try:
        for _ in range(1000):
            conn = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            idle.append(conn)
            conn.connect(path)  # blocking: waits while the backlog is full
        latencies = []
        for _ in range(3):
            started = time.monotonic()
            assert daemon.request("stop")["ok"]
            latencies.append(time.monotonic() - started)
        assert max(latencies) < 2.0, latencies
        assert statistics.median(latencies) < 1.0, latencies
    finally:
        for conn in idle:
            conn.close()
    assert daemon.request("status")["ok"]
    control_lines = [line for line in daemon.log().splitlines() if "control:" in line]
    assert 1 <= len(control_lines) <= 4, control_lines
