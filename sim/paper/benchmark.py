"""The paper's numerical evaluation on the three-mass benchmark, Figs. 5-19, in simulation.

Parameters as in the paper: w1 = sqrt(2) rad/s, alpha = 0.5, r = 4.4, x_d = 20; U = 5 s when
x_d varies; x_d = 10 when U or r varies (U = 5 s when r varies). Equal unit masses, springs
solved for the modes (cfstream.sim.three_mass), undamped. Deflection is x3 - x1; Figs. 6, 7 show the
position of mass 3. Every figure function draws one PNG and returns its Entry for summary.md.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from cfstream.errors import PlanError
from cfstream.profiles.branches import largest_feasible
from cfstream.profiles.closed_form import closed_form_two_mode, two_mode_branch
from cfstream.profiles.onoff import OnOffCommand
from cfstream.profiles.planner import MoveRequest, plan
from cfstream.profiles.residual import TOLERANCE, residual, sensitivity_curve
from cfstream.sim.metrics import evaluate, insensitivity_per_mode, normalized_residual
from cfstream.sim.modal import ModalModel
from cfstream.sim.plotting import plot_lines, plot_response
from cfstream.sim.simulate import command_input, simulate
from cfstream.sim.three_mass import ThreeMassParams, three_mass_linear_model

W1, ALPHA, RATIO, DISTANCE = math.sqrt(2.0), 0.5, 4.4, 20.0
FUEL_FOR_DISTANCE_SWEEP, DISTANCE_FOR_SWEEPS = 5.0, 10.0


#: How our numbers stand to a claim of the paper, as summary.md marks them.
VERDICTS = ("agree", "partly", "disagree")


@dataclass
class Entry:
    """One figure's line in summary.md: the paper's claim, what the simulation gives, and
    the verdict (one of :data:`VERDICTS`) with its reason, both worked out from the numbers
    (:func:`verdict`), never written in by hand."""

    figure: str
    title: str
    claim: str
    ours: str
    verdict: str
    why: str
    numbers: dict[str, float] = field(default_factory=dict)


def verdict(checks: dict[str, bool]) -> tuple[str, str]:
    """The verdict on a claim made of ``checks`` (each part of the claim -> whether our
    numbers bear it out): agree when all do, disagree when none does, partly otherwise; the
    reason names the parts that fail (or says that every part holds)."""
    failed = [part for part, ok in checks.items() if not ok]
    if not failed:
        return "agree", "every part holds: " + "; ".join(checks)
    kept = [part for part, ok in checks.items() if ok]
    word = "disagree" if not kept else "partly"
    return word, "not borne out: " + "; ".join(failed) + (
        f" (holds: {'; '.join(kept)})" if kept else "")


def near(ours: float, paper: float, rel: float) -> bool:
    """Whether ``ours`` is within ``rel`` (relative) of the paper's figure."""
    return abs(ours - paper) <= rel * abs(paper)


@dataclass(frozen=True)
class Context:
    """Where to write, how fine the sweeps are, and the progress callback."""

    out: str
    points: int
    progress: Callable[[str], None]


def benchmark(r: float = RATIO, w1: float = W1, w2: float | None = None) -> ModalModel:
    """The three-mass chain with modes w1 and w2 (default r * w1)."""
    w2 = r * w1 if w2 is None else w2
    return three_mass_linear_model(ThreeMassParams.from_modes(w1, w2 / w1))


def cf_command(distance: float, fuel: float, r: float = RATIO) -> OnOffCommand:
    """The paper's closed-form command (exact fuel); PlanError where the fuel is infeasible."""
    return plan("closed-form", MoveRequest(distance, ALPHA, (W1, r * W1), fuel=fuel)).command


def bcb_command(distance: float, fuel: float) -> OnOffCommand:
    """Bang-coast-bang with exactly ``fuel``; PlanError where infeasible."""
    return plan("bang-coast-bang", MoveRequest(distance, ALPHA, (), fuel=fuel)).command


