"""The control request parser is bounded, and no request of any shape raises out of the
server or takes the daemon down (issue 19: B1, B15); a short fuzz run (the long one is
bench/fuzz_control.py)."""

from __future__ import annotations

import json
import random
import re
import selectors
import socket

import pytest
from control_fuzz_support import InProcessDaemon, hostile_cases, requests
from daemon_support import raw_exchange
from hypothesis import HealthCheck, given, settings

from cfstream.streamer.daemon import server as control_server
from cfstream.streamer.daemon.control import socket_path
from cfstream.streamer.daemon.protocol import MAX_DEPTH, MAX_VALUES, parse_request
from cfstream.streamer.daemon.server import ControlServer


@pytest.mark.parametrize(("data", "reason"), [
    (b"[" * 990, "not JSON: recursion limit"),  # B1: RecursionError in json.loads
    (b'{"a":' * 100_000, "not JSON: recursion limit"),
    (b'{"op": "status", "x": ' + b"[" * MAX_DEPTH + b"]" * MAX_DEPTH + b"}",
     f"deeper than {MAX_DEPTH}"),
    (b'{"op": "submit", "text": "\\udcff"}', "lone surrogate"),  # B15: "internal error"
    (b'{"op": "submit", "text": "a\\ud800b"}', "not JSON: unexpected end of hex escape"),
    (b'{"op": "status", "x": NaN}', "not JSON"),
    (b'{"op": "status", "x": -Infinity}', "not JSON"),
    (b'{"op": "status", "x": 1e999}', "out of range"),
    (b'{"op": "status", "x": ' + b"9" * 20 + b"}", "beyond +-2**53"),
    (b'{"op": "status", "x": ' + b"9" * 5000 + b"}", "not JSON: number out of range"),
    (json.dumps({"op": "status", "x": list(range(MAX_VALUES))}).encode(), "more than"),
    (b'{"op": 3}', "string 'op'"),
    (b"[]", "JSON object"),
    (b"\xed\xb3\xbf", "not UTF-8"),  # a surrogate encoded as UTF-8 bytes
])
def test_hostile_requests_are_refused_in_one_line(data, reason):
    with pytest.raises(ValueError, match=re.escape(reason)) as refused:
        parse_request(data)
    assert "\n" not in str(refused.value) and len(str(refused.value)) < 200


def test_what_a_request_may_hold_is_parsed_as_before():
    request = {"op": "submit", "name": "j.yaml", "text": "axis: trolley\n\u00e9\U0001f600",
               "x": [1, 2.5, -(2 ** 53), None, True, {"y": "z"}]}
    assert parse_request(json.dumps(request).encode()) == request
    assert parse_request(b'{"op": "status", "t": "\\ud83d\\ude00"}')["t"] == "\U0001f600"


@pytest.fixture
def daemon(tmp_path):
    served = InProcessDaemon(str(tmp_path))
    yield served
    served.close()


def _one_line_refusal_or_answer(reply):
    """A reply as the server sends it: strict JSON, one line; a refusal names no internal
    error (that is a bug met serving the request)."""
    line = json.dumps(reply, allow_nan=False)
    assert "\n" not in line
    assert isinstance(reply["ok"], bool)
    assert "internal error" not in reply.get("error", ""), reply


@settings(max_examples=300, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(requests())
def test_fuzz_any_json_request_is_answered_never_raised(daemon, line):
    _one_line_refusal_or_answer(daemon.answer(line))


def test_fuzz_hostile_bytes_are_answered_never_raised(daemon):
    """Raw bytes, mutated requests, deep nesting, huge numbers, wrong types, oversize lines:
    2 000 of them (bench/fuzz_control.py runs 100 000)."""
    cases = hostile_cases(random.Random(19))
    for _ in range(2000):
        _one_line_refusal_or_answer(daemon.answer(next(cases)))


def test_a_deeply_nested_request_does_not_kill_the_daemon(daemons):
    """B1: ``[`` x 990 to control.sock was a RecursionError, exit 1, the socket removed."""
    daemon = daemons().start()
    reply = raw_exchange(str(daemon.state_dir / "control.sock"), b"[" * 990 + b"\n")
    assert json.loads(reply)["ok"] is False and b"recursion limit" in reply
    assert daemon.request("status")["ok"]
    assert "Traceback" not in daemon.log()


def test_a_lone_surrogate_in_a_submit_is_refused_as_input(daemons):
    """B15: a submit whose text holds "\\udcff" (valid JSON) got "internal error"."""
    daemon = daemons().start()
    reply = json.loads(raw_exchange(str(daemon.state_dir / "control.sock"),
                                    b'{"op":"submit","name":"s.yaml","text":"\\udcff"}\n'))
    assert reply["ok"] is False and "lone surrogate" in reply["error"], reply
    assert daemon.request("status")["queue"] == []
    assert "Traceback" not in daemon.log()


def test_an_unexpected_error_serving_a_connection_is_a_refusal_and_the_server_goes_on(
        tmp_path, monkeypatch):
    """The class of B1: whatever escapes the parser (a RecursionError there killed the
    daemon) is answered with a one-line refusal, logged, and the next request is served."""
    selector = selectors.DefaultSelector()
    server = ControlServer(socket_path(str(tmp_path)), lambda request: {"ok": True}, selector)

    def broken(data):
        raise RecursionError("maximum recursion depth exceeded")

    try:
        for parser, expected in ((broken, b"internal error"), (parse_request, b'"ok":true')):
            monkeypatch.setattr(control_server, "parse_request", parser)
            with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as conn:
                conn.connect(server.path)
                conn.sendall(b'{"op": "status"}\n')
                for key, mask in selector.select(1):  # accepted and read in one pass
                    key.data(mask)
                conn.settimeout(5)
                assert expected in conn.recv(65536)
    finally:
        server.close()
