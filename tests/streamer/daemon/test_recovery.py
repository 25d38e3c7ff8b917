"""Start-up recovery after a kill -9: the restart reports what happened, not a guess.

A move killed midway is aborted, never resumed, and holds the queue. A job is filed into
``done/`` or ``failed/`` before its end is journalled: the daemon here kills itself (SIGKILL)
right between the two, or in the middle of the filing, and the next daemon on the same state
directory must journal the end the files record: the job is not reported ``aborted`` (or its
file ``missing``), its note is not overwritten, the queue goes on or holds as that end says,
and no job id is given twice.
"""

from __future__ import annotations

import json
import signal
import time

import pytest
from daemon_support import REPO, SHORT_JOB, DaemonProcess

from cfstream.streamer.daemon.control import DaemonUnreachable
from cfstream.streamer.daemon.journal import read_records
from cfstream.streamer.daemon.spool import Spool

#: the daemon kills itself instead of journalling its first EVENT record
KILLED_AT_EVENT = '''
import os, signal
import cfstream.streamer.daemon.journal
_append = cfstream.streamer.daemon.journal.Journal.append
def _append_or_die(self, event, **fields):
    if event == EVENT:
        os.kill(os.getpid(), signal.SIGKILL)
    return _append(self, event, **fields)
cfstream.streamer.daemon.journal.Journal.append = _append_or_die
'''

#: the daemon kills itself when it moves a job file into done/ or failed/ (its note or result
#: already written beside where it goes)
KILLED_WHILE_FILING = '''
import os, signal
import cfstream.streamer.daemon.spool
_move = cfstream.streamer.daemon.spool.Spool._move
def _move_or_die(self, path, directory, name):
    if directory in (self.done, self.failed):
        os.kill(os.getpid(), signal.SIGKILL)
    return _move(self, path, directory, name)
cfstream.streamer.daemon.spool.Spool._move = _move_or_die
'''


def _killed_at(event: str) -> str:
    return KILLED_AT_EVENT.replace("EVENT", repr(event))


def _killed(daemon: DaemonProcess) -> None:
    assert daemon.wait_exit() == -9, daemon.log()
    daemon.notify.close()


def _queued(daemon: DaemonProcess, *names: str, distance: float) -> list[str]:
    """Jobs ``names`` queued before the first starts (the queue held meanwhile)."""
    daemon.request("stop")
    jobs = [daemon.submit(SHORT_JOB.format(distance=distance), name)["job"] for name in names]
    assert daemon.request("resume")["released"] is True
    return jobs


def _listing(daemon: DaemonProcess, directory: str) -> list[str]:
    return sorted(p.name for p in (daemon.state_dir / directory).iterdir())


def test_sigkill_mid_move_then_restart_aborts_and_resumes_nothing(daemons):
    first = daemons(speed="realtime").start()
    moving = first.submit(SHORT_JOB.format(distance=0.3), "moving.yaml")["job"]
    waiting = first.submit(SHORT_JOB.format(distance=0.1), "waiting.yaml")["job"]
    checkpoint = first.wait_event(moving, "progress", timeout=10)
    time.sleep(0.2)
    first.signal(signal.SIGKILL)
    first.wait_exit()
    last_known = [r for r in first.journal() if "positions" in r][-1]["positions"]
    assert last_known["trolley"] >= checkpoint["positions"]["trolley"] > 0.0

    second = daemons(speed="fast").start()
    aborted = second.wait_terminal(moving)
    assert aborted["event"] == "aborted" and "not resumed" in aborted["reason"]
    status = second.request("status")
    assert status["state"] == "held" and "aborted" in status["held"]
    assert status["positions"] == pytest.approx(last_known)
    assert status["positions_restored"] is True
    assert [q["job"] for q in status["queue"]] == [waiting]
    assert "aborted" in (second.state_dir / "failed" / f"{moving}-moving.yaml.error").read_text()
    time.sleep(0.3)  # nothing starts by itself
    assert second.events_of(waiting) == ["accepted"]
    assert second.events_of(moving) == ["accepted", "started",
                                        *["progress"] * (len(second.events_of(moving)) - 3),
                                        "aborted"]
    assert any(s.startswith("aborted: job") for s in second.notify.statuses())

    assert second.request("resume")["released"] is True
    done = second.wait_terminal(waiting)
    assert done["event"] == "done"
    started = next(r for r in second.journal()
                   if r.get("job") == waiting and r["event"] == "started")
    assert started["positions"] == pytest.approx(last_known)  # continued from where it was
    assert done["positions"]["trolley"] == pytest.approx(last_known["trolley"] + 0.1, abs=1e-3)


