"""What the daemon's client commands share: ``--state-dir`` and one request to the daemon."""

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
    reply = control.call(control.resolve_state_dir(args.state_dir), {"op": op, **fields})
    if not reply.get("ok"):
        error = str(reply.get("error", "refused"))
        key = reply.get("key")
        if isinstance(key, str):
            raise InputError(key, error)
        raise CfstreamError(f"the daemon refused: {error}")
    return reply
