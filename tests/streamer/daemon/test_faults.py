"""The daemon survives bugs met while validating: a job or config that makes validation raise
something unexpected is refused like invalid input, and the daemon carries on (a crash would
meet the same file again at every restart). Also the daemon's and its clients' edge checks."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from daemon_support import REPO, SHORT_JOB, DaemonProcess, wait_until
from fault_support import STUCK_FILING

from cfstream.streamer.cli.main import main
from cfstream.streamer.daemon.journal import TERMINAL_EVENTS
from cfstream.streamer.daemon.supervisor import SPOOL_POLL_S

#: validating a job whose file name says "poison" raises, as a bug in the schema would
POISONED_PARSER = '''
import cfstream.streamer.daemon.validation
_parse_job_text = cfstream.streamer.daemon.validation.parse_job_text
def _poisoned(text, config, source):
    if "poison" in source:
        raise OverflowError("int too large to convert to float")
    return _parse_job_text(text, config, source)
cfstream.streamer.daemon.validation.parse_job_text = _poisoned
'''

#: validating a config that mentions "poison" raises; the second opening of the drives
#: (the first reload that gets that far) raises too
POISONED_RELOAD = '''
import cfstream.streamer.loop.axes
import cfstream.streamer.daemon.machine
_read_config = cfstream.streamer.daemon.machine.read_config
def _poisoned(path):
    config, text = _read_config(path)
    if "poison" in text:
        raise RuntimeError("a bug in config validation")
    return config, text
cfstream.streamer.daemon.machine.read_config = _poisoned
_open_drives = cfstream.streamer.loop.axes.open_drives
_opened = []
def _flaky(config):
    _opened.append(config)
    if len(_opened) == 2:
        raise RuntimeError("a bug in opening the drives")
    return _open_drives(config)
cfstream.streamer.loop.axes.open_drives = _flaky
'''

#: renaming anything out of incoming/ whose name says "locked" fails, as it does for a
#: daemon not running as root with a directory it may not write (its ".." entry)
UNMOVABLE = '''
import os
_rename = os.rename
def _rename_as_a_user(src, dst, *args, **options):
    if "/incoming/locked" in os.fsdecode(src):
        raise PermissionError(13, "Permission denied", src, None, dst)
    return _rename(src, dst, *args, **options)
os.rename = _rename_as_a_user
'''

OVERFLOW = "internal error while validating: OverflowError: int too large to convert to float"


def _tracebacks(daemon: DaemonProcess) -> list[str]:
    return [line for line in daemon.log().splitlines() if "Traceback" in line]


def _rejected_into_failed(daemon: DaemonProcess, job: str, file: str) -> str:
    """The reason of ``job``'s rejection, checked filed as ``failed/<job>-<file>``."""
    end = daemon.wait_terminal(job)
    assert end["event"] == "rejected"
    failed = daemon.state_dir / "failed" / f"{job}-{file}"
    assert failed.exists()
    assert (failed.parent / f"{failed.name}.error").read_text() == f"rejected: {end['reason']}\n"
    return end["reason"]


def test_a_bug_validating_a_dropped_job_rejects_it_and_the_daemon_goes_on(daemons):
    daemon = daemons(patch=POISONED_PARSER).start()
    daemon.drop("poison.yaml", SHORT_JOB.format(distance=0.1))
    assert OVERFLOW in _rejected_into_failed(daemon, "000001", "poison.yaml")
    assert daemon.events_of("000001") == ["rejected"]
    assert not list((daemon.state_dir / "queue").iterdir())
    [traceback] = _tracebacks(daemon)  # logged once, at ERROR, with its traceback
    assert " ERROR job file 000001-poison.yaml: unexpected error" in traceback
    assert "OverflowError" in traceback
    daemon.drop("good.yaml", SHORT_JOB.format(distance=0.1))
    assert daemon.wait_terminal("000002")["event"] == "done"
    assert daemon.process is not None and daemon.process.poll() is None


def test_a_bug_validating_a_submitted_job_is_exit_2_and_leaves_no_poison(daemons, capsys):
    daemon = daemons(patch=POISONED_PARSER).start()
    job_file = daemon.root / "poison.yaml"
    job_file.write_text(SHORT_JOB.format(distance=0.1))
    assert main(["submit", str(job_file), "--state-dir", str(daemon.state_dir)]) == 2
    [line] = capsys.readouterr().err.splitlines()
    assert line.startswith("cfstream submit: 000001-poison.yaml: job 000001 rejected: ")
    assert OVERFLOW in line
    assert OVERFLOW in _rejected_into_failed(daemon, "000001", "poison.yaml")
    assert not list((daemon.state_dir / "queue").iterdir())  # nothing for a restart to meet
    assert len(_tracebacks(daemon)) == 1

    daemon.signal(signal.SIGTERM)
    assert daemon.wait_exit() == 0
    again = daemons(patch=POISONED_PARSER).start()
    assert again.request("status")["state"] == "idle"
    assert again.events_of("000001") == ["rejected"]
    assert not _tracebacks(again)


