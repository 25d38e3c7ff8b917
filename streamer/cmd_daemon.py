"""Run the job daemon: a systemd notify service executing YAML move jobs from a spool."""

from __future__ import annotations

import argparse
import os

from streamer import control


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", required=True, metavar="FILE",
                        help="configuration file (re-read on SIGHUP)")
    parser.add_argument("--state-dir", metavar="DIR",
                        help="spool, control socket and journal (default: $STATE_DIRECTORY, "
                             f"else {control.DEFAULT_STATE_DIR})")
    parser.add_argument("--speed", choices=("realtime", "fast"), default="realtime",
                        help="realtime (default), or fast: the same schedule on virtual time")


def execute(args: argparse.Namespace) -> int:
    from streamer.axes import open_drives
    from streamer.daemon import Daemon
    from streamer.logs import configure_logging
    from streamer.runner import run_job

    configure_logging()
    daemon = Daemon(os.path.abspath(args.config), control.resolve_state_dir(args.state_dir),
                    args.speed, open_drives=open_drives, run_job=run_job, environ=os.environ)
    return daemon.run()
