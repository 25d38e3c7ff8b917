"""The front: duration against worst-case residual sway for every family, on two boxes.

The paper's crane (4 m move, cable 3.42-4.18 m x payload 5-30 kg, issue 16's box) and a
second, shorter crane of our choice: every profile ``auto`` offers, and bang-coast-bang, is
planned with the box as its uncertainty, and its duration and worst residual over the box are
taken on the plan's check grid (25 x 25) and on a finer one (41 x 41). ``auto``'s choice must
lie on the front: no offered family both faster and within the tolerance. ``cfstream report``
writes the table into summary.md and draws front.png; ``bench/front.py`` prints it and times
``plan --profile auto``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

from cfstream.errors import PlanError
from cfstream.profiles.planner import AUTO_FAMILIES, MoveRequest, plan
from cfstream.profiles.uncertainty import Uncertainty, worst_residual
from cfstream.sim.crane import CraneParams, crane_linear_model, crane_linear_plants, crane_modes
from cfstream.sim.plotting import pyplot, save
from cfstream.sim.uncertainty import box_uncertainty

#: Grid points per parameter of the finer check.
FINE = 41
#: Tolerances (relative to the case's) the robust design's own front is traced at.
SWEEP = (0.4, 0.6, 1.0, 1.5, 2.5, 4.0)
#: The unit of each parameter a box may give.
UNITS = {"cable_length": "m", "payload_mass": "kg"}


@dataclass(frozen=True)
class Case:
    """A crane, its uncertainty box, the move and its limits, and the tolerance (m)."""

    name: str
    crane: CraneParams
    box: dict[str, tuple[float, float]]
    distance: float
    v_max: float
    a_max: float
    tolerance: float

    @property
    def label(self) -> str:
        """``cable_length 3.42-4.18 m x payload_mass 5-30 kg``."""
        return " x ".join(f"{k} {lo:g}-{hi:g} {UNITS[k]}" for k, (lo, hi) in self.box.items())


CASES = (
    Case("paper crane, 4 m", CraneParams(),
         {"cable_length": (3.42, 4.18), "payload_mass": (5.0, 30.0)}, 4.0, 0.339, 0.678, 0.0044),
    Case("short crane, 2 m", CraneParams(cable_length=2.0, rigging_length=1.0, hook_mass=30.0,
                                         payload_mass=50.0),
         {"cable_length": (1.6, 2.4), "payload_mass": (20.0, 80.0)}, 2.0, 0.25, 0.5, 0.002),
)


@dataclass(frozen=True)
class Row:
    """One family on one box: duration (s), worst residual (m) on the check and fine grids."""

    profile: str
    duration: float
    worst: float
    fine: float


@dataclass(frozen=True)
class Front:
    """A case's rows, ``auto``'s choice and the families that beat it (empty: on the front)."""

    case: Case
    rows: tuple[Row, ...]
    chosen: str

    @property
    def beaten_by(self) -> tuple[str, ...]:
        """The families both faster than auto's choice and within the tolerance."""
        auto = next(r for r in self.rows if r.profile == self.chosen)
        return tuple(r.profile for r in self.rows
                     if r.duration < auto.duration and r.worst <= self.case.tolerance)


def request(case: Case) -> MoveRequest:
    """The case's move with its box as the uncertainty (a fresh box: no cached grid)."""
    u = box_uncertainty(case.crane, case.box, crane_linear_model, case.tolerance,
                        crane_linear_plants)
    return MoveRequest(case.distance, case.a_max, crane_modes(case.crane),
                       velocity_limit=case.v_max, uncertainty=u)


def _box(r: MoveRequest) -> Uncertainty:
    assert r.uncertainty is not None  # request() always gives one
    return r.uncertainty


def front(case: Case) -> Front:
    """Every family auto offers, and bang-coast-bang, planned on the case's box."""
    r = request(case)
    rows = []
    for family in (*AUTO_FAMILIES, "bang-coast-bang"):
        c = plan(family, r).command
        rows.append(Row(family, c.duration, worst_residual(c, _box(r)),
                        worst_residual(c, _box(r), FINE)))
    return Front(case, tuple(rows), plan("auto", r).profile)


def robust_curve(case: Case) -> list[tuple[float, float]]:
    """(duration, worst on the fine grid) of the robust design at each tolerance of SWEEP
    (a tolerance it cannot meet is left out)."""
    points = []
    for factor in SWEEP:
        r = request(dataclasses.replace(case, tolerance=case.tolerance * factor))
        try:
            c = plan("robust", r).command
        except PlanError:
            continue
        points.append((c.duration, worst_residual(c, _box(r), FINE)))
    return points


def table(f: Front) -> list[str]:
    """The case's rows as a markdown table, auto's choice marked, and whether it is on the
    front."""
    lines = [f"{f.case.name}: {f.case.label}, tolerance {f.case.tolerance * 100:g} cm", "",
             "| profile | duration (s) | worst residual (cm, 25 x 25) | worst (cm, 41 x 41) |",
             "| --- | --- | --- | --- |"]
    lines += [f"| {r.profile}{' (auto)' if r.profile == f.chosen else ''} | {r.duration:.3f} "
              f"| {r.worst * 100:.3f} | {r.fine * 100:.3f} |" for r in f.rows]
    beaten = f.beaten_by
    return [*lines, "", f"auto chooses {f.chosen}: on the front, "
            + (f"no: beaten by {', '.join(beaten)}" if beaten else
               "yes (no family both faster and within the tolerance)")]


def draw(fronts: Sequence[tuple[Front, list[tuple[float, float]]]], path: str) -> None:
    """One panel per case: every family's duration against its worst residual on the fine
    grid (log scale, auto's choice a star), the tolerance, the robust design's swept front."""
    plt = pyplot()
    fig, axes = plt.subplots(1, len(fronts), figsize=(11, 4.2))
    for ax, (f, curve) in zip(axes, fronts, strict=True):
        if curve:
            ax.plot([d for d, _ in curve], [w * 100 for _, w in curve], "-", color="grey",
                    linewidth=1, label="robust design, tolerance swept")
        labels: dict[tuple[float, float], list[str]] = {}
        for r in f.rows:
            chosen = r.profile == f.chosen
            ax.scatter(r.duration, r.fine * 100, marker="*" if chosen else "o",
                       s=160 if chosen else 40, zorder=3)
            labels.setdefault((round(r.duration, 2), round(r.fine * 100, 3)), []).append(
                r.profile)
        for (duration, sway), names in labels.items():
            ax.annotate(" = ".join(names), (duration, sway), textcoords="offset points",
                        xytext=(4, 4), fontsize=8)
        if curve:
            ax.legend(fontsize=8, loc="upper right")
        ax.axhline(f.case.tolerance * 100, linestyle="--", linewidth=0.8, color="grey")
        ax.annotate(f"tolerance {f.case.tolerance * 100:g} cm",
                    (ax.get_xlim()[0], f.case.tolerance * 100), textcoords="offset points",
                    xytext=(4, -10), fontsize=8)
        ax.set_yscale("log")
        ax.set_xlabel("move duration (s)")
        ax.set_ylabel(f"worst-case residual hook sway (cm, {FINE} x {FINE} grid)")
        ax.set_title(f"{f.case.name}\n{f.case.label}", fontsize=9)
    fig.tight_layout()
    save(fig, path, dpi=110)
    plt.close(fig)
