"""A flood of pages against ``cfstream hmi`` (its own process, beside a real daemon): event
streams opened and dropped, connections dropped before their request. Afterwards the HMI and
the daemon hold the descriptors and threads they held after a first, small flood (read from
/proc), and the HMI still serves a page."""

from __future__ import annotations

import os
import urllib.request

import pytest
from daemon_support import DaemonProcess, resources, settled, wait_until
from hmi_support import HmiProcess, flood

pytestmark = [pytest.mark.slow,
              pytest.mark.skipif(not os.path.isdir("/proc/self/fd"),
                                 reason="counts descriptors in /proc (Linux)")]


def test_a_flood_of_pages_leaves_no_descriptor_nor_thread_behind(tmp_path):
    daemon = DaemonProcess(tmp_path).start()
    hmi = HmiProcess(tmp_path, daemon.state_dir, password=False)
    try:
        hmi.start()
        assert hmi.process is not None and daemon.process is not None
        pids = {"hmi": hmi.process.pid, "daemon": daemon.process.pid}
        # a first, small flood: what serving pages at all takes (the poller, its worker
        # thread, aiohttp's own) is held from then on; a leak grows with every flood
        flood(hmi.port, streams=20, bare=20)
        before = wait_until(lambda: settled(pids), 60, "the processes at rest")
        flood(hmi.port, streams=100, bare=100)
        wait_until(lambda: all(resources(pid)[:2] <= before[name] for name, pid in pids.items()),
                   60, f"the descriptors and threads of before the flood, {before}")
        with urllib.request.urlopen(f"{hmi.url}/api/session", timeout=30) as reply:
            assert reply.status == 200
    finally:
        hmi.close()
        daemon.close()


