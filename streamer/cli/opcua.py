"""Serve the daemon over OPC UA (namespace urn:cfstream): axes, jobs, methods, events."""

from __future__ import annotations

import argparse
import getpass
import logging
import sys

from cfstream.errors import InputError
from cfstream.streamer.daemon.client import add_state_dir_argument

#: asyncua logs every connection and request at INFO; the gateway logs what matters itself
_ASYNCUA_LEVEL = logging.WARNING


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", metavar="FILE",
                        help="the gateway's settings (opcua.yaml: endpoint, security); "
                             "required unless --hash-password")
    add_state_dir_argument(parser)
    parser.add_argument("--hash-password", action="store_true",
                        help="read a password (from the terminal, else one line of stdin) and "
                             "print its hash for the users file; nothing is served")


def execute(args: argparse.Namespace) -> int:
    if args.hash_password:
        return _hash_password()
    if args.config is None:
        raise InputError("--config", "the gateway's settings file is required")
    from cfstream.streamer.daemon.control import resolve_state_dir
    from cfstream.streamer.logs import configure_logging
    from cfstream.streamer.opcua.server import run
    from cfstream.streamer.opcua_config import load_gateway

    settings, users = load_gateway(args.config)
    configure_logging()
    logging.getLogger("asyncua").setLevel(_ASYNCUA_LEVEL)
    return run(settings, users, args.config, resolve_state_dir(args.state_dir))


def _hash_password() -> int:
    from cfstream.streamer.passwords import hash_password

    if sys.stdin.isatty():
        password = getpass.getpass("password: ")
        if getpass.getpass("again: ") != password:
            raise InputError("password", "the two entries differ")
    else:
        password = sys.stdin.readline().rstrip("\n")
    if not password:
        raise InputError("password", "must not be empty")
    print(hash_password(password))
    return 0
