"""The daemon on a disk that fills, and on a state directory it cannot use.

A full disk degrades the daemon to refusing new work and holding the queue: it never crashes
(nor crash-loops under systemd), says why in its status, and goes on once space returns. A
record torn by the full disk is never glued to the next one, so nothing the journal said is
lost or changed; a job that ended is never run again because its file could not be filed;
and a job file, once accepted, is the daemon's own copy, which its dropper cannot change.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest
from daemon_support import REPO, SHORT_JOB, wait_until
from fault_support import (
    STUCK_FILING,
    enospc_patch,
    observed_moves,
    observer_patch,
    patches,
)
from fault_support import small_compaction_patch as small_compaction

from cfstream.streamer.daemon.journal import read_records


def _faulty(daemons, tmp_path, *extra, **options):
    """A daemon whose writes fail (ENOSPC, torn) while ``tmp_path/full`` exists (holding
    the part of the state directory that is full), and whose moves are observed."""
    return daemons(patch=patches(enospc_patch(tmp_path / "full", tmp_path / "state"),
                                 observer_patch(tmp_path / "moves.log"), *extra), **options)


def _disk_full(tmp_path, part: str = "") -> None:
    (tmp_path / "full").write_text(part)


def _space_back(tmp_path) -> None:
    (tmp_path / "full").unlink()


def test_a_record_torn_by_a_full_disk_loses_nothing_and_an_aborted_job_stays_aborted(
        daemons, tmp_path):
    """B2: the journal fills mid-record; the next job's ``accepted`` was appended to the torn
    line and lost, so after a kill mid-move that job was aborted AND queued again under a new
    id (and recovery tried to file the state directory itself), and ``resume`` ran it."""
    first = _faulty(daemons, tmp_path, speed="realtime").start()
    _disk_full(tmp_path, "journal.jsonl")
    refused = first.submit(SHORT_JOB.format(distance=0.1), "a.yaml")
    assert refused["ok"] is False and "could not record it" in refused["error"], refused
    _space_back(tmp_path)
    wait_until(lambda: first.request("status")["disk_fault"] is None, 10, "the disk back")
    moving = first.submit(SHORT_JOB.format(distance=0.3), "b.yaml")
    assert moving["ok"] is True, moving
    wait_until(lambda: observed_moves(tmp_path / "moves.log") == ["b"], 10, "b moving")
    first.signal(signal.SIGKILL)
    first.wait_exit()
    assert read_records(str(first.state_dir / "journal.jsonl"))[1] == 0  # nothing glued

    second = _faulty(daemons, tmp_path).start()
    assert second.wait_terminal(moving["job"])["event"] == "aborted"
    assert second.request("status")["queue"] == []
    assert second.request("resume")["released"] is True
    time.sleep(0.5)
    assert observed_moves(tmp_path / "moves.log") == ["b"]  # the aborted job never again
    assert (second.state_dir / "failed" / f"{moving['job']}-b.yaml").exists()
    assert sorted(os.listdir(second.state_dir / "queue")) == []


def test_a_started_job_the_journal_never_accepted_is_aborted_with_its_own_file(
        daemons, tmp_path):
    """A journal torn before ``accepted`` (written by an older daemon): the job's file is
    found by its id, filed into failed/, and not admitted again as a new job."""
    state = tmp_path / "state"
    (state / "queue").mkdir(parents=True)
    (state / "queue" / "000001-b.yaml").write_text(SHORT_JOB.format(distance=0.1))
    (state / "journal.jsonl").write_text(json.dumps(
        {"ts": "2026-01-01T00:00:00.000Z", "event": "started", "job": "000001", "name": "b"})
        + "\n")
    daemon = daemons().start()
    assert daemon.events_of("000001") == ["started", "aborted"]
    assert (state / "failed" / "000001-b.yaml").exists() and state.is_dir()
    assert daemon.request("status")["queue"] == []
    assert "cannot file" not in daemon.log()


@pytest.mark.parametrize("fault", ["full", "denied"])
def test_a_done_job_that_could_not_be_filed_never_runs_again_after_a_compaction(
        daemons, tmp_path, fault):
    """B3: done/ is full as a finished job is filed, so its file stays in queue/; once the
    journal was compacted past its records a restart admitted the file as a new job and ran
    it at once. (A full disk is retried once it has room; a filing refused otherwise is left
    for the next start, after the compaction.)"""
    first = _faulty(daemons, tmp_path, small_compaction(2048),
                    *[STUCK_FILING] if fault == "denied" else []).start()
    _disk_full(tmp_path, "done/")
    ended = first.submit(SHORT_JOB.format(distance=0.1), "stuck.yaml")["job"]
    assert first.wait_terminal(ended)["event"] == "done"
    _space_back(tmp_path)
    wait_until(lambda: first.request("status")["disk_fault"] is None, 10, "the disk back")
    assert (first.state_dir / "queue" / f"{ended}-stuck.yaml").exists() == (fault == "denied")
    for n in range(12):  # more finished jobs than a compaction keeps
        first.wait_terminal(first.submit(SHORT_JOB.format(distance=0.01), f"j{n}.yaml")["job"])
    wait_until(lambda: (first.state_dir / "journal.jsonl.1").exists(), 30, "a compaction")
    first.signal(signal.SIGTERM)
    assert first.wait_exit() == 0

    second = _faulty(daemons, tmp_path).start()
    time.sleep(0.5)
    assert observed_moves(tmp_path / "moves.log").count("stuck") == 1
    assert second.request("status")["queue"] == []
    assert os.listdir(second.state_dir / "queue") == []  # filed now that there is room
    assert (second.state_dir / "done" / f"{ended}-stuck.yaml").exists()


def test_a_full_disk_during_a_move_holds_the_daemon_up_and_it_recovers(daemons, tmp_path):
    """B4: the move's end could not be journalled, an OSError killed the daemon. Now it stays
    up, refuses new work naming the disk, and journals the end once space returns."""
    daemon = _faulty(daemons, tmp_path, speed="realtime").start()
    moving = daemon.submit(SHORT_JOB.format(distance=0.3), "m.yaml")["job"]
    daemon.wait_event(moving, "started")
    _disk_full(tmp_path)
    wait_until(lambda: daemon.request("status")["current"] is None, 30, "the move's end")
    status = daemon.request("status")
    assert "No space left" in status["disk_fault"] and status["state"] == "held", status
    assert status["status"].startswith("the state directory cannot be written"), status
    refused = daemon.submit(SHORT_JOB.format(distance=0.1), "n.yaml")
    assert refused["ok"] is False and "No space left" in refused["error"], refused
    assert daemon.process.poll() is None
    _space_back(tmp_path)
    assert daemon.wait_terminal(moving)["event"] == "done"
    wait_until(lambda: daemon.request("status")["state"] == "idle", 10, "idle again")
    after = daemon.submit(SHORT_JOB.format(distance=0.1), "n.yaml")
    assert daemon.wait_terminal(after["job"])["event"] == "done"
    assert observed_moves(tmp_path / "moves.log") == ["m", "n"]
    assert "Traceback" not in daemon.log()


def test_a_restart_on_a_full_disk_comes_up_held_instead_of_crash_looping(daemons, tmp_path):
    """B4: every restart died journalling the interrupted move's abort while the disk stayed
    full (a restart loop under systemd)."""
    state = tmp_path / "state"
    (state / "queue").mkdir(parents=True)
    (state / "queue" / "000001-m.yaml").write_text(SHORT_JOB.format(distance=0.1))
    (state / "journal.jsonl").write_text("".join(json.dumps(
        {"ts": "2026-01-01T00:00:00.000Z", **r}) + "\n" for r in (
            {"event": "accepted", "job": "000001", "name": "m", "file": "queue/000001-m.yaml"},
            {"event": "started", "job": "000001", "name": "m"})))
    _disk_full(tmp_path)
    daemon = _faulty(daemons, tmp_path).start()
    status = daemon.request("status")
    assert status["state"] == "held" and "No space left" in status["disk_fault"], status
    _space_back(tmp_path)
    assert daemon.wait_terminal("000001")["event"] == "aborted"
    assert daemon.request("status")["held"].startswith("aborted: job 000001")
    assert observed_moves(tmp_path / "moves.log") == []


def _start_error(tmp_path, patch: str = "") -> subprocess.CompletedProcess[str]:
    config = tmp_path / "config.yaml"
    config.write_text((REPO / "config.yaml").read_text())
    return subprocess.run(
        [sys.executable, "-c", f"{patch}\nimport sys\nfrom cfstream.streamer.cli.main import main"
         "\nsys.exit(main(sys.argv[1:]))", "daemon", "--config", str(config), "--state-dir",
         str(tmp_path / "state"), "--speed", "fast"],
        cwd=REPO, capture_output=True, text=True, timeout=60)


#: opening the journal for writing is refused, as for a file the daemon's user may not write
UNWRITABLE_JOURNAL = '''
import os
_open = os.open
def _open_as_a_user(path, flags, *args, **options):
    if os.fsdecode(path).endswith("journal.jsonl") and flags & (os.O_WRONLY | os.O_RDWR):
        raise PermissionError(13, "Permission denied", path)
    return _open(path, flags, *args, **options)
os.open = _open_as_a_user
'''


def test_a_state_directory_the_daemon_cannot_use_is_one_line_and_exit_2(tmp_path):
    """B14: journal.jsonl a directory, or not writable: a traceback at start."""
    (tmp_path / "state" / "journal.jsonl").mkdir(parents=True)
    for patch in ("", UNWRITABLE_JOURNAL):
        if patch:
            (tmp_path / "state" / "journal.jsonl").rmdir()
        run = _start_error(tmp_path, patch)
        lines = [line for line in run.stderr.splitlines() if "cfstream daemon:" in line]
        assert run.returncode == 2, run.stderr
        assert "Traceback" not in run.stderr, run.stderr
        assert len(lines) == 1 and "journal.jsonl" in lines[0], run.stderr
        assert lines[0].startswith("cfstream daemon: --state-dir: "), lines


def test_an_accepted_job_is_the_daemons_copy_and_so_are_its_results(daemons, tmp_path):
    """B10: a file dropped into incoming/ kept its dropper as owner (and inode): they could
    rewrite the accepted queue file into a longer move, run after a restart, and the
    records in done/."""
    daemon = daemons().start()
    daemon.request("stop")
    kept = tmp_path / "kept.yaml"  # the dropper's second name for the file it drops
    staging = daemon.state_dir / ".staging"
    staging.write_text(SHORT_JOB.format(distance=0.05))
    os.chown(staging, 65534, 65534)
    os.link(staging, kept)
    os.rename(staging, daemon.state_dir / "incoming" / "small.yaml")
    job = daemon.wait_event("000001", "accepted")
    queued = daemon.state_dir / job["file"]
    for path in (queued, *(daemon.state_dir / "done").iterdir()):
        info = os.stat(path)
        assert (info.st_uid, info.st_mode & 0o7777) == (os.geteuid(), 0o640), path
    assert os.stat(queued).st_ino != os.stat(kept).st_ino
    kept.write_text(SHORT_JOB.format(distance=1.5))  # the dropper changes its file
    assert queued.read_text() == SHORT_JOB.format(distance=0.05)
    daemon.signal(signal.SIGTERM)
    assert daemon.wait_exit() == 0

    again = daemons().start()
    assert again.request("resume")["released"] is True
    end = again.wait_terminal("000001")
    assert end["event"] == "done"
    assert end["positions"]["trolley"] == pytest.approx(0.05, abs=1e-3)
    for path in (again.state_dir / "done").iterdir():
        info = os.stat(path)
        assert (info.st_uid, info.st_mode & 0o7777) == (os.geteuid(), 0o640), path


def test_a_queued_file_edited_while_the_daemon_was_down_is_rejected_not_run(daemons, tmp_path):
    """What runs after a restart is the text accepted: the journal holds its sha256."""
    first = daemons(patch=observer_patch(tmp_path / "moves.log")).start()
    first.request("stop")
    job = first.submit(SHORT_JOB.format(distance=0.05), "small.yaml")["job"]
    first.signal(signal.SIGTERM)
    assert first.wait_exit() == 0
    (first.state_dir / "queue" / f"{job}-small.yaml").write_text(SHORT_JOB.format(distance=1.5))

    second = daemons(patch=observer_patch(tmp_path / "moves.log")).start()
    end = second.wait_terminal(job)
    assert end["event"] == "rejected" and "changed since it was accepted" in end["reason"], end
    assert second.request("resume")["ok"] is True
    time.sleep(0.3)
    assert observed_moves(tmp_path / "moves.log") == []
