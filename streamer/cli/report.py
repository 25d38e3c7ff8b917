"""Reproduce the paper's evaluation in simulation: PNG figures (Figs. 5-19, 22-24) and summary.md.

Needs matplotlib (the ``[plot]`` extra). Progress goes to stderr.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

from cfstream.errors import InputError
from cfstream.profiles.sampler import SAMPLER_RULE, setpoints
from cfstream.sim.paper.report import FULL_POINTS, write_report


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, metavar="DIR",
                        help="directory for the report (made if missing; its parent must "
                             "exist)")
    parser.add_argument("--points", type=int, default=FULL_POINTS, metavar="N",
                        help=f"points per sweep (default {FULL_POINTS}; fewer is faster)")


#: The most sweep points per curve (the full report's 200 take about 6 s; time grows in step).
MAX_POINTS = 2000


def check_out(out: str) -> None:
    """Refuse, before the minutes of work, an --out that is not a directory or whose parent
    does not exist: the report makes DIR (as ``mkdir``, not ``mkdir -p``), never a chain of
    directories from a typo (``/nonexistent/a/b`` once made them from the root)."""
    parent = os.path.dirname(os.path.abspath(out))
    if os.path.exists(out) and not os.path.isdir(out):
        raise InputError("--out", f"{out} is not a directory")
    if not os.path.isdir(parent):
        raise InputError("--out", f"no directory {parent}: the report makes {out}, not its "
                                  "parents")


def execute(args: argparse.Namespace) -> int:
    if not 7 <= args.points <= MAX_POINTS:
        raise InputError("--points", f"must be 7 to {MAX_POINTS}, got {args.points}")
    check_out(args.out)
    start = time.monotonic()

    def progress(message: str) -> None:
        print(f"report {time.monotonic() - start:6.1f} s  {message}", file=sys.stderr,
              flush=True)

    try:
        entries = write_report(args.out, setpoints, SAMPLER_RULE, points=args.points,
                               progress=progress)
    except OSError as exc:  # the directory cannot be made, or a file in it not written
        raise InputError("--out", f"{exc.filename}: {exc.strerror}") from None
    except InputError as exc:  # a file in it is no file to write (a FIFO)
        raise InputError("--out", exc.reason) from None
    progress(f"done: {len(entries)} figures' numbers in {args.out}/summary.md")
    return 0
