"""The daemon's control socket: a tiny request/reply protocol over a local unix socket.

Protocol (one request per connection)::

    client -> daemon   one JSON object, UTF-8, ending with a newline or with the client
                       shutting down its sending side; at most MAX_REQUEST_BYTES
    daemon -> client   one JSON object and a newline, then the daemon closes

Every request has ``"op"`` (``status``, ``submit``, ``cancel``, ``stop``, ``resume``); every
reply has ``"ok"``. A refused request gets ``{"ok": false, "error": "<one line>"}``, plus
``"key"`` naming the parameter or key path when the input was at fault. A request that is too
large, not JSON, not an object, or not finished within REQUEST_TIMEOUT_S is refused that way
and costs the daemon nothing else: the server is non-blocking and serves clients from the
supervisor's event loop.

Access: the socket file is created with mode 0660 (owner and group may connect; the kernel
refuses others), and each peer's credentials are checked again: root, the daemon's own user,
and members of the socket's group are served, anyone else refused. The peer's user and primary
group come from SO_PEERCRED, its supplementary groups from SO_PEERGROUPS (Linux >= 4.13),
which keeps working under the unit's ``ProtectProc=invisible``; only where that is missing
are they read from ``/proc/<pid>/status`` (hidden by that setting: members are then refused,
never a stranger served).
"""

from __future__ import annotations

import json
import logging
import os
import platform
import selectors
import socket
import struct
import sys
import time
from collections.abc import Callable, Mapping
from typing import Any

from cfstream.errors import CfstreamError

log = logging.getLogger(__name__)

SOCKET_NAME = "control.sock"
SOCKET_MODE = 0o660
MAX_REQUEST_BYTES = 256 * 1024
MAX_REPLY_BYTES = 16 * 1024 * 1024
REQUEST_TIMEOUT_S = 5.0
#: connections served at once; more wait in the listen backlog until one is done
MAX_CLIENTS = 32
#: connections the kernel queues for the server (beyond them a connect fails with EAGAIN,
#: which the client retries until its timeout)
LISTEN_BACKLOG = 256
#: the client's pause between connect attempts while the backlog is full (s)
CONNECT_RETRY_S = 0.01
DEFAULT_STATE_DIR = "/var/lib/cfstream"

Handler = Callable[[dict[str, Any]], dict[str, Any]]

#: SO_PEERGROUPS, not exported by Python's socket module: 59 in Linux's asm-generic socket.h,
#: which these architectures use (others number it differently: not guessed there).
_SO_PEERGROUPS = getattr(socket, "SO_PEERGROUPS", 59 if sys.platform == "linux" and (
    platform.machine() in {"x86_64", "aarch64", "i686", "armv7l", "armv8l", "riscv64"})
    else None)
#: Supplementary groups read per peer: Python's getsockopt buffer holds at most 1024 bytes.
_MAX_PEER_GROUPS = 256


class DaemonUnreachable(CfstreamError):
    """The control socket cannot be reached (daemon not running, wrong --state-dir, access)."""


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


def parse_request(data: bytes) -> dict[str, Any]:
    """The request object in ``data``; ValueError with a one-line reason when malformed."""
    try:
        request = json.loads(data.decode("utf-8"))
    except UnicodeDecodeError:
        raise ValueError("request is not UTF-8") from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"request is not JSON: {exc.msg} at byte {exc.pos}") from None
    if not isinstance(request, dict):
        raise ValueError("request must be a JSON object")
    if not isinstance(request.get("op"), str):
        raise ValueError("request needs a string 'op'")
    return request


def peer_allowed(uid: int, gid: int, pid: int, socket_gid: int,
                 groups: tuple[int, ...] | None = None) -> bool:
    """True for root, the daemon's own user, and members of the socket's group.

    ``groups`` are the peer's supplementary groups when known (SO_PEERGROUPS); None reads
    them from the peer's ``/proc/<pid>/status``, and an unreadable one counts as no group.
    """
    if uid in (0, os.geteuid()) or gid == socket_gid:
        return True
    if groups is not None:
        return socket_gid in groups
    try:
        with open(f"/proc/{pid}/status") as status:
            for line in status:
                if line.startswith("Groups:"):
                    return str(socket_gid) in line.split()[1:]
    except OSError:
        pass
    return False


