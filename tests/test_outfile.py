"""Files written for the user (cfstream.outfile): refused before the work unless a regular file
or a character device, never blocking on a FIFO, never left half-written, no stray temporary
kept after a kill; one written while the work runs (open_in_place) checked the same way."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading

import pytest

from cfstream.errors import ConfigError
from cfstream.outfile import check_writable, open_in_place, open_output


def test_a_regular_file_a_new_one_and_dev_null_may_be_written(tmp_path):
    existing = tmp_path / "old.csv"
    existing.write_text("old")
    for path in (existing, tmp_path / "new.csv", "/dev/null"):
        check_writable(str(path), "--log")
        with open_output(str(path), "--log") as stream:
            stream.write(b"new")
    assert existing.read_text() == "new" and (tmp_path / "new.csv").read_text() == "new"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["new.csv", "old.csv"]  # no temporary


@pytest.mark.parametrize("kind", ["fifo", "socket", "directory"])
def test_anything_else_is_refused_before_the_work(tmp_path, kind):
    path = tmp_path / "log.csv"
    if kind == "fifo":
        os.mkfifo(path)
    elif kind == "socket":
        server = socket.socket(socket.AF_UNIX)
        server.bind(str(path))
        server.close()
    else:
        path.mkdir()
    with pytest.raises(ConfigError) as info:
        check_writable(str(path), "--log")
    assert info.value.key == "--log" and str(path) in str(info.value)


def _in_time(work, timeout=10.0):
    """Run ``work`` in a thread; fail (instead of hanging the suite) if it blocks."""
    outcome = []
    thread = threading.Thread(target=lambda: outcome.append(_capture(work)), daemon=True)
    thread.start()
    thread.join(timeout)
    assert not thread.is_alive(), "blocked"
    return outcome[0]


def _capture(work):
    try:
        work()
    except Exception as exc:  # handed to the test to judge
        return exc
    return None


@pytest.mark.parametrize("reader", [False, True])
def test_a_fifo_swapped_in_after_the_check_neither_blocks_nor_is_written(tmp_path, reader):
    # B8: open() of a FIFO blocked after the move with the drives still enabled
    path = tmp_path / "log.csv"
    check_writable(str(path), "--log")  # nothing there yet: fine
    os.mkfifo(path)
    held = os.open(path, os.O_RDONLY | os.O_NONBLOCK) if reader else None
    try:
        def write():
            with open_output(str(path), "--log") as stream:
                stream.write(b"x")
        error = _in_time(write)
    finally:
        if held is not None:
            os.close(held)
    # written beside it and renamed onto its name, which opens nothing: the FIFO is replaced
    assert error is None
    assert not path.is_fifo() and path.read_bytes() == b"x"


def test_a_character_device_is_written_in_place_and_its_failure_is_an_oserror():
    with pytest.raises(OSError) as info, open_output("/dev/full", "--log") as stream:
        stream.write(b"x" * 10)
        stream.flush()
    assert info.value.strerror == os.strerror(28)  # ENOSPC


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path):
    path = tmp_path / "log.csv"
    path.write_text("old")
    with pytest.raises(RuntimeError), open_output(str(path), "--log") as stream:
        stream.write(b"half")
        raise RuntimeError("the disk filled")
    assert path.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["log.csv"]


KILLED_MIDWAY = """
import os, signal, sys
from cfstream.outfile import open_output
with open_output(sys.argv[1], "--log") as stream:
    stream.write(b"half")
    stream.flush()
    os.kill(os.getpid(), signal.SIGKILL)
