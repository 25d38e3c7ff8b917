"""The control socket's requests: submit, status, cancel, stop and resume, on a daemon's state
alone (in-process) and through a running daemon."""

from __future__ import annotations

import os
import signal

from daemon_support import (
    SHORT_JOB,
    DaemonProcess,
    journalled,
    queued_file,
    requests_on,
    wait_until,
)

from cfstream.errors import DriveError
from cfstream.streamer.cli.main import main


class _Drive:
    def __init__(self, fails: bool = False) -> None:
        self.fails = fails
        self.enabled = 0

    def enable(self):
        if self.fails:
            raise DriveError("no power stage")
        self.enabled += 1


def test_requests_act_on_the_state_alone_and_unknown_ops_are_refused(state):
    requests = requests_on(state)
    assert requests.handle({"op": "status"}) == {"ok": True, "state": "idle"}
    refused = requests.handle({"op": "launch"})
    assert refused["ok"] is False and refused["key"] == "op" and "submit" in refused["error"]


def test_a_submit_is_queued_or_rejected_and_refused_while_stopping(state):
    requests = requests_on(state)
    reply = requests.handle({"op": "submit", "text": SHORT_JOB.format(distance=0.1),
                             "name": "good.yaml"})
    assert reply == {"ok": True, "job": "000001", "name": "good.yaml", "position": 1,
                     "held": None}
    bad = requests.handle({"op": "submit", "text": "axis: trolley\ndistance: 0\n",
                           "name": "bad.yaml"})
    assert bad["ok"] is False and bad["key"] == "distance" and "000002 rejected" in bad["error"]
    assert [r["event"] for r in journalled(state)] == ["accepted", "rejected"]
    assert os.path.exists(os.path.join(state.spool.failed, "000002-bad.yaml.error"))
    assert requests.handle({"op": "submit", "text": 1})["key"] == "text"
    state.stopping = True
    assert "stopping" in requests.handle({"op": "submit", "text": "x", "name": "x.yaml"})["error"]
    assert state.next_id == 3  # no id given to what was refused before it was stored


def test_cancel_drops_a_queued_job_or_stops_the_running_one(state):
    requests = requests_on(state)
    first, second = (state.accept(queued_file(state, name), via="spool")
                     for name in ("first.yaml", "second.yaml"))
    assert requests.handle({"op": "cancel"})["key"] == "JOB"  # nothing runs
    state.start_next()
    assert requests.handle({"op": "cancel", "job": "second.yaml"})["action"] == "dropped"
    assert state.queue == [] and journalled(state)[-1]["reason"] == (
        "dropped from the queue by request")
    assert requests.handle({"op": "cancel", "job": "nonexistent"})["key"] == "JOB"
    reply = requests.handle({"op": "cancel", "job": first.job_id})
    assert reply["action"] == "stopping" and state.cancel_reason == "cancelled by request"
    assert journalled(state)[-1]["job"] == second.job_id  # the running one ends by itself


def test_stop_holds_the_queue_and_resume_releases_it_once_the_drives_enable(state):
    drive = _Drive()
    requests = requests_on(state, drive)
    assert requests.handle({"op": "resume"}) == {"ok": True, "released": False, "queue": 0}
    assert requests.handle({"op": "stop"}) == {"ok": True, "stopping": None,
                                               "held": "stopped by request"}
    assert journalled(state)[-1] == {"event": "held", "reason": "stopped by request"}
    assert requests.handle({"op": "resume"}) == {"ok": True, "released": True, "queue": 0}
    assert drive.enabled == 1 and state.held is None
    state.hold("tripped: overspeed")
    state.accept(queued_file(state), via="spool")
    state.start_next()  # a job still stopping after its trip
    assert "still stopping" in requests.handle({"op": "resume"})["error"]


def test_a_drive_that_will_not_enable_keeps_the_queue_held(state):
    requests = requests_on(state, _Drive(fails=True))
    state.hold("tripped: overspeed")
    reply = requests.handle({"op": "resume"})
    assert reply["ok"] is False and "no power stage" in reply["error"]
    assert state.held == "tripped: overspeed" and journalled(state)[-1]["event"] == "held"


def test_cancel_stop_and_resume(tmp_path):
    daemon = DaemonProcess(tmp_path, speed="realtime").start()
    try:
        state = ["--state-dir", str(daemon.state_dir)]
        first = daemon.submit(SHORT_JOB.format(distance=0.3), "first.yaml")["job"]
        second = daemon.submit(SHORT_JOB.format(distance=0.3), "second.yaml")["job"]
        third = daemon.submit(SHORT_JOB.format(distance=0.3), "third.yaml")["job"]
        assert main(["cancel", second, *state]) == 0
        assert daemon.wait_terminal(second)["reason"] == "dropped from the queue by request"
        assert main(["cancel", "nonexistent", *state]) == 2
        daemon.wait_event(first, "started")
        assert main(["cancel", *state]) == 0  # the running one
        end = daemon.wait_terminal(first)
        assert end["event"] == "cancelled" and end["reason"] == "cancelled by request"
        wait_until(lambda: daemon.request("status")["state"] == "held", 5)
        assert daemon.events_of(third) == ["accepted"]
        assert main(["resume", *state]) == 0
        daemon.wait_event(third, "started")
        assert main(["stop", *state]) == 0
        assert daemon.wait_terminal(third)["event"] == "cancelled"
        assert daemon.request("status")["state"] == "held"
    finally:
        daemon.close()


def test_status_lists_the_last_results_in_the_order_they_ended_also_after_a_restart(daemons):
    """A rejected job was missing until a restart, which then listed arrival order."""
    daemon = daemons().start()
    daemon.request("stop")
    first = daemon.submit(SHORT_JOB.format(distance=0.1), "first.yaml")["job"]
    second = daemon.submit("axis: trolley\ndistance: 0\n", "second.yaml")
    assert not second["ok"] and "rejected" in second["error"]

    def ends(running):
        return [(r["job"], r["event"]) for r in running.request("status")["last_results"]]

    assert ends(daemon) == [("000002", "rejected")]
    assert daemon.request("resume")["released"]
    assert daemon.wait_terminal(first)["event"] == "done"
    assert ends(daemon) == [("000002", "rejected"), ("000001", "done")]
    daemon.signal(signal.SIGTERM)
    assert daemon.wait_exit() == 0
    again = daemons().start()  # on the same tmp_path, closed after the test
    assert ends(again) == [("000002", "rejected"), ("000001", "done")]


#: the journal cannot record an accepted job (a full or failing disk)
JOURNAL_REFUSES_ACCEPTED = '''
import errno
import cfstream.streamer.daemon.journal
_append = cfstream.streamer.daemon.journal.Journal.append
def _append_or_fail(self, event, **fields):
    if event == "accepted":
        raise OSError(errno.ENOSPC, "No space left on device")
    return _append(self, event, **fields)
cfstream.streamer.daemon.journal.Journal.append = _append_or_fail
'''


def test_a_submit_the_journal_cannot_record_is_refused_and_never_runs(daemons):
    """The client is told it was not queued, so it must not run after a restart either
    (its file in queue/ was: the restart admitted it as unrecorded and moved the axis)."""
    first = daemons(patch=JOURNAL_REFUSES_ACCEPTED).start()
    reply = first.submit(SHORT_JOB.format(distance=0.1), "lost.yaml")
    assert reply["ok"] is False and "not queued" in reply["error"], reply
    assert list((first.state_dir / "queue").iterdir()) == []
    first.close()

    second = daemons().start()
    status = second.request("status")
    assert status["queue"] == [] and status["current"] is None, status
    assert second.events_of("000001") == []
