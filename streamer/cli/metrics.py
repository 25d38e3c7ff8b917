"""Serve the daemon's Prometheus metrics over HTTP: cycle lateness, trips, jobs, axes."""

from __future__ import annotations

import argparse
import ipaddress

from cfstream.errors import InputError
from cfstream.streamer.daemon.client import add_state_dir_argument

DEFAULT_LISTEN = "127.0.0.1:9464"


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--listen", default=DEFAULT_LISTEN, metavar="ADDRESS:PORT",
                        help=f"where to serve /metrics (default: {DEFAULT_LISTEN}, loopback; "
                             "0.0.0.0:PORT for every interface)")
    add_state_dir_argument(parser)


def listen_address(text: str) -> tuple[str, int]:
    """``ADDRESS:PORT`` (an IP address; ``[::1]:PORT`` for IPv6) as (address, port)."""
    address, _, port = text.rpartition(":")
    address = address.removeprefix("[").removesuffix("]")
    try:
        ipaddress.ip_address(address)
        number = int(port)
    except ValueError:
        raise InputError("--listen", f"must be ADDRESS:PORT with an IP address, got {text!r}"
                         ) from None
    if not 0 < number < 65536:
        raise InputError("--listen", f"port must be 1..65535, got {number}")
    return address, number


def execute(args: argparse.Namespace) -> int:
    from cfstream.streamer.daemon.control import resolve_state_dir
    from cfstream.streamer.logs import configure_logging
    from cfstream.streamer.metrics import serve

    address, port = listen_address(args.listen)
    configure_logging()
    return serve(address, port, resolve_state_dir(args.state_dir))
