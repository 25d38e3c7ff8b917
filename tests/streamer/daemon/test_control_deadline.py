"""The client's one deadline: connect, send and the whole reply within ``timeout``."""

from __future__ import annotations

import socket
import threading
import time

import pytest

from cfstream.streamer.daemon.control import DaemonUnreachable, call, socket_path


def _serve_one(path: str, reply_chunks: list[bytes], pause: float, stop: threading.Event):
    """A fake daemon: accepts one client, reads its request, then sends ``reply_chunks`` with
    ``pause`` seconds between them (until ``stop``)."""
    listener = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    listener.bind(path)
    listener.listen(1)

    def serve():
        with listener:
            conn, _ = listener.accept()
            with conn:
                while conn.recv(65536):
                    pass
                for chunk in reply_chunks:
                    if stop.wait(pause):
                        return
                    try:
                        conn.sendall(chunk)
                    except OSError:  # the client gave up
                        return

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    return thread


def test_a_reply_sent_a_byte_at_a_time_ends_at_the_deadline(tmp_path):
    """Each byte comes well within the socket timeout, so a per-call timeout never fires:
    the reply would take 100 x 0.1 s. The deadline ends the call after ``timeout``."""
    stop = threading.Event()
    thread = _serve_one(socket_path(str(tmp_path)), [b"{"] + [b" "] * 99 + [b"}"], 0.1, stop)
    started = time.monotonic()
    try:
        with pytest.raises(DaemonUnreachable, match=r"no whole reply .* within 0.5 s"):
            call(str(tmp_path), {"op": "status"}, timeout=0.5)
        assert time.monotonic() - started < 1.5
    finally:
        stop.set()
        thread.join(5)


def test_a_reply_in_pieces_within_the_deadline_is_read_whole(tmp_path):
    stop = threading.Event()
    thread = _serve_one(socket_path(str(tmp_path)), [b'{"ok": ', b"true", b"}\n"], 0.05, stop)
    try:
        assert call(str(tmp_path), {"op": "status"}, timeout=5) == {"ok": True}
    finally:
        stop.set()
        thread.join(5)