def _peer_credentials(conn: socket.socket) -> tuple[int, int, int]:
    """(pid, uid, gid) of the connected peer, from SO_PEERCRED."""
    raw = conn.getsockopt(socket.SOL_SOCKET, socket.SO_PEERCRED, struct.calcsize("3i"))
    pid, uid, gid = struct.unpack("3i", raw)
    return pid, uid, gid


def _peer_groups(conn: socket.socket) -> tuple[int, ...] | None:
    """The connected peer's supplementary groups (SO_PEERGROUPS), None where unavailable."""
    if _SO_PEERGROUPS is None:
        return None
    try:
        raw = conn.getsockopt(socket.SOL_SOCKET, _SO_PEERGROUPS, 4 * _MAX_PEER_GROUPS)
    except OSError:  # ENOPROTOOPT before Linux 4.13, ERANGE beyond _MAX_PEER_GROUPS
        return None
    return struct.unpack(f"{len(raw) // 4}I", raw)


def _encode(reply: Mapping[str, Any]) -> bytes:
    return (json.dumps(reply, separators=(",", ":"), allow_nan=False) + "\n").encode()


class _Client:
    """One connection: read a request (bounded in size and time), then write the reply."""

    def __init__(self, server: ControlServer, conn: socket.socket) -> None:
        self.server = server
        self.conn = conn
        self.inbox = bytearray()
        self.outbox = b""
        self.deadline = time.monotonic() + REQUEST_TIMEOUT_S

    def on_event(self, mask: int) -> None:
        try:
            if mask & selectors.EVENT_READ and not self.outbox:
                self._receive()
            elif mask & selectors.EVENT_WRITE:
                self._send()
        except OSError as exc:  # the client went away; nothing of ours is affected
            log.debug("control client dropped: %s", exc)
            self.close()

    def _receive(self) -> None:
        chunk = self.conn.recv(64 * 1024)
        self.inbox += chunk
        if len(self.inbox) > MAX_REQUEST_BYTES:
            self.reply(refusal(f"request larger than {MAX_REQUEST_BYTES} bytes"))
        elif not chunk or b"\n" in chunk:
            self.reply(self.server.dispatch(bytes(self.inbox).split(b"\n", 1)[0]))

    def reply(self, reply: Mapping[str, Any]) -> None:
        try:
            self.outbox = _encode(reply)
        except (TypeError, ValueError):  # not strict JSON (NaN, an object): a handler's bug
            log.exception("control: reply not encodable as JSON")
            self.outbox = _encode(refusal("internal error (see the daemon's log)"))
        self.server.selector.modify(self.conn, selectors.EVENT_WRITE, self.on_event)
        self._send()

    def _send(self) -> None:
        sent = self.conn.send(self.outbox)
        self.outbox = self.outbox[sent:]
        if not self.outbox:
            self.close()

    def close(self) -> None:
        if self.conn.fileno() >= 0:
            self.server.selector.unregister(self.conn)
            self.conn.close()
        self.server.closed(self)


