"""The control socket protocol: one JSON request per connection, refusals that harm nothing,
and only the socket's group may talk to the daemon."""

from __future__ import annotations

import contextlib
import os
import selectors
import shutil
import socket
import stat
import tempfile
import threading
import time
from pathlib import Path

import pytest
from daemon_support import DaemonProcess, raw_exchange, wait_until

from cfstream.streamer.config import DaemonLimits
from cfstream.streamer.daemon import server as server_module
from cfstream.streamer.daemon.control import (
    DaemonUnreachable,
    call,
    resolve_state_dir,
    socket_path,
)
from cfstream.streamer.daemon.protocol import MAX_REQUEST_BYTES
from cfstream.streamer.daemon.server import ControlServer, _peer_groups, peer_allowed


def _handler(request):
    if request["op"] == "boom":
        raise RuntimeError("a bug")
    if request["op"] == "nan":
        return {"ok": True, "position": float("nan")}  # strict JSON has no NaN
    return {"ok": True, "echo": request}


@pytest.fixture
def server(tmp_path):
    selector = selectors.DefaultSelector()
    served = ControlServer(socket_path(str(tmp_path)), _handler, selector)
    running = threading.Event()
    running.set()

    def loop():
        while running.is_set():
            for key, mask in selector.select(0.05):
                key.data(mask)
            served.expire()

    thread = threading.Thread(target=loop, daemon=True)
    thread.start()
    yield served
    running.clear()
    thread.join()
    served.close()


def test_round_trip_and_socket_mode(server, tmp_path):
    reply = call(str(tmp_path), {"op": "status", "x": [1, 2]})
    assert reply == {"ok": True, "echo": {"op": "status", "x": [1, 2]}}
    assert stat.S_IMODE(os.stat(server.path).st_mode) == 0o660


@pytest.mark.parametrize(("data", "reason"), [
    (b"not json\n", "not JSON"),
    (b"[1, 2]\n", "JSON object"),
    (b'{"op": 3}\n', "'op'"),
    (b"\xff\xfe\n", "UTF-8"),
    (b'{"op": "boom"}\n', "internal error"),
    (b'{"op": "nan"}\n', "internal error"),
])
def test_malformed_requests_are_refused_and_the_server_goes_on(server, tmp_path, data,
                                                                reason):
    reply = raw_exchange(server.path, data)
    assert b'"ok":false' in reply and reason.encode() in reply
    assert call(str(tmp_path), {"op": "status"})["ok"]


def test_a_large_request_is_refused_without_reading_it_all(server, tmp_path):
    huge = b'{"op": "submit", "text": "' + b"x" * (4 * MAX_REQUEST_BYTES)
    reply = raw_exchange(server.path, huge)
    assert b"larger than" in reply
    assert call(str(tmp_path), {"op": "status"})["ok"]


def test_a_silent_client_does_not_block_others(server, tmp_path):
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as idle:
        idle.connect(server.path)
        idle.sendall(b'{"op": ')  # and then nothing
        assert call(str(tmp_path), {"op": "status"})["ok"]


