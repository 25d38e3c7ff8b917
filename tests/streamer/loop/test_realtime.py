"""The OS real-time measures around a move: each one the OS refuses is a warning and the move
goes on; the garbage collector, the PM QoS CPU latency and the timer slack are held only inside
the section."""

from __future__ import annotations

import gc
import logging
import os
import struct

import pytest

from cfstream.streamer.config import RealtimeOptions
from cfstream.streamer.loop import realtime as realtime_module
from cfstream.streamer.loop.realtime import (
    STREAMING_TIMER_SLACK_NS,
    partner_section,
    realtime_section,
)


def test_refused_real_time_measures_warn_and_the_move_goes_on(monkeypatch, caplog):
    def refuse(*_):
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    monkeypatch.setattr(os, "sched_setaffinity", refuse)
    options = RealtimeOptions(sched_fifo=True, priority=80, cpu_affinity=(1,))
    with caplog.at_level(logging.WARNING, "cfstream.scheduler"), \
            realtime_section(options) as warnings:
        pass
    assert len(warnings) == 2
    assert any(w.startswith("realtime.sched_fifo: the OS refused SCHED_FIFO priority 80")
               and "Operation not permitted" in w for w in warnings)
    assert any(w.startswith("realtime.cpu_affinity:") for w in warnings)
    assert [r.getMessage() for r in caplog.records] == warnings


class Policies:
    """os.sched_* of one thread, recorded: SCHED_OTHER at first."""

    def __init__(self) -> None:
        self.policy, self.priority, self.calls = os.SCHED_OTHER, 0, []

    def install(self, monkeypatch) -> None:
        monkeypatch.setattr(os, "sched_getscheduler", lambda pid: self.policy)
        monkeypatch.setattr(os, "sched_getparam", lambda pid: os.sched_param(self.priority))
        monkeypatch.setattr(os, "sched_setscheduler", self.set)

    def set(self, pid, policy, param) -> None:
        self.calls.append((pid, policy, param.sched_priority))
        self.policy, self.priority = policy, param.sched_priority


@pytest.mark.parametrize(("priority", "partner"), [(50, 49), (1, 1)])
def test_the_loops_partner_runs_one_priority_below_it_during_the_section(monkeypatch, priority,
                                                                          partner):
    thread = Policies()
    thread.install(monkeypatch)
    with partner_section(RealtimeOptions(sched_fifo=True, priority=priority)) as warnings:
        assert (thread.policy, thread.priority) == (os.SCHED_FIFO, partner)
    assert warnings == []
    assert (thread.policy, thread.priority) == (os.SCHED_OTHER, 0)
    assert [pid for pid, _, _ in thread.calls] == [0, 0]  # the calling thread, not another


def test_without_sched_fifo_the_partner_keeps_its_priority(monkeypatch):
    thread = Policies()
    thread.install(monkeypatch)
    with partner_section(RealtimeOptions(sched_fifo=False)) as warnings:
        pass
    assert warnings == [] and thread.calls == []


def test_a_refused_partner_priority_warns(monkeypatch):
    def refuse(*_):
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    with partner_section(RealtimeOptions(sched_fifo=True, priority=50)) as warnings:
        pass
    assert len(warnings) == 1
    assert warnings[0].startswith("realtime.sched_fifo: the OS refused SCHED_FIFO priority 49")


def test_mlockall_refusal_warns(monkeypatch):
    class RefusingLibc:
        def mlockall(self, flags):
            return -1

        def prctl(self, *args):
            return 0

    monkeypatch.setattr(realtime_module, "_libc", RefusingLibc)
    with realtime_section(RealtimeOptions(mlockall=True)) as warnings:
        pass
    assert len(warnings) == 1 and warnings[0].startswith("realtime.mlockall:")


def test_gc_is_held_during_the_section_and_restored_after():
    assert gc.isenabled()
    with realtime_section(RealtimeOptions(hold_gc=True)) as warnings:
        assert not gc.isenabled()
        assert gc.get_freeze_count() > 0
    assert warnings == []
    assert gc.isenabled()
    assert gc.get_freeze_count() == 0


def _open_files_named(path: str) -> int:
    """How many of this process's descriptors are open on ``path``."""
    fds = os.listdir("/proc/self/fd")
    return sum(1 for fd in fds if _link(f"/proc/self/fd/{fd}") == path)


def _link(path: str) -> str | None:
    try:
        return os.readlink(path)
    except OSError:  # the descriptor listdir itself used, closed by now
        return None