def cf(distance: float, fuel: float, r: float = RATIO) -> OnOffCommand | None:
    """:func:`cf_command`, None where the fuel is infeasible (a sweep's NaN)."""
    try:
        return cf_command(distance, fuel, r)
    except PlanError:
        return None


def bcb(distance: float, fuel: float) -> OnOffCommand | None:
    """:func:`bcb_command`, None where the fuel is infeasible (a sweep's NaN)."""
    try:
        return bcb_command(distance, fuel)
    except PlanError:
        return None


def sweep(model: ModalModel | list[ModalModel],
          commands: list[OnOffCommand | None]) -> dict[str, np.ndarray]:
    """Duration, max deflection and both insensitivities per command (NaN where None);
    ``model`` is one for every command or one per command."""
    feasible = [(i, c) for i, c in enumerate(commands) if c is not None]
    keep = [i for i, _ in feasible]
    chosen = [c for _, c in feasible]
    out = {k: np.full(len(commands), np.nan) for k in ("duration", "max_deflection", "I1", "I2")}
    if not keep:
        return out
    per_command = model if isinstance(model, list) else [model] * len(commands)
    batch_model = [per_command[i] for i in keep] if isinstance(model, list) else model
    ev = evaluate(batch_model, command_input(chosen), np.array([c.distance for c in chosen]))
    out["duration"][keep], out["max_deflection"][keep] = ev.duration, ev.max_deflection
    for i, c in feasible:
        out["I1"][i], out["I2"][i] = insensitivity_per_mode(c, per_command[i].frequencies)
    return out


def _png(ctx: Context, name: str) -> str:
    return f"{ctx.out}/{name}.png"


def fig5_switch_times(ctx: Context) -> Entry:
    w2 = RATIO * W1
    top = largest_feasible(lambda u: two_mode_branch(W1, w2, u), ALPHA, DISTANCE).fuel
    fuels = np.linspace(0.02, top * (1 - 1e-6), 4 * ctx.points)
    rows = []
    for u in fuels:
        t3, t5 = closed_form_two_mode(W1, w2, u, ALPHA, DISTANCE).delays
        tau = u / 8
        rows.append((tau, t3, t3 + tau, t5, t5 + tau, t3 + t5, t3 + t5 + tau,
                     2 * DISTANCE / (ALPHA * u)))
    table = np.array(rows)
    names = ("t2", "t3", "t4", "t5", "t6", "t7", "t8", "t9")
    plot_lines(_png(ctx, "fig05_switch_times"), fuels, dict(zip(names, table.T, strict=True)),
               "fuel U (s)", "switch time (s)", "Fig. 5: CF switch times vs fuel (x_d = 20)",
               ylim=(0.0, 2.5 * float(table[:, 6].max())))  # t9 -> inf as U -> 0
    jump = 4 * 2 * math.pi / w2  # t2 = t3 at m = 0: U/8 = T2/2
    meet = table[-1, 7] - table[-1, 6]
    return Entry("5", "switch times vs fuel",
                 "t2, t4 grow linearly; t3 jumps to 1.5 T2 when t2 reaches t3; t8 and t9 "
                 "approach and meet at the largest usable fuel",
                 f"t3 jumps from {0.5 * 2 * math.pi / w2:.3f} to {1.5 * 2 * math.pi / w2:.3f} s "
                 f"at U = {jump:.3f} s (= 4 T2); t9 - t8 falls to "
                 f"{meet:.2e} s at the largest feasible U = {top:.4f} s",
                 *verdict({"t8 and t9 meet at the largest fuel (within 1 ms)": meet < 1e-3}),
                 {"m_jump_fuel": jump, "largest_fuel": top})