@pytest.mark.parametrize("patch", [_killed_at("done"), KILLED_WHILE_FILING],
                         ids=["before-journal", "while-filing"])
def test_a_job_killed_after_it_ended_done_is_done_and_the_queue_goes_on(daemons, patch):
    first = daemons(patch=patch).start()
    ended, waiting = _queued(first, "ended.yaml", "waiting.yaml", distance=0.1)
    _killed(first)
    assert first.events_of(ended)[-1] in ("started", "progress")  # its end not journalled
    assert first.events_of(waiting) == ["accepted"]

    second = daemons().start()
    end = second.wait_terminal(ended)
    assert end["event"] == "done", end  # was: aborted, and the queue held
    result = json.loads((second.state_dir / "done" / f"{ended}-ended.yaml.result.json"
                         ).read_text())
    assert result["status"] == "done"
    assert end["positions"]["trolley"] == result["axes"]["trolley"]["position"]
    assert end["duration"] == result["duration"]
    assert second.wait_terminal(waiting)["event"] == "done"  # no resume needed
    started = next(r for r in second.journal()
                   if r.get("job") == waiting and r["event"] == "started")
    assert started["positions"]["trolley"] == pytest.approx(
        result["axes"]["trolley"]["position"], abs=1e-9)  # restored from the result
    assert _listing(second, "done") == [f"{ended}-ended.yaml", f"{ended}-ended.yaml.result.json",
                                        f"{waiting}-waiting.yaml",
                                        f"{waiting}-waiting.yaml.result.json"]
    assert _listing(second, "failed") == [] and _listing(second, "queue") == []
    assert second.request("status")["held"] is None


@pytest.mark.parametrize("patch", [_killed_at("tripped"), KILLED_WHILE_FILING],
                         ids=["before-journal", "while-filing"])
def test_a_job_killed_after_it_tripped_is_tripped_and_holds_the_queue(daemons, patch):
    lagging = (REPO / "config.yaml").read_text().replace("lag: 0.0 ", "lag: 1.0 ")
    first = daemons(patch=patch, config_text=lagging).start()
    tripping, waiting = _queued(first, "tripping.yaml", "waiting.yaml", distance=0.3)
    _killed(first)
    note = first.state_dir / "failed" / f"{tripping}-tripping.yaml.error"
    assert note.read_text().startswith("tripped: ")  # filed before the kill

    second = daemons().start()
    end = second.wait_terminal(tripping)
    assert end["event"] == "tripped" and "following" in end["reason"], end  # was: aborted
    assert note.read_text() == f"tripped: {end['reason']}\n"  # was overwritten: aborted
    status = second.request("status")
    assert status["held"] == f"tripped: {end['reason']} (job {tripping} tripping)"
    assert [q["job"] for q in status["queue"]] == [waiting]
    assert second.events_of(waiting) == ["accepted"]
    assert (second.state_dir / "failed" / f"{tripping}-tripping.yaml").exists()


