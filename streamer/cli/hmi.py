"""Serve the operator's web page: the daemon's state, a live plot, stop, cancel, resume, submit."""

from __future__ import annotations

import argparse
import getpass
import logging
import socket
import sys

from cfstream.errors import CfstreamError, InputError
from cfstream.streamer.daemon import control
from cfstream.streamer.daemon.client import add_state_dir_argument

#: the HMI's default port (35: the tick, in ms)
DEFAULT_PORT = 8035


def configure(parser: argparse.ArgumentParser) -> None:
    add_state_dir_argument(parser)
    parser.add_argument("--listen", default="127.0.0.1", metavar="ADDRESS",
                        help="address to listen on (default: 127.0.0.1, this machine only)")
    parser.add_argument("--port", type=int, default=DEFAULT_PORT,
                        help=f"TCP port (default: {DEFAULT_PORT})")
    parser.add_argument("--password-file", metavar="FILE",
                        help="the operators' password hash (mode 0600); without it the page "
                             "is read-only")
    parser.add_argument("--allow-host", action="append", default=[], metavar="NAME",
                        help="a host name the page is reached by, besides the listening "
                             "address, localhost and this machine's name (repeatable)")
    parser.add_argument("--rate", type=float, default=None, metavar="HZ",
                        help="how often the daemon is asked for its state while a page is "
                             "open (1 to 20 a second; default 20)")
    parser.add_argument("--set-password", metavar="FILE",
                        help="write the hash of a password read from the terminal (or the "
                             "first line of stdin) to FILE, mode 0600, and exit")


def execute(args: argparse.Namespace) -> int:
    from cfstream.streamer.hmi.access import write_password_file
    from cfstream.streamer.hmi.feed import MAX_RATE_HZ

    if args.set_password is not None:
        write_password_file(args.set_password, _read_password())
        print(f"password hash written to {args.set_password}")
        return 0
    if not 0 < args.port < 65536:
        raise InputError("--port", f"{args.port} is not a TCP port (1-65535)")
    if args.rate is not None and not 1.0 <= args.rate <= MAX_RATE_HZ:
        raise InputError("--rate", f"{args.rate:g} is not between 1 and {MAX_RATE_HZ:g} "
                                   "(per second)")
    return _serve(args)


def _read_password() -> str:
    if sys.stdin.isatty():
        first = getpass.getpass("password: ")
        if getpass.getpass("again: ") != first:
            raise InputError("--set-password", "the two passwords differ")
        return first
    return sys.stdin.readline().rstrip("\n")


def _serve(args: argparse.Namespace) -> int:
    try:
        from aiohttp import web
    except ImportError:
        raise CfstreamError("cfstream hmi needs aiohttp: pip install 'cfstream[hmi]'") from None

    from cfstream.streamer.hmi.access import Access, read_password_file
    from cfstream.streamer.hmi.feed import RATE_HZ, Feed
    from cfstream.streamer.hmi.server import make_app
    from cfstream.streamer.logs import configure_logging

    password = None if args.password_file is None else read_password_file(args.password_file)
    configure_logging()
    hosts = {args.listen, "localhost", "127.0.0.1", "::1", socket.gethostname(),
             *args.allow_host}
    feed = Feed(control.resolve_state_dir(args.state_dir),
                rate_hz=RATE_HZ if args.rate is None else args.rate)
    app = make_app(feed, Access(password), hosts)
    logging.getLogger("cfstream.hmi").info(
        "hmi: serving http://%s:%d/ for the daemon at %s (%s)", args.listen, args.port,
        feed.state_dir, "operators log in" if password else "read-only")
    try:
        web.run_app(app, host=args.listen, port=args.port, print=None,
                    access_log=None, handle_signals=True)
    except OSError as exc:
        raise InputError("--listen", f"cannot listen on {args.listen}:{args.port}: "
                                     f"{exc.strerror or exc}") from None
    return 0