"""


def test_a_kill_midway_leaves_the_old_file_and_its_temporary_goes_with_the_next_write(tmp_path):
    path = tmp_path / "log.csv"
    path.write_text("old")
    child = subprocess.run([sys.executable, "-c", KILLED_MIDWAY, str(path)], timeout=60,
                           check=False)
    assert child.returncode == -signal.SIGKILL
    assert path.read_text() == "old"
    strays = [p.name for p in tmp_path.iterdir() if p.name != "log.csv"]
    assert len(strays) == 1 and strays[0].endswith(".tmp")  # what SIGKILL cannot clean up
    with open_output(str(path), "--log") as stream:
        stream.write(b"new")
    assert [p.name for p in tmp_path.iterdir()] == ["log.csv"]
    assert path.read_text() == "new"


def test_a_temporary_of_a_live_writer_is_left_alone(tmp_path):
    path = tmp_path / "log.csv"
    live = tmp_path / f".log.csv.cfstream-{os.getppid()}.tmp"
    live.write_text("someone is writing")
    with open_output(str(path), "--log") as stream:
        stream.write(b"new")
    assert live.exists()


def test_a_mode_given_is_exact_whatever_the_umask_and_the_file_replaced(tmp_path):
    # a password file or the user's own config keeps who may read it (identify --write-config)
    path = tmp_path / "secret"
    path.write_text("old")
    path.chmod(0o644)
    previous = os.umask(0)
    try:
        with open_output(str(path), "--set-password", mode=0o600) as stream:
            stream.write(b"new")
    finally:
        os.umask(previous)
    assert path.read_bytes() == b"new" and path.stat().st_mode & 0o777 == 0o600
    assert os.listdir(tmp_path) == ["secret"]


def test_the_daemons_durable_write_shares_the_temporary_and_its_cleanup(tmp_path):
    # durable.write_atomically goes through the same replacing(): a failed write leaves the
    # old file and no temporary, a written one has exactly its mode
    from cfstream.streamer.durable import write_atomically

    path = tmp_path / "state.json"
    write_atomically(str(path), b"{}", mode=0o640)
    assert path.stat().st_mode & 0o777 == 0o640
    with pytest.raises(OSError):
        write_atomically(str(tmp_path / "missing" / "state.json"), b"{}")
    os.mkfifo(tmp_path / ".state.json.tmp")  # a crash's leftover: removed, never opened
    write_atomically(str(path), b"[]")
    assert path.read_bytes() == b"[]" and sorted(os.listdir(tmp_path)) == ["state.json"]


def test_in_place_a_regular_file_is_emptied_and_written_as_it_is_and_a_device_too(tmp_path):
    path = tmp_path / "bus.log"
    path.write_text("an earlier, longer log")
    inode = path.stat().st_ino
    for target in (path, tmp_path / "new.log", os.devnull):
        with open_in_place(str(target), "--log-can") as stream:
            stream.write(b"new")
            assert stream.name == str(target)  # (python-can's TRC writer prints it)
    assert path.read_bytes() == b"new" and path.stat().st_ino == inode  # no temporary
    assert (tmp_path / "new.log").read_bytes() == b"new"
    assert sorted(os.listdir(tmp_path)) == ["bus.log", "new.log"]


def test_in_place_new_leaves_whatever_is_there(tmp_path):
    path = tmp_path / "bus.log"
    path.write_text("old")
    os.mkfifo(tmp_path / "fifo.log")
    for there in (path, tmp_path / "fifo.log"):  # a FIFO is not even opened
        error = _in_time(lambda there=there: open_in_place(str(there), "--log-can", new=True))
        assert isinstance(error, FileExistsError)
    assert path.read_text() == "old"


@pytest.mark.parametrize("reader", [False, True])
def test_in_place_a_fifo_is_refused_at_once(tmp_path, reader):
    path = tmp_path / "bus.log"
    os.mkfifo(path)
    held = os.open(path, os.O_RDONLY | os.O_NONBLOCK) if reader else None
    try:
        error = _in_time(lambda: open_in_place(str(path), "--log-can"))
    finally:
        if held is not None:
            os.close(held)
    assert isinstance(error, ConfigError)
    assert str(error) == f"--log-can: {path} is a FIFO, not a regular file"
