"""The HMI's web server (aiohttp): the page, its events, and the operator's requests.

Routes: ``GET /`` the page and ``/static/*`` its files (all from the package: the plant floor
has no internet); ``GET /api/events`` the Server-Sent Events of :mod:`.feed`; ``GET
/api/session`` whether a login is possible and open; ``GET /api/cycle_log`` the last move's
cycle log as a CSV download; ``POST /api/login`` and ``/api/logout``; ``POST /api/stop``,
``/api/cancel``, ``/api/resume`` and ``/api/submit`` (the job file's bytes as the body),
passed to the daemon as ``cfstream stop``, ``cancel``, ``resume`` and ``submit`` send them.

Every POST must come from the page itself: its ``Origin`` is this server's, it carries the
session cookie (SameSite=Strict) and that session's CSRF token in ``X-CSRF-Token``, and its
body is JSON or raw bytes (types a form of another site cannot send without the browser
asking first). Requests naming another ``Host`` are refused (a DNS-rebinding page would
name its own). Every response carries a Content-Security-Policy that allows only this
server's own scripts and styles (no inline script), and the page writes job names and reasons
with ``textContent`` only.
"""

from __future__ import annotations

import asyncio
import contextlib
import hmac
import json
import logging
from collections.abc import Awaitable, Callable, Collection
from importlib import resources
from typing import Any

from aiohttp import web

from cfstream.errors import CfstreamError
from cfstream.streamer.hmi.access import COOKIE, Access, Session
from cfstream.streamer.hmi.feed import Feed
from cfstream.textfile import MAX_FILE_BYTES

log = logging.getLogger("cfstream.hmi")

CSP = ("default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self' data:; "
       "connect-src 'self'; form-action 'none'; frame-ancestors 'none'; base-uri 'none'")
SECURITY_HEADERS = {
    "Content-Security-Policy": CSP, "X-Content-Type-Options": "nosniff",
    "Referrer-Policy": "no-referrer", "X-Frame-Options": "DENY",
    "Cross-Origin-Opener-Policy": "same-origin", "Cross-Origin-Resource-Policy": "same-origin"}
#: the page's files, by name, with their types (nothing else under static/ is served)
STATIC_TYPES = {"index.html": "text/html", "app.js": "text/javascript",
                "plot.js": "text/javascript", "style.css": "text/css",
                "uPlot.iife.min.js": "text/javascript", "uPlot.min.css": "text/css"}
#: largest POST body: a job file of at most MAX_FILE_BYTES, or a small JSON request
MAX_BODY_BYTES = MAX_FILE_BYTES + 1
#: how long a failed login delays its answer (s): guessing runs at most one try a second
LOGIN_DELAY_S = 1.0

Handler = Callable[[web.Request], Awaitable[web.StreamResponse]]
FEED: web.AppKey[Feed] = web.AppKey("feed", Feed)
ACCESS: web.AppKey[Access] = web.AppKey("access", Access)
HOSTS: web.AppKey[frozenset[str]] = web.AppKey("hosts", frozenset)


def make_app(feed: Feed, access: Access, hosts: Collection[str]) -> web.Application:
    """The HMI's application over ``feed``; ``hosts`` are the names it answers to (the Host
    header without its port: the listening address, localhost, ...). The feed's poller runs
    while the application does."""
    app = web.Application(middlewares=[_guard], client_max_size=MAX_BODY_BYTES)
    app[FEED], app[ACCESS], app[HOSTS] = feed, access, frozenset(h.lower() for h in hosts)
    app.router.add_get("/", _page)
    app.router.add_get("/static/{name}", _static)
    app.router.add_get("/favicon.ico", _no_icon)
    app.router.add_get("/api/events", _events)
    app.router.add_get("/api/session", _session)
    app.router.add_get("/api/cycle_log", _cycle_log)
    app.router.add_post("/api/login", _login)
    app.router.add_post("/api/logout", _logout)
    app.router.add_post("/api/stop", _operator(lambda _body: ("stop", {})))
    app.router.add_post("/api/resume", _operator(lambda _body: ("resume", {})))
    app.router.add_post("/api/cancel", _operator(lambda body: ("cancel",
                                                               {"job": body.get("job")})))
    app.router.add_post("/api/submit", _submit)
    app.cleanup_ctx.append(_poller)
    return app