def _position_figure(ctx: Context, name: str, figure: str,
                     build: Callable[[float, float], OnOffCommand]) -> dict[float, float]:
    model = benchmark()
    commands = {u: build(DISTANCE, u) for u in (1.0, 3.0, 5.0)}
    # the window covers the longest move (U = 1 s: 80 s) and a fifth more of what follows
    t = np.linspace(0.0, 1.2 * max(c.duration for c in commands.values()), 3000)
    series: dict[str, np.ndarray] = {}
    residuals: dict[float, float] = {}
    for u, c in commands.items():
        series[f"U = {u:g} s (arrives {c.duration:.1f} s)"] = simulate(
            model, command_input(c), t).observed[0]
        residuals[u] = float(evaluate(model, command_input(c), DISTANCE).residual_vibration[0])
    plot_lines(_png(ctx, name), t, series, "t (s)", "x3 (units)",
               f"Fig. {figure}: position of mass 3, x_d = 20 units")
    return residuals


def fig6_7_positions(ctx: Context) -> list[Entry]:
    bcb_res = _position_figure(ctx, "fig06_bcb_positions", "6 (BCB)", bcb_command)
    cf_res = _position_figure(ctx, "fig07_cf_positions", "7 (CF)", cf_command)

    def text(residuals: dict[float, float]) -> str:
        return ", ".join(f"U={u:g}: {v:.3g}" for u, v in residuals.items())

    return [Entry("6", "mass 3 under BCB", "oscillation while moving and residual vibration "
                  "at every fuel", f"residual x3 - x1 amplitude {text(bcb_res)} units",
                  *verdict({"residual vibration at every fuel (above 1e-3 units)":
                            min(bcb_res.values()) > 1e-3})),
            Entry("7", "mass 3 under CF", "no visible oscillation while coasting, no residual",
                  f"residual amplitude {text(cf_res)} units (rounding)",
                  *verdict({"no residual (below 1e-9 units)": max(cf_res.values()) < 1e-9}))]


def _plot_duration_and_deflection(ctx: Context, x: np.ndarray, c: dict[str, np.ndarray],
                                  b: dict[str, np.ndarray],
                                  xlabel: str, figs: tuple[str, str],
                                  titles: tuple[str, str]) -> None:
    """The two CF-vs-BCB figures every sweep draws: move duration and max deflection."""
    plot_lines(_png(ctx, figs[0]), x, {"CF": c["duration"], "BCB": b["duration"]}, xlabel,
               "duration (s)", titles[0])
    plot_lines(_png(ctx, figs[1]), x, {"CF": c["max_deflection"], "BCB": b["max_deflection"]},
               xlabel, "max |x3 - x1| (units)", titles[1])


def distance_sweep(ctx: Context) -> list[Entry]:
    model = benchmark()
    distances = np.linspace(6.0, 40.0, ctx.points)
    u = FUEL_FOR_DISTANCE_SWEEP
    c = sweep(model, [cf(d, u) for d in distances])
    b = sweep(model, [bcb(d, u) for d in distances])
    ctx.progress("  distance sweep evaluated")
    _plot_duration_and_deflection(
        ctx, distances, c, b, "x_d (units)",
        ("fig08_duration_vs_distance", "fig09_deflection_vs_distance"),
        ("Fig. 8: move duration vs distance (U = 5 s)",
         "Fig. 9: max deflection vs distance (U = 5 s)"))
    for k, fig in ((1, "12"), (2, "13")):
        plot_lines(_png(ctx, f"fig{fig}_insensitivity{k}_vs_distance"), distances,
                   {"CF": c[f"I{k}"], "BCB": b[f"I{k}"]}, "x_d (units)",
                   f"5 % insensitivity, mode {k} (band width / w{k})",
                   f"Fig. {fig}: mode-{k} 5 % insensitivity vs distance")
    gap = c["duration"] - b["duration"]  # how much sooner BCB arrives
    less = 1 - np.nanmean(c["max_deflection"]) / np.nanmean(b["max_deflection"])
    spread = np.ptp(c["max_deflection"]) / np.mean(c["max_deflection"])
    return [
        Entry("8", "duration vs distance", "BCB about 2 s faster throughout",
              f"BCB faster by {np.nanmin(gap):.2f} to {np.nanmax(gap):.2f} s "
              f"(CF takes t9 + t3 + t5 + U/8, BCB t9 + U/2: a constant gap at fixed U)",
              *verdict({"BCB about 2 s faster (within 10 %)":
                        bool(np.all(np.abs(gap[np.isfinite(gap)] - 2.0) <= 0.2))}),
              {"gap_mean": float(np.nanmean(gap))}),
        Entry("9", "max deflection vs distance",
              "CF averages 70 % less deflection; CF constant over distance",
              f"CF {100 * less:.0f} % less on average (CF {np.nanmean(c['max_deflection']):.3f}"
              f", BCB {np.nanmean(b['max_deflection']):.3f}); CF varies by "
              f"{100 * spread:.2g} % over the sweep",
              *verdict({"CF about 70 % less (within 5 points)": abs(less - 0.70) <= 0.05,
                        "CF constant over distance (within 1 %)": spread < 0.01}),
              {"cf_less": float(less)}),
        *(Entry(fig, f"mode-{k} insensitivity vs distance", "CF much more robust than BCB",
                f"CF mean {np.nanmean(c[f'I{k}']):.4f}, BCB mean {np.nanmean(b[f'I{k}']):.4f}",
                *verdict({"CF's insensitivity at least twice BCB's":
                          np.nanmean(c[f"I{k}"]) >= 2 * np.nanmean(b[f"I{k}"])}))
          for k, fig in ((1, "12"), (2, "13"))),
    ]


