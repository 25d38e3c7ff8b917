"""The paper's crane experiments, Figs. 22-24, in simulation: the double pendulum (l1 = 3.8 m,
l2 = 2.3 m, 50 kg hook, 15 kg payload) behind an ideal rate-limited drive at 0.678 m/s^2, fed
the sampled velocity setpoints at 35 ms.

The fuel: the paper says U = 2 s, but its velocity limit 0.339 m/s and acceleration
0.678 m/s^2 allow only U = 2 V / alpha = 1 s (every command here peaks at alpha U / 2). With
U = 1 s the CF move takes 15.29 s and BCB 12.30 s, matching the paper's "BCB arrives about
3 s faster"; with U = 2 s the peak velocity would be 0.678 m/s. Physics wins: U = 2 V / alpha.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from cfstream.profiles.onoff import OnOffCommand
from cfstream.profiles.planner import MoveRequest, plan
from cfstream.sim.crane import CraneParams, crane_linear_model, crane_modes
from cfstream.sim.drive_model import DriveModel
from cfstream.sim.metrics import Sampler, evaluate
from cfstream.sim.paper.benchmark import Context, Entry, near, verdict
from cfstream.sim.plotting import plot_lines, plot_response
from cfstream.sim.simulate import PiecewiseInput, setpoint_input, simulate

VELOCITY_LIMIT, ACCEL, PERIOD = 0.339, 0.678, 0.035
FUEL = 2.0 * VELOCITY_LIMIT / ACCEL  # = 1 s (module docstring)
NOMINAL, LIGHT = CraneParams(), CraneParams(payload_mass=10.0)
DRIVE = DriveModel(accel_limit=ACCEL)
PROFILES = ("closed-form", "bang-coast-bang")
LABEL = {"closed-form": "CF", "bang-coast-bang": "BCB"}


def crane_command(profile: str, distance: float) -> OnOffCommand:
    """The command for the nominal crane's modes, exactly U = 2 V / alpha of fuel."""
    request = MoveRequest(distance, ACCEL, crane_modes(NOMINAL), fuel=FUEL)
    return plan(profile, request).command


def sampled_inputs(commands: Sequence[OnOffCommand], sampler: Sampler,
                   rule: str) -> PiecewiseInput:
    """The commands' setpoints at 35 ms through the drive model, one batch row each."""
    return setpoint_input([sampler(c, PERIOD, rule) for c in commands], PERIOD, DRIVE)


def fig22_hook_response(ctx: Context, sampler: Sampler, rule: str) -> Entry:
    model = crane_linear_model(NOMINAL)
    t = np.linspace(0.0, 30.0, 3000)
    rows, found = {}, {}
    for profile in PROFILES:
        c = crane_command(profile, 4.0)
        inputs = sampled_inputs([c], sampler, rule)
        r = simulate(model, inputs, t)
        rows[f"{LABEL[profile]}: hook offset (cm)"] = 100 * r.deflection[0]
        near_target = 100 * (r.observed[0] - 4.0)  # shown within 40 cm: the overshoot
        rows[f"{LABEL[profile]}: hook - target (cm)"] = np.where(
            np.abs(near_target) <= 40.0, near_target, np.nan)
        ev = evaluate(model, inputs, 4.0)
        found[profile] = (float(ev.duration[0]), float(ev.max_deflection[0]),
                          float(ev.residual_vibration[0]), float(np.max(r.observed[0]) - 4.0))
    order = sorted(rows, key=lambda label: "target" in label)  # offsets, then the overshoot
    plot_response(_png(ctx, "fig22_crane_hook_4m"), t, {k: rows[k] for k in order},
                  "Fig. 22: crane hook, 4 m at 0.339 m/s, 0.678 m/s², sampled at 35 ms")
    (cf_t, cf_max, cf_res, _), (b_t, b_max, b_res, b_over) = found.values()
    return Entry("22", "crane hook, 4 m move",
                 "CF vastly better; BCB arrives about 3 s sooner, overshoots and leaves "
                 "multimode residual swing",
                 f"arrival CF {cf_t:.2f} s, BCB {b_t:.2f} s ({cf_t - b_t:.2f} s sooner); max "
                 f"hook offset CF {100 * cf_max:.1f} cm, BCB {100 * b_max:.1f} cm; residual "
                 f"CF {1000 * cf_res:.3f} mm, BCB {100 * b_res:.1f} cm; BCB hook overshoots "
                 f"the target by {100 * b_over:.1f} cm",
                 *verdict({"BCB about 3 s sooner (within 0.5 s)": abs(cf_t - b_t - 3.0) <= 0.5,
                           "BCB overshoots the target (by more than 1 cm)": b_over > 0.01,
                           "BCB leaves residual swing (more than 10x CF's)":
                           b_res > 10 * cf_res}),
                 {"cf_duration": cf_t, "bcb_duration": b_t})


