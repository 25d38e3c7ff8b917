"""Submit a job file to the daemon's queue (validated by the daemon on arrival)."""

from __future__ import annotations

import argparse
import os

from cfstream.streamer.daemon.client import add_state_dir_argument, request
from cfstream.textfile import read_text


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("job", metavar="JOB.yaml", help="the job file")
    add_state_dir_argument(parser)


def execute(args: argparse.Namespace) -> int:
    text = read_text(args.job, "job")
    reply = request(args, "submit", name=os.path.basename(args.job), text=text)
    print(f"job {reply['job']} {reply['name']} accepted, number {reply['position']} in the queue")
    if reply.get("held"):
        print(f"note: the queue is held ({reply['held']}); `cfstream resume` releases it")
    return 0
