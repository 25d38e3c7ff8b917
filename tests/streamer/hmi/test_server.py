"""The HMI's server without a browser (aiohttp's test client): what it serves, who may act,
CSRF refusals, and job files refused before anything moves.

The daemon is a stand-in here (:class:`FakeDaemon` answers the control socket's requests and
records them), so that "nothing moved" is "no request reached the daemon"; test_feed.py and
test_browser.py use a real one.
"""

from __future__ import annotations

import asyncio
import json
import re
from collections.abc import Mapping
from typing import Any

import pytest
from aiohttp.test_utils import TestClient, TestServer
from hmi_support import PASSWORD, log_in, same_origin

from cfstream.streamer.daemon.control import DaemonUnreachable
from cfstream.streamer.hmi import server
from cfstream.streamer.hmi.access import COOKIE, Access
from cfstream.streamer.hmi.feed import Feed
from cfstream.streamer.hmi.server import CSP, STATIC_TYPES, make_app
from cfstream.streamer.passwords import hash_password
from cfstream.textfile import MAX_FILE_BYTES

HASH = hash_password(PASSWORD)
TELEMETRY = {"ok": True, "state": "idle", "held": None, "current": None, "queue": 0,
             "axes": {"trolley": {"position": 0.0, "velocity": 0.0, "command": 0.0,
                                  "sway": None, "state": "Standstill"}},
             "last_move": None}


class FakeDaemon:
    """Answers like the daemon; ``requests`` holds every op asked, ``up`` False makes it
    unreachable."""

    def __init__(self) -> None:
        self.requests: list[dict[str, Any]] = []
        self.up = True

    def __call__(self, state_dir: str, request: Mapping[str, Any],
                 timeout: float) -> dict[str, Any]:
        if not self.up:
            raise DaemonUnreachable("cannot reach the daemon at test: gone")
        self.requests.append(dict(request))
        op = request["op"]
        if op == "telemetry":
            return TELEMETRY
        if op == "status":
            return {"ok": True, "state": "idle", "queue": [], "last_results": []}
        if op == "submit":
            return {"ok": True, "job": "000001", "name": request["name"], "position": 1,
                    "held": None}
        if op == "cycle_log":
            return {"ok": True, "job": "000007", "csv": "k,t\n0,0.0\n"}
        return {"ok": True, "stopping": None}

    def ops(self, *ignored: str) -> list[str]:
        return [r["op"] for r in self.requests if r["op"] not in ignored]

    def moving_ops(self) -> list[str]:
        """The requests that act on the machine (not the poller's reads)."""
        return [op for op in self.ops() if op in ("submit", "stop", "cancel", "resume")]


def run(scenario: Any, daemon: FakeDaemon | None = None, password: str | None = HASH,
        hosts: tuple[str, ...] = ("127.0.0.1",)) -> Any:
    """Run ``scenario(client, daemon)`` against a fresh app."""
    daemon = daemon or FakeDaemon()

    async def main() -> Any:
        app = make_app(Feed("state", call=daemon), Access(password), hosts)
        async with TestClient(TestServer(app, host="127.0.0.1")) as client:
            return await scenario(client, daemon)
    return asyncio.run(main())


@pytest.fixture(autouse=True)
def no_login_delay(monkeypatch):
    monkeypatch.setattr(server, "LOGIN_DELAY_S", 0.0)


def test_the_page_has_no_inline_script_and_a_strict_policy():
    async def scenario(client, daemon):
        page = await client.get("/")
        html = await page.text()
        assert page.headers["Content-Security-Policy"] == CSP
        assert "'unsafe-inline'" not in CSP and "script-src 'self'" in CSP
        for script in re.findall(r"<script[^>]*>(.*?)</script>", html, re.S):
            assert not script.strip(), "inline script"
        assert not re.search(r"\son\w+\s*=", html), "inline event handler"
        assert page.headers["X-Frame-Options"] == "DENY"
        for name in STATIC_TYPES:
            reply = await client.get(f"/static/{name}")
            assert reply.status == 200 and reply.content_type == STATIC_TYPES[name], name
        for bad in ("/static/server.py", "/static/..%2Fserver.py", "/static/uPlot.LICENSE"):
            assert (await client.get(bad)).status == 404, bad
        app_js = await (await client.get("/static/app.js")).text()
        assert "innerHTML" not in app_js and "insertAdjacentHTML" not in app_js
    run(scenario)


def test_a_foreign_host_name_is_refused():
    """A DNS-rebinding page reaches the loopback server under its own name: refused."""
    async def scenario(client, daemon):
        reply = await client.get("/api/session", headers={"Host": "evil.example:8035"})
        assert reply.status == 421
        assert (await client.get("/api/session")).status == 200
    run(scenario)


def test_reading_needs_no_login_but_acting_does():
    async def scenario(client, daemon):
        session = await (await client.get("/api/session")).json()
        assert session == {"ok": True, "login_enabled": True, "logged_in": False, "csrf": None}
        for path in ("/api/stop", "/api/cancel", "/api/resume"):
            reply = await client.post(path, json={}, headers=same_origin(client))
            assert reply.status == 401, path
            assert "log in" in (await reply.json())["error"]
        reply = await client.post("/api/submit?name=a.yaml", data=b"axis: trolley\n",
                                  headers=same_origin(client,
                                                      **{"Content-Type":
                                                         "application/octet-stream"}))
        assert reply.status == 401
        download = await client.get("/api/cycle_log")
        assert download.status == 200 and download.content_type == "text/csv"
        assert download.headers["Content-Disposition"] == \
            'attachment; filename="cycles-000007.csv"'
        return daemon.moving_ops()
    assert run(scenario) == []


