"""The control socket's server: the listener and its connections, served from the supervisor's
event loop (the protocol: :mod:`~cfstream.streamer.daemon.control`).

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

from cfstream.streamer.config import DaemonLimits
from cfstream.streamer.daemon.connections import ClosedLog, Connections
from cfstream.streamer.daemon.control import encode, refusal
from cfstream.streamer.daemon.protocol import MAX_REQUEST_BYTES, parse_request

log = logging.getLogger(__name__)

SOCKET_MODE = 0o660
#: connections the kernel queues for the server between two passes of its loop (beyond them
#: a connect fails with EAGAIN, which the client retries until its timeout)
LISTEN_BACKLOG = 256
#: how long accepting pauses when it fails (out of descriptors, with none to free) (s)
ACCEPT_PAUSE_S = 0.1
#: a connection younger than this is not closed for its user's limit (s): a burst of one
#: user's clients, each between its connect and its request, is served whole (up to the
#: limit of all users, which closes the oldest whatever its age)
BURST_GRACE_S = 0.5

Handler = Callable[[dict[str, Any]], dict[str, Any]]

#: SO_PEERGROUPS, not exported by Python's socket module: 59 in Linux's asm-generic socket.h,
#: which these architectures use (others number it differently: not guessed there).
_SO_PEERGROUPS = getattr(socket, "SO_PEERGROUPS", 59 if sys.platform == "linux" and (
    platform.machine() in {"x86_64", "aarch64", "i686", "armv7l", "armv8l", "riscv64"})
    else None)
#: Supplementary groups read per peer: Python's getsockopt buffer holds at most 1024 bytes.
_MAX_PEER_GROUPS = 256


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
        self.accepted = time.monotonic()
        self.deadline = self.accepted + server.limits.request_timeout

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
            self.outbox = encode(reply)
        except (TypeError, ValueError):  # not strict JSON (NaN, an object): a handler's bug
            log.exception("control: reply not encodable as JSON")
            self.outbox = encode(refusal("internal error (see the daemon's log)"))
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
                self.conn.send(encode(reply))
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
    ``connections_per_user``, and a new connection beyond closes that user's oldest, unless
    that one is younger than BURST_GRACE_S (a flood closes its own connections, never another
    user's, and a new request of the flooding user is still served: refusing the newest
    instead would lock out its ``cfstream stop``); all users together hold at most
    ``connections`` (beyond, the oldest of the user holding most is closed); and a connection
    that has not sent its whole request within ``request_timeout`` is closed. The kernel's
    backlog (LISTEN_BACKLOG) only buffers connections between two passes of the loop.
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
                conn.send(encode(refusal("permission denied")))
            conn.close()
            return
        limits = self.limits
        oldest = self.connections.oldest(uid)
        if (self.connections.held_by(uid) >= limits.connections_per_user and oldest is not None
                and time.monotonic() - oldest.accepted >= BURST_GRACE_S):
            self._make_room(uid, f"closed over the per-user limit "
                            f"(daemon.connections_per_user: {limits.connections_per_user})")
        if self.connections.total >= limits.connections:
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
