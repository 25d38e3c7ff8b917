"""The daemon's threads under ``realtime.sched_fifo`` (deploy/config.yaml's): while a move
streams, the thread that streams runs SCHED_FIFO at the config's priority and the supervisor
one below it; between moves both are back at the normal policy. Read from the kernel (/proc),
in a real daemon process."""

from __future__ import annotations

import os

import pytest
import yaml
from daemon_support import DaemonProcess, may_use_sched_fifo, realtime_config_text, wait_until

pytestmark = pytest.mark.slow


def _policies(pid: int) -> dict[str, set[tuple[int, int]]]:
    """The (policy, priority) of the main thread (the supervisor) and of the others."""
    found: dict[str, set[tuple[int, int]]] = {"supervisor": set(), "others": set()}
    for tid in map(int, os.listdir(f"/proc/{pid}/task")):
        try:
            entry = (os.sched_getscheduler(tid), os.sched_getparam(tid).sched_priority)
        except ProcessLookupError:  # a thread that has just ended
            continue
        found["supervisor" if tid == pid else "others"].add(entry)
    return found


@pytest.mark.skipif(not hasattr(os, "sched_getscheduler") or not os.path.isdir("/proc/self/task")
                    or not may_use_sched_fifo(),
                    reason="needs Linux and the right to use SCHED_FIFO (root, CAP_SYS_NICE or "
                           "an rtprio limit, as deploy/cfstream.service's LimitRTPRIO=50)")
def test_the_loop_and_the_supervisor_run_sched_fifo_only_while_a_move_streams(tmp_path):
    tree = yaml.safe_load(realtime_config_text())
    tree["realtime"].update(sched_fifo=True, priority=50)
    daemon = DaemonProcess(tmp_path, speed="realtime", config_text=yaml.safe_dump(tree)).start()
    try:
        assert daemon.process is not None
        pid = daemon.process.pid
        idle = _policies(pid)
        assert idle["supervisor"] == {(os.SCHED_OTHER, 0)}
        assert (os.SCHED_FIFO, 50) not in idle["others"]
        job = daemon.submit("axis: trolley\ndistance: 1.0\n")["job"]
        during = wait_until(lambda: (found := _policies(pid))["supervisor"] == {
            (os.SCHED_FIFO, 49)} and (os.SCHED_FIFO, 50) in found["others"] and found, 30,
            "the supervisor at SCHED_FIFO 49 and the loop at 50")
        assert (os.SCHED_FIFO, 50) in during["others"]
        assert daemon.wait_terminal(job, 120)["event"] == "done"
        after = wait_until(lambda: (found := _policies(pid))["supervisor"] == {
            (os.SCHED_OTHER, 0)} and found, 30, "the supervisor back at SCHED_OTHER")
        assert (os.SCHED_FIFO, 50) not in after["others"]
    finally:
        daemon.close()
