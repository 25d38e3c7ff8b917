"""Fixtures for the daemon's in-process tests: a fresh state on its own spool and journal."""

from __future__ import annotations

import threading

import pytest

from cfstream.streamer.daemon.journal import Journal
from cfstream.streamer.daemon.spool import Spool
from cfstream.streamer.daemon.state import DaemonState


@pytest.fixture
def state(tmp_path):
    """A fresh daemon state with its spool and journal on ``tmp_path``; its cancel event is
    the one a motion thread would be given."""
    with Journal(str(tmp_path / "journal.jsonl")) as journal:
        yield DaemonState(journal, Spool(str(tmp_path)), threading.Event())
