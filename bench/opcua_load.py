"""OPC UA load benchmark: does a busy gateway disturb the daemon's real-time loop?

A daemon streams one real-time move on the in-process plant (35 ms ticks, ``--seconds`` long,
default 60) twice, taking turns:

- alone: no gateway running at all;
- loaded: ``cfstream opcua`` serving 20 clients, each subscribed at 10 Hz (100 ms publishing)
  to the axis's Position, Velocity, Sway and State and the daemon's State and Progress, plus
  one client calling methods in a loop for the whole move, one call per 100 ms PLC task
  cycle (each refused, so none moves the crane: Cancel of an unknown job and SubmitJob of an
  invalid one, both answered by the daemon, and MoveRelative of an unknown axis, answered by
  the gateway), all over Basic256Sha256 SignAndEncrypt sessions. ``--call-period 0`` calls
  back to back instead (the gateway then refuses what exceeds its ``max_calls_per_second``).

The gateway runs at ``--gateway-nice`` (default 19, as deploy/cfstream-opcua.service runs
it: the real-time loop comes first; on a machine that other work keeps busy, 0 keeps it from
starving, and its clients from giving up on it); the clients, which on a plant run on other
machines, share this process at the normal priority. ``--sched-fifo`` runs the daemon's
loop under SCHED_FIFO (config ``realtime.sched_fifo``, as a production crane would; needs
root or RLIMIT_RTPRIO), in both turns alike.

The two take turns for ``--rounds`` rounds (default 3; this machine's load changes from minute
to minute, so the verdict takes the median of the rounds). Printed: the loop's lateness p99 of
each move (from the daemon's result file), the ratio of the medians loaded/alone (target
<= 1.2), the updates the subscribers received and the calls made. Then a
connection flood against the gateway (200 TCP connections dropped after the OPC UA hello, 30
encrypted sessions dropped without closing them): its open file descriptors and threads
before and after (target: back to the count before).

    .venv/bin/python bench/opcua_load.py [--seconds 60] [--clients 20] [--rounds 3]
        [--call-period 0.1]
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import os
import socket
import statistics
import struct
import sys
import tempfile
import time
from pathlib import Path

import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

from asyncua import Client, ua
from daemon_support import DaemonProcess, realtime_config_text, wait_until
from opcua_support import USERS, GatewayProcess, certificate, write_settings

V_MAX = 0.339  # m/s, config.yaml's trolley


def move(daemon: DaemonProcess, seconds: float, direction: float) -> dict:
    """One real-time move of about ``seconds``; its result file's summary."""
    reply = daemon.submit(f"axis: trolley\ndistance: {direction * V_MAX * (seconds - 3):.3f}\n",
                          name="bench.yaml")
    job = reply["job"]
    end = daemon.wait_terminal(job, timeout=seconds * 3 + 60)
    assert end["event"] == "done", end
    [path] = (daemon.state_dir / "done").glob(f"{job}-*.result.json")
    return json.loads(path.read_text())


async def session(gateway: GatewayProcess, keys) -> tuple[Client, int]:
    c = Client(gateway.endpoint, timeout=30)
    c.application_uri = "urn:cfstream:test-client"
    await c.set_security_string(f"Basic256Sha256,SignAndEncrypt,{keys[0]},{keys[1]}")
    c.set_user("operator1")
    c.set_password(USERS["operator1"][1])
    await c.connect()
    return c, await c.get_namespace_index("urn:cfstream")


class Counter:
    def __init__(self) -> None:
        self.updates = 0

    def datachange_notification(self, node, value, data) -> None:
        self.updates += 1


async def loaded(daemon: DaemonProcess, gateway: GatewayProcess, keys, clients: int,
                 seconds: float, call_period: float) -> tuple[dict, int, dict[str, int]]:
    counter = Counter()
    sessions = []
    for _ in range(clients):
        c, ns = await session(gateway, keys)
        sub = await c.create_subscription(100, counter)
        await sub.subscribe_data_change([c.get_node(ua.NodeId(i, ns)) for i in (
            "Axes.trolley.Position", "Axes.trolley.Velocity", "Axes.trolley.Sway",
            "Axes.trolley.State", "Daemon.State", "Daemon.Progress")])
        sessions.append(c)
    caller, ns = await session(gateway, keys)
    root = caller.get_node(ua.NodeId("Cfstream", ns))
    calls = {"made": 0, "refused": 0}
    done = asyncio.Event()

    async def call_loop() -> None:
        plan = [("Cancel", "999999"), ("SubmitJob", "axis: trolley\ndistance: 0\n"),
                ("MoveRelative", "gantry", 1.0)]
        while not done.is_set():
            name, *args = plan[calls["made"] % len(plan)]
            calls["made"] += 1
            try:
                await root.call_method(ua.QualifiedName(name, ns), *args)
            except ua.UaStatusCodeError:
                calls["refused"] += 1
            except (ConnectionError, TimeoutError):  # counted: a gateway too slow to answer
                calls["lost"] = calls.get("lost", 0) + 1
                return
            await asyncio.sleep(call_period)

    task = asyncio.create_task(call_loop())
    result = await asyncio.to_thread(move, daemon, seconds, -1.0)
    done.set()
    await task
    for c in [*sessions, caller]:
        with contextlib.suppress(ConnectionError, TimeoutError, ua.UaError):
            await c.disconnect()
    return result, counter.updates, calls


