"""The HMI against a real daemon (on the in-process plant, fast): a daemon not yet there is
shown disconnected and found once it starts; job files the daemon refuses (not YAML, invalid)
come back with its one-line reason and the key at fault, and nothing moves."""

from __future__ import annotations

import asyncio
import json
import re

from aiohttp.test_utils import TestClient, TestServer
from daemon_support import DaemonProcess
from hmi_support import PASSWORD, log_in, same_origin

from cfstream.streamer.hmi.access import Access
from cfstream.streamer.hmi.feed import Feed
from cfstream.streamer.hmi.server import make_app
from cfstream.streamer.passwords import hash_password


def _client(state_dir) -> TestClient:
    app = make_app(Feed(str(state_dir)), Access(hash_password(PASSWORD)), ("127.0.0.1",))
    return TestClient(TestServer(app, host="127.0.0.1"))


async def _next_link(reply) -> dict:
    while True:
        event = (await reply.content.readuntil(b"\n\n")).decode()
        if event.startswith("event: link\n"):
            return json.loads(re.search(r"^data: (.*)$", event, re.M).group(1))


def test_a_closed_daemon_is_shown_disconnected_and_retried(tmp_path):
    daemon = DaemonProcess(tmp_path)

    async def main():
        async with _client(daemon.state_dir) as client:
            events = await client.get("/api/events")
            first = await _next_link(events)
            assert not first["connected"] and "cannot reach the daemon" in first["error"]
            again = await _next_link(events)  # retried, still down
            assert not again["connected"] and again["t"] - first["t"] >= 0.5 * first["retry_s"]
            await asyncio.to_thread(daemon.start)
            while not (await _next_link(events))["connected"]:
                pass
            events.close()
    try:
        asyncio.run(main())
    finally:
        daemon.close()


def test_job_files_the_daemon_refuses_move_nothing(tmp_path):
    daemon = DaemonProcess(tmp_path).start()

    async def main():
        async with _client(daemon.state_dir) as client:
            csrf = await log_in(client)
            headers = same_origin(client, **{"X-CSRF-Token": csrf,
                                             "Content-Type": "application/octet-stream"})
            replies = {}
            for name, text in (("not-yaml.yaml", "axis: [trolley\n"),
                               ("invalid.yaml", "axis: trolley\ndistance: far\n"),
                               ("unknown-axis.yaml", "axis: hoist\ndistance: 1\n")):
                reply = await client.post(f"/api/submit?name={name}", data=text.encode(),
                                          headers=headers)
                replies[name] = (reply.status, await reply.json())
            return replies
    try:
        replies = asyncio.run(main())
        for name, (status, body) in replies.items():
            assert status == 409 and not body["ok"], name
            assert "rejected" in body["error"] and "\n" not in body["error"], name
        assert replies["invalid.yaml"][1]["key"] == "distance"
        assert replies["unknown-axis.yaml"][1]["key"] == "axis"
        events = [r["event"] for r in daemon.journal()]
        assert events.count("rejected") == 3
        assert not {"started", "done", "tripped", "cancelled"} & set(events)
        assert daemon.request("status")["queue"] == []
    finally:
        daemon.close()
