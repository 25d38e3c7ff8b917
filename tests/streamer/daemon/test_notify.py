"""The notify protocol: addresses, datagrams on a real socket, and the watchdog's pacing."""

from __future__ import annotations

import itertools
import os
import socket

import pytest

from cfstream.streamer.daemon.notify import (
    Notifier,
    WatchdogPinger,
    notify_address,
    watchdog_period_ns,
)


@pytest.mark.parametrize(("value", "address"), [
    ("/run/systemd/notify", "/run/systemd/notify"),
    ("@cfstream/notify", b"\0cfstream/notify"),
    ("vsock:2:1234", None),
    ("", None),
    (None, None),
])
def test_notify_address_forms(value, address):
    assert notify_address(value) == address


@pytest.mark.parametrize(("environ", "expected"), [
    ({"WATCHDOG_USEC": "2000000"}, 2_000_000_000),
    ({"WATCHDOG_USEC": "2000000", "WATCHDOG_PID": "4242"}, 2_000_000_000),
    ({"WATCHDOG_USEC": "2000000", "WATCHDOG_PID": "1"}, None),
    ({"WATCHDOG_USEC": "0"}, None),
    ({"WATCHDOG_USEC": "soon"}, None),
    ({}, None),
])
def test_watchdog_period_honours_usec_and_pid(environ, expected):
    assert watchdog_period_ns(environ, pid=4242) == expected


def _listener(address):
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(address)
    sock.settimeout(2.0)
    return sock


def test_messages_reach_a_path_socket(tmp_path):
    path = str(tmp_path / "notify")
    with _listener(path) as listener:
        notifier = Notifier.from_environment({"NOTIFY_SOCKET": path})
        notifier.ready("idle")
        notifier.status("running trolley-4m 42 %")
        notifier.stopping("stopping")
        received = [listener.recv(4096).decode() for _ in range(3)]
    assert received == ["READY=1\nSTATUS=idle", "STATUS=running trolley-4m 42 %",
                        "STOPPING=1\nSTATUS=stopping"]


def test_messages_reach_an_abstract_socket():
    name = f"@cfstream-test-{os.getpid()}"
    with _listener(notify_address(name)) as listener:
        assert Notifier.from_environment({"NOTIFY_SOCKET": name}).send("READY=1")
        assert listener.recv(4096) == b"READY=1"


def test_a_missing_manager_is_harmless(tmp_path):
    assert not Notifier.from_environment({}).send("READY=1")
    gone = Notifier(str(tmp_path / "nobody-listens"))
    assert gone.enabled and not gone.send("READY=1")


class _Clock:
    def __init__(self):
        self.now_ns = 0

    def __call__(self):
        return self.now_ns


class _Recorder(Notifier):
    def __init__(self):
        super().__init__(None)
        self.sent = []

    @property
    def enabled(self):
        return True

    def send(self, *assignments):
        self.sent.append(assignments)
        return True


def test_pinger_sends_at_half_the_period_and_only_while_the_supervisor_lives():
    clock, notifier = _Clock(), _Recorder()
    pinger = WatchdogPinger(notifier, period_ns=1_000, clock_ns=clock)
    assert pinger.interval_ns == 500
    for now_ns in range(0, 5_000, 10):  # the loop kicks every 10 ns; the supervisor lives
        clock.now_ns = now_ns
        pinger.heartbeat()
        pinger.kick()
    assert len(notifier.sent) == 10  # t = 0, 500, ..., 4500
    assert all(sent == ("WATCHDOG=1",) for sent in notifier.sent)
    for now_ns in range(5_000, 10_000, 10):  # supervisor hung: no more pings
        clock.now_ns = now_ns
        pinger.kick()
    assert len(notifier.sent) == 11  # the one due at 5000, within the half period


def test_pinger_is_silent_without_a_watchdog_request():
    notifier = _Recorder()
    pinger = WatchdogPinger(notifier, period_ns=None)
    pinger.kick()
    assert pinger.interval_s is None and notifier.sent == []


def test_wait_s_says_how_long_a_caller_may_wait_before_the_next_ping_is_due():
    """The motion thread's idle wait was a whole interval from whenever a job ended: after
    a job that ended just after a ping, the next came nearly two intervals (the full
    WatchdogSec) later. Waiting what wait_s() says keeps every gap at the interval."""
    clock, notifier = _Clock(), _Recorder()
    pinger = WatchdogPinger(notifier, period_ns=1_000, clock_ns=clock)
    pings = []

    def kick():
        pinger.heartbeat()
        pinger.kick()
        wait_s = pinger.wait_s()
        if notifier.sent:
            pings.append(clock.now_ns)
            notifier.sent.clear()
        return wait_s

    for job_ns in (30, 260, 490, 730):  # jobs of these lengths, each after an idle spell
        for _ in range(3):  # idle: the motion thread waits what wait_s() says
            clock.now_ns += round(kick() * 1e9)
        for _ in range(job_ns // 10):  # the job's control loop kicks every 10 ns
            kick()
            clock.now_ns += 10
    gaps = [b - a for a, b in itertools.pairwise(pings)]
    assert max(gaps) <= 500 + 10, gaps  # at most one control-loop tick late
    assert min(gaps) >= 500, gaps
    clock.now_ns += 10_000  # the supervisor hung: no ping, and a short poll
    pinger.kick()
    assert pinger.wait_s() == pytest.approx(50e-9) and notifier.sent == []


def test_wait_s_is_none_without_a_watchdog():
    assert WatchdogPinger(_Recorder(), period_ns=None).wait_s() is None
