"""What the daemon's clients share: ``--state-dir`` and one request to the daemon (the CLI's
client verbs and the gateways)."""

from __future__ import annotations

import argparse
from typing import Any

from cfstream.errors import CfstreamError, InputError
from cfstream.streamer.daemon import control


def add_state_dir_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--state-dir", metavar="DIR",
                        help="the daemon's state directory (default: $STATE_DIRECTORY, "
                             f"else {control.DEFAULT_STATE_DIR})")


def request(args: argparse.Namespace, op: str, **fields: Any) -> dict[str, Any]:
    """Send ``op`` to the daemon; a refusal raises (InputError when the input was at fault)."""
    return ask(control.resolve_state_dir(args.state_dir), op, **fields)


def ask(state_dir: str, op: str, *, timeout: float = 10.0, **fields: Any) -> dict[str, Any]:
    """Send ``op`` to the daemon serving ``state_dir`` and return its reply, all within
    ``timeout`` s; a refusal raises (InputError when the input was at fault, naming its key),
    an unreachable or silent daemon DaemonUnreachable."""
    reply = control.call(state_dir, {"op": op, **fields}, timeout)
    if not reply.get("ok"):
        error = str(reply.get("error", "refused"))
        key = reply.get("key")
        if isinstance(key, str):
            raise InputError(key, error)
        raise CfstreamError(f"the daemon refused: {error}")
    return reply
