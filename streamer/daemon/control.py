"""The daemon's control socket: a tiny request/reply protocol over a local unix socket.

Protocol (one request per connection)::

    client -> daemon   one JSON object, UTF-8, ending with a newline or with the client
                       shutting down its sending side; at most MAX_REQUEST_BYTES
    daemon -> client   one JSON object and a newline, then the daemon closes

Every request has ``"op"`` (``status``, ``telemetry``, ``submit``, ``cancel``, ``stop``,
``resume``); every reply has ``"ok"``. A refused request gets ``{"ok": false, "error":
"<one line>"}``, plus
``"key"`` naming the parameter or key path when the input was at fault. A request that is too
large, not JSON (or beyond the bounds of :mod:`~cfstream.streamer.daemon.protocol`), not an
object, or not finished within the config's ``daemon.request_timeout`` is refused that way and
costs the daemon nothing else: the server is non-blocking and serves clients from the
supervisor's event loop, and what clients may hold open is bounded per user (see
:mod:`~cfstream.streamer.daemon.server`, which serves it; this module holds what the
client and the server share, and the client's :func:`call`).
"""

from __future__ import annotations

import json
import os
import socket
import time
from collections.abc import Mapping
from typing import Any

from cfstream.errors import CfstreamError

SOCKET_NAME = "control.sock"
MAX_REPLY_BYTES = 16 * 1024 * 1024
#: the client's pause between connect attempts while the backlog is full (s)
CONNECT_RETRY_S = 0.01
DEFAULT_STATE_DIR = "/var/lib/cfstream"


class DaemonUnreachable(CfstreamError):
    """The control socket cannot be reached (daemon not running, wrong --state-dir, access)."""


class ReplyLost(DaemonUnreachable):
    """The request went to the daemon (in part or whole) but no whole reply came back: it
    may or may not have been carried out."""


def resolve_state_dir(given: str | None, environ: Mapping[str, str] | None = None) -> str:
    """``--state-dir``, else systemd's ``$STATE_DIRECTORY`` (first entry), else the default."""
    env = os.environ if environ is None else environ
    return given or (env.get("STATE_DIRECTORY") or "").split(":")[0] or DEFAULT_STATE_DIR


def socket_path(state_dir: str) -> str:
    return os.path.join(state_dir, SOCKET_NAME)


def refusal(error: str, key: str | None = None) -> dict[str, Any]:
    """The reply refusing a request; ``key`` when the caller's input is at fault."""
    reply: dict[str, Any] = {"ok": False, "error": error}
    if key is not None:
        reply["key"] = key
    return reply


def encode(reply: Mapping[str, Any]) -> bytes:
    """A request or reply as sent: strict JSON (no NaN) on one line."""
    return (json.dumps(reply, separators=(",", ":"), allow_nan=False) + "\n").encode()


def _connect(conn: socket.socket, path: str, deadline: float) -> None:
    """Connect ``conn`` to ``path``. A unix socket refuses a connect with a timeout (EAGAIN)
    while the server's backlog is full instead of waiting: it is tried again until
    ``deadline`` (a burst of clients is served in turn)."""
    while True:
        try:
            conn.connect(path)
            return
        except BlockingIOError:
            if time.monotonic() >= deadline:
                raise
            time.sleep(CONNECT_RETRY_S)


def _until(conn: socket.socket, deadline: float) -> None:
    """Give ``conn``'s next operation what is left until ``deadline``; TimeoutError if
    nothing is."""
    left = deadline - time.monotonic()
    if left <= 0.0:
        raise TimeoutError
    conn.settimeout(left)


def call(state_dir: str, request: Mapping[str, Any], timeout: float = 10.0) -> dict[str, Any]:
    """Send one request to the daemon serving ``state_dir`` and return its reply, all within
    ``timeout`` seconds: the connect, the send and the whole reply share one deadline (a
    socket's own timeout counts per call, so a daemon sending its reply a byte at a time
    would hold the client for ever)."""
    path = socket_path(state_dir)
    deadline = time.monotonic() + timeout
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM | socket.SOCK_CLOEXEC) as conn:
        conn.settimeout(timeout)
        try:
            _connect(conn, path, deadline)
        except OSError as exc:
            raise DaemonUnreachable(
                f"cannot reach the daemon at {path}: {exc.strerror or exc} "
                "(is it running? is --state-dir right? are you in its group?)") from None
        try:
            _until(conn, deadline)
            conn.sendall(encode(request))
            conn.shutdown(socket.SHUT_WR)
        except (BrokenPipeError, ConnectionResetError):
            pass  # the daemon refused early; its reply says why
        except TimeoutError:  # a daemon that stopped reading (frozen, or stopped by a signal)
            raise ReplyLost(f"the daemon at {path} took no request for {timeout:g} s"
                            ) from None
        data = bytearray()
        try:
            while len(data) <= MAX_REPLY_BYTES:
                _until(conn, deadline)
                if not (chunk := conn.recv(64 * 1024)):
                    break
                data += chunk
        except TimeoutError:
            raise ReplyLost(f"no whole reply from the daemon at {path} within "
                            f"{timeout:g} s") from None
        except OSError as exc:  # a reset after a refusal still leaves the reply readable
            if not data:
                raise ReplyLost(f"no reply from the daemon at {path}: {exc}") from None
    if not data:  # the daemon closed without a word (killed meanwhile, say)
        raise ReplyLost(f"no reply from the daemon at {path}")
    try:
        reply = json.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, ValueError):
        raise ReplyLost(f"unreadable reply from the daemon at {path}") from None
    if not isinstance(reply, dict):
        raise ReplyLost(f"unreadable reply from the daemon at {path}")
    return reply