def fig23_payload_change(ctx: Context, sampler: Sampler, rule: str) -> Entry:
    distances = np.arange(2.0, 9.0)  # seven distances, 2..8 m (U = 1 s needs >= 1.18 m)
    models = {"15 kg": crane_linear_model(NOMINAL), "10 kg": crane_linear_model(LIGHT)}
    series, res = {}, {}
    for profile in PROFILES:
        inputs = sampled_inputs([crane_command(profile, d) for d in distances], sampler, rule)
        for payload, model in models.items():
            res[profile, payload] = evaluate(model, inputs, distances).residual_vibration
            series[f"{LABEL[profile]}, {payload}"] = 100 * res[profile, payload]
    plot_lines(_png(ctx, "fig23_crane_residual_10kg"), distances, series, "distance (m)",
               "residual hook swing (cm)", "Fig. 23: residual swing, designed for 15 kg",
               style="o-")
    rise_cf = np.mean(res["closed-form", "10 kg"] - res["closed-form", "15 kg"])
    rise_b = np.mean(res["bang-coast-bang", "10 kg"] - res["bang-coast-bang", "15 kg"])
    return Entry("23", "residual with a 10 kg payload (w1 +2 %, w2 -5.9 %)",
                 "CF: +0.3 cm on average, below 1.5 cm; BCB: +2.8 cm, 16.5 cm on average",
                 f"CF +{100 * rise_cf:.2f} cm on average, at most "
                 f"{100 * res['closed-form', '10 kg'].max():.2f} cm; BCB {100 * rise_b:+.2f} cm"
                 f", {100 * res['bang-coast-bang', '10 kg'].mean():.1f} cm on average "
                 "(undamped model; the paper measured a real, damped crane)",
                 *verdict({"CF rise about 0.3 cm (within 0.2 cm)": abs(rise_cf - 0.003) <= 0.002,
                           "CF below 1.5 cm": res["closed-form", "10 kg"].max() < 0.015,
                           "BCB rise about 2.8 cm (within 1 cm)": abs(rise_b - 0.028) <= 0.01,
                           "BCB about 16.5 cm on average (within 25 %)": near(
                               res["bang-coast-bang", "10 kg"].mean(), 0.165, 0.25)}),
                 {"cf_rise": float(rise_cf), "bcb_rise": float(rise_b)})


def fig24_max_deflection(ctx: Context, sampler: Sampler, rule: str) -> Entry:
    distances = np.linspace(1.5, 8.0, max(7, ctx.points // 4))
    model = crane_linear_model(NOMINAL)
    peaks = {}
    for profile in PROFILES:
        inputs = sampled_inputs([crane_command(profile, d) for d in distances], sampler, rule)
        peaks[profile] = evaluate(model, inputs, distances).max_deflection
    plot_lines(_png(ctx, "fig24_crane_max_deflection"), distances,
               {LABEL[p]: 100 * v for p, v in peaks.items()}, "distance (m)",
               "max hook offset while moving (cm)", "Fig. 24: crane max deflection vs distance")
    cf_peaks, b_peaks = peaks["closed-form"], peaks["bang-coast-bang"]
    return Entry("24", "crane max deflection vs distance",
                 "CF about 6 cm on average and nearly constant; BCB about 23 cm, 18 to 30 cm",
                 f"CF {100 * cf_peaks.mean():.1f} cm ({100 * cf_peaks.min():.1f}.."
                 f"{100 * cf_peaks.max():.1f}); BCB {100 * b_peaks.mean():.1f} cm "
                 f"({100 * b_peaks.min():.1f}..{100 * b_peaks.max():.1f})",
                 *verdict({"CF about 6 cm (within 1 cm)": abs(cf_peaks.mean() - 0.06) <= 0.01,
                           "CF nearly constant (within 10 %)":
                           float(np.ptp(cf_peaks)) <= 0.1 * float(cf_peaks.mean()),
                           "BCB about 23 cm (within 25 %)": near(b_peaks.mean(), 0.23, 0.25),
                           "BCB spans 18 to 30 cm (within 2 cm)": b_peaks.min() <= 0.20
                           and b_peaks.max() >= 0.28}),
                 {"cf_mean": float(cf_peaks.mean()), "bcb_mean": float(b_peaks.mean())})


def _png(ctx: Context, name: str) -> str:
    return f"{ctx.out}/{name}.png"


FIGURES: tuple[Callable[[Context, Sampler, str], Entry | list[Entry]], ...] = (
    fig22_hook_response, fig23_payload_change, fig24_max_deflection)