def test_a_wrong_password_opens_no_session_and_without_a_password_file_none_can():
    async def scenario(client, daemon):
        reply = await client.post("/api/login", json={"password": "guess"},
                                  headers=same_origin(client))
        assert reply.status == 401 and COOKIE not in reply.cookies
        assert (await client.post("/api/stop", json={}, headers=same_origin(client))
                ).status == 401
    run(scenario)

    async def read_only(client, daemon):
        reply = await client.post("/api/login", json={"password": PASSWORD},
                                  headers=same_origin(client))
        assert reply.status == 403 and "read-only" in (await reply.json())["error"]
    run(read_only, password=None)


def test_csrf_refusals_move_nothing():
    async def scenario(client, daemon):
        csrf = await log_in(client)
        refusals = {
            "no token": same_origin(client),
            "a wrong token": same_origin(client, **{"X-CSRF-Token": csrf[:-1] + "x"}),
            "another origin": {"Origin": "http://evil.example", "X-CSRF-Token": csrf},
            "no origin": {"X-CSRF-Token": csrf},
            "a cross-site fetch": same_origin(client, **{"X-CSRF-Token": csrf,
                                                         "Sec-Fetch-Site": "cross-site"}),
        }
        for what, headers in refusals.items():
            reply = await client.post("/api/stop", json={}, headers=headers)
            assert reply.status == 403, what
        form = await client.post("/api/stop", data="x=1", headers=same_origin(
            client, **{"X-CSRF-Token": csrf,
                       "Content-Type": "application/x-www-form-urlencoded"}))
        assert form.status == 415
        assert daemon.moving_ops() == []
        reply = await client.post("/api/stop", json={},
                                  headers=same_origin(client, **{"X-CSRF-Token": csrf}))
        assert reply.status == 200
        assert daemon.moving_ops() == ["stop"]
        logout = await client.post("/api/logout",
                                   headers=same_origin(client, **{"X-CSRF-Token": csrf}))
        assert logout.status == 200
        again = await client.post("/api/stop", json={},
                                  headers=same_origin(client, **{"X-CSRF-Token": csrf}))
        assert again.status == 401
        return daemon.moving_ops()
    assert run(scenario) == ["stop"]


def test_job_files_too_large_or_not_text_are_refused_before_the_daemon():
    async def scenario(client, daemon):
        csrf = await log_in(client)
        octets = same_origin(client, **{"X-CSRF-Token": csrf,
                                        "Content-Type": "application/octet-stream"})
        big = await client.post("/api/submit?name=big.yaml",
                                data=b"#" * (MAX_FILE_BYTES + 1), headers=octets)
        assert big.status == 413
        assert (await big.json())["error"] == \
            f"job file big.yaml is larger than {MAX_FILE_BYTES} bytes"
        binary = await client.post("/api/submit?name=b.yaml", data=b"axis: \xff\xfe",
                                   headers=octets)
        assert binary.status == 400 and "not UTF-8" in (await binary.json())["error"]
        named = await client.post("/api/submit?name=../x.yaml", data=b"a: 1", headers=octets)
        assert named.status == 400 and (await named.json())["key"] == "name"
        as_json = await client.post("/api/submit?name=a.yaml", json={"text": "a"},
                                    headers=same_origin(client, **{"X-CSRF-Token": csrf}))
        assert as_json.status == 415
        assert daemon.moving_ops() == []
        good = await client.post("/api/submit?name=a.yaml", data=b"axis: trolley\n",
                                 headers=octets)
        assert good.status == 200 and (await good.json())["job"] == "000001"
        [submitted] = [r for r in daemon.requests if r["op"] == "submit"]
        assert submitted == {"op": "submit", "name": "a.yaml", "text": "axis: trolley\n"}
    run(scenario)


def test_events_stream_the_daemons_state_and_say_when_it_is_gone():
    async def scenario(client, daemon):
        reply = await client.get("/api/events")
        assert reply.content_type == "text/event-stream"
        assert reply.headers["Content-Security-Policy"] == CSP
        seen: list[tuple[str, dict[str, Any]]] = []

        async def until(kind, predicate):
            while True:
                event = (await reply.content.readuntil(b"\n\n")).decode()
                name = re.search(r"^event: (\w+)$", event, re.M).group(1)
                data = json.loads(re.search(r"^data: (.*)$", event, re.M).group(1))
                seen.append((name, data))
                if name == kind and predicate(data):
                    return data
        await until("link", lambda d: d["connected"])
        await until("status", lambda d: d["queue"] == [])
        tick = await until("tick", lambda d: True)
        assert tick["state"] == "idle" and tick["axes"]["trolley"]["state"] == "Standstill"
        daemon.up = False
        down = await until("link", lambda d: not d["connected"])
        assert "gone" in down["error"] and down["retry_s"] > 0
        daemon.up = True
        await until("link", lambda d: d["connected"])
        await until("tick", lambda d: True)
        reply.close()
        return [name for name, _ in seen]
    kinds = run(scenario)
    assert kinds.count("tick") >= 2 and "status" in kinds


def test_an_unreachable_daemon_is_a_clear_refusal():
    async def scenario(client, daemon):
        csrf = await log_in(client)
        daemon.up = False
        reply = await client.post("/api/stop", json={},
                                  headers=same_origin(client, **{"X-CSRF-Token": csrf}))
        assert reply.status == 503
        assert "cannot be reached" in (await reply.json())["error"]
    run(scenario)


def test_with_no_page_open_the_daemon_is_not_asked():
    async def scenario(client, daemon):
        await asyncio.sleep(0.3)  # six polls' time at 20 Hz
        idle = daemon.ops()
        events = await client.get("/api/events")
        await events.content.readuntil(b"\n\n")
        events.close()
        return idle, daemon.ops()
    idle, watched = run(scenario)
    assert idle == [] and "telemetry" in watched
