"""Harness for the HMI's tests: ``cfstream hmi`` as its own process, and Debian's chromium.

:class:`HmiProcess` starts the HMI on a free loopback port for a daemon's state directory
(tests/daemon_support.py runs the daemon), with a password file. :func:`launch_chromium`
starts the system's headless chromium through Playwright (its own browser downloads are never
fetched: the machine reaches package registries only). Where chromium or Playwright is
missing the browser tests skip, saying why, unless ``CFSTREAM_REQUIRE_BROWSER=1`` (set by
.ci/run) makes that a failure: CI must not pass with no browser test run. Holds no tests.
"""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import tempfile
import urllib.error
import urllib.request
from pathlib import Path
from typing import Any

import pytest
from daemon_support import REPO, end_process, wait_until

from cfstream.streamer.hmi.access import COOKIE

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                 "--no-first-run", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync"]
PASSWORD = "correct horse"


def same_origin(client: Any, **headers: str) -> dict[str, str]:
    """Headers of a request from the page itself (aiohttp's test ``client``), and ``headers``."""
    return {"Origin": str(client.make_url("")).rstrip("/"), **headers}


async def log_in(client: Any) -> str:
    """Log in through aiohttp's test ``client`` with PASSWORD; the session's CSRF token. The
    cookie is checked to be HttpOnly and SameSite=Strict."""
    reply = await client.post("/api/login", json={"password": PASSWORD},
                              headers=same_origin(client))
    assert reply.status == 200, await reply.text()
    body = await reply.json()
    cookie = reply.cookies[COOKIE]
    assert cookie["samesite"] == "Strict" and cookie["httponly"]
    return str(body["csrf"])


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def write_password(path: Path, password: str = PASSWORD) -> Path:
    subprocess.run([sys.executable, "-m", "cfstream", "hmi", "--set-password", str(path)],
                   input=f"{password}\n", text=True, check=True, capture_output=True)
    return path


class HmiProcess:
    """``cfstream hmi`` for the daemon at ``state_dir``; ``url`` once started."""

    def __init__(self, root: Path, state_dir: Path, *, password: bool = True,
                 nice: int = 0, rate: float | None = None) -> None:
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.log_path = root / f"hmi-{self.port}.log"
        self.password_file = write_password(root / "hmi.password") if password else None
        # ``nice``: the priority deploy/cfstream-hmi.service gives it (Nice=10), for the bench
        self.args = [*(["nice", "-n", str(nice)] if nice else []), sys.executable, "-m",
                     "cfstream", "hmi", "--state-dir", str(state_dir), "--port", str(self.port),
                     *(["--rate", str(rate)] if rate is not None else [])]
        if self.password_file is not None:
            self.args += ["--password-file", str(self.password_file)]
        self.process: subprocess.Popen[bytes] | None = None

    def start(self) -> HmiProcess:
        with open(self.log_path, "wb") as log:
            self.process = subprocess.Popen(self.args, cwd=REPO, stdin=subprocess.DEVNULL,
                                            stdout=log, stderr=log)
        wait_until(self._up, 30, f"the HMI at {self.url}")
        return self

    def _up(self) -> bool:
        assert self.process is not None
        if self.process.poll() is not None:
            raise AssertionError(f"hmi exited {self.process.returncode}:\n{self.log()}")
        try:
            with urllib.request.urlopen(f"{self.url}/api/session", timeout=2):
                return True
        except (urllib.error.URLError, OSError):
            return False

    def log(self) -> str:
        return self.log_path.read_text() if self.log_path.exists() else ""

    def close(self) -> None:
        end_process(self.process, 10)


def flood(port: int, streams: int = 200, bare: int = 200) -> None:
    """``streams`` pages that open the event stream, read its first event and drop it, then
    ``bare`` connections dropped before their request: what must leave nothing behind."""
    request = (f"GET /api/events HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\n"
               "Accept: text/event-stream\r\n\r\n").encode()
    for _ in range(streams):
        with socket.create_connection(("127.0.0.1", port), timeout=30) as page:
            page.sendall(request)
            seen = b""
            while b"\n\n" not in seen.partition(b"\r\n\r\n")[2]:  # the first event
                chunk = page.recv(65536)
                if not chunk:
                    break
                seen += chunk
    for _ in range(bare):
        socket.create_connection(("127.0.0.1", port), timeout=30).close()


def unavailable(reason: str) -> None:
    """Skip the calling test saying why, or fail it where CFSTREAM_REQUIRE_BROWSER=1."""
    if os.environ.get("CFSTREAM_REQUIRE_BROWSER") == "1":
        pytest.fail(f"browser tests required (CFSTREAM_REQUIRE_BROWSER=1) but {reason}")
    pytest.skip(reason)


def launch_chromium(playwright: Any) -> Any:
    """Debian's chromium, headless, with a fresh profile (removed with the browser's
    temporary directory by the caller's tmp_path); skips (or fails in CI) without it."""
    if not os.access(CHROMIUM, os.X_OK):
        unavailable(f"{CHROMIUM} is not installed (apt-get install chromium)")
    profile = tempfile.mkdtemp(prefix="cfstream-chromium-")
    try:
        return playwright.chromium.launch_persistent_context(
            profile, executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS,
            viewport={"width": 1280, "height": 900})
    except Exception as exc:  # a browser that does not start: skipped (or failed in CI)
        shutil.rmtree(profile, ignore_errors=True)
        unavailable(f"chromium does not start: {str(exc).splitlines()[0]}")
        raise


def sync_playwright() -> Any:
    """Playwright's sync API (skips, or fails in CI, when it is not installed)."""
    try:
        from playwright.sync_api import sync_playwright as start
    except ImportError:
        unavailable("playwright is not installed (pip install playwright)")
        raise
    return start()