def fig10_sensitivity(ctx: Context) -> Entry:
    command = cf_command(DISTANCE, FUEL_FOR_DISTANCE_SWEEP)
    modes = (W1, RATIO * W1)
    curves = [sensitivity_curve(command, w, (0.5, 1.5), 1000) for w in modes]
    ratio = curves[0][0]  # the same w / w0 grid for both modes
    series = {f"mode {k} (w0 = {w:.3f})": v
              for k, (w, (_, v)) in enumerate(zip(modes, curves, strict=True), 1)}
    # log scale: V reaches 10 on mode 2, and the 5 % line would lie on the axis
    plot_lines(_png(ctx, "fig10_sensitivity"), ratio, series, "w / w0 (actual / modelled)",
               "V (fraction of a step's vibration)",
               "Fig. 10: CF sensitivity curves (x_d = 20 units, U = 5 s); dashed: 5 %",
               hline=TOLERANCE, yscale="log", ylim=(1e-4, 20.0))
    widths = insensitivity_per_mode(command, modes)
    probes = np.array([0.9, 0.97, 1.0, 1.03, 1.1]) * W1
    simulated = normalized_residual(command, probes)
    analytic = residual(command, probes)
    return Entry("10", "sensitivity curve and 5 % insensitivity",
                 "the width of the curve below 5 % is the insensitivity",
                 f"I1 = {widths[0]:.4f}, I2 = {widths[1]:.4f}; V by simulation at w/w1 = "
                 f"0.9..1.1 matches the analytic V within "
                 f"{np.max(np.abs(simulated - analytic)):.1e}",
                 *verdict({"V by simulation equals the analytic V (within 1e-9)":
                           float(np.max(np.abs(simulated - analytic))) < 1e-9}),
                 {"I1": widths[0], "I2": widths[1]})