def test_a_job_killed_after_it_was_dropped_from_the_queue_keeps_its_reason(daemons):
    first = daemons(patch=_killed_at("cancelled")).start()
    first.request("stop")  # held: the job stays queued until it is dropped
    dropped = first.submit(SHORT_JOB.format(distance=0.1), "dropped.yaml")["job"]
    with pytest.raises(DaemonUnreachable):  # it died handling the request: no reply
        first.request("cancel", job=dropped)
    _killed(first)

    second = daemons().start()
    end = second.wait_terminal(dropped)
    assert end["event"] == "cancelled", end  # was: failed, "its spool file is missing"
    assert end["reason"] == "dropped from the queue by request"
    assert (second.state_dir / "failed" / f"{dropped}-dropped.yaml.error").read_text() == (
        "cancelled: dropped from the queue by request\n")
    assert second.request("status")["held"] == "stopped by request"


def test_an_arrival_killed_after_it_was_rejected_is_journalled_and_its_id_not_reused(
        daemons):
    first = daemons(patch=_killed_at("rejected")).start()
    first.drop("typo.yaml", "axis: trolley\ndistanse: 1\n")
    _killed(first)
    assert first.events_of("000001") == []  # no record at all: it was refused on arrival
    filed = first.state_dir / "failed" / "000001-typo.yaml"
    assert filed.exists()

    second = daemons().start()
    end = second.wait_terminal("000001")
    assert end["event"] == "rejected" and "distanse" in end["reason"], end  # was: lost
    assert (filed.parent / f"{filed.name}.error").read_text() == f"rejected: {end['reason']}\n"
    again = second.submit("axis: trolley\ndistanse: 1\n", "typo.yaml")
    assert again["ok"] is False and "job 000002 rejected" in again["error"], again  # not 000001
    assert [r["job"] for r in second.request("status")["last_results"]] == ["000001", "000002"]
    assert filed.exists() and (filed.parent / f"{filed.name}.error").read_text() == (
        f"rejected: {end['reason']}\n")  # not replaced by the next job of that name


def test_a_move_cancelled_then_killed_before_the_hold_is_journalled_still_holds(daemons):
    """The end is journalled, then ``held``: a kill between them let the next job run by
    itself after the restart, with nobody having looked at the machine."""
    first = daemons(patch=_killed_at("held"), speed="realtime").start()
    moving = first.submit(SHORT_JOB.format(distance=0.3), "moving.yaml")["job"]
    waiting = first.submit(SHORT_JOB.format(distance=0.1), "waiting.yaml")["job"]
    first.wait_event(moving, "progress", timeout=10)
    first.request("cancel")
    _killed(first)
    assert [r["event"] for r in first.journal()][-1] == "cancelled"

    second = daemons().start()
    status = second.request("status")
    assert status["held"] == "cancelled: cancelled by request (job 000001 moving)", status
    assert [q["job"] for q in status["queue"]] == [waiting]
    assert second.events_of(waiting) == ["accepted"]  # was: started and done
    assert second.request("resume")["released"] is True
    assert second.wait_terminal(waiting)["event"] == "done"


def _stale_setup(state, stale_end: str) -> None:
    """A journal that has seen ids up to 000011 (older ones compacted away), the note or
    result of an old 000001-again.yaml still filed, and that job's file moved back into
    queue/ by hand to run it again."""
    state.mkdir(parents=True)
    (state / "journal.jsonl").write_text("".join(json.dumps(
        {"ts": "2026-01-01T00:00:00.000Z", "job": "000011", "name": "j", **r}) + "\n" for r in (
            {"event": "accepted", "file": "queue/000011-j.yaml"}, {"event": "done"})))
    for directory in ("done", "failed", "queue"):
        (state / directory).mkdir()
    if stale_end == "done":
        (state / "done" / "000001-again.yaml.result.json").write_text(json.dumps(
            {"status": "done", "axes": {"trolley": {"position": 9.0}}}))
    else:
        (state / "failed" / "000001-again.yaml.error").write_text("rejected: a typo\n")
    (state / "queue" / "000001-again.yaml").write_text(SHORT_JOB.format(distance=0.3))


