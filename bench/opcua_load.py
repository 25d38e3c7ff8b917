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

Both turns run as a plant deploys them: the daemon with deploy/config.yaml's ``realtime:``
(SCHED_FIFO for the loop; ``--realtime off``: the loop at normal priority, to compare), the
gateway at the ``Nice=`` of deploy/cfstream-opcua.service (``--gateway-nice`` overrides it).
The clients, which on a plant run on other machines, share this process at the normal
priority. ``--busy-loops 2`` runs two busy loops (``python3 -c 'while 1: pass'``) through the
whole run, both turns alike: every CPU is then contended for.

The turns alternate for ``--rounds`` rounds (default 3), the one going first alternating too
(this machine's load changes from minute to minute, so the verdict takes the median of the
rounds). Printed: the loop's lateness p99 of each move (from the daemon's result file) with
the load average, the medians of the p99 alone and loaded and their ratio (target <= 1.2),
the updates the subscribers received and the calls made. Then a connection flood against the
gateway, twice (200 TCP connections dropped after the OPC UA hello, 30 encrypted sessions
dropped without closing them): the open file descriptors, threads and resident memory of the
gateway and of the daemon before and after each (target: back to the counts before; memory
that grows again with the second flood would be a leak).

    .venv/bin/python bench/opcua_load.py [--seconds 60] [--clients 20] [--rounds 3]
        [--call-period 0.1] [--busy-loops 2] [--realtime off] [--gateway-nice N]
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

from asyncua import ua
from daemon_support import DaemonProcess, realtime_config_text, recovered, resources, wait_until
from deployed import busy_loops, deployed_realtime, load, steal_s, unit_nice
from opcua_support import (
    GatewayProcess,
    certificate,
    flood,
    operator_session,
    write_settings,
)

V_MAX = 0.339  # m/s, config.yaml's trolley
#: how long the gateway may take to start (s): at a low priority on a busy machine, minutes
START_S = 300.0


def move(daemon: DaemonProcess, seconds: float, direction: float) -> dict:
    """One real-time move of about ``seconds``; its result file's summary, with the CPU
    seconds the hypervisor took meanwhile (``steal_s``)."""
    stolen = steal_s()
    reply = daemon.submit(f"axis: trolley\ndistance: {direction * V_MAX * (seconds - 3):.3f}\n",
                          name="bench.yaml")
    job = reply["job"]
    end = daemon.wait_terminal(job, timeout=seconds * 3 + 60)
    assert end["event"] == "done", end
    [path] = (daemon.state_dir / "done").glob(f"{job}-*.result.json")
    return {**json.loads(path.read_text()), "steal_s": steal_s() - stolen}


class Counter:
    def __init__(self) -> None:
        self.updates = 0

    def datachange_notification(self, node, value, data) -> None:
        self.updates += 1


