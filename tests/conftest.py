"""Shared fixtures: the repository's own default configuration and example jobs."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import pytest

from cfstream.streamer.config import Config, StopPolicy, load_config

REPO_ROOT = Path(__file__).resolve().parent.parent

# ``python -m pytest`` puts the working directory on sys.path, where the repository's folders
# would import as generic top-level packages (``import profiles``): a stale import would then
# pass here and fail once installed. Only the ``cfstream`` namespace may be importable.
sys.path[:] = [entry for entry in sys.path if Path(entry or ".").resolve() != REPO_ROOT]


def pytest_configure(config: pytest.Config) -> None:
    """Run hypothesis without its per-example deadline (200 ms of wall clock): a loaded
    machine stalls an example past it with no bug in sight, and hypothesis reports that as a
    failure ("Unreliable test timings"). Only where its plugin is on: tests/vcan/run turns it
    off (its imports cost seconds in the VM)."""
    if config.pluginmanager.has_plugin("hypothesispytest"):
        from hypothesis import settings

        settings.register_profile("cfstream", deadline=None)
        settings.load_profile("cfstream")


@pytest.fixture(scope="session")
def repo_root() -> Path:
    """The repository's top directory (config.yaml, examples/)."""
    return REPO_ROOT


@pytest.fixture(scope="session")
def crane_config() -> Config:
    """The default config.yaml: the paper's crane on the plant drive."""
    return load_config(REPO_ROOT / "config.yaml")


@pytest.fixture(scope="session")
def ramp_stop_config(crane_config: Config) -> Config:
    """config.yaml with the operator's stop the a_max ramp (``stops: {operator: ramp}``): a
    cancel then leaves the load swinging, as a trip does (the tests of what comes after)."""
    return dataclasses.replace(crane_config, stops=StopPolicy(operator="ramp"))


@pytest.fixture
def daemons(tmp_path):
    """``make(**options)`` starts a daemon process on ``tmp_path`` (daemon_support);
    every one started is closed after the test."""
    from daemon_support import DaemonProcess

    started = []

    def make(**options):
        daemon = DaemonProcess(tmp_path, **options)
        started.append(daemon)
        return daemon

    yield make
    for daemon in started:
        daemon.close()
