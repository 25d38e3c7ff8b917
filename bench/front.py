"""The front: duration against worst-case residual sway for every family, on two cranes.

Prints, for the paper's crane (4 m move, cable 3.42-4.18 m x payload 5-30 kg) and a second,
shorter crane of our choice, every profile's duration and worst residual over the box (the
plan's check grid, 25 x 25, and a finer 41 x 41 one), whether ``auto``'s choice lies on the
front (no offered family both faster and within the tolerance), and times ``plan --profile
auto`` with the box (median of a few plans, a fresh design each time). The front itself is
cfstream.sim.paper.front's, which ``cfstream report`` writes into its summary too.

    python bench/front.py [--figure docs/figures/front.png] [--repeat 3]
"""

from __future__ import annotations

import argparse
import statistics
import time

from cfstream.profiles.planner import plan
from cfstream.sim.paper.front import CASES, Case, Front, draw, front, request, robust_curve


def timed_auto(case: Case, repeat: int) -> list[float]:
    """Seconds per ``plan("auto")``, each on a fresh box (no cached grid)."""
    times = []
    for _ in range(repeat):
        fresh = request(case)
        start = time.perf_counter()
        plan("auto", fresh)
        times.append(time.perf_counter() - start)
    return times


def report(f: Front, times: list[float]) -> None:
    print(f"\n{f.case.name}: box {f.case.box}, tolerance {f.case.tolerance * 100:g} cm")
    print("profile          duration (s)  worst (cm)  worst fine (cm)")
    for r in f.rows:
        mark = "  <- auto" if r.profile == f.chosen else ""
        print(f"{r.profile:<15}  {r.duration:12.3f}  {r.worst * 100:10.3f}  "
              f"{r.fine * 100:15.3f}{mark}")
    beaten = f.beaten_by
    print(f"auto on the front: {not beaten}" + (f" (beaten by {list(beaten)})" if beaten
                                                else ""))
    print(f"plan --profile auto: median {statistics.median(times) * 1000:.0f} ms over "
          f"{len(times)} (target 50 ms)")


def main(args: argparse.Namespace) -> None:
    fronts = []
    for case in CASES:
        f = front(case)
        report(f, timed_auto(case, args.repeat))
        fronts.append((f, robust_curve(case) if args.figure else []))
    if args.figure:
        draw(fronts, args.figure)
        print(f"\nwrote {args.figure}")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--figure", help="write the front's figure (PNG) here")
    parser.add_argument("--repeat", type=int, default=3, help="auto plans timed per case")
    main(parser.parse_args())
