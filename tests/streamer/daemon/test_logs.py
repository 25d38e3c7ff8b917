"""Daemon logs: one line per event; syslog priority prefixes when stderr is the journal."""

from __future__ import annotations

import logging
import os
import sys

import pytest

from cfstream.streamer.logs import configure_logging, quiet_library_logs


@pytest.fixture
def stderr_file(tmp_path):
    """A file to stand in for stderr (tests patch it in themselves: pytest's capture
    re-installs its own stderr at each test phase)."""
    root = logging.getLogger()
    saved = root.handlers[:], root.level
    with open(tmp_path / "stderr", "w") as handle:
        yield handle
    root.handlers[:], level = saved
    root.setLevel(level)


def _logged(handle):
    logging.getLogger("cfstream.test").warning("queue held:\ncheck")
    handle.flush()
    with open(handle.name) as written:
        return written.read()


def test_under_systemd_each_line_carries_its_priority(stderr_file, monkeypatch):
    monkeypatch.setattr(sys, "stderr", stderr_file)
    info = os.fstat(stderr_file.fileno())
    configure_logging({"JOURNAL_STREAM": f"{info.st_dev}:{info.st_ino}"})
    assert _logged(stderr_file) == "<4>queue held: | check\n"


def test_on_a_terminal_each_line_carries_time_and_level(stderr_file, monkeypatch):
    monkeypatch.setattr(sys, "stderr", stderr_file)
    configure_logging({"JOURNAL_STREAM": "1:2"})  # someone else's stream: not ours
    line = _logged(stderr_file)
    assert line.endswith(" WARNING queue held: | check\n") and line.count("\n") == 1


def test_canopen_records_reach_the_daemons_log_though_the_command_line_drops_them(
        stderr_file, monkeypatch):
    monkeypatch.setattr(sys, "stderr", stderr_file)
    canopen_log = logging.getLogger("canopen.sdo.client")
    saved = logging.getLogger("canopen").handlers[:]
    try:
        quiet_library_logs()  # every command does this (cfstream.streamer.cli.main)
        assert any(isinstance(h, logging.NullHandler)  # so no last-resort printing
                   for h in logging.getLogger("canopen").handlers)
        configure_logging({})  # the daemon's root handler
        canopen_log.warning("SDO abort 0x06020000")
        stderr_file.flush()
        with open(stderr_file.name) as written:
            assert "WARNING SDO abort 0x06020000" in written.read()
    finally:
        logging.getLogger("canopen").handlers[:] = saved
