"""The daemon's state: each change journalled as a restart replays it, a job filed before its
end is journalled, and only positions that are known."""

from __future__ import annotations

import os
import threading
from pathlib import Path

import pytest
from daemon_support import journalled, queued_file

from cfstream.streamer.daemon.journal import Journal, read_records, replay
from cfstream.streamer.daemon.state import DaemonState, progress_positions, result_positions
from cfstream.streamer.loop.runner import AxisState, Progress


def test_unknown_positions_never_reach_the_journal(tmp_path):
    """A tick without feedback leaves NaN in a progress report, and an axis that never
    reported leaves None in a result: the daemon keeps the last known position instead of
    writing them (strict JSON refuses NaN, and the supervisor must not fail on it)."""
    progress = Progress(fraction=0.5, t=1.0, duration=2.0, axes={
        "trolley": AxisState(float("nan"), 0.3, None), "bridge": AxisState(1.5, 0.0, None)})
    summary = {"axes": {"trolley": {"position": None}, "bridge": {"position": 2.0}}}
    positions = {"trolley": 3.0}
    positions.update(progress_positions(progress))
    positions.update(result_positions(summary))
    assert positions == {"trolley": 3.0, "bridge": 2.0}
    with Journal(str(tmp_path / "journal.jsonl")) as journal:
        with pytest.raises(ValueError):  # why the guard matters: strict JSON refuses NaN
            journal.append("progress", job="000001", positions={"trolley": float("nan")})
        journal.append("progress", job="000001", positions=positions)
    assert read_records(str(tmp_path / "journal.jsonl"))[0][-1]["positions"] == positions


def test_each_change_is_journalled_as_replay_reads_it_back(state):
    """The records each operation writes (the journal format a restart replays)."""
    item = state.accept(queued_file(state, "a.yaml"), via="socket")
    state.positions_restored = True
    assert state.may_start_next()
    assert state.start_next() is item and state.current is item and not state.queue
    assert state.positions_restored is False  # measured from here on
    state.positions["trolley"] = 0.5
    state.checkpoint(Progress(fraction=0.25, t=1.0, duration=4.0,
                              axes={"trolley": AxisState(0.75, 0.1, None)}))
    assert state.end_current() is item and state.current is None
    state.terminal("tripped", item.job_id, item.name, item.path, "overspeed",
                   {"duration": 1.5, "max_deflection": float("nan")})
    state.hold("tripped: overspeed")
    assert journalled(state) == [
        {"event": "accepted", "job": "000001", "name": "a.yaml",
         "file": "queue/000001-a.yaml", "via": "socket"},
        {"event": "started", "job": "000001", "name": "a.yaml", "positions": {}},
        {"event": "progress", "job": "000001", "fraction": 0.25,
         "positions": {"trolley": 0.75}},
        {"event": "tripped", "job": "000001", "name": "a.yaml",
         "positions": {"trolley": 0.75}, "reason": "overspeed", "duration": 1.5,
         "max_deflection": None},
        {"event": "held", "reason": "tripped: overspeed"}]
    assert list(state.last_results) == [read_records(state.journal.path)[0][3]]
    replayed = replay(read_records(state.journal.path)[0])
    assert replayed.held == state.held and replayed.positions == state.positions
    assert replayed.next_id == state.next_id == 2 and replayed.unfinished() == []
    state.release()
    assert state.held is None and journalled(state)[-1] == {"event": "released"}


def test_a_job_is_filed_before_its_end_is_journalled(state, monkeypatch):
    """A crash between the two finds the end in the files (recovery relies on it)."""
    item = state.accept(queued_file(state), via="spool")
    filed_at_append = []
    append = state.journal.append

    def append_seeing_the_files(event, **fields):
        filed_at_append.append(sorted(os.listdir(state.spool.failed)))
        return append(event, **fields)

    monkeypatch.setattr(state.journal, "append", append_seeing_the_files)
    state.terminal("cancelled", item.job_id, item.name, item.path, "by request")
    assert filed_at_append == [["000001-job.yaml", "000001-job.yaml.error"]]
    note = Path(state.spool.failed, "000001-job.yaml.error")
    assert note.read_text() == "cancelled: by request\n"


def test_an_end_that_cannot_be_filed_is_journalled_all_the_same(state, monkeypatch, caplog):
    item = state.accept(queued_file(state), via="spool")

    def refuse(path, **options):
        raise PermissionError(13, "Permission denied", path)

    monkeypatch.setattr(state.spool, "finish", refuse)
    state.reject(item.job_id, item.name, item.path, "invalid")
    assert journalled(state)[-1]["event"] == "rejected"
    assert os.path.exists(item.path)  # left where it is
    assert "cannot file queue/000001-job.yaml into failed/" in caplog.text


def test_the_next_job_starts_only_when_nothing_runs_holds_or_stops(state):
    assert not state.may_start_next()  # nothing queued
    state.accept(queued_file(state), via="spool")
    assert state.may_start_next()
    state.held = "tripped"
    assert not state.may_start_next()
    state.held, state.stopping = None, True
    assert not state.may_start_next()
    state.stopping = False
    state.start_next()
    state.accept(queued_file(state), via="spool")
    assert not state.may_start_next()  # one runs


def test_cancelling_the_running_job_tells_the_motion_thread_and_keeps_the_reason(state):
    cancel = threading.Event()  # the motion thread's
    state = DaemonState(state.journal, state.spool, cancel)
    state.cancel_current("stopped by request")
    assert cancel.is_set() and state.cancel_reason == "stopped by request"
    state.accept(queued_file(state), via="spool")
    state.start_next()
    assert state.cancel_reason is None  # each job starts without one


def test_the_phase_status_shows(state):
    assert state.phase() == "idle"
    state.held = "stopped by request"
    assert state.phase() == "held"
    state.accept(queued_file(state), via="spool")
    state.held = None
    state.start_next()
    assert state.phase() == "running"
    state.stopping = True
    assert state.phase() == "stopping"
