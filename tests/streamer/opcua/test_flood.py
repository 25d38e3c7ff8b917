"""A flood of clients against ``cfstream opcua`` (its own process, beside a real daemon): TCP
connections dropped after the OPC UA hello, encrypted sessions dropped without closing them.
Afterwards the gateway and the daemon hold the descriptors and threads they held after a
first, small flood (read from /proc), and the gateway still serves a session."""

from __future__ import annotations

import asyncio
import os

import pytest
from asyncua import ua
from daemon_support import DaemonProcess, resources, settled, wait_until
from opcua_support import GatewayProcess, certificate, flood, operator_session, write_settings

pytestmark = [pytest.mark.slow,
              pytest.mark.skipif(not os.path.isdir("/proc/self/fd"),
                                 reason="counts descriptors in /proc (Linux)")]


async def _reads_state(gateway: GatewayProcess, keys) -> str:
    c, ns = await operator_session(gateway, keys)
    try:
        return await c.get_node(ua.NodeId("Daemon.State", ns)).read_value()
    finally:
        await c.disconnect()


def test_a_flood_of_clients_leaves_no_descriptor_nor_thread_behind(tmp_path):
    daemon = DaemonProcess(tmp_path).start()
    gateway = GatewayProcess(write_settings(tmp_path), daemon.state_dir)
    try:
        gateway.start()
        keys = certificate(tmp_path, "client", "urn:cfstream:test-client")
        assert gateway.process is not None and daemon.process is not None
        pids = {"gateway": gateway.process.pid, "daemon": daemon.process.pid}
        assert asyncio.run(_reads_state(gateway, keys)) == "idle"
        # a first, small flood: what serving clients at all takes is held from then on; a
        # leak grows with every flood
        asyncio.run(flood(gateway, keys, connections=10, sessions=2))
        before = wait_until(lambda: settled(pids), 60, "the processes at rest")
        asyncio.run(flood(gateway, keys, connections=100, sessions=10))
        wait_until(lambda: all(resources(pid)[:2] <= before[name] for name, pid in pids.items()),
                   60, f"the descriptors and threads of before the flood, {before}")
        assert asyncio.run(_reads_state(gateway, keys)) == "idle"
    finally:
        gateway.close()
        daemon.close()