@pytest.mark.skipif(not os.path.isdir("/proc/self/fd"), reason="reads /proc/self/fd (Linux)")
def test_cpu_dma_latency_is_written_held_open_and_released(monkeypatch, tmp_path):
    device = tmp_path / "cpu_dma_latency"  # stands for the kernel's PM QoS file
    device.write_bytes(b"")
    monkeypatch.setattr(realtime_module, "CPU_DMA_LATENCY", str(device))
    with realtime_section(RealtimeOptions(cpu_dma_latency=20)) as warnings:
        assert _open_files_named(str(device)) == 1  # the request lasts while it is open
        assert device.read_bytes() == struct.pack("=i", 20)  # the kernel's binary s32
    assert warnings == []
    assert _open_files_named(str(device)) == 0


def test_cpu_dma_latency_refusal_warns_and_the_move_goes_on(monkeypatch, tmp_path):
    monkeypatch.setattr(realtime_module, "CPU_DMA_LATENCY", str(tmp_path / "absent" / "x"))
    with realtime_section(RealtimeOptions(cpu_dma_latency=0)) as warnings:
        pass
    assert len(warnings) == 1
    assert warnings[0].startswith("realtime.cpu_dma_latency: the OS refused holding the CPU "
                                  "wake-up latency at 0 us")
    assert "No such file" in warnings[0]


@pytest.mark.skipif(not os.path.isdir("/proc/self/fd"), reason="reads /proc/self/fd (Linux)")
def test_no_cpu_dma_latency_asked_opens_nothing(monkeypatch, tmp_path):
    device = tmp_path / "cpu_dma_latency"
    device.write_bytes(b"")
    monkeypatch.setattr(realtime_module, "CPU_DMA_LATENCY", str(device))
    with realtime_section(RealtimeOptions()) as warnings:
        assert _open_files_named(str(device)) == 0
    assert warnings == [] and device.read_bytes() == b""


def _kernel_cpu_latency() -> int:
    """The PM QoS CPU latency the kernel applies now (us): the smallest one held."""
    fd = os.open(realtime_module.CPU_DMA_LATENCY, os.O_RDONLY)
    try:
        return struct.unpack("=i", os.read(fd, 4))[0]
    finally:
        os.close(fd)


@pytest.mark.skipif(not os.access("/dev/cpu_dma_latency", os.R_OK | os.W_OK),
                    reason="needs read and write access to /dev/cpu_dma_latency (root, or a "
                           "udev rule as in deploy/cfstream.service)")
def test_the_kernel_applies_the_cpu_latency_only_while_streaming():
    before = _kernel_cpu_latency()
    with realtime_section(RealtimeOptions(cpu_dma_latency=0)) as warnings:
        assert _kernel_cpu_latency() == 0
    assert warnings == []
    assert _kernel_cpu_latency() == before


def test_a_cpu_number_too_large_for_the_os_warns_instead_of_crashing():
    with realtime_section(RealtimeOptions(cpu_affinity=(2**40,))) as warnings:
        pass
    assert len(warnings) == 1 and warnings[0].startswith("realtime.cpu_affinity: the OS refused")


# -- found by mutation testing: the timer slack asked for and given back ----------------------


class RecordingLibc:
    """prctl only: the timer slack is ``slack`` ns; records every call."""

    def __init__(self, slack=50_000, set_result=0):
        self.slack, self.set_result, self.calls = slack, set_result, []

    def __call__(self):
        return self

    def prctl(self, option, value, *_):
        self.calls.append((option, value))
        return self.slack if option == realtime_module._PR_GET_TIMERSLACK else self.set_result


def test_the_timer_slack_is_asked_for_while_streaming_and_given_back_after(monkeypatch):
    libc = RecordingLibc()
    monkeypatch.setattr(realtime_module, "_libc", libc)
    with realtime_section(RealtimeOptions()) as warnings:
        assert libc.calls == [(realtime_module._PR_GET_TIMERSLACK, 0),
                              (realtime_module._PR_SET_TIMERSLACK, STREAMING_TIMER_SLACK_NS)]
    assert warnings == []
    assert libc.calls[-1] == (realtime_module._PR_SET_TIMERSLACK, 50_000)
    assert len(libc.calls) == 3


@pytest.mark.parametrize(("slack", "set_result"), [(-1, 0), (50_000, -1)],
                         ids=["get-refused", "set-refused"])
def test_a_timer_slack_never_changed_is_not_restored(monkeypatch, slack, set_result):
    libc = RecordingLibc(slack, set_result)
    monkeypatch.setattr(realtime_module, "_libc", libc)
    with realtime_section(RealtimeOptions()):
        pass
    assert all(value != slack for option, value in libc.calls
               if option == realtime_module._PR_SET_TIMERSLACK)
    assert len(libc.calls) == (1 if slack < 0 else 2)