def test_a_bug_validating_a_job_met_again_at_start_up_rejects_it(daemons, tmp_path):
    """A queued file whose validation raises (an orphan the journal has no record of, or
    one accepted before) is rejected at start-up instead of crashing every restart. The
    orphan's id is below the journal's next one, so it gets a new id (ids are never given
    twice: what is filed under an old one is not this file's)."""
    queue = tmp_path / "state" / "queue"
    queue.mkdir(parents=True)
    (queue / "000001-poison-orphan.yaml").write_text(SHORT_JOB.format(distance=0.1))
    (queue / "000002-poison-accepted.yaml").write_text(SHORT_JOB.format(distance=0.1))
    (tmp_path / "state" / "journal.jsonl").write_text(json.dumps(
        {"ts": "2026-01-01T00:00:00.000Z", "event": "accepted", "job": "000002",
         "name": "poison-accepted", "file": "queue/000002-poison-accepted.yaml"}) + "\n")
    daemon = daemons(patch=POISONED_PARSER).start()
    assert OVERFLOW in _rejected_into_failed(daemon, "000003", "000001-poison-orphan.yaml")
    assert OVERFLOW in _rejected_into_failed(daemon, "000002", "poison-accepted.yaml")
    assert daemon.events_of("000002") == ["accepted", "rejected"]
    assert not list(queue.iterdir())
    assert len(_tracebacks(daemon)) == 2
    job = daemon.submit(SHORT_JOB.format(distance=0.1))["job"]
    assert daemon.wait_terminal(job)["event"] == "done"


def _journal(state: Path, *records: dict[str, str]) -> None:
    state.mkdir(exist_ok=True)
    (state / "journal.jsonl").write_text("".join(
        json.dumps({"ts": "2026-01-01T00:00:00.000Z", **r}) + "\n" for r in records))


def _interrupted(job: str, file: str) -> tuple[dict[str, str], dict[str, str]]:
    """A job's records as a crash mid-move left them."""
    return ({"event": "accepted", "job": job, "name": "j", "file": f"queue/{file}"},
            {"event": "started", "job": job, "name": "j"})


def test_a_long_named_job_interrupted_by_a_crash_is_aborted_at_start_up(daemons, tmp_path):
    """A daemon that did not shorten names queued this one (239 bytes); each restart then
    died writing its failed/ note (NAME_MAX), before ``aborted`` was journalled."""
    queued = "000328-" + "a" * 227 + ".yaml"
    (tmp_path / "state" / "queue").mkdir(parents=True)
    (tmp_path / "state" / "queue" / queued).write_text(SHORT_JOB.format(distance=0.1))
    _journal(tmp_path / "state", *_interrupted("000328", queued))
    daemon = daemons().start()
    assert daemon.events_of("000328") == ["accepted", "started", "aborted"]
    failed = daemon.state_dir / "failed" / ("000328-" + "a" * 225 + "~.yaml")
    assert failed.exists() and (failed.parent / f"{failed.name}.error").read_text(
        ).startswith("aborted: the daemon stopped during the move")
    assert daemon.request("status")["state"] == "held"


def test_a_job_that_cannot_be_filed_at_start_up_is_journalled_and_left(daemons, tmp_path):
    """Filing a job at start-up fails (an OSError): its end is journalled all the same, the
    error logged, and the daemon starts; the next start does not meet it again."""
    queue = tmp_path / "state" / "queue"
    queue.mkdir(parents=True)
    (queue / "000001-stuck.yaml").write_text(SHORT_JOB.format(distance=0.1))
    (queue / "000002-stuck-invalid.yaml").write_text("axis: trolley\ndistanse: 1\n")
    _journal(tmp_path / "state", *_interrupted("000001", "000001-stuck.yaml"),
             {"event": "accepted", "job": "000002", "name": "k",
              "file": "queue/000002-stuck-invalid.yaml"})
    daemon = daemons(patch=STUCK_FILING).start()
    assert daemon.events_of("000001") == ["accepted", "started", "aborted"]
    assert daemon.events_of("000002") == ["accepted", "rejected"]
    assert "job 000001: cannot file queue/000001-stuck.yaml into failed/ (" in daemon.log()
    assert "job 000002: cannot file queue/000002-stuck-invalid.yaml" in daemon.log()
    assert sorted(p.name for p in queue.iterdir()) == ["000001-stuck.yaml",
                                                       "000002-stuck-invalid.yaml"]
    assert not _tracebacks(daemon)
    daemon.signal(signal.SIGTERM)
    assert daemon.wait_exit() == 0
    again = daemons().start()  # the journal says they ended: left where they are
    assert again.events_of("000001") == ["accepted", "started", "aborted"]
    assert again.events_of("000002") == ["accepted", "rejected"]
    assert again.submit(SHORT_JOB.format(distance=0.1))["job"] == "000003"