class ControlServer:
    """The listening socket, served from ``selector`` by the caller's event loop.

    The caller's loop dispatches ``key.data(mask)`` for each ready key and calls ``expire()``
    now and then; ``handler`` turns a parsed request into a reply and must not block.

    Every pending connection is accepted in one pass, up to MAX_CLIENTS at once; while that
    many are open the listener is not watched, and further ones wait in the kernel's backlog
    (LISTEN_BACKLOG) until a client is done or expires.
    """

    def __init__(self, path: str, handler: Handler, selector: selectors.BaseSelector) -> None:
        self.path = path
        self.handler = handler
        self.selector = selector
        self.clients: set[_Client] = set()
        if os.path.exists(path):  # a stale socket from a previous run (one daemon per dir)
            os.unlink(path)
        self.listener = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM | socket.SOCK_CLOEXEC)
        old_umask = os.umask(0o117)  # never even briefly wider than 0660
        try:
            self.listener.bind(path)
        finally:
            os.umask(old_umask)
        os.chmod(path, SOCKET_MODE)
        self.socket_gid = os.stat(path).st_gid
        self.listener.listen(LISTEN_BACKLOG)
        self.listener.setblocking(False)
        self._listening = False
        self._listen(True)

    def _listen(self, on: bool) -> None:
        """Watch the listener for connections, or stop (while MAX_CLIENTS are open)."""
        if on and not self._listening:
            self.selector.register(self.listener, selectors.EVENT_READ, self._accept)
        elif self._listening and not on:
            self.selector.unregister(self.listener)
        self._listening = on

    def _accept(self, _mask: int) -> None:
        """Accept every pending connection, as long as fewer than MAX_CLIENTS are open."""
        while len(self.clients) < MAX_CLIENTS:
            try:
                conn, _ = self.listener.accept()
            except BlockingIOError:
                return
            self._serve(conn)
        self._listen(False)

    def _serve(self, conn: socket.socket) -> None:
        conn.setblocking(False)
        client = _Client(self, conn)
        self.clients.add(client)
        self.selector.register(conn, selectors.EVENT_READ, client.on_event)
        pid, uid, gid = _peer_credentials(conn)
        if not peer_allowed(uid, gid, pid, self.socket_gid, _peer_groups(conn)):
            log.warning("control: refused pid %d uid %d gid %d (not root, owner or group)",
                        pid, uid, gid)
            client.reply(refusal("permission denied"))

    def closed(self, client: _Client) -> None:
        """``client`` is done: its place goes to the next connection waiting."""
        self.clients.discard(client)
        if self.listener.fileno() >= 0:  # not while closing
            self._listen(True)

    def dispatch(self, data: bytes) -> dict[str, Any]:
        """Parse and handle one request; a bad request or a handler bug becomes a refusal."""
        try:
            request = parse_request(data)
        except ValueError as exc:
            log.warning("control: refused a malformed request: %s", exc)
            return refusal(str(exc))
        try:
            return self.handler(request)
        except Exception:  # a bug in one request must not take the daemon down
            log.exception("control: request %r failed", request.get("op"))
            return refusal("internal error (see the daemon's log)")

    def expire(self) -> None:
        """Drop clients that took longer than REQUEST_TIMEOUT_S."""
        now = time.monotonic()
        for client in [c for c in self.clients if c.deadline < now]:
            if client.outbox:
                client.close()
            else:
                log.warning("control: refused a request not finished in %.0f s",
                            REQUEST_TIMEOUT_S)
                client.reply(refusal(f"request not finished within {REQUEST_TIMEOUT_S:.0f} s"))
                client.deadline = now + REQUEST_TIMEOUT_S

    def close(self) -> None:
        self._listen(False)
        self.listener.close()
        for client in list(self.clients):
            client.close()
        if os.path.exists(self.path):
            os.unlink(self.path)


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
            conn.sendall(_encode(request))
            conn.shutdown(socket.SHUT_WR)
        except (BrokenPipeError, ConnectionResetError):
            pass  # the daemon refused early; its reply says why
        except TimeoutError:  # a daemon that stopped reading (frozen, or stopped by a signal)
            raise DaemonUnreachable(f"the daemon at {path} took no request for {timeout:g} s"
                                    ) from None
        data = bytearray()
        try:
            while len(data) <= MAX_REPLY_BYTES:
                _until(conn, deadline)
                if not (chunk := conn.recv(64 * 1024)):
                    break
                data += chunk
        except TimeoutError:
            raise DaemonUnreachable(f"no whole reply from the daemon at {path} within "
                                    f"{timeout:g} s") from None
        except OSError as exc:  # a reset after a refusal still leaves the reply readable
            if not data:
                raise DaemonUnreachable(f"no reply from the daemon at {path}: {exc}") from None
    try:
        reply = json.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, ValueError):
        raise DaemonUnreachable(f"unreadable reply from the daemon at {path}") from None
    if not isinstance(reply, dict):
        raise DaemonUnreachable(f"unreadable reply from the daemon at {path}")
    return reply
