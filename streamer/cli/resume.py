"""Release the daemon's held queue (after a stop, a trip, a cancel or a crash)."""

from __future__ import annotations

import argparse

from cfstream.streamer.daemon.client import add_state_dir_argument, request


def configure(parser: argparse.ArgumentParser) -> None:
    add_state_dir_argument(parser)


def execute(args: argparse.Namespace) -> int:
    reply = request(args, "resume")
    if reply["released"]:
        print(f"queue released; {reply['queue']} job(s) waiting")
    else:
        print(f"the queue was not held; {reply['queue']} job(s) waiting")
    return 0
