"""Shared fixtures: the repository's own default configuration and example jobs."""

from __future__ import annotations

from pathlib import Path

import pytest

from streamer.config import Config, load_config

REPO_ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="session")
def repo_root() -> Path:
    """The repository's top directory (config.yaml, examples/)."""
    return REPO_ROOT


@pytest.fixture(scope="session")
def crane_config() -> Config:
    """The default config.yaml: the paper's crane on the plant drive."""
    return load_config(REPO_ROOT / "config.yaml")


@pytest.fixture
def daemons(tmp_path):
    """``make(**options)`` starts a daemon process on ``tmp_path`` (test_daemon_harness);
    every one started is closed after the test."""
    from test_daemon_harness import DaemonProcess

    started = []

    def make(**options):
        daemon = DaemonProcess(tmp_path, **options)
        started.append(daemon)
        return daemon

    yield make
    for daemon in started:
        daemon.close()
