"""Run the job daemon: a systemd notify service executing YAML move jobs from a spool."""

from __future__ import annotations

import argparse
import os

from cfstream.errors import InputError
from cfstream.streamer.daemon import control


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", required=True, metavar="FILE",
                        help="configuration file (re-read on SIGHUP)")
    parser.add_argument("--state-dir", metavar="DIR",
                        help="spool, control socket and journal (default: $STATE_DIRECTORY, "
                             f"else {control.DEFAULT_STATE_DIR}); created if missing, but "
                             "only inside an existing directory")
    parser.add_argument("--speed", choices=("realtime", "fast"), default="realtime",
                        help="realtime (default), or fast: the same schedule on virtual time")


def state_directory(path: str) -> None:
    """Check the state directory ``path``, creating it (mode 0750) when missing.

    Only the directory itself is created, never its parents: a mistyped ``--state-dir``
    is refused (InputError naming it) rather than scattering directories about.
    """
    if os.path.isdir(path):
        if not os.access(path, os.R_OK | os.W_OK | os.X_OK):
            raise InputError("--state-dir", f"{path}: not readable and writable by this user "
                                            "(the daemon's user must own it)")
        return
    if os.path.lexists(path):
        raise InputError("--state-dir", f"{path} exists and is not a directory")
    parent = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(parent):
        raise InputError("--state-dir", f"{path}: its parent directory {parent} does not exist")
    try:
        os.mkdir(path, 0o750)
    except OSError as exc:
        raise InputError("--state-dir", f"cannot create {path}: {exc.strerror or exc}") from None


def execute(args: argparse.Namespace) -> int:
    from cfstream.streamer.daemon.supervisor import Daemon
    from cfstream.streamer.logs import configure_logging
    from cfstream.streamer.loop.axes import open_drives
    from cfstream.streamer.loop.sequence import run_job

    configure_logging()
    daemon = Daemon(os.path.abspath(args.config), control.resolve_state_dir(args.state_dir),
                    args.speed, open_drives=open_drives, run_job=run_job, environ=os.environ)
    state_directory(daemon.state_dir)  # only once the config is valid: nothing made for a typo
    return daemon.run()
