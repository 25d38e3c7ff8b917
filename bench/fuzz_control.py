"""Control-request fuzzer, the long run (the short one is tests/streamer/daemon/test_protocol.py):
hostile request lines thrown at the daemon's real parser, dispatch, requests and job
validation, counting what no request may cause (issue 19 target: zero in 100 000 cases).

- ``--cases N`` (default 100 000) lines from tests/control_fuzz_support.py's generator (seeded:
  ``--seed``): raw random bytes, valid requests mutated, deep nesting, huge numbers, NaN and
  Infinity, lone surrogates, wrong types, oversize lines, too many values. In process, on a
  fresh state (config.yaml), with a ``submit`` queueing for real (the queue limit is met and
  refused like any other request).
- ``--hypothesis M`` (default 2 000) more from its hypothesis strategy (any JSON value in any
  field, as json.dumps writes NaN, Infinity and surrogate escapes).
- ``--socket K`` (default 2 000) of the generator's lines sent to a running daemon over its
  control socket; the daemon must still answer ``status`` after each 100 and at the end.

Printed: cases run, answered (ok / refused), crashes (an exception out of the server's
dispatch), internal errors (a refusal saying one: a bug met serving a request), tracebacks
logged, and the first few offending cases.

    .venv/bin/python bench/fuzz_control.py [--cases 100000] [--hypothesis 2000] [--socket 2000]
"""

from __future__ import annotations

import argparse
import itertools
import logging
import random
import socket
import sys
import tempfile
import time
import traceback
from pathlib import Path
from typing import Any

from daemon_process import ROOT, Daemon

sys.path.insert(0, str(ROOT / "tests"))
from control_fuzz_support import InProcessDaemon, hostile_cases, requests
from hypothesis import HealthCheck, given, settings

from cfstream.streamer.daemon.control import DaemonUnreachable


class Tally(logging.Handler):
    """Counts what the run found; keeps the first few offenders."""

    def __init__(self) -> None:
        super().__init__(logging.DEBUG)
        self.cases = self.ok = self.refused = self.crashes = self.internal = 0
        self.tracebacks = 0
        self.examples: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        if record.exc_info:
            self.tracebacks += 1
            self._keep(f"traceback logged: {record.getMessage()}")

    def _keep(self, what: str) -> None:
        if len(self.examples) < 5:
            self.examples.append(what[:300])

    def answer(self, daemon: InProcessDaemon, line: bytes) -> None:
        self.cases += 1
        try:
            reply: dict[str, Any] = daemon.answer(line)
        except Exception:
            self.crashes += 1
            self._keep(f"crash on {line[:120]!r}: {traceback.format_exc(limit=3)}")
            return
        if reply.get("ok"):
            self.ok += 1
        else:
            self.refused += 1
            if "internal error" in str(reply.get("error")):
                self.internal += 1
                self._keep(f"internal error on {line[:120]!r}")


def in_process(tally: Tally, cases: int, hypothesis: int, seed: int) -> None:
    with tempfile.TemporaryDirectory(prefix="cfstream-fuzz-") as root:
        daemon = InProcessDaemon(root)
        try:
            for line in itertools.islice(hostile_cases(random.Random(seed)), cases):
                tally.answer(daemon, line)
            if hypothesis:
                @settings(max_examples=hypothesis, deadline=None, database=None,
                          suppress_health_check=list(HealthCheck))
                @given(requests())
                def run(line: bytes) -> None:
                    tally.answer(daemon, line)
                run()
        finally:
            daemon.close()


def over_socket(count: int, seed: int) -> tuple[int, int, int]:
    """Lines sent to a daemon process; (sent, times it stopped answering, tracebacks)."""
    lost = 0
    with tempfile.TemporaryDirectory(prefix="cfstream-fuzz-") as root:
        daemon = Daemon(Path(root))
        daemon.start()
        path = str(daemon.state_dir / "control.sock")
        try:
            for n, line in enumerate(itertools.islice(hostile_cases(random.Random(seed)),
                                                      count), 1):
                send_raw(path, line)
                if n % 100 == 0 or n == count:
                    try:
                        daemon.request("status")
                    except DaemonUnreachable:
                        lost += 1
                        daemon.stop()
                        daemon.start()
        finally:
            daemon.stop()
        tracebacks = daemon.log().count("Traceback")
    return count, lost, tracebacks


def send_raw(path: str, line: bytes) -> None:
    """Send one line as a client would and read the answer to its end."""
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as conn:
        conn.settimeout(10)
        conn.connect(path)
        try:
            conn.sendall(line)
            conn.shutdown(socket.SHUT_WR)
            while conn.recv(65536):
                pass
        except OSError:  # refused early (too large): the daemon closed first
            pass


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", type=int, default=100_000)
    parser.add_argument("--hypothesis", type=int, default=2000)
    parser.add_argument("--socket", type=int, default=2000)
    parser.add_argument("--seed", type=int, default=19)
    args = parser.parse_args()
    tally = Tally()
    logging.getLogger("cfstream").addHandler(tally)
    logging.getLogger("cfstream").setLevel(logging.INFO)
    logging.getLogger("cfstream").propagate = False
    started = time.monotonic()
    in_process(tally, args.cases, args.hypothesis, args.seed)
    took = time.monotonic() - started
    print(f"in process: {tally.cases} cases in {took:.1f} s ({args.cases} generated, "
          f"{tally.cases - args.cases} hypothesis, seed {args.seed})")
    print(f"  answered ok {tally.ok}, refused {tally.refused}")
    print(f"  crashes {tally.crashes}, internal errors {tally.internal}, "
          f"tracebacks logged {tally.tracebacks}")
    for example in tally.examples:
        print(f"    {example}")
    if args.socket:
        sent, lost, tracebacks = over_socket(args.socket, args.seed + 1)
        print(f"over the socket: {sent} cases to a daemon process; it stopped answering "
              f"{lost} times; tracebacks in its log {tracebacks}")


if __name__ == "__main__":
    main()
