"""Show the daemon's state: current job and progress, queue, last results, axis positions."""

from __future__ import annotations

import argparse
import json
from collections.abc import Mapping
from typing import Any

from cfstream.streamer.daemon.client import add_state_dir_argument, request


def configure(parser: argparse.ArgumentParser) -> None:
    add_state_dir_argument(parser)
    parser.add_argument("--json", action="store_true", help="print the daemon's JSON reply")


def format_status(status: Mapping[str, Any]) -> str:
    """The status reply as a short table."""
    lines = [f"state      {status['state']}", f"status     {status['status']}"]
    current = status.get("current")
    if current:
        lines.append(f"job        {current['job']} {current['name']}, "
                     f"{100 * current['progress']:.0f} % done")
    queue = status.get("queue") or []
    waiting = ", ".join(f"{q['job']} {q['name']}" for q in queue[:8])
    more = f", ... (+{len(queue) - 8})" if len(queue) > 8 else ""
    lines.append(f"queue      {len(queue)} waiting{': ' + waiting if queue else ''}{more}")
    positions = ", ".join(f"{axis} {x:.4f} m" for axis, x in status["positions"].items())
    restored = " (restored from the journal)" if status.get("positions_restored") else ""
    lines.append(f"positions  {positions or 'unknown'}{restored}")
    config = status["config"]
    lines.append(f"config     {config['path']} (sha256 {config['sha256'][:12]})")
    for i, result in enumerate(reversed(status.get("last_results") or [])):
        reason = f": {result['reason']}" if result.get("reason") else ""
        duration = f" {result['duration']:.2f} s" if "duration" in result else ""
        lines.append(f"{'last' if i == 0 else '':<10} {result['job']} {result['name']} "
                     f"{result['event']}{_swaying(result)}{duration}{reason}")
    return "\n".join(lines)


def _swaying(result: Mapping[str, Any]) -> str:
    """`` swaying (1.234 cm)`` after a job that ended with sway above its tolerance."""
    if not result.get("sway_exceeded"):
        return ""
    sway = result.get("residual_vibration")
    return " swaying" + (f" ({sway * 100:.3f} cm)" if isinstance(sway, float) else "")


def execute(args: argparse.Namespace) -> int:
    status = request(args, "status")
    print(json.dumps(status, indent=2, sort_keys=True) if args.json else format_status(status))
    return 0