def test_a_bug_during_a_reload_refuses_it_and_keeps_the_old_config(daemons):
    daemon = daemons(patch=POISONED_RELOAD).start()
    before = daemon.request("status")["config"]["sha256"]
    good_text = daemon.config_path.read_text()
    daemon.config_path.write_text(good_text + "# poison\n")
    daemon.signal(signal.SIGHUP)
    wait_until(lambda: "reload refused" in daemon.log(), 10, "the refusal in the log")
    assert ("internal error while validating the configuration: RuntimeError: a bug in config "
            "validation") in daemon.log()
    daemon.config_path.write_text(good_text.replace("v_max: 0.339", "v_max: 0.2"))
    daemon.signal(signal.SIGHUP)
    wait_until(lambda: "opening the drives: RuntimeError" in daemon.log(), 10,
               "the second refusal in the log")
    assert len(_tracebacks(daemon)) == 2
    assert daemon.request("status")["config"]["sha256"] == before
    job = daemon.submit(SHORT_JOB.format(distance=0.1))["job"]  # on the old drives
    assert daemon.wait_terminal(job)["event"] == "done"


def test_every_rejection_note_names_the_file_not_its_queue_path(daemons):
    daemon = daemons().start()
    (daemon.state_dir / "incoming" / ".x").write_bytes(b"\xff\xfe")
    (daemon.state_dir / "incoming" / ".x").rename(daemon.state_dir / "incoming" / "bin.yaml")
    daemon.drop("notes.txt", SHORT_JOB.format(distance=0.1))
    daemon.drop("typo.yaml", "axis: trolley\ndistanse: 1\n")
    daemon.drop(os.fsdecode(b"\xff.yaml"), "axis: trolley\ndistanse: 1\n")  # crashed
    wait_until(lambda: len(list((daemon.state_dir / "failed").glob("*.error"))) == 4, 10)
    notes = {p.name: p.read_text() for p in (daemon.state_dir / "failed").glob("*.error")}
    assert notes["000001-bin.yaml.error"] == (
        "rejected: 000001-bin.yaml: job is not UTF-8 text (byte 0)\n")
    assert notes[os.fsdecode(b"000004-\xff.yaml.error")].endswith(
        "(\\udcff.yaml)\n")  # the byte that is not UTF-8 as in the log
    for note in notes.values():
        assert "queue" not in note and str(daemon.state_dir) not in note


def test_what_cannot_be_moved_out_of_incoming_is_refused_and_left_alone(daemons):
    """`mkdir incoming/.g.tmp && mv incoming/.g.tmp incoming/dir.yaml`: a daemon not running
    as root could not rename it into queue/ (PermissionError) and died, at every restart."""
    daemon = daemons(patch=UNMOVABLE).start()
    incoming = daemon.state_dir / "incoming"
    for name in ("locked-dir.yaml", "open-dir.yaml"):
        (incoming / ".g.tmp").mkdir()
        (incoming / ".g.tmp").rename(incoming / name)
    daemon.drop("locked-file.yaml", SHORT_JOB.format(distance=0.1))
    wait_until(lambda: len(list((daemon.state_dir / "failed").glob("*.error"))) == 3
               or daemon._died(), 10, "three notes")  # the unmovable ones' too
    time.sleep(3 * SPOOL_POLL_S)  # scans that must leave the unmovable ones alone
    ends = {r["name"]: r for r in daemon.journal() if r["event"] in TERMINAL_EVENTS}
    assert sorted(ends) == ["locked-dir.yaml", "locked-file.yaml", "open-dir.yaml"]
    assert all(r["event"] == "rejected" for r in ends.values())
    reasons = {name: r["reason"].removeprefix(f"{r['job']}-{name}: ")
               for name, r in ends.items()}
    assert reasons == {"locked-dir.yaml": "not a regular file",
                       "locked-file.yaml": "cannot be moved into queue/: Permission denied",
                       "open-dir.yaml": "not a regular file"}
    assert sorted(p.name for p in incoming.iterdir()) == ["locked-dir.yaml",
                                                          "locked-file.yaml"]
    assert (daemon.state_dir / "failed" / f"{ends['open-dir.yaml']['job']}-open-dir.yaml"
            ).is_dir()  # what could be moved is filed
    assert daemon.log().count("is ignored until the daemon restarts") == 2  # logged once
    assert not _tracebacks(daemon)
    job = daemon.submit(SHORT_JOB.format(distance=0.1))["job"]
    assert daemon.wait_terminal(job)["event"] == "done"


