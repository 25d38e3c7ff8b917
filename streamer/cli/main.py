"""The ``cfstream`` command line: one module per verb, imported only when that verb runs.

The verbs and their one-line help are one static table (:data:`VERBS`, the first line of each
verb module's docstring, checked by a test), so listing them, ``--help`` and ``--version``
import no verb module, and a command line imports and configures only the verb it names: a
client verb such as ``status`` starts without numpy, scipy or the drivers.

``cfstream`` with no verb prints the help (usage and the verbs) on stderr and exits 2, a usage
error, as git (1), ruff and argparse's own usage errors (2) do: a script that forgot its verb
fails instead of passing. Exit codes (DESIGN.md): 0 ok, 1 a drive failed or the daemon is
unreachable, 2 invalid input (one line naming the parameter, nothing moved), 3 tripped (a
controlled stop was carried out), 130 cancelled.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence
from types import ModuleType

from cfstream import __version__
from cfstream.errors import CfstreamError, InputError, WatchdogTrip
from cfstream.streamer.logs import quiet_library_logs

EXIT_OK, EXIT_INVALID, EXIT_TRIPPED = 0, 2, 3
#: As a shell reports a process ended by SIGPIPE (128 + 13).
EXIT_BROKEN_PIPE = 141

#: verb -> its one-line help, the first line of the docstring of the verb's module
#: ``cfstream.streamer.cli.<verb>``, which provides ``configure(parser)`` and
#: ``execute(args) -> int``.
VERBS: dict[str, str] = {
    "plan": "Plan a move: print the on-off command's switch times, multiples and residuals.",
    "simulate": "Simulate a move on a plant model: duration, max deflection, residual "
                "vibration, final error.",
    "identify": "Identify an axis's sway modes and damping from a record of trolley motion and "
                "sway.",
    "report": "Reproduce the paper's evaluation in simulation: PNG figures (Figs. 5-19, 22-24) "
              "and summary.md.",
    "run": "Run a move job on the configured drives, in real time (or fast, on virtual time).",
    "emulate": "Emulate the config's CAN drives (CiA 402 over the crane plant) until SIGTERM "
               "or Ctrl-C.",
    "daemon": "Run the job daemon: a systemd notify service executing YAML move jobs from a "
              "spool.",
    "submit": "Submit a job file to the daemon's queue (validated by the daemon on arrival).",
    "status": "Show the daemon's state: current job and progress, queue, last results, axis "
              "positions.",
    "cancel": "Cancel a job: stop the running one (controlled stop) or drop a queued one.",
    "stop": "Stop now: controlled stop of the running job, and hold the queue until "
            "`cfstream resume`.",
    "resume": "Release the daemon's held queue (after a stop, a trip, a cancel or a crash).",
    "opcua": "Serve the daemon over OPC UA (namespace urn:cfstream): axes, jobs, methods, "
             "events.",
    "metrics": "Serve the daemon's Prometheus metrics over HTTP: cycle lateness, trips, jobs, "
               "axes.",
    "hmi": "Serve the operator's web page: the daemon's state, a live plot, stop, cancel, "
           "resume, submit.",
}

DESCRIPTION = ("Closed-form on-off commands for flexible systems (cranes), streamed in real "
               "time as velocity setpoints to a drive.")
EPILOG = ("`cfstream COMMAND --help` describes a command. Exit codes: 0 ok, 1 a drive failed or "
          "the daemon is unreachable, 2 invalid input (nothing moved; also no COMMAND), "
          "3 tripped (controlled stop), 130 cancelled.")


class _OneLineParser(argparse.ArgumentParser):
    """argparse that reports a bad argument in one line (and exit code 2), no usage dump."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(EXIT_INVALID, f"{self.prog}: {message}\n")


class _VerbsFormatter(argparse.HelpFormatter):
    """argparse's help, the verbs listed under "commands:" without its extra "COMMAND" row."""

    def _format_action(self, action: argparse.Action) -> str:
        if isinstance(action, argparse._SubParsersAction):
            return "".join(self._format_action(verb) for verb in action._get_subactions())
        return super()._format_action(action)


def verb_module(verb: str) -> ModuleType:
    """The module implementing ``verb`` (imported now, if it was not yet)."""
    return importlib.import_module(f"cfstream.streamer.cli.{verb}")


def named_verb(argv: Sequence[str]) -> str | None:
    """The verb a command line names: its first argument that is not an option (cfstream's
    own options, ``--help`` and ``--version``, take no value); None without one."""
    return next((arg for arg in argv if not arg.startswith("-")), None)


def build_parser(verb: str | None = None) -> argparse.ArgumentParser:
    """The parser listing every verb; only ``verb``'s arguments are configured (its module
    imported), the others' are not needed to parse a command line naming ``verb``."""
    parser = _OneLineParser(prog="cfstream", description=DESCRIPTION, epilog=EPILOG,
                            formatter_class=_VerbsFormatter)
    parser.add_argument("--version", action="version", version=f"cfstream {__version__}",
                        help="print the version and exit")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", title="commands",
                                parser_class=_OneLineParser)
    for name, summary in VERBS.items():
        command = sub.add_parser(name, help=summary, description=summary)
        if name == verb:
            verb_module(name).configure(command)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the console script."""
    argv = sys.argv[1:] if argv is None else list(argv)
    verb = named_verb(argv)
    parser = build_parser(verb if verb in VERBS else None)
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version (0) or a bad argument (2, already reported)
        return int(exc.code or 0)
    if args.command is None:
        parser.print_help(sys.stderr)
        return EXIT_INVALID
    module = verb_module(args.command)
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
