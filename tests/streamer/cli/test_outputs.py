"""Files the CLI writes: a FIFO or device refused before anything is enabled (B8), a log that
fails after the move reported in one line after the summary (B13), report --out not made from
the root (its parent must exist)."""

from __future__ import annotations

import os
import resource
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from cfstream.streamer.cli.main import main

ROOT = Path(__file__).resolve().parents[3]
JOB = str(ROOT / "examples/jobs/trolley-4m.yaml")
CONFIG = ("--config", str(ROOT / "config.yaml"))
CAN_CONFIG = ("--config", str(ROOT / "examples/config-can-virtual.yaml"))


def cli(*argv, timeout=120, limit_file_size=None):
    """``cfstream *argv`` as its own process (a hang fails the test instead of the suite)."""
    def limited():
        if limit_file_size is not None:  # writes past it fail with EFBIG, as on a full disk
            signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
            resource.setrlimit(resource.RLIMIT_FSIZE, (limit_file_size, limit_file_size))
    return subprocess.run([sys.executable, "-m", "cfstream", *argv], capture_output=True,
                          text=True, timeout=timeout, preexec_fn=limited, check=False)


def test_a_log_that_fails_after_the_move_is_one_line_after_the_summary():
    # B13: /dev/full made a traceback, exit 1 and no summary after a completed move
    done = cli("run", JOB, *CONFIG, "--speed", "fast", "--log", "/dev/full")
    assert done.returncode == 1
    assert done.stdout.startswith("trolley-4m: done\n")
    assert "warning: the cycle log was not written: cannot write /dev/full: No space" in (
        done.stdout)
    assert done.stderr.splitlines() == [
        "cfstream run: error: --log: cannot write /dev/full: No space left on device"]


def test_a_full_disk_leaves_no_torn_log_and_no_temporary(tmp_path):
    log = tmp_path / "cycles.csv"
    done = cli("run", JOB, *CONFIG, "--speed", "fast", "--log", str(log), "--json",
               limit_file_size=4096)  # the log of this move is about 60 KB
    assert done.returncode == 1 and "Traceback" not in done.stderr
    assert '"status": "done"' in done.stdout
    assert len(done.stderr.splitlines()) == 1 and "File too large" in done.stderr
    assert list(tmp_path.iterdir()) == []  # neither a torn cycles.csv nor its temporary


@pytest.mark.parametrize("option", ["--log", "--log-can"])
def test_a_fifo_is_refused_before_anything_is_enabled(tmp_path, option):
    # B8: the open blocked (--log after the move, drives enabled; --log-can before enable)
    fifo = tmp_path / ("bus.asc" if option == "--log-can" else "cycles.csv")
    os.mkfifo(fifo)
    reader = os.open(fifo, os.O_RDONLY | os.O_NONBLOCK)  # a reader there: an open would work
    try:
        config = CAN_CONFIG if option == "--log-can" else CONFIG
        done = cli("run", JOB, *config, "--speed", "fast", option, str(fifo), timeout=60)
    finally:
        os.close(reader)
    assert (done.returncode, done.stdout) == (2, "")
    assert done.stderr.splitlines() == [
        f"cfstream run: {option}: {fifo} is a FIFO, not a regular file"]


def test_a_figure_into_a_fifo_is_refused_before_the_simulation(tmp_path, capsys):
    fifo = tmp_path / "move.png"
    os.mkfifo(fifo)
    assert main(["simulate", JOB, *CONFIG, "--plot", str(fifo)]) == 2
    out = capsys.readouterr()
    assert out.out == "" and out.err.splitlines() == [
        f"cfstream simulate: --plot: {fifo} is a FIFO, not a regular file"]


def test_report_makes_its_directory_but_not_a_chain_of_parents(tmp_path, capsys):
    # "report --out /nonexistent/a/b" once made the directories from the root
    missing = tmp_path / "nonexistent" / "a" / "b"
    assert main(["report", "--out", str(missing), "--points", "7"]) == 2
    err = capsys.readouterr().err
    assert err.splitlines() == [f"cfstream report: --out: no directory {missing.parent}: the "
                                f"report makes {missing}, not its parents"]
    assert not (tmp_path / "nonexistent").exists()
    afile = tmp_path / "file"
    afile.write_text("")
    assert main(["report", "--out", str(afile), "--points", "7"]) == 2
    assert f"{afile} is not a directory" in capsys.readouterr().err
