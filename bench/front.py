"""The front: duration against worst-case residual sway for every family, on two cranes.

Prints, for the paper's crane (4 m move, cable 3.42-4.18 m x payload 5-30 kg) and a second,
shorter crane of our choice, every profile's duration and worst residual over the box (the
plan's check grid, 25 x 25, the front's finer 41 x 41 one, and 97 x 97: finer than any the
robust design uses, 9 x 9 checked on 49 x 49); asserts that ``auto``'s choice lies on the
front (no offered family both faster and within the tolerance) and within the tolerance on
97 x 97; designs ``robust`` at ZVD x ZVD's own worst residual (the issue's measure: shorter at
the same worst case); and times ``plan --profile auto`` with the box (a fresh box each time:
no cached grid or design) against its peer, ZVD x ZVD's plan with its worst case: medians of
wall and CPU time and their ratio. The front itself is cfstream.sim.paper.front's, which
``cfstream report`` writes into its summary too.

    python bench/front.py [--figure docs/figures/front.png] [--repeat 9]
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import time

from cfstream.profiles.planner import plan
from cfstream.profiles.uncertainty import worst_residual
from cfstream.sim.paper.front import CASES, Case, Front, draw, front, request, robust_curve

#: Grid points per parameter of the finest check, finer than any grid the design uses.
FINEST = 97
#: The issue's target for one plan of auto with its worst case (s, two modes).
TARGET = 0.050


def timed(case: Case, profile: str, repeat: int) -> tuple[float, float]:
    """Median wall and CPU seconds of planning ``case`` with ``profile`` and taking its worst
    case (what ``plan --json`` computes), each on a fresh box."""
    wall, cpu = [], []
    for _ in range(repeat):
        fresh = request(case)
        start, start_cpu = time.perf_counter(), time.process_time()
        plan(profile, fresh).worst_residual  # noqa: B018  (computed, as plan --json does)
        wall.append(time.perf_counter() - start)
        cpu.append(time.process_time() - start_cpu)
    return statistics.median(wall), statistics.median(cpu)


def finest(case: Case, profile: str) -> tuple[float, float]:
    """Duration (s) and worst residual (m) on FINEST x FINEST of ``profile`` on the box."""
    r = request(case)
    command = plan(profile, r).command
    return command.duration, worst_residual(command, r.uncertainty, FINEST)  # type: ignore[arg-type]


def report(f: Front, repeat: int) -> None:
    case = f.case
    print(f"\n{case.name}: box {case.box}, tolerance {case.tolerance * 100:g} cm")
    print(f"profile          duration (s)  worst (cm)  worst 41x41 (cm)  worst {FINEST}x{FINEST}")
    for r in f.rows:
        mark = "  <- auto" if r.profile == f.chosen else ""
        print(f"{r.profile:<15}  {r.duration:12.3f}  {r.worst * 100:10.3f}  "
              f"{r.fine * 100:16.3f}  {finest(case, r.profile)[1] * 100:11.3f}{mark}")
    beaten = f.beaten_by
    print(f"auto on the front: {not beaten}" + (f" (beaten by {list(beaten)})" if beaten
                                                else ""))
    _, chosen_worst = finest(case, f.chosen)
    print(f"auto's {f.chosen} within the tolerance on {FINEST}x{FINEST}: "
          f"{chosen_worst <= case.tolerance} ({chosen_worst * 100:.3f} cm)")
    zvd = next(r for r in f.rows if r.profile == "zvd")
    robust = next(r for r in f.rows if r.profile == "robust")
    gain = robust.duration - zvd.duration
    print(f"robust {robust.duration:.2f} s at {robust.fine * 100:.3f} cm vs ZVD x ZVD "
          f"{zvd.duration:.2f} s at {zvd.fine * 100:.3f} cm ({gain:+.2f} s)")
    matched_duration, matched_worst = finest(dataclasses.replace(case, tolerance=zvd.worst),
                                             "robust")
    print(f"robust at ZVD x ZVD's {zvd.worst * 100:.3f} cm: {matched_duration:.2f} s "
          f"({matched_duration - zvd.duration:+.2f} s), {matched_worst * 100:.3f} cm on "
          f"{FINEST}x{FINEST}")
    assert not beaten, f"{case.name}: auto's {f.chosen} is beaten by {beaten}"
    assert chosen_worst <= case.tolerance, f"{case.name}: auto leaves {chosen_worst:.3g} m"
    assert matched_duration < zvd.duration and matched_worst <= zvd.worst
    (wall, cpu), (peer_wall, peer_cpu) = timed(case, "auto", repeat), timed(case, "zvd", repeat)
    verdict = "met" if cpu < TARGET else "missed"
    print(f"plan --profile auto: median {wall * 1000:.0f} ms wall, {cpu * 1000:.0f} ms CPU over "
          f"{repeat} (target {TARGET * 1000:.0f} ms CPU: {verdict}); zvd {peer_wall * 1000:.0f} "
          f"ms wall, {peer_cpu * 1000:.0f} ms CPU; auto / zvd {wall / peer_wall:.1f} (wall), "
          f"{cpu / peer_cpu:.1f} (CPU)")


def main(args: argparse.Namespace) -> None:
    plan("auto", request(CASES[0]))  # the imports (highspy) outside the timings
    fronts = []
    for case in CASES:
        f = front(case)
        report(f, args.repeat)
        fronts.append((f, robust_curve(case) if args.figure else []))
    if args.figure:
        draw(fronts, args.figure)
        print(f"\nwrote {args.figure}")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--figure", help="write the front's figure (PNG) here")
    parser.add_argument("--repeat", type=int, default=9, help="plans timed per case")
    main(parser.parse_args())
