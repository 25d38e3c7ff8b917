"""Cancel a job: stop the running one (controlled stop) or drop a queued one."""

from __future__ import annotations

import argparse

from cfstream.streamer.daemon.client import add_state_dir_argument, request


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("job", metavar="JOB", nargs="?",
                        help="job id or name (default: the running job)")
    add_state_dir_argument(parser)


def execute(args: argparse.Namespace) -> int:
    reply = request(args, "cancel", job=args.job)
    if reply["action"] == "stopping":
        print(f"job {reply['job']} {reply['name']}: controlled stop under way; "
              "the queue will be held (`cfstream resume` releases it)")
    else:
        print(f"job {reply['job']} {reply['name']}: dropped from the queue")
    return 0
