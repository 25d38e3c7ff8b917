"""What the page shows, polled from the daemon and pushed to every open page.

One poller per HMI process, however many pages are open: it asks the daemon for its
``telemetry`` ``rate_hz`` times a second (:data:`RATE_HZ` by default) over the control socket
(answered by the supervisor's thread from the motion thread's snapshot, never by the control
loop), its ``status`` (queue names, last results) at :data:`STATUS_HZ`, the running move's
``plan`` once per job and the ``move`` figures once per job end, and only while a page
listens (with none open the HMI asks the daemon nothing). Each becomes one Server-Sent Event
kind (``tick``, ``status``, ``plan``, ``move``, and ``link`` for the connection itself); a
page that joins gets the latest of each, then every new one. A page that falls behind loses
its oldest events, never the poller's pace.

A daemon that cannot be reached is shown as disconnected (``link``) and asked again every
:data:`RETRY_S`; the page keeps its last picture, marked stale.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import time
from collections.abc import AsyncIterator, Callable, Mapping
from typing import Any

from cfstream.errors import CfstreamError
from cfstream.streamer.daemon import control

log = logging.getLogger("cfstream.hmi")

#: polls of the daemon's telemetry per second by default (the page's plot rate), and the
#: most: the daemon takes a progress snapshot every 50 ms, more polls would only repeat them
RATE_HZ = MAX_RATE_HZ = 20.0
#: the status (queue, last results) is asked twice a second
STATUS_HZ = 2.0
#: seconds between two attempts to reach a daemon that did not answer
RETRY_S = 1.0
#: seconds one request may take before the daemon counts as unreachable
REQUEST_TIMEOUT_S = 2.0
#: events a page may fall behind by before its oldest are dropped (5 s at 20 Hz)
BACKLOG = 100

Call = Callable[[str, Mapping[str, Any], float], dict[str, Any]]
Event = tuple[str, str]  # (kind, JSON data)


class Feed:
    """The poller of the daemon at ``state_dir`` (``rate_hz`` polls a second) and the pages it
    feeds; ``call`` is the control socket's client (a test may give another)."""

    def __init__(self, state_dir: str, call: Call = control.call,
                 rate_hz: float = RATE_HZ) -> None:
        self.state_dir = state_dir
        self._call = call
        self.rate_hz = rate_hz
        self._latest: dict[str, Event] = {}
        self._pages: set[asyncio.Queue[Event]] = set()
        self._plan_job: str | None = None
        self._plan_end = 0.0  # command time the plan shown ends at (a job of steps: its step)
        self._plan_asked = 0.0  # monotonic s
        self._move_job: str | None = None
        self._watched = asyncio.Event()  # set while a page listens
        self.connected = False

    async def ask(self, op: str, **fields: Any) -> dict[str, Any]:
        """One request to the daemon, off the event loop (the client blocks); the reply, a
        refusal included. DaemonUnreachable when it cannot be reached."""
        request = {"op": op, **fields}
        return await asyncio.to_thread(self._call, self.state_dir, request, REQUEST_TIMEOUT_S)

    async def run(self) -> None:
        """Poll until cancelled."""
        polls = 0
        period = 1.0 / self.rate_hz
        status_every = max(1, round(self.rate_hz / STATUS_HZ))
        next_at = time.monotonic()
        while True:
            if not self._watched.is_set():
                await self._watched.wait()
                polls, next_at = 0, time.monotonic()  # a page that comes sees it all fresh
            try:
                await self._poll(status=polls % status_every == 0)
                polls += 1
                next_at = max(next_at + period, time.monotonic())
            except CfstreamError as exc:  # DaemonUnreachable, or a reply it could not read
                self._link(False, str(exc))
                polls = 0  # a daemon back is asked for its status first
                next_at = time.monotonic() + RETRY_S
            await asyncio.sleep(max(0.0, next_at - time.monotonic()))

    async def _poll(self, status: bool) -> None:
        telemetry = await self.ask("telemetry")
        seen = time.time()
        self._link(True, None)
        current: dict[str, Any] = telemetry.get("current") or {}
        job = current.get("job")
        self._publish("tick", {
            "t": seen, "state": telemetry.get("state"), "held": telemetry.get("held"),
            "current": current or None, "queue": telemetry.get("queue"),
            "axes": {name: {key: axis.get(key) for key in
                            ("position", "velocity", "command", "sway", "state")}
                     for name, axis in (telemetry.get("axes") or {}).items()}})
        if job is not None and self._new_plan(job, current):
            self._plan_asked = time.monotonic()
            plan = await self.ask("plan")
            if plan.get("ok") and plan.get("job") == job:
                self._plan_job = job
                self._plan_end = float(plan.get("start_t") or 0.0) + float(
                    plan.get("duration") or 0.0)
                self._publish("plan", plan)
        ends = telemetry.get("last_move") or {}
        if ends.get("job") and ends["job"] != self._move_job:
            move = await self.ask("move", job=ends["job"])
            if move.get("ok"):
                self._move_job = ends["job"]
                self._publish("move", move)
            status = True
        if status:
            self._publish("status", await self.ask("status"))

    def _new_plan(self, job: str, current: Mapping[str, Any]) -> bool:
        """Whether to ask for the running move's plan: a new job, or the next step of a job
        of steps (past the end of the plan shown; asked at most once a second)."""
        if job != self._plan_job:
            return True
        return (float(current.get("t") or 0.0) > self._plan_end
                and time.monotonic() - self._plan_asked >= 1.0)

    def _link(self, connected: bool, error: str | None) -> None:
        """Publish the connection's state: once when it comes, at every attempt while it is
        down (the page sees the retries)."""
        if connected and self.connected:
            return
        if connected != self.connected or "link" not in self._latest:
            if connected:
                log.info("hmi: connected to the daemon at %s", self.state_dir)
            else:
                log.warning("hmi: daemon unreachable (%s); retrying every %g s", error, RETRY_S)
        self.connected = connected
        self._publish("link", {"connected": connected, "error": error, "t": time.time(),
                               "retry_s": RETRY_S})

    def _publish(self, kind: str, data: Mapping[str, Any]) -> None:
        event = (kind, json.dumps(data, separators=(",", ":"), allow_nan=False))
        self._latest[kind] = event
        for page in self._pages:
            if page.full():
                with contextlib.suppress(asyncio.QueueEmpty):
                    page.get_nowait()  # the oldest goes; the poller never waits for a page
            page.put_nowait(event)

    @property
    def pages(self) -> int:
        """How many pages are listening now."""
        return len(self._pages)

    async def events(self) -> AsyncIterator[Event]:
        """One page's events: the latest of each kind first, then every new one."""
        page: asyncio.Queue[Event] = asyncio.Queue(BACKLOG)
        for kind in ("link", "status", "plan", "move", "tick"):
            if kind in self._latest:
                page.put_nowait(self._latest[kind])
        self._pages.add(page)
        self._watched.set()
        try:
            while True:
                yield await page.get()
        finally:
            self._pages.discard(page)
            if not self._pages:
                self._watched.clear()