def test_a_burst_of_clients_is_served_every_one(server, tmp_path):
    """50 clients at once: 14 got "cannot reach the daemon ... Resource temporarily
    unavailable" (one accept per pass, a backlog of 32, and no retry on EAGAIN)."""
    barrier = threading.Barrier(50)
    replies = []

    def client(i):
        barrier.wait()
        try:
            replies.append(call(str(tmp_path), {"op": "status", "i": i}))
        except DaemonUnreachable as exc:
            replies.append({"ok": False, "error": str(exc)})

    threads = [threading.Thread(target=client, args=(i,)) for i in range(50)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert [r for r in replies if not r["ok"]] == []
    assert sorted(r["echo"]["i"] for r in replies) == list(range(50))


@pytest.mark.parametrize(("grace", "held", "why"), [
    (0.0, 8, b"connections_per_user: 8"),  # each older than the grace: the user's limit
    (60.0, 16, b"daemon.connections: 16"),  # a burst: up to the limit of all users
])
def test_the_server_accepts_every_pending_connection_and_bounds_what_a_user_holds(
        tmp_path, monkeypatch, grace, held, why):
    """Every pending connection is taken in one pass; past the limits the oldest are closed,
    saying why (the old server took 32, then let the rest wait in the backlog behind idle
    ones)."""
    monkeypatch.setattr(server_module, "BURST_GRACE_S", grace)
    selector = selectors.DefaultSelector()
    served = ControlServer(socket_path(str(tmp_path)), _handler, selector,
                           DaemonLimits(connections_per_user=8, connections=16))
    waiting = [socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) for _ in range(40)]
    try:
        for conn in waiting:
            conn.setblocking(False)
            conn.connect(served.path)
        served._accept(selectors.EVENT_READ)
        assert len(served.clients) == held
        assert len(selector.get_map()) == held + 1  # the open ones and the listener
        waiting[0].settimeout(2)
        assert why in waiting[0].recv(65536)
        waiting[-1].setblocking(False)
        with pytest.raises(BlockingIOError):  # the newest is open, waiting for its request
            waiting[-1].recv(65536)
    finally:
        for conn in waiting:
            conn.close()
        served.close()
    assert len(selector.get_map()) == 0  # closing unwatched the listener and every client


def test_the_client_waits_while_the_backlog_is_full(tmp_path):
    """A connect with a timeout fails at once with EAGAIN while the backlog is full: the
    client tries again until its timeout."""
    path = socket_path(str(tmp_path))
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as listener:
        listener.bind(path)
        listener.listen(0)
        listener.settimeout(5)
        backlog = []
        while True:  # fill it
            conn = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            conn.setblocking(False)
            try:
                conn.connect(path)
            except BlockingIOError:
                conn.close()
                break
            backlog.append(conn)

        def serve_late():
            time.sleep(0.3)
            for _ in backlog:
                listener.accept()[0].close()
            conn, _ = listener.accept()
            with conn:
                conn.recv(65536)
                conn.sendall(b'{"ok": true}\n')

        thread = threading.Thread(target=serve_late)
        thread.start()
        try:
            assert call(str(tmp_path), {"op": "status"}, timeout=5) == {"ok": True}
        finally:
            thread.join()
            for conn in backlog:
                conn.close()


def test_idle_connections_beyond_the_limit_do_not_delay_a_request(server, tmp_path):
    """300 idle connections: a request is still answered at once (issue 19, B6: `cfstream
    stop` failed after 10 s behind 32 idle places taken for 5 s each); the oldest idle ones
    were closed over the per-user limit, and no more than it are held."""
    idle = [socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) for _ in range(300)]
    try:
        for conn in idle:
            conn.connect(server.path)
        started = time.monotonic()
        assert call(str(tmp_path), {"op": "status"}, timeout=5)["ok"]
        assert time.monotonic() - started < 2.0
        # a burst may exceed a user's limit for BURST_GRACE_S, never the limit of all users
        assert len(server.clients) <= server.limits.connections
        idle[0].settimeout(2)
        assert b"connection closed over the" in idle[0].recv(65536)  # a limit, named
    finally:
        for conn in idle:
            conn.close()


def test_a_connection_without_a_request_is_closed_at_the_deadline(server, tmp_path):
    server.limits = DaemonLimits(request_timeout=0.3)
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as idle:
        idle.connect(server.path)
        idle.sendall(b'{"op": ')
        idle.settimeout(5)
        started = time.monotonic()
        assert b"not finished within 0.3 s" in idle.recv(65536)
        assert 0.2 <= time.monotonic() - started < 3.0
        assert idle.recv(65536) == b""  # and closed
    wait_until(lambda: server.clients == [], 5, "the connection forgotten")


