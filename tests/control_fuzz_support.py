"""Hostile control requests, for the fuzz test (tests/streamer/daemon/test_protocol.py) and the
long run (bench/fuzz_control.py): raw random bytes, valid requests mutated, and structures
made to hurt a parser (deep nesting, huge numbers, NaN and Infinity, lone surrogates, wrong
types, oversize lines). Also the in-process daemon they are thrown at. Holds no tests.
"""

from __future__ import annotations

import json
import os
import random
import selectors
import threading
from collections.abc import Callable, Iterator
from types import SimpleNamespace
from typing import Any

from hypothesis import strategies as st

from cfstream.streamer.config import load_config
from cfstream.streamer.daemon.control import socket_path
from cfstream.streamer.daemon.journal import Journal
from cfstream.streamer.daemon.protocol import MAX_REQUEST_BYTES
from cfstream.streamer.daemon.requests import ControlRequests
from cfstream.streamer.daemon.server import ControlServer
from cfstream.streamer.daemon.spool import Spool
from cfstream.streamer.daemon.state import DaemonState
from cfstream.streamer.daemon.validation import validate_job

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
OPS = ("status", "submit", "cancel", "stop", "resume")
FIELDS = ("op", "text", "name", "job", "submission_key")
GOOD_JOB = "axis: trolley\ndistance: 0.1\n"
#: JSON texts no parser should take lightly
NASTY_SCALARS = ["NaN", "Infinity", "-Infinity", "1e999", "-1e999", "1e-999", "9" * 5000,
                 "-" + "9" * 4300, str(2 ** 64), "0.1e400", '"\\udcff"', '"\\ud800"',
                 '"\\udc00\\ud800"', '"\\u0000"', '"\\ud83d\\ude00"', "true", "null", "[]",
                 "{}", '""', '"' + "x" * 1000 + '"', "-0", "1E+2", "01", "+1", ".5", "0x10"]


def hostile_cases(rng: random.Random) -> Iterator[bytes]:
    """Request lines, for ever, drawn by ``rng``: a mix of every kind below."""
    makers: list[Callable[[random.Random], bytes]] = [
        _random_bytes, _mutated, _deep, _nasty_field, _wrong_types, _oversize, _many_values]
    while True:
        yield rng.choice(makers)(rng)


def _valid(rng: random.Random) -> dict[str, Any]:
    op = rng.choice(OPS)
    request: dict[str, Any] = {"op": op}
    if op == "submit":
        request.update(text=GOOD_JOB, name="job.yaml")
        if rng.random() < 0.5:
            request["submission_key"] = f"k{rng.randrange(50)}"
    if op == "cancel" and rng.random() < 0.7:
        request["job"] = f"{rng.randrange(1, 30):06d}"
    return request


def _random_bytes(rng: random.Random) -> bytes:
    return bytes(rng.randrange(256) for _ in range(rng.randrange(64))) + b"\n"


def _mutated(rng: random.Random) -> bytes:
    """A valid request with a few bytes flipped, inserted or cut."""
    data = bytearray(json.dumps(_valid(rng)).encode())
    for _ in range(rng.randrange(1, 4)):
        at = rng.randrange(len(data) + 1)
        kind = rng.randrange(3)
        if kind == 0 and at < len(data):
            data[at] = rng.randrange(256)
        elif kind == 1:
            data[at:at] = rng.choice([b"[", b"{", b'"', b"\\", b",", b":", b"\\u", b"\x00"])
        else:
            del data[at:at + rng.randrange(1, 5)]
    return bytes(data).replace(b"\n", b" ") + b"\n"


def _deep(rng: random.Random) -> bytes:
    depth = rng.choice([9, 50, 199, 201, 990, 10_000, 100_000])
    opener = rng.choice([b"[", b'{"a":', b'{"op":"status","x":['])
    closer = b"]" if opener == b"[" else b"}" if opener == b'{"a":' else b"]"
    return opener * depth + (closer * depth if rng.random() < 0.5 else b"") + b"\n"


