"""Submit a job file to the daemon's queue (validated by the daemon on arrival).

Every submit carries a submission key (a fresh uuid4, or ``--submission-key``): the daemon
queues a job once per key, so when the reply is lost (the daemon killed or restarted between
taking the job and answering) the submit is sent once more with the same key, which either
queues it or is answered with the job the first one queued, never both.
"""

from __future__ import annotations

import argparse
import os
import time
import uuid
from typing import Any

from cfstream.streamer.daemon.client import add_state_dir_argument, request
from cfstream.streamer.daemon.control import DaemonUnreachable, ReplyLost
from cfstream.textfile import read_text

#: the pause before sending a submit again whose reply was lost (s)
RETRY_PAUSE_S = 1.0


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("job", metavar="JOB.yaml", help="the job file")
    parser.add_argument("--submission-key", metavar="KEY",
                        help="queue the job at most once under KEY, however often it is "
                             "submitted (default: a new random key; up to 128 letters, "
                             "digits, '.', '_', ':' or '-')")
    add_state_dir_argument(parser)


def execute(args: argparse.Namespace) -> int:
    text = read_text(args.job, "job")
    key = args.submission_key or str(uuid.uuid4())
    reply = _submit(args, name=os.path.basename(args.job), text=text, submission_key=key)
    if reply.get("repeated"):
        where = (f"number {reply['position']} in the queue" if reply.get("position")
                 else f"{reply.get('state', 'ended')}; see `cfstream status`")
        print(f"job {reply['job']} {reply['name']} was accepted before under submission key "
              f"{key}: {where}")
    else:
        print(f"job {reply['job']} {reply['name']} accepted, number {reply['position']} in "
              "the queue")
    if reply.get("held"):
        print(f"note: the queue is held ({reply['held']}); `cfstream resume` releases it")
    return 0


def _submit(args: argparse.Namespace, **fields: Any) -> dict[str, Any]:
    """The submit's reply; sent once more (same key) when the first reply is lost."""
    try:
        return request(args, "submit", **fields)
    except ReplyLost:
        time.sleep(RETRY_PAUSE_S)
    try:
        return request(args, "submit", **fields)
    except DaemonUnreachable as exc:  # the first may still have been taken
        raise ReplyLost(f"{exc}; the job may have been queued: submit it again with "
                        f"--submission-key {fields['submission_key']} (it is queued at most "
                        "once under that key)") from None