@pytest.mark.parametrize("stale_end", ["done", "rejected"])
def test_an_old_id_in_queue_gets_a_new_one_so_an_interrupted_move_is_aborted_not_the_old_end(
        daemons, tmp_path, stale_end):
    """What is filed under an old <id>-<name> is not a re-run's: the re-run gets a new id, and
    a kill mid-move is reported aborted, holding the queue (was: the old end, unheld)."""
    _stale_setup(tmp_path / "state", stale_end)
    first = daemons(patch=_killed_at("progress"), speed="realtime").start()
    _killed(first)  # mid-move: at its first progress record
    assert [r["job"] for r in first.journal() if r["event"] == "started"] == ["000012"]

    second = daemons().start()
    end = second.wait_terminal("000012")
    assert end["event"] == "aborted", end
    status = second.request("status")
    assert status["held"] is not None and status["held"].startswith("aborted: job 000012")
    assert status["positions"].get("trolley") != 9.0  # not the old result's
    assert second.events_of("000001") == []  # the old job is not journalled again
    assert (tmp_path / "state" / "failed" / "000012-000001-again.yaml").exists()


@pytest.mark.parametrize("note", ["done: by hand", "tripped", "Tripped: odd case"])
def test_a_note_the_daemon_never_writes_tells_nothing(tmp_path, note):
    spool = Spool(str(tmp_path))
    (tmp_path / "failed" / "000001-j.yaml.error").write_text(note + "\n")
    assert spool.filed_end(str(tmp_path / "queue" / "000001-j.yaml"), "000001") is None


def test_names_with_other_digits_and_odd_results_do_not_stop_the_start(daemons, tmp_path):
    """'²' is a digit to str.isdigit but not to int(); a result not shaped as the runner
    writes it gives no positions instead of an exception."""
    state = tmp_path / "state"
    state.mkdir()
    for directory in ("done", "failed", "queue"):
        (state / directory).mkdir()
    (state / "done" / "²-notes.txt").write_text("x")
    (state / "journal.jsonl").write_text("".join(json.dumps(
        {"ts": "2026-01-01T00:00:00.000Z", "job": "000001", "name": "odd", **r}) + "\n" for r in (
            {"event": "accepted", "file": "queue/000001-odd.yaml"}, {"event": "started"})))
    (state / "done" / "000001-odd.yaml.result.json").write_text(
        json.dumps({"status": "done", "axes": {"trolley": 5}}))
    daemon = daemons().start()
    assert daemon.wait_terminal("000001")["event"] == "done"
    assert daemon.submit(SHORT_JOB.format(distance=0.1))["job"] == "000002"


#: the daemon kills itself as it writes a failed job's result (its note already written)
KILLED_BEFORE_A_FAILED_RESULT = '''
import os, signal
import cfstream.streamer.daemon.spool
_write = cfstream.streamer.daemon.spool.write_atomically
def _write_or_die(path, data, *args, **kwargs):
    if path.endswith(".result.json") and os.sep + "failed" + os.sep in path:
        os.kill(os.getpid(), signal.SIGKILL)
    return _write(path, data, *args, **kwargs)
cfstream.streamer.daemon.spool.write_atomically = _write_or_die
'''


def test_a_trip_killed_between_its_note_and_its_result_is_still_a_trip(daemons):
    """The note comes first, so the end is known (the result is what the kill loses)."""
    lagging = (REPO / "config.yaml").read_text().replace("lag: 0.0 ", "lag: 1.0 ")
    first = daemons(patch=KILLED_BEFORE_A_FAILED_RESULT, config_text=lagging).start()
    tripping = first.submit(SHORT_JOB.format(distance=0.3), "tripping.yaml")["job"]
    _killed(first)

    second = daemons().start()
    end = second.wait_terminal(tripping)
    assert end["event"] == "tripped" and "following" in end["reason"], end
    assert second.request("status")["held"].startswith("tripped: ")