def fig11_mode_errors(ctx: Context) -> Entry:
    fuel = 3.0
    plant = benchmark(w1=1.05 * W1, w2=0.95 * RATIO * W1)
    t = np.linspace(0.0, 60.0, 4000)
    rows: dict[str, np.ndarray] = {}
    numbers: dict[str, tuple[float, float]] = {}
    for name, build in (("CF", cf_command), ("BCB", bcb_command)):
        inputs = command_input(build(DISTANCE, fuel))
        rows[f"{name}: x3 - x1"] = simulate(plant, inputs, t).deflection[0]
        ev = evaluate(plant, inputs, DISTANCE)
        numbers[name] = (float(ev.max_deflection[0]), float(ev.residual_vibration[0]))
    plot_response(_png(ctx, "fig11_mode_errors"), t, {f"{k} (units)": v for k, v in rows.items()},
                  "Fig. 11: deflection with +5 % w1, -5 % w2 (U = 3 s, x_d = 20)")
    (cf_max, cf_res), (b_max, b_res) = numbers["CF"], numbers["BCB"]
    return Entry("11", "deflection with +5 % / -5 % mode errors",
                 "BCB: 2x the transient deflection and 4x the residual of CF",
                 f"BCB/CF transient {b_max / cf_max:.2f}x ({b_max:.3f} vs {cf_max:.3f}), "
                 f"residual {b_res / cf_res:.2f}x ({b_res:.3f} vs {cf_res:.3f})",
                 *verdict({"BCB 2x the transient (within 25 %)": near(b_max / cf_max, 2.0, 0.25),
                           "BCB 4x the residual (within 25 %)": near(b_res / cf_res, 4.0, 0.25),
                           "BCB worse on both": b_max > cf_max and b_res > cf_res}),
                 {"transient_ratio": b_max / cf_max, "residual_ratio": b_res / cf_res})


def fuel_sweep(ctx: Context) -> list[Entry]:
    model = benchmark()
    top = largest_feasible(lambda u: two_mode_branch(W1, RATIO * W1, u), ALPHA,
                           DISTANCE_FOR_SWEEPS).fuel
    fuels = np.linspace(0.25, top * (1 - 1e-6), ctx.points)
    c = sweep(model, [cf(DISTANCE_FOR_SWEEPS, u) for u in fuels])
    b = sweep(model, [bcb(DISTANCE_FOR_SWEEPS, u) for u in fuels])
    ctx.progress("  fuel sweep evaluated")
    _plot_duration_and_deflection(
        ctx, fuels, c, b, "U (s)", ("fig14_duration_vs_fuel", "fig15_deflection_vs_fuel"),
        ("Fig. 14: move duration vs fuel (x_d = 10)",
         "Fig. 15: max deflection vs fuel (x_d = 10)"))
    plot_lines(_png(ctx, "fig16_insensitivity_vs_fuel"), fuels,
               {"CF mode 1": c["I1"], "CF mode 2": c["I2"]}, "U (s)",
               "5 % insensitivity (band width / w)",
               "Fig. 16: CF 5 % insensitivity vs fuel (x_d = 10)")
    gap = c["duration"] - b["duration"]
    early, late = fuels < 4.0, fuels > 4.0
    finite = gap[np.isfinite(gap)]

    def mean(values: np.ndarray, where: np.ndarray) -> float:
        return float(np.nanmean(values[where]))

    return [
        Entry("14", "duration vs fuel", "BCB 2 to 3 s faster over the fuel range",
              f"BCB faster by {np.nanmin(gap):.2f} to {np.nanmax(gap):.2f} s "
              f"(U = {fuels[0]:.2f}..{fuels[-1]:.2f} s)",
              *verdict({"BCB at least 2 s faster": bool(finite.min() >= 1.9),
                        "BCB at most 3 s faster": bool(finite.max() <= 3.1)})),
        Entry("15", "max deflection vs fuel",
              "BCB larger and strongly fuel dependent; CF drops slightly after U = 4 s",
              f"CF mean {np.nanmean(c['max_deflection'][early]):.3f} below 4 s, "
              f"{np.nanmean(c['max_deflection'][late]):.3f} above; BCB "
              f"{np.nanmin(b['max_deflection']):.3f}..{np.nanmax(b['max_deflection']):.3f}",
              *verdict({"BCB larger on average":
                        np.nanmean(b["max_deflection"]) > np.nanmean(c["max_deflection"]),
                        "CF lower above U = 4 s than below": mean(c["max_deflection"], late)
                        < mean(c["max_deflection"], early)})),
        Entry("16", "CF insensitivity vs fuel",
              "mode-1 insensitivity grows with fuel; mode-2 falls after U = 4 s",
              f"I1 {np.nanmean(c['I1'][early]):.4f} (U < 4) -> {np.nanmean(c['I1'][late]):.4f}"
              f" (U > 4); I2 {np.nanmean(c['I2'][early]):.4f} -> "
              f"{np.nanmean(c['I2'][late]):.4f}",
              *verdict({"I1 grows with fuel": mean(c["I1"], late) > mean(c["I1"], early),
                        "I2 falls after U = 4 s": mean(c["I2"], late) < mean(c["I2"], early)})),
    ]


