"""The control socket's requests: submit, status, cancel, stop and resume."""

from __future__ import annotations

import signal

from cfstream.streamer.cli.main import main
from daemon_support import SHORT_JOB, DaemonProcess, wait_until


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