def _spool(state):
    state.mkdir(parents=True, exist_ok=True)
    for directory in ("done", "failed", "queue"):
        (state / directory).mkdir(exist_ok=True)
    return state


def test_files_the_journal_never_recorded_end_as_filed_or_keep_their_ids(daemons, tmp_path):
    """No journal yet: a job queued just before a kill keeps its id and runs; one killed
    while its rejection was filed (the note written, the file still in queue/) is journalled
    rejected under its own id; only rejections are journalled from failed/ (a trip note
    there, with nothing that started it, tells nothing)."""
    state = _spool(tmp_path / "state")
    (state / "queue" / "000001-ok.yaml").write_text(SHORT_JOB.format(distance=0.1))
    (state / "queue" / "000002-typo.yaml").write_text("axis: trolley\ndistanse: 1\n")
    (state / "failed" / "000002-typo.yaml.error").write_text("rejected: distanse: unknown\n")
    (state / "failed" / "000003-x.yaml").write_text(SHORT_JOB.format(distance=0.1))
    (state / "failed" / "000003-x.yaml.error").write_text("tripped: by hand\n")
    daemon = daemons().start()
    assert daemon.wait_terminal("000001")["event"] == "done"
    assert daemon.events_of("000002") == ["rejected"]
    assert (state / "failed" / "000002-typo.yaml").exists()
    assert daemon.events_of("000003") == []
    assert daemon.submit(SHORT_JOB.format(distance=0.1))["job"] == "000004"
    assert sorted(p.name for p in (state / "failed").iterdir()) == [
        "000002-typo.yaml", "000002-typo.yaml.error", "000003-x.yaml", "000003-x.yaml.error"]


def test_a_started_job_filed_rejected_is_rejected_and_an_odd_result_gives_no_positions(
        daemons, tmp_path):
    state = _spool(tmp_path / "state")
    (state / "journal.jsonl").write_text("".join(json.dumps(
        {"ts": "2026-01-01T00:00:00.000Z", **r}) + "\n" for r in (
            {"event": "accepted", "job": "000001", "name": "j", "file": "queue/000001-j.yaml"},
            {"event": "started", "job": "000001", "name": "j"},
            {"event": "accepted", "job": "000002", "name": "k", "file": "queue/000002-k.yaml"},
            {"event": "started", "job": "000002", "name": "k"})))
    (state / "failed" / "000001-j.yaml").write_text("axis: trolley\n")
    (state / "failed" / "000001-j.yaml.error").write_text(
        "rejected: refused before motion: target: beyond the travel\n")
    (state / "done" / "000002-k.yaml").write_text(SHORT_JOB.format(distance=0.1))
    (state / "done" / "000002-k.yaml.result.json").write_text(
        json.dumps({"status": "done", "axes": 5}))
    daemon = daemons().start()
    assert daemon.wait_terminal("000001")["event"] == "rejected"
    assert daemon.wait_terminal("000002")["event"] == "done"
    assert daemon.request("status")["held"] is None  # nothing moved that needs looking at


def test_the_journal_survives_a_torn_last_line(tmp_path):
    state = tmp_path / "state"
    state.mkdir()
    journal = state / "journal.jsonl"
    journal.write_bytes(b'{"ts":"x","event":"accepted","job":"000001","name":"a",'
                        b'"file":"queue/000001-a.yaml"}\n{"ts":"x","event":"sta')
    daemon = DaemonProcess(tmp_path).start()
    try:
        assert "incomplete" in daemon.log()
        job = daemon.submit(SHORT_JOB.format(distance=0.1))["job"]
        assert job == "000002"
        assert daemon.wait_terminal(job)["event"] == "done"
        records, skipped = read_records(str(journal))
        assert skipped == 1
        assert daemon.events_of("000001") == ["accepted", "failed"]  # its file is gone
        assert journal.read_bytes().count(b"\n") == len(records) + skipped
    finally:
        daemon.close()