async def _poller(app: web.Application) -> Any:
    task = asyncio.create_task(app[FEED].run())
    yield
    task.cancel()
    with contextlib.suppress(asyncio.CancelledError):
        await task


def _error(status: int, message: str, key: str | None = None) -> web.Response:
    return web.json_response({"ok": False, "error": message, "key": key}, status=status)


@web.middleware
async def _guard(request: web.Request, handler: Handler) -> web.StreamResponse:
    """Host check for all, same-origin checks for every POST, security headers on all."""
    host = (request.host or "").rsplit(":", 1)[0].strip("[]").lower()
    if host not in request.app[HOSTS]:
        response: web.StreamResponse = _error(421, f"this HMI does not answer to {host!r}")
    elif request.method == "POST" and (refused := _cross_site(request)) is not None:
        response = _error(403, refused)
    else:
        try:
            response = await handler(request)
        except web.HTTPException as exc:
            response = _error(exc.status, exc.reason)
    if not response.prepared:  # an event stream set its own before it started
        response.headers.update(SECURITY_HEADERS)
    return response


def _cross_site(request: web.Request) -> str | None:
    """Why a POST did not come from this server's own page, or None."""
    origin = request.headers.get("Origin")
    if origin != f"{request.scheme}://{request.host}":
        return "refused: the request did not come from this page (Origin)"
    if request.headers.get("Sec-Fetch-Site", "same-origin") != "same-origin":
        return "refused: the request did not come from this page (Sec-Fetch-Site)"
    return None


def _session_of(request: web.Request) -> Session | None:
    return request.app[ACCESS].session(request.cookies.get(COOKIE))


def _authorized(request: web.Request) -> web.Response | None:
    """A refusal unless the request carries a live session and that session's CSRF token."""
    session = _session_of(request)
    if session is None:
        return _error(401, "log in to move or stop the crane")
    given = request.headers.get("X-CSRF-Token", "")
    if not hmac.compare_digest(given.encode(), session.csrf.encode()):
        return _error(403, "refused: missing or wrong CSRF token; reload the page")
    return None


async def _json_body(request: web.Request) -> dict[str, Any]:
    """The POST's JSON object body ({} when empty); 400/415 otherwise."""
    if not request.can_read_body:
        return {}
    if request.content_type != "application/json":
        raise web.HTTPUnsupportedMediaType(reason="send application/json")
    try:
        body = json.loads(await request.read())
    except (UnicodeDecodeError, ValueError):
        raise web.HTTPBadRequest(reason="the request's body is not JSON") from None
    if not isinstance(body, dict):
        raise web.HTTPBadRequest(reason="the request's body is not a JSON object")
    return body


async def _daemon(request: web.Request, op: str, **fields: Any) -> web.Response:
    """Pass ``op`` to the daemon; its reply as JSON (a refusal as 409 with its error and key,
    an unreachable daemon as 503)."""
    try:
        reply = await request.app[FEED].ask(op, **fields)
    except CfstreamError as exc:
        return _error(503, f"the daemon cannot be reached: {exc}")
    if not reply.get("ok"):
        key = reply.get("key")
        return _error(409, str(reply.get("error", "refused")),
                      key if isinstance(key, str) else None)
    log.info("hmi: %s %s", op, {k: v for k, v in fields.items() if k != "text"} or "")
    return web.json_response(reply)


def _operator(parse: Callable[[dict[str, Any]], tuple[str, dict[str, Any]]]) -> Handler:
    """A POST handler for an operator's request to the daemon (``parse`` makes op and fields
    of the JSON body)."""
    async def handle(request: web.Request) -> web.StreamResponse:
        if (refusal := _authorized(request)) is not None:
            return refusal
        op, fields = parse(await _json_body(request))
        return await _daemon(request, op, **fields)
    return handle


