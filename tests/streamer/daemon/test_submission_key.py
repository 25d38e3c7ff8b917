"""Idempotent submission (issue 19, B9): a submit sent again with the same key is answered
with the first one's job and never queues twice, across a kill -9 and restart too; a
submit the daemon died before journalling is not run; `cfstream submit` sends a key and
retries once when the reply is lost."""

from __future__ import annotations

import json
import os
import socket
import threading
import uuid

import pytest
from daemon_support import SHORT_JOB, journalled, requests_on, wait_until

from cfstream.streamer.cli import submit
from cfstream.streamer.cli.main import main
from cfstream.streamer.daemon.control import ReplyLost, socket_path
from cfstream.streamer.daemon.journal import compacted, replay

JOB = SHORT_JOB.format(distance=0.1)

#: the daemon kills itself (SIGKILL) right after journalling its first submitted job
#: ``accepted``: before the file has its place in queue/, and before the reply
KILLED_AFTER_ACCEPTING = '''
import os, signal
import cfstream.streamer.daemon.journal
_append = cfstream.streamer.daemon.journal.Journal.append
def _append_then_die(self, event, **fields):
    record = _append(self, event, **fields)
    if event == "accepted" and fields.get("via") == "socket":
        os.kill(os.getpid(), signal.SIGKILL)
    return record
cfstream.streamer.daemon.journal.Journal.append = _append_then_die
'''

#: ... or right before it would journal it (the job's file written, pending)
KILLED_BEFORE_ACCEPTING = KILLED_AFTER_ACCEPTING.replace(
    "record = _append(self, event, **fields)\n    if", "if").replace(
    "    return record", "    return _append(self, event, **fields)")


def _submit(requests, key, name="job.yaml"):
    return requests.handle({"op": "submit", "text": JOB, "name": name, "submission_key": key})


def test_the_same_key_is_answered_with_the_first_job_and_queues_nothing(state):
    requests = requests_on(state)
    first = _submit(requests, "k-1")
    again = _submit(requests, "k-1", name="other.yaml")
    assert first["ok"] and first["job"] == "000001"
    assert again == {"ok": True, "job": "000001", "name": "job.yaml", "position": 1,
                     "held": None, "repeated": True, "state": "queued"}
    assert _submit(requests, "k-2")["job"] == "000002"  # another key: another job
    assert [q.job_id for q in state.queue] == ["000001", "000002"]
    assert [r["event"] for r in journalled(state)] == ["accepted", "accepted"]
    assert journalled(state)[0]["submission_key"] == "k-1"
    assert sorted(os.listdir(state.spool.queue)) == ["000001-job.yaml", "000002-job.yaml"]


@pytest.mark.parametrize("key", ["", "a" * 129, "a b", "x/y", "\u00e9", 7, None])
def test_a_malformed_key_is_refused_naming_it(state, key):
    requests = requests_on(state)
    reply = requests.handle({"op": "submit", "text": JOB, "name": "j.yaml",
                             **({} if key is None else {"submission_key": key})})
    if key is None:  # no key at all: a plain submit, as before
        assert reply["ok"]
    else:
        assert reply["ok"] is False and reply["key"] == "submission_key", reply
        assert state.queue == []


def test_a_key_survives_compaction_with_its_job():
    records = [{"event": "accepted", "job": "000001", "name": "a", "file": "queue/000001-a",
                "submission_key": "k"},
               {"event": "started", "job": "000001", "positions": {}}]
    [history] = replay(compacted(replay(records), 10)).jobs.values()
    assert history.submission_key == "k" and history.state == "started"


def test_a_reply_lost_to_a_kill_then_the_retry_after_the_restart_queues_once(daemons):
    first = daemons(patch=KILLED_AFTER_ACCEPTING).start()
    first.request("stop")  # held: the job stays queued where the test can see it
    with pytest.raises(ReplyLost):
        first.request("submit", text=JOB, name="once.yaml", submission_key="retry-me")
    assert first.wait_exit() == -9
    first.notify.close()

    second = daemons().start()
    again = second.request("submit", text=JOB, name="once.yaml", submission_key="retry-me")
    assert again["ok"] and again["repeated"] is True, again  # was: a second job
    status = second.request("status")
    assert [q["job"] for q in status["queue"]] == [again["job"]]
    # its file, journalled but not yet in place at the kill, was given its place
    assert os.listdir(second.state_dir / "queue") == [f"{again['job']}-once.yaml"]


