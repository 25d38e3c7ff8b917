"""The control socket protocol: one JSON request per connection, refusals that harm nothing."""

from __future__ import annotations

import os
import selectors
import socket
import stat
import threading

import pytest
from test_daemon_harness import raw_exchange

from streamer.control import (
    MAX_REQUEST_BYTES,
    ControlServer,
    DaemonUnreachable,
    _peer_groups,
    call,
    peer_allowed,
    resolve_state_dir,
    socket_path,
)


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
