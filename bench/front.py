"""The front: duration against worst-case residual sway for every family, on two cranes.

For the paper's crane (4 m move, cable 3.42-4.18 m x payload 5-30 kg) and a second, shorter
crane of our choice, plans every profile and reports its duration and worst residual over the
box (the plan's check grid, 25 x 25, and a finer 41 x 41 one); checks that ``auto``'s choice
lies on the front (no offered family both faster and within the tolerance); and times
``plan --profile auto`` with the box (median of a few plans, a fresh design each time).

    python bench/front.py [--figure docs/figures/front.png] [--repeat 3]
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import time
from dataclasses import dataclass

from cfstream.errors import PlanError
from cfstream.profiles.planner import AUTO_FAMILIES, MoveRequest, plan
from cfstream.profiles.uncertainty import worst_residual
from cfstream.sim.crane import CraneParams, crane_linear_model, crane_modes
from cfstream.sim.uncertainty import box_uncertainty

FINE = 41


@dataclass(frozen=True)
class Case:
    name: str
    crane: CraneParams
    box: dict[str, tuple[float, float]]
    distance: float
    v_max: float
    a_max: float
    tolerance: float


CASES = (
    Case("paper crane, 4 m", CraneParams(),
         {"cable_length": (3.42, 4.18), "payload_mass": (5.0, 30.0)}, 4.0, 0.339, 0.678, 0.0044),
    Case("short crane, 2 m", CraneParams(cable_length=2.0, rigging_length=1.0, hook_mass=30.0,
                                         payload_mass=50.0),
         {"cable_length": (1.6, 2.4), "payload_mass": (20.0, 80.0)}, 2.0, 0.25, 0.5, 0.002),
)


def _request(case: Case) -> MoveRequest:
    u = box_uncertainty(case.crane, case.box, crane_linear_model, case.tolerance)
    return MoveRequest(case.distance, case.a_max, crane_modes(case.crane),
                       velocity_limit=case.v_max, uncertainty=u)


#: Tolerances (relative to the case's) the robust design's own front is traced at.
SWEEP = (0.4, 0.6, 1.0, 1.5, 2.5, 4.0)


def robust_curve(case: Case) -> list[tuple[float, float]]:
    """(duration, worst on the fine grid) of the robust design at each tolerance of SWEEP."""
    points = []
    for factor in SWEEP:
        request = _request(dataclasses.replace(case, tolerance=case.tolerance * factor))
        try:
            p = plan("robust", request)
        except PlanError:
            continue
        points.append((p.command.duration,
                       worst_residual(p.command, request.uncertainty, FINE)))  # type: ignore[arg-type]
    return points


def front(case: Case) -> tuple[list[tuple[str, float, float, float]], str, list[float]]:
    """Rows (profile, duration, worst on the check grid, worst on the fine grid), auto's
    choice, and the times of auto's plans."""
    request = _request(case)
    rows = []
    for family in (*AUTO_FAMILIES, "bang-coast-bang"):
        p = plan(family, request)
        fine = worst_residual(p.command, request.uncertainty, FINE)  # type: ignore[arg-type]
        rows.append((family, p.command.duration, worst_residual(p.command, request.uncertainty),
                     fine))  # type: ignore[arg-type]
    times = []
    chosen = ""
    for _ in range(ARGS.repeat):
        fresh = _request(case)  # a new box: no cached grid
        start = time.perf_counter()
        chosen = plan("auto", fresh).profile
        times.append(time.perf_counter() - start)
    return rows, chosen, times


def report(case: Case, rows: list[tuple[str, float, float, float]], chosen: str,
           times: list[float]) -> None:
    print(f"\n{case.name}: box {case.box}, tolerance {case.tolerance * 100:g} cm")
    print("profile          duration (s)  worst (cm)  worst fine (cm)")
    for name, duration, worst, fine in rows:
        mark = "  <- auto" if name == chosen else ""
        print(f"{name:<15}  {duration:12.3f}  {worst * 100:10.3f}  {fine * 100:15.3f}{mark}")
    auto = next(r for r in rows if r[0] == chosen)
    dominated = [r[0] for r in rows if r[1] < auto[1] and r[2] <= case.tolerance]
    print(f"auto on the front: {not dominated}" + (f" (beaten by {dominated})" if dominated
                                                   else ""))
    print(f"plan --profile auto: median {statistics.median(times) * 1000:.0f} ms over "
          f"{len(times)} (target 50 ms)")


def figure(results: list[tuple[Case, list[tuple[str, float, float, float]], str,
                               list[tuple[float, float]]]], path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(results), figsize=(11, 4.2))
    for ax, (case, rows, chosen, curve) in zip(axes, results, strict=True):
        if curve:
            ax.plot([d for d, _ in curve], [r * 100 for _, r in curve], "-", color="grey",
                    linewidth=1, label="robust design, tolerance swept")
        labels: dict[tuple[float, float], list[str]] = {}
        for name, duration, _, fine in rows:
            ax.scatter(duration, fine * 100, marker="*" if name == chosen else "o",
                       s=160 if name == chosen else 40, zorder=3)
            labels.setdefault((round(duration, 2), round(fine * 100, 3)), []).append(name)
        for (duration, sway), names in labels.items():
            ax.annotate(" = ".join(names), (duration, sway), textcoords="offset points",
                        xytext=(4, 4), fontsize=8)
        ax.legend(fontsize=8, loc="upper right")
        ax.axhline(case.tolerance * 100, linestyle="--", linewidth=0.8, color="grey")
        ax.annotate(f"tolerance {case.tolerance * 100:g} cm", (ax.get_xlim()[0],
                                                              case.tolerance * 100),
                    textcoords="offset points", xytext=(4, -10), fontsize=8)
        ax.set_yscale("log")
        ax.set_xlabel("move duration (s)")
        ax.set_ylabel(f"worst-case residual hook sway (cm, {FINE} x {FINE} grid)")
        ax.set_title(f"{case.name}\n" + " x ".join(f"{k} {lo:g}-{hi:g}"
                                                   for k, (lo, hi) in case.box.items()),
                     fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main() -> None:
    results = []
    for case in CASES:
        rows, chosen, times = front(case)
        report(case, rows, chosen, times)
        curve = robust_curve(case) if ARGS.figure else []
        results.append((case, rows, chosen, curve))
    if ARGS.figure:
        figure(results, ARGS.figure)
        print(f"\nwrote {ARGS.figure}")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--figure", help="write the front's figure (PNG) here")
    parser.add_argument("--repeat", type=int, default=3, help="auto plans timed per case")
    ARGS = parser.parse_args()
    main()