def ratio_sweep(ctx: Context) -> list[Entry]:
    ratios = np.linspace(1.8, 8.0, ctx.points)
    models = [benchmark(r) for r in ratios]
    u = FUEL_FOR_DISTANCE_SWEEP
    c = sweep(models, [cf(DISTANCE_FOR_SWEEPS, u, r) for r in ratios])
    b = sweep(models, [bcb(DISTANCE_FOR_SWEEPS, u) for _ in ratios])
    ctx.progress("  mode-ratio sweep evaluated")
    _plot_duration_and_deflection(
        ctx, ratios, c, b, "r = w2 / w1",
        ("fig17_duration_vs_ratio", "fig18_deflection_vs_ratio"),
        ("Fig. 17: move duration vs mode ratio (x_d = 10, U = 5 s)",
         "Fig. 18: max deflection vs mode ratio"))
    plot_lines(_png(ctx, "fig19_insensitivity_vs_ratio"), ratios,
               {"CF mode 1": c["I1"], "CF mode 2": c["I2"]}, "r = w2 / w1",
               "5 % insensitivity (band width / w)", "Fig. 19: CF 5 % insensitivity vs mode ratio")
    better = ratios[c["I2"] > c["I1"]]
    longer = float(np.nanmean(c["duration"] / b["duration"]) - 1.0)
    return [
        Entry("17", "duration vs mode ratio", "BCB duration does not depend on r; CF does, "
              "and averages 25 % longer than BCB over the range",
              f"BCB {np.nanmin(b['duration']):.3f} s for every r; CF "
              f"{np.nanmin(c['duration']):.2f}..{np.nanmax(c['duration']):.2f} s, "
              f"{100 * longer:.1f} % longer than BCB on average",
              *verdict({"BCB independent of r": float(np.ptp(b["duration"])) < 1e-9,
                        "CF varies with r": float(np.nanmax(c["duration"])
                                                  - np.nanmin(c["duration"])) > 0.01,
                        "CF 25 % longer (within 5 points)": abs(longer - 0.25) <= 0.05}),
              {"cf_longer": longer}),
        Entry("18", "max deflection vs mode ratio",
              "BCB considerably larger; weak dependence on r except at small r",
              f"CF {np.nanmin(c['max_deflection']):.3f}..{np.nanmax(c['max_deflection']):.3f},"
              f" BCB {np.nanmin(b['max_deflection']):.3f}..{np.nanmax(b['max_deflection']):.3f}"
              " (r >= 1.8: equal masses need r >= sqrt(3))",
              *verdict({"BCB larger at every r where CF is feasible": bool(np.all(
                  (b["max_deflection"] > c["max_deflection"])[np.isfinite(c["max_deflection"])]
              ))})),
        Entry("19", "CF insensitivity vs mode ratio",
              "mode 2 more robust than mode 1 for certain r",
              f"I2 > I1 on {len(better)} of {len(ratios)} ratios"
              + (f" (r = {better.min():.2f}..{better.max():.2f})" if len(better) else ""),
              *verdict({"I2 > I1 for some r, not all": 0 < len(better) < len(ratios)})),
    ]


FIGURES: tuple[Callable[[Context], Entry | list[Entry]], ...] = (
    fig5_switch_times, fig6_7_positions, distance_sweep, fig10_sensitivity, fig11_mode_errors,
    fuel_sweep, ratio_sweep)