def _nasty_field(rng: random.Random) -> bytes:
    request = _valid(rng)
    field = rng.choice(FIELDS)
    text = json.dumps(request)
    value = rng.choice(NASTY_SCALARS)
    if field in request:
        return _with(text, field, value)
    return (text[:-1] + f', "{field}": {value}}}').encode() + b"\n"


def _with(text: str, field: str, value: str) -> bytes:
    """``text`` (a JSON object) with ``field`` given the raw JSON ``value``."""
    tree = json.loads(text)
    tree[field] = "@@"
    return json.dumps(tree).replace('"@@"', value, 1).encode() + b"\n"


def _wrong_types(rng: random.Random) -> bytes:
    request = _valid(rng)
    field = rng.choice(FIELDS)
    request[field] = rng.choice([1, -1.5, True, None, [], {}, ["x"], {"op": "stop"},
                                 "x" * rng.choice([0, 1, 129, 5000]), "../../etc/passwd",
                                 "\u0000", "\u202e", "a\nb"])
    return json.dumps(request).encode() + b"\n"


def _oversize(rng: random.Random) -> bytes:
    size = rng.choice([MAX_REQUEST_BYTES - 100, MAX_REQUEST_BYTES + 10, 2 * MAX_REQUEST_BYTES])
    return json.dumps({"op": "submit", "name": "big.yaml", "text": "#" * size}).encode() + b"\n"


def _many_values(rng: random.Random) -> bytes:
    n = rng.choice([1000, 1025, 20_000])
    return json.dumps({"op": "status", "x": list(range(n))}).encode() + b"\n"


def json_values() -> st.SearchStrategy[Any]:
    """Any JSON-ish value: floats with NaN and Infinity, huge integers, any text (surrogates
    included), nested lists and objects."""
    scalars = (st.none() | st.booleans() | st.integers() | st.integers(min_value=2 ** 60)
               | st.floats() | st.text(st.characters(codec=None), max_size=20))
    return st.recursive(scalars, lambda inner: st.lists(inner, max_size=4)
                        | st.dictionaries(st.text(max_size=8), inner, max_size=4),
                        max_leaves=30)


def requests() -> st.SearchStrategy[bytes]:
    """A request line as json.dumps writes it (NaN, Infinity, surrogate escapes and all):
    an object with a real op or not, and fields of any value."""
    return st.builds(
        lambda op, fields: (json.dumps({"op": op, **fields}) + "\n").encode(),
        st.sampled_from(OPS) | json_values(),
        st.dictionaries(st.sampled_from(FIELDS[1:]) | st.text(max_size=8), json_values(),
                        max_size=4))


class InProcessDaemon:
    """The daemon's request handling on a fresh state in ``root``: the real parser, server
    dispatch, requests and job validation (config.yaml), no drives and no socket."""

    def __init__(self, root: str) -> None:
        self.journal = Journal(os.path.join(root, "journal.jsonl"))
        self.state = DaemonState(self.journal, Spool(root), threading.Event())
        config = load_config(os.path.join(REPO, "config.yaml"))

        def validate(path: str, text: str):  # type: ignore[no-untyped-def]
            return validate_job(self.state.spool, path, text, config, self.state.positions)

        machine = SimpleNamespace(drives={})
        requests = ControlRequests(self.state, machine, validate,  # type: ignore[arg-type]
                                   lambda: {"ok": True, "queue": len(self.state.queue)},
                                   lambda: {"ok": True, "axes": {}})
        self.selector = selectors.DefaultSelector()  # never run: requests go to dispatch
        self.server = ControlServer(socket_path(root), requests.handle, self.selector)

    def answer(self, line: bytes) -> dict[str, Any]:
        """The reply to one request line as the server makes it (the first line, at most
        MAX_REQUEST_BYTES: the server refuses longer ones before parsing)."""
        if len(line) > MAX_REQUEST_BYTES:
            return {"ok": False, "error": "too large"}
        return self.server.dispatch(line.split(b"\n", 1)[0], 0)

    def close(self) -> None:
        self.server.close()
        self.selector.close()
        self.journal.close()