def _daemon_cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "cfstream", "daemon", "--config",
                           str(REPO / "config.yaml"), "--speed", "fast", *args],
                          cwd=REPO, capture_output=True, text=True, timeout=20)


def test_an_invalid_config_is_refused_before_the_state_dir_is_created(tmp_path):
    config = tmp_path / "config.yaml"
    config.write_text((REPO / "config.yaml").read_text().replace("v_max: 0.339", "v_max: -1"))
    done = subprocess.run([sys.executable, "-m", "cfstream", "daemon", "--config",
                           str(config), "--state-dir", str(tmp_path / "state")],
                          cwd=REPO, capture_output=True, text=True, timeout=20)
    assert done.returncode == 2, done.stderr
    [line] = done.stderr.splitlines()
    assert line.startswith("cfstream daemon: ") and "v_max" in line
    assert not (tmp_path / "state").exists()


def test_a_state_dir_that_is_a_file_or_has_no_parent_is_refused(tmp_path):
    (tmp_path / "t.sh").write_text("#!/bin/sh\n")
    typo = tmp_path / "nonexistent" / "deep" / "x"
    for state_dir, reason in ((tmp_path / "t.sh", "exists and is not a directory"),
                              (typo, "its parent directory")):
        done = _daemon_cli("--state-dir", str(state_dir))
        assert done.returncode == 2, done.stderr
        [line] = done.stderr.splitlines()
        assert line.startswith("cfstream daemon: --state-dir: ") and reason in line
    assert not (tmp_path / "nonexistent").exists()
    assert (tmp_path / "t.sh").read_text() == "#!/bin/sh\n"


@pytest.mark.parametrize("command", [["status"], ["status", "--json"], ["submit", "JOB"],
                                     ["cancel"], ["cancel", "000001"], ["stop"], ["resume"]])
def test_an_unreachable_daemon_is_exit_1_in_one_line(tmp_path, capsys, command):
    job = tmp_path / "job.yaml"
    job.write_text(SHORT_JOB.format(distance=0.1))
    argv = [str(job) if word == "JOB" else word for word in command]
    assert main([*argv, "--state-dir", str(tmp_path / "no-daemon")]) == 1
    [line] = capsys.readouterr().err.splitlines()
    assert line.startswith(f"cfstream {command[0]}: error: cannot reach the daemon at ")
    assert "is --state-dir right?" in line


def test_an_invalid_submit_is_exit_2_even_without_a_daemon(tmp_path, capsys):
    assert main(["submit", str(tmp_path / "missing.yaml"),
                 "--state-dir", str(tmp_path / "no-daemon")]) == 2
    [line] = capsys.readouterr().err.splitlines()
    assert "missing.yaml" in line and "cannot read the job" in line


def test_a_state_dir_this_user_cannot_write_is_refused(tmp_path, monkeypatch):
    """Root passes any permission check, so the test asks os.access to say no (it is what
    the daemon asks); before, the lock file's PermissionError was a traceback."""
    from cfstream.errors import InputError
    from cfstream.streamer.cli.daemon import state_directory

    real_access = os.access
    monkeypatch.setattr(os, "access", lambda path, mode: False if str(path) == str(tmp_path)
                        else real_access(path, mode))
    with pytest.raises(InputError) as refused:
        state_directory(str(tmp_path))
    assert refused.value.key == "--state-dir" and "not readable and writable" in str(
        refused.value)


def test_a_daemon_that_takes_no_request_is_exit_1_not_a_traceback(tmp_path):
    """A socket that accepts (the kernel's backlog) but never reads: a request larger than
    the socket buffers times out in sendall."""
    import socket

    from cfstream.streamer.daemon import control

    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as server:
        server.bind(control.socket_path(str(tmp_path)))
        server.listen(1)
        with pytest.raises(control.DaemonUnreachable, match="took no request"):
            control.call(str(tmp_path), {"padding": "x" * 8_000_000}, timeout=0.3)
