"""The daemon's control socket: a tiny request/reply protocol over a local unix socket.

Protocol (one request per connection)::

    client -> daemon   one JSON object, UTF-8, ending with a newline or with the client
                       shutting down its sending side; at most MAX_REQUEST_BYTES
    daemon -> client   one JSON object and a newline, then the daemon closes

Every request has ``"op"`` (``status``, ``submit``, ``cancel``, ``stop``, ``resume``); every
reply has ``"ok"``. A refused request gets ``{"ok": false, "error": "<one line>"}``, plus
``"key"`` naming the parameter or key path when the input was at fault. A request that is too
large, not JSON (or beyond the bounds of :mod:`~cfstream.streamer.daemon.protocol`), not an
object, or not finished within the config's ``daemon.request_timeout`` is refused that way and
costs the daemon nothing else: the server is non-blocking and serves clients from the
supervisor's event loop, and what clients may hold open is bounded per user (see
:class:`ControlServer`).

Access: the socket file is created with mode 0660 (owner and group may connect; the kernel
refuses others), and each peer's credentials are checked again: root, the daemon's own user,
and members of the socket's group are served, anyone else refused. The peer's user and primary
group come from SO_PEERCRED, its supplementary groups from SO_PEERGROUPS (Linux >= 4.13),
which keeps working under the unit's ``ProtectProc=invisible``; only where that is missing
are they read from ``/proc/<pid>/status`` (hidden by that setting: members are then refused,
never a stranger served).
"""

from __future__ import annotations

import contextlib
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
from cfstream.streamer.config import DaemonLimits
from cfstream.streamer.daemon.connections import ClosedLog, Connections
from cfstream.streamer.daemon.protocol import MAX_REQUEST_BYTES, parse_request

log = logging.getLogger(__name__)

SOCKET_NAME = "control.sock"
SOCKET_MODE = 0o660
MAX_REPLY_BYTES = 16 * 1024 * 1024
#: connections the kernel queues for the server between two passes of its loop (beyond them
#: a connect fails with EAGAIN, which the client retries until its timeout)
LISTEN_BACKLOG = 256
#: how long accepting pauses when it fails (out of descriptors, with none to free) (s)
ACCEPT_PAUSE_S = 0.1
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
    """One connection: read a request (bounded in size and time), then write the reply.

    Nothing a client sends, nor any bug met while serving it, raises out of here: an
    unexpected exception is logged and answered with a one-line refusal, and the daemon's
    loop goes on (issue 19, B1: a RecursionError ended the daemon)."""

    def __init__(self, server: ControlServer, conn: socket.socket, uid: int) -> None:
        self.server = server
        self.conn = conn
        self.uid = uid
        self.inbox = bytearray()
        self.outbox = b""
        self.deadline = time.monotonic() + server.limits.request_timeout

    def on_event(self, mask: int) -> None:
        try:
            if mask & selectors.EVENT_READ and not self.outbox:
                self._receive()
            elif mask & selectors.EVENT_WRITE:
                self._send()
        except (BlockingIOError, InterruptedError):  # nothing (more) to read or send yet
            return
        except OSError as exc:  # the client went away; nothing of ours is affected
            log.debug("control client dropped: %s", exc)
            self.close()
        except Exception:  # a bug met serving this one client: refused, the daemon goes on
            log.exception("control: unexpected error serving a connection")
            self.abandon(refusal("internal error (see the daemon's log)"))

    def _receive(self) -> None:
        chunk = self.conn.recv(64 * 1024)
        self.inbox += chunk
        if not self.inbox:  # gone without a word: nobody to answer
            log.debug("control client closed without a request")
            self.close()
        elif len(self.inbox) > MAX_REQUEST_BYTES:
            self.reply(refusal(f"request larger than {MAX_REQUEST_BYTES} bytes"))
        elif not chunk or b"\n" in chunk:
            self.reply(self.server.dispatch(bytes(self.inbox).split(b"\n", 1)[0], self.uid))

    def reply(self, reply: Mapping[str, Any]) -> None:
        try:
            self.outbox = _encode(reply)
        except (TypeError, ValueError):  # not strict JSON (NaN, an object): a handler's bug
            log.exception("control: reply not encodable as JSON")
            self.outbox = _encode(refusal("internal error (see the daemon's log)"))
        self.server.selector.modify(self.conn, selectors.EVENT_WRITE, self.on_event)
        self.deadline = time.monotonic() + self.server.limits.request_timeout  # to take it
        self.server.connections.reschedule(self)
        self._send()

    def _send(self) -> None:
        sent = self.conn.send(self.outbox)
        self.outbox = self.outbox[sent:]
        if not self.outbox:
            self.close()

    def abandon(self, reply: Mapping[str, Any]) -> None:
        """Close now, with ``reply`` sent if the socket takes it at once (it is one short
        line: a client that stopped reading is not waited for)."""
        if not self.outbox:
            with contextlib.suppress(OSError):
                self.conn.send(_encode(reply))
        self.close()

    def close(self) -> None:
        if self.conn.fileno() >= 0:
            with contextlib.suppress(KeyError, ValueError):
                self.server.selector.unregister(self.conn)
            self.conn.close()
        self.server.connections.remove(self)