def test_no_daemon_is_reported_clearly(tmp_path):
    with pytest.raises(DaemonUnreachable, match="cannot reach the daemon"):
        call(str(tmp_path), {"op": "status"})


def test_who_may_talk_to_the_daemon():
    me = os.geteuid()
    assert peer_allowed(0, 12345, os.getpid(), socket_gid=999)
    assert peer_allowed(me, 12345, os.getpid(), socket_gid=999)
    assert peer_allowed(54321, 999, os.getpid(), socket_gid=999)
    # a stranger whose process has gone has no groups to offer
    assert not peer_allowed(54321, 12345, 2 ** 22 + 1, socket_gid=999)
    # supplementary groups from SO_PEERGROUPS decide without /proc (ProtectProc=invisible)
    assert peer_allowed(54321, 12345, 2 ** 22 + 1, socket_gid=999, groups=(5, 999))
    assert not peer_allowed(54321, 12345, os.getpid(), socket_gid=999, groups=(5,))


def test_the_peers_supplementary_groups_come_from_the_socket():
    a, b = socket.socketpair(socket.AF_UNIX)
    with a, b:
        groups = _peer_groups(a)
    assert groups is not None  # Linux >= 4.13 on the architectures the constant is known for
    assert set(groups) == set(os.getgroups())


def test_state_dir_resolution():
    assert resolve_state_dir("/x", {"STATE_DIRECTORY": "/y"}) == "/x"
    assert resolve_state_dir(None, {"STATE_DIRECTORY": "/y:/z"}) == "/y"
    assert resolve_state_dir(None, {}) == "/var/lib/cfstream"


def _as_stranger(path: str, groups: tuple[int, ...] = ()) -> str:
    """Connect to ``path`` as uid/gid 65534 in a forked child, member of the supplementary
    ``groups``; what happened, in a word."""
    read, write = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: drop to nobody, try, report, and leave without cleanup
        os.close(read)
        try:
            os.setgroups(list(groups))
            os.setgid(65534)
            os.setuid(65534)
            with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as conn:
                conn.settimeout(5)
                conn.connect(path)
                with contextlib.suppress(BrokenPipeError, ConnectionResetError):
                    conn.sendall(b'{"op": "status"}\n')  # refused on sight: read why below
                reply = conn.recv(65536)
            word = b"refused-by-daemon" if b"permission denied" in reply else b"served"
        except PermissionError:
            word = b"refused-by-kernel"
        except Exception as exc:
            word = repr(exc).encode()
        os.write(write, word)
        os._exit(0)
    os.close(write)
    with os.fdopen(read, "rb") as pipe:
        word = pipe.read().decode()
    os.waitpid(pid, 0)
    return word


@pytest.mark.skipif(os.geteuid() != 0, reason="needs root to become another user")
def test_the_control_socket_refuses_a_client_without_permission(tmp_path):
    world = Path(tempfile.mkdtemp(prefix="cfstream-perm-", dir="/tmp"))
    try:
        world.chmod(0o755)  # traversable by anyone: only the socket's own mode decides
        daemon = DaemonProcess(tmp_path, state_dir=world / "state").start()
        try:
            (world / "state").chmod(0o755)
            sock = str(world / "state" / "control.sock")
            assert stat.S_IMODE(os.stat(sock).st_mode) == 0o660
            assert _as_stranger(sock) == "refused-by-kernel"
            # `usermod -aG cfstream alice`: a member of the socket's group is served
            assert _as_stranger(sock, groups=(os.stat(sock).st_gid,)) == "served"
            os.chmod(sock, 0o666)  # an administrator's mistake: the daemon still refuses
            assert _as_stranger(sock) == "refused-by-daemon"
            assert "refused pid" in daemon.log()
            assert daemon.request("status")["ok"]
        finally:
            daemon.close()
    finally:
        shutil.rmtree(world)