async def _submit(request: web.Request) -> web.StreamResponse:
    """A job file: its bytes as the body (application/octet-stream), its name in ``name``.
    Refused here when too large or not UTF-8; the daemon validates the rest (YAML, schema,
    limits) and names the key at fault. Nothing moves on a refusal."""
    if (refusal := _authorized(request)) is not None:
        return refusal
    if request.content_type != "application/octet-stream":
        return _error(415, "send the job file as application/octet-stream")
    name = request.query.get("name", "job.yaml")
    if not name or len(name) > 255 or "/" in name or "\0" in name:
        return _error(400, "the job file's name must be a file name", key="name")
    data = await request.content.read(MAX_FILE_BYTES + 1)
    if len(data) > MAX_FILE_BYTES:
        return _error(413, f"job file {name} is larger than {MAX_FILE_BYTES} bytes", key="job")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        return _error(400, f"job file {name} is not UTF-8 text (byte {exc.start})", key="job")
    return await _daemon(request, "submit", name=name, text=text)


async def _login(request: web.Request) -> web.StreamResponse:
    access = request.app[ACCESS]
    if not access.enabled:
        return _error(403, "no password is configured: this HMI is read-only "
                           "(`cfstream hmi --set-password FILE`, then --password-file FILE)")
    password = (await _json_body(request)).get("password")
    if not isinstance(password, str):
        return _error(400, "send the password", key="password")
    opened = await asyncio.to_thread(access.login, password)
    if opened is None:
        await asyncio.sleep(LOGIN_DELAY_S)
        log.warning("hmi: a login with a wrong password from %s", request.remote)
        return _error(401, "wrong password", key="password")
    token, session = opened
    log.info("hmi: an operator logged in from %s", request.remote)
    response = web.json_response({"ok": True, "logged_in": True, "csrf": session.csrf})
    response.set_cookie(COOKIE, token, httponly=True, samesite="Strict", path="/",
                        secure=request.secure)
    return response


async def _logout(request: web.Request) -> web.StreamResponse:
    if (refusal := _authorized(request)) is not None:
        return refusal
    request.app[ACCESS].logout(request.cookies.get(COOKIE))
    response = web.json_response({"ok": True, "logged_in": False})
    response.del_cookie(COOKIE, path="/")
    return response


async def _session(request: web.Request) -> web.StreamResponse:
    session = _session_of(request)
    return web.json_response({"ok": True, "login_enabled": request.app[ACCESS].enabled,
                              "logged_in": session is not None,
                              "csrf": None if session is None else session.csrf},
                             headers={"Cache-Control": "no-store"})


async def _cycle_log(request: web.Request) -> web.StreamResponse:
    """The last move's cycle log as a CSV download (read-only: no login needed)."""
    job = request.query.get("job")
    try:
        reply = await request.app[FEED].ask("cycle_log", job=job)
    except CfstreamError as exc:
        return _error(503, f"the daemon cannot be reached: {exc}")
    if not reply.get("ok"):
        return _error(404, str(reply.get("error", "no cycle log")), key="job")
    filename = f"cycles-{reply['job']}.csv"
    return web.Response(text=reply["csv"], content_type="text/csv",
                        headers={"Content-Disposition": f'attachment; filename="{filename}"'})


async def _events(request: web.Request) -> web.StreamResponse:
    """The feed's events as text/event-stream, until the page goes."""
    response = web.StreamResponse(headers={
        "Content-Type": "text/event-stream", "Cache-Control": "no-store",
        "X-Accel-Buffering": "no", **SECURITY_HEADERS})
    await response.prepare(request)
    with contextlib.suppress(ConnectionResetError):
        async for kind, data in request.app[FEED].events():
            await response.write(f"event: {kind}\ndata: {data}\n\n".encode())
    return response


async def _page(request: web.Request) -> web.StreamResponse:
    return _file("index.html")


async def _no_icon(request: web.Request) -> web.StreamResponse:
    return web.Response(status=204)


async def _static(request: web.Request) -> web.StreamResponse:
    name = request.match_info["name"]
    if name not in STATIC_TYPES:
        return _error(404, "no such file")
    return _file(name)


def _file(name: str) -> web.Response:
    body = resources.files("cfstream.streamer.hmi").joinpath("static", name).read_bytes()
    return web.Response(body=body, content_type=STATIC_TYPES[name],
                        charset="utf-8", headers={"Cache-Control": "no-cache"})