class ControlServer:
    """The listening socket, served from ``selector`` by the caller's event loop.

    The caller's loop dispatches ``key.data(mask)`` for each ready key and calls ``expire()``
    now and then; ``handler`` turns a parsed request into a reply and must not block.

    Every pending connection is accepted at once and its request read if it has come, so a
    request is answered in the pass of the loop it arrives in, however many connections are
    open. What clients may hold is bounded by ``limits`` (the config's ``daemon:``, which
    the caller may replace on a reload): a user (peer uid) holds at most
    ``connections_per_user``, and a new connection beyond closes that user's oldest (a flood
    closes its own connections, never another user's, and a new request of the flooding user
    is still served: refusing the newest instead would lock out its ``cfstream stop``); all
    users together hold at most ``connections`` (beyond, the oldest of the user holding most
    is closed); and a connection that has not sent its whole request within
    ``request_timeout`` is closed. The kernel's backlog (LISTEN_BACKLOG) only buffers
    connections between two passes of the loop.
    """

    def __init__(self, path: str, handler: Handler, selector: selectors.BaseSelector,
                 limits: DaemonLimits | None = None) -> None:
        self.path = path
        self.handler = handler
        self.selector = selector
        self.limits = limits or DaemonLimits()
        self.connections: Connections[_Client] = Connections()
        self.closed_log = ClosedLog()
        self._paused_until: float | None = None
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
        self.selector.register(self.listener, selectors.EVENT_READ, self._accept)

    @property
    def clients(self) -> list[_Client]:
        """The connections open now."""
        return list(self.connections)

    def _accept(self, _mask: int) -> None:
        """Accept the pending connections (up to a backlog's worth per pass of the loop)."""
        for _ in range(LISTEN_BACKLOG):
            try:
                conn, _ = self.listener.accept()
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:  # out of descriptors (EMFILE, ENFILE) or kernel memory
                if self._make_room(None, "closed to free a descriptor"):
                    continue
                self.closed_log.note("accept failures", -1, f"cannot accept a connection: "
                                     f"{exc.strerror or exc}; paused {ACCEPT_PAUSE_S:g} s")
                self._pause()
                return
            try:
                self._serve(conn)
            except OSError as exc:  # the peer gone before it was looked at, say
                self.closed_log.note("failed to serve", -1, f"cannot serve a connection: {exc}")
                conn.close()
            except Exception:  # a bug met taking one connection: closed, the daemon goes on
                log.exception("control: unexpected error taking a connection")
                conn.close()

    def _serve(self, conn: socket.socket) -> None:
        conn.setblocking(False)
        pid, uid, gid = _peer_credentials(conn)
        if not peer_allowed(uid, gid, pid, self.socket_gid, _peer_groups(conn)):
            self.closed_log.note("refused", uid, f"refused pid {pid} uid {uid} gid {gid} "
                                 "(not root, owner or group)")
            with contextlib.suppress(OSError):
                conn.send(_encode(refusal("permission denied")))
            conn.close()
            return
        limits = self.limits
        if self.connections.held_by(uid) >= limits.connections_per_user:
            self._make_room(uid, f"closed over the per-user limit "
                            f"(daemon.connections_per_user: {limits.connections_per_user})")
        elif self.connections.total >= limits.connections:
            self._make_room(None, f"closed over the limit of all users "
                            f"(daemon.connections: {limits.connections})")
        client = _Client(self, conn, uid)
        self.selector.register(conn, selectors.EVENT_READ, client.on_event)
        self.connections.add(client)  # from here on its own on_event handles every error
        client.on_event(selectors.EVENT_READ)  # its request may be here already

    def _make_room(self, uid: int | None, why: str) -> bool:
        """Close the oldest connection of ``uid`` (None: of the user holding most), telling
        it ``why``; whether there was one."""
        oldest = self.connections.oldest(uid)
        if oldest is None:
            return False
        self.closed_log.note(why, oldest.uid, f"a connection of uid {oldest.uid} {why}")
        oldest.abandon(refusal(f"connection {why}"))
        return True

    def _pause(self) -> None:
        """Stop watching the listener for ACCEPT_PAUSE_S (it stays readable while accept
        fails: the loop would spin)."""
        if self._paused_until is None:
            self.selector.unregister(self.listener)
        self._paused_until = time.monotonic() + ACCEPT_PAUSE_S

    def dispatch(self, data: bytes, uid: int) -> dict[str, Any]:
        """Parse and handle one request from ``uid``; a bad request or a handler bug becomes
        a refusal (malformed ones are counted in the log, not logged one line each)."""
        try:
            request = parse_request(data)
        except ValueError as exc:
            self.closed_log.note("malformed requests refused", uid,
                                 f"refused a malformed request from uid {uid}: {exc}")
            return refusal(str(exc))
        try:
            return self.handler(request)
        except Exception:  # a bug in one request must not take the daemon down
            log.exception("control: request %r failed", request.get("op"))
            return refusal("internal error (see the daemon's log)")

    def expire(self) -> None:
        """Close the connections past their deadline (a request not sent in time, or a reply
        not taken), resume accepting after a pause, and log what was closed."""
        now = time.monotonic()
        timeout = self.limits.request_timeout
        for client in self.connections.due(now):
            if not client.outbox:
                self.closed_log.note("closed idle", client.uid,
                                     f"closed a connection of uid {client.uid}: no whole "
                                     f"request within {timeout:g} s")
            client.abandon(refusal(f"request not finished within {timeout:g} s"))
        if self._paused_until is not None and now >= self._paused_until:
            self._paused_until = None
            self.selector.register(self.listener, selectors.EVENT_READ, self._accept)
        self.closed_log.flush(now)

    def close(self) -> None:
        if self._paused_until is None:
            with contextlib.suppress(KeyError, ValueError):
                self.selector.unregister(self.listener)
        self.listener.close()
        for client in list(self.connections):
            client.close()
        self.closed_log.flush(force=True)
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
