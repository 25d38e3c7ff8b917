"""Stop now: controlled stop of the running job, and hold the queue until `cfstream resume`."""

from __future__ import annotations

import argparse

from cfstream.streamer.daemon.client import add_state_dir_argument, request


def configure(parser: argparse.ArgumentParser) -> None:
    add_state_dir_argument(parser)


def execute(args: argparse.Namespace) -> int:
    reply = request(args, "stop")
    if reply["stopping"]:
        print(f"job {reply['stopping']}: controlled stop under way")
    print("queue held; `cfstream resume` releases it")
    return 0