async def loaded(daemon: DaemonProcess, gateway: GatewayProcess, keys, clients: int,
                 seconds: float, call_period: float,
                 direction: float) -> tuple[dict, int, dict[str, int]]:
    counter = Counter()
    sessions = []
    for _ in range(clients):
        c, ns = await operator_session(gateway, keys)
        sub = await c.create_subscription(100, counter)
        await sub.subscribe_data_change([c.get_node(ua.NodeId(i, ns)) for i in (
            "Axes.trolley.Position", "Axes.trolley.Velocity", "Axes.trolley.Sway",
            "Axes.trolley.State", "Daemon.State", "Daemon.Progress")])
        sessions.append(c)
    caller, ns = await operator_session(gateway, keys)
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
    result = await asyncio.to_thread(move, daemon, seconds, direction)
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
          f"{timing['missed']} ({note}; {load()}, {result['steal_s']:.1f} s stolen)", flush=True)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--clients", type=int, default=20)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--gateway-nice", type=int, default=unit_nice("cfstream-opcua.service"),
                        help="default: the Nice= of deploy/cfstream-opcua.service")
    parser.add_argument("--realtime", choices=("deployed", "off"), default="deployed",
                        help="the daemon's realtime: section (deployed: deploy/config.yaml's)")
    parser.add_argument("--busy-loops", type=int, default=0,
                        help="busy loops beside it all run long (2: every CPU contended)")
    parser.add_argument("--call-period", type=float, default=0.1,
                        help="s between the method caller's calls (0: back to back)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as where, busy_loops(args.busy_loops):
        root = Path(where)
        config = yaml.safe_load(realtime_config_text())
        if args.realtime == "deployed":
            config["realtime"] = deployed_realtime()
        daemon = DaemonProcess(root, speed="realtime", config_text=yaml.safe_dump(config)).start()
        gateway = GatewayProcess(write_settings(root), daemon.state_dir, nice=args.gateway_nice)
        print(f"daemon realtime: {config['realtime']}; gateway at nice {args.gateway_nice}; "
              f"{args.busy_loops} busy loops", flush=True)
        try:
            keys = certificate(root, "client", "urn:cfstream:test-client")
            p99s: dict[str, list[float]] = {"alone": [], "loaded": []}
            moves = 0
            for r in range(args.rounds):
                for turn in ("alone", "loaded")[::1 if r % 2 == 0 else -1]:
                    direction = 1.0 if moves % 2 == 0 else -1.0
                    moves += 1
                    if turn == "alone":
                        result = move(daemon, args.seconds, direction)
                        report(r, "alone ", result, "no gateway")
                    else:
                        gateway.start(timeout=START_S)
                        result, updates, calls = asyncio.run(loaded(
                            daemon, gateway, keys, args.clients, args.seconds, args.call_period,
                            direction))
                        report(r, "loaded", result,
                               f"{args.clients} clients at 10 Hz: {updates} updates, "
                               f"{updates / args.clients / result['duration']:.1f} per client "
                               f"per s; {calls['made']} calls, {calls['refused']} refused, "
                               f"{calls.get('lost', 0)} connections lost")
                        gateway.close()
                    p99s[turn].append(result["timing"]["late_p99_us"])
            alone_p99, loaded_p99 = (statistics.median(p99s[k]) for k in ("alone", "loaded"))
            print(f"lateness p99, median of {args.rounds} rounds: alone {alone_p99:.0f} us, "
                  f"loaded {loaded_p99:.0f} us, ratio {loaded_p99 / alone_p99:.2f} "
                  f"(target <= 1.2; per round: "
                  f"{', '.join(f'{b / a:.2f}' for a, b in zip(*p99s.values(), strict=True))})")
            flooded(daemon, gateway, keys)
        finally:
            gateway.close()
            daemon.close()
    return 0


def flooded(daemon: DaemonProcess, gateway: GatewayProcess, keys) -> None:
    """The connection flood, and what the gateway and the daemon hold before and after."""
    gateway.start(timeout=START_S)
    assert gateway.process is not None and daemon.process is not None
    pids = {"gateway": gateway.process.pid, "daemon": daemon.process.pid}
    time.sleep(2.0)
    before = {name: resources(pid) for name, pid in pids.items()}
    for n in (1, 2):  # twice: memory that grows again with the second one is a leak
        refused = asyncio.run(flood(gateway, keys))
        after = recovered(pids, before)
        wait_until(lambda: daemon.request("telemetry")["ok"], 10)
        print(f"after flood {n} of 200 connections and 30 dropped sessions ({refused} of them "
              "refused at the gateway's limit): " + "; ".join(
                  f"{name} fds {before[name][0]} -> {after[name][0]}, threads "
                  f"{before[name][1]} -> {after[name][1]}, memory {before[name][2] / 1024:.1f}"
                  f" -> {after[name][2] / 1024:.1f} MiB" for name in pids), flush=True)


if __name__ == "__main__":
    sys.exit(main())
