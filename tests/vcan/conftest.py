"""The SocketCAN loopback suite: vcan0, the drive emulator in its own process.

Every test here needs a kernel with AF_CAN and a vcan0 interface; without them the tests are
skipped with the reason (this host's kernel: errno 97). ``tests/vcan/run`` provides both,
natively or in a small VM. One ``cfstream emulate`` process serves the session: it is started
when pytest starts (its imports then overlap with collection, which matters in a software-
emulated VM), and every test begins with an NMT reset of the emulated node, which clears any
fault a previous test injected.
"""

from __future__ import annotations

import os
import select
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest
import yaml
from vcan_support import REPO, vcan_config_tree, vcan_unavailable

#: how long the emulator process may take to import and join the bus (a TCG VM is slow)
STARTUP_TIMEOUT = 300.0


def _start_emulator(config_path: Path) -> subprocess.Popen:
    env = dict(os.environ, PYTHONDONTWRITEBYTECODE="1", PYTHONUNBUFFERED="1")
    return subprocess.Popen([sys.executable, "-m", "cfstream", "emulate", "--config",
                             str(config_path)], cwd=REPO, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)


_REASON = vcan_unavailable()
_SESSION: dict = {}


def pytest_configure(config: pytest.Config) -> None:
    if _REASON is not None:
        return
    directory = Path(tempfile.mkdtemp(prefix="cfstream-vcan-"))
    path = directory / "config-vcan.yaml"
    path.write_text(yaml.safe_dump(vcan_config_tree()))
    _SESSION.update(config_path=path, process=_start_emulator(path))


def pytest_unconfigure(config: pytest.Config) -> None:
    process = _SESSION.get("process")
    if process is not None and process.poll() is None:
        process.send_signal(signal.SIGTERM)
        try:
            process.wait(timeout=30)
        except subprocess.TimeoutExpired:
            process.kill()


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    here = Path(__file__).parent
    for item in items:
        if here in Path(item.fspath).parents:
            item.add_marker(pytest.mark.vcan)
            if _REASON is not None:
                item.add_marker(pytest.mark.skip(reason=_REASON))


@pytest.fixture(scope="session")
def emulator() -> Path:
    """The running emulator process (once it is on the bus); yields its config file."""
    process = _SESSION["process"]
    deadline = time.monotonic() + STARTUP_TIMEOUT
    output = []
    while time.monotonic() < deadline:
        ready, _, _ = select.select([process.stdout], [], [], 1.0)
        if ready:
            line = process.stdout.readline()
            if not line:
                break
            output.append(line)
            if line.startswith("emulating axis"):
                return _SESSION["config_path"]
        if process.poll() is not None:
            break
    pytest.fail(f"cfstream emulate did not come up: {''.join(output) or process.poll()}")
