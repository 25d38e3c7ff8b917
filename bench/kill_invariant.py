"""No move without a request, at length: ``--cycles`` kill cycles of a daemon process (the
crane plant on virtual time), with random submits, drops, resumes and cancels, kill -9 from
outside and at random points of the daemon's own work, SIGTERM, ENOSPC injected into its
writes (torn, then failing), a tmpfs filled for real where one can be mounted (root), and the
journal compacted past 4 KiB. The invariants (tests/invariant_support.py) are checked after
every cycle against an observer of every move started; the counts and the violations found
are printed (none is the only passing outcome: the exit code is 1 otherwise).

    .venv/bin/python bench/kill_invariant.py --cycles 500 [--seed N] [--no-tmpfs]

The short run of the same campaign is tests/streamer/daemon/test_no_move_without_request.py.
"""

from __future__ import annotations

import argparse
import contextlib
import random
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from fault_support import tmpfs  # found through the path set just above
from invariant_support import TMPFS_BYTES, Campaign


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--cycles", type=int, default=500, help="kill cycles (default 500)")
    parser.add_argument("--seed", type=int, default=None, help="random seed (default: drawn)")
    parser.add_argument("--no-tmpfs", action="store_true",
                        help="injected ENOSPC only, no tmpfs mounted")
    args = parser.parse_args()
    seed = random.randrange(2**32) if args.seed is None else args.seed
    with tempfile.TemporaryDirectory(prefix="kill-invariant-") as temporary:
        root = Path(temporary)
        mounted = (contextlib.nullcontext("not asked for (--no-tmpfs)") if args.no_tmpfs
                   else tmpfs(root / "disk", TMPFS_BYTES))
        with mounted as why:
            print(f"seed {seed}; full-disk windows: injected ENOSPC"
                  + (", and a tmpfs filled for real" if why is None else f" only ({why})"))
            started = time.monotonic()
            outcome = Campaign(root, random.Random(seed),
                               root / "disk" if why is None else None).run(args.cycles)
            elapsed = time.monotonic() - started
    print(outcome.report())
    print(f"{'wall time':<28} {elapsed:.0f} s ({elapsed / max(1, args.cycles):.2f} s a cycle)")
    return 1 if outcome.violations else 0


if __name__ == "__main__":
    sys.exit(main())