def report(r: int, label: str, result: dict, note: str) -> None:
    timing = result["timing"]
    print(f"round {r + 1} {label}: {result['duration']:.1f} s, lateness p99 "
          f"{timing['late_p99_us']:.0f} us, max {timing['late_max_us']:.0f} us, missed "
          f"{timing['missed']} ({note})", flush=True)


def resources(pid: int) -> tuple[int, int]:
    """(open file descriptors, threads) of process ``pid``."""
    return len(os.listdir(f"/proc/{pid}/fd")), len(os.listdir(f"/proc/{pid}/task"))


async def flood(gateway: GatewayProcess, keys) -> int:
    host, port = gateway.endpoint.split("//")[1].split("/")[0].rsplit(":", 1)
    hello = ua.Hello()
    hello.EndpointUrl = gateway.endpoint
    body = ua.ua_binary.struct_to_binary(hello)
    message = b"HELF" + struct.pack("<I", 8 + len(body)) + body
    refused = 0
    for _ in range(200):
        with socket.create_connection((host, int(port)), timeout=5) as s:
            s.sendall(message)
    for _ in range(30):  # sessions dropped without closing them
        try:
            c, _ = await session(gateway, keys)
        except (OSError, ua.UaError, TimeoutError):
            refused += 1  # at max_sessions while the flood's connections are closing
            continue
        c.uaclient.protocol.transport.abort()
    return refused


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--clients", type=int, default=20)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--gateway-nice", type=int, default=19)
    parser.add_argument("--sched-fifo", action="store_true",
                        help="the daemon's loop under SCHED_FIFO (root or RLIMIT_RTPRIO)")
    parser.add_argument("--call-period", type=float, default=0.1,
                        help="s between the method caller's calls (0: back to back)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as where:
        root = Path(where)
        config = yaml.safe_load(realtime_config_text())
        config["realtime"] = {"sched_fifo": args.sched_fifo, "priority": 50}
        daemon = DaemonProcess(root, speed="realtime", config_text=yaml.safe_dump(config)).start()
        gateway = GatewayProcess(write_settings(root), daemon.state_dir, nice=args.gateway_nice)
        try:
            keys = certificate(root, "client", "urn:cfstream:test-client")
            p99s: dict[str, list[float]] = {"alone": [], "loaded": []}
            for r in range(args.rounds):
                alone = move(daemon, args.seconds, 1.0)
                report(r, "alone ", alone, "no gateway")
                gateway.start()
                result, updates, calls = asyncio.run(
                    loaded(daemon, gateway, keys, args.clients, args.seconds, args.call_period))
                report(r, "loaded", result,
                       f"{args.clients} clients at 10 Hz: {updates} updates, "
                       f"{updates / args.clients / result['duration']:.1f} per client per s; "
                       f"{calls['made']} calls, {calls['refused']} refused, "
                       f"{calls.get('lost', 0)} connections lost")
                p99s["alone"].append(alone["timing"]["late_p99_us"])
                p99s["loaded"].append(result["timing"]["late_p99_us"])
                if r < args.rounds - 1:
                    gateway.close()
            alone_p99, loaded_p99 = (statistics.median(p99s[k]) for k in ("alone", "loaded"))
            print(f"lateness p99, median of {args.rounds} rounds: alone {alone_p99:.0f} us, "
                  f"loaded {loaded_p99:.0f} us, ratio {loaded_p99 / alone_p99:.2f} "
                  "(target <= 1.2)")
            assert gateway.process is not None
            time.sleep(1.0)
            before = resources(gateway.process.pid)
            refused = asyncio.run(flood(gateway, keys))
            after = before
            deadline = time.monotonic() + 30
            while time.monotonic() < deadline:
                time.sleep(1.0)
                after = resources(gateway.process.pid)
                if after <= before:
                    break
            print(f"gateway after a flood of 200 connections and 30 dropped sessions "
                  f"({refused} of them refused at its limit): fds {before[0]} -> {after[0]}, "
                  f"threads {before[1]} -> {after[1]}")
            wait_until(lambda: daemon.request("telemetry")["ok"], 10)
        finally:
            gateway.close()
            daemon.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