def test_a_submit_killed_before_its_acceptance_is_not_run_and_its_retry_queues_once(daemons):
    first = daemons(patch=KILLED_BEFORE_ACCEPTING).start()
    first.request("stop")
    with pytest.raises(ReplyLost):
        first.request("submit", text=JOB, name="lost.yaml", submission_key="k")
    assert first.wait_exit() == -9
    first.notify.close()
    assert [n for n in os.listdir(first.state_dir / "queue")] != []  # its file was written

    second = daemons().start()
    assert second.request("status")["queue"] == []  # was: admitted, and run once resumed
    assert os.listdir(second.state_dir / "queue") == []  # the pending file deleted
    retried = second.request("submit", text=JOB, name="lost.yaml", submission_key="k")
    assert retried["ok"] and "repeated" not in retried
    assert [q["job"] for q in second.request("status")["queue"]] == [retried["job"]]
    assert "deleted 1 file(s) a crash left" in second.log()


def _fake_daemon(path: str, replies: list[bytes | None]) -> tuple[threading.Thread, list]:
    """Serves one connection per entry of ``replies``: reads the request, then sends the
    reply, or closes without one (None). The requests read are collected."""
    listener = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    listener.bind(path)
    listener.listen(4)
    listener.settimeout(10)
    received: list[dict] = []

    def serve():
        with listener:
            for reply in replies:
                conn, _ = listener.accept()
                with conn:
                    data = b""
                    while chunk := conn.recv(65536):
                        data += chunk
                    received.append(json.loads(data))
                    if reply is not None:
                        conn.sendall(reply)

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    return thread, received


def test_cfstream_submit_sends_a_key_and_retries_once_on_a_lost_reply(tmp_path, capsys,
                                                                       monkeypatch):
    monkeypatch.setattr(submit, "RETRY_PAUSE_S", 0.0)
    job = tmp_path / "j.yaml"
    job.write_text(JOB)
    ok = b'{"ok": true, "job": "000001", "name": "j", "position": 1, "held": null}\n'
    thread, received = _fake_daemon(socket_path(str(tmp_path)), [None, ok])
    assert main(["submit", str(job), "--state-dir", str(tmp_path)]) == 0
    thread.join(10)
    assert "job 000001 j accepted" in capsys.readouterr().out
    first, second = received
    assert first == second  # the very same submit, key and all
    assert uuid.UUID(first["submission_key"]).version == 4


def test_cfstream_submit_names_the_key_when_the_retry_fails_too(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(submit, "RETRY_PAUSE_S", 0.0)
    job = tmp_path / "j.yaml"
    job.write_text(JOB)
    thread, received = _fake_daemon(socket_path(str(tmp_path)), [None, None])
    assert main(["submit", str(job), "--state-dir", str(tmp_path),
                 "--submission-key", "mine-1"]) == 1
    thread.join(10)
    assert [r["submission_key"] for r in received] == ["mine-1", "mine-1"]
    err = capsys.readouterr().err
    assert "--submission-key mine-1" in err and len(err.strip().splitlines()) == 1


def test_cfstream_submit_tells_a_repeated_submit_apart(daemons, tmp_path, capsys):
    daemon = daemons().start()
    job = tmp_path / "again.yaml"
    job.write_text(JOB)
    args = ["submit", str(job), "--state-dir", str(daemon.state_dir), "--submission-key", "z"]
    daemon.request("stop")
    assert main(args) == 0 and main(args) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("job 000001 again accepted")
    assert "was accepted before under submission key z: number 1 in the queue" in out[2]
    wait_until(lambda: len(daemon.request("status")["queue"]) == 1)


def test_leftovers_of_a_kill_in_the_queue_are_deleted_at_start(daemons, tmp_path):
    """A pending submission never journalled and the temporaries of writes cut short (issue
    19: stray .tmp files in queue/ after kills) are deleted at start-up, in one line; a job
    file is kept."""
    queue = tmp_path / "state" / "queue"
    queue.mkdir(parents=True)
    leftovers = [".000001-a.yaml.submitted", "..000002-b.yaml.submitted.tmp",
                 ".000003-c.yaml.tmp"]
    for name in leftovers:
        (queue / name).write_text(JOB)
    daemon = daemons().start()
    daemon.request("stop")
    assert os.listdir(queue) == []
    assert "deleted 3 file(s) a crash left, never accepted" in daemon.log()
    assert daemon.request("status")["queue"] == []
