"""The ``cfstream`` command line: one subcommand per module, loaded on first use.

Exit codes (DESIGN.md): 0 ok, 2 invalid input (one line naming the parameter, nothing moved),
3 tripped (a controlled stop was carried out).
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence

from cfstream.streamer.logs import quiet_library_logs

from cfstream.errors import CfstreamError, InputError, WatchdogTrip

EXIT_OK, EXIT_INVALID, EXIT_TRIPPED = 0, 2, 3
#: As a shell reports a process ended by SIGPIPE (128 + 13).
EXIT_BROKEN_PIPE = 141

#: subcommand -> module providing ``configure(parser)`` and ``execute(args) -> int``.
COMMANDS: dict[str, str] = {
    "plan": "cfstream.streamer.cli.plan",
    "simulate": "cfstream.streamer.cli.simulate",
    "report": "cfstream.streamer.cli.report",
    "run": "cfstream.streamer.cli.run",
    "emulate": "cfstream.streamer.cli.emulate",
    "daemon": "cfstream.streamer.cli.daemon",
    "submit": "cfstream.streamer.cli.submit",
    "status": "cfstream.streamer.cli.status",
    "cancel": "cfstream.streamer.cli.cancel",
    "stop": "cfstream.streamer.cli.stop",
    "resume": "cfstream.streamer.cli.resume",
}


class _OneLineParser(argparse.ArgumentParser):
    """argparse that reports a bad argument in one line (and exit code 2), no usage dump."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(EXIT_INVALID, f"{self.prog}: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    """The full parser, every subcommand configured by its own module."""
    parser = _OneLineParser(prog="cfstream", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_OneLineParser)
    for name, module_name in COMMANDS.items():
        module = importlib.import_module(module_name)
        doc = (module.__doc__ or "").strip().splitlines()
        module.configure(sub.add_parser(name, help=doc[0] if doc else None,
                                        description=doc[0] if doc else None))
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the console script."""
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as exc:  # argparse: --help (0) or a bad argument (2, already reported)
        return int(exc.code or 0)
    module = importlib.import_module(COMMANDS[args.command])
    quiet_library_logs()
    try:
        return int(module.execute(args))
    except BrokenPipeError:  # the reader went away (``cfstream plan --json | head``)
        # Point stdout at /dev/null so that the interpreter's final flush does not fail too.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_BROKEN_PIPE
    except InputError as exc:
        print(f"cfstream {args.command}: {exc}", file=sys.stderr)
        return EXIT_INVALID
    except WatchdogTrip as exc:
        print(f"cfstream {args.command}: tripped: {exc.reason}", file=sys.stderr)
        return EXIT_TRIPPED
    except CfstreamError as exc:
        print(f"cfstream {args.command}: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
