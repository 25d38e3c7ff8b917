"""Draw the docs' figures: hook sway of the paper's 4 m crane move, closed-form vs
bang-coast-bang (README), and the same move stopped by the operator at 7 s, by the a_max
ramp vs the shaped stop (docs/cli.md).

Both jobs (examples/jobs/trolley-4m.yaml and trolley-4m-bcb.yaml) are planned against
config.yaml, sampled into the 35 ms setpoints `cfstream run` streams, and passed through the
config's plant drive model and the exact linear crane model: what `cfstream simulate` reports,
drawn over time and for a while after the move, where the residual sway shows.

    .venv/bin/python docs/figures/make_figures.py     # writes both .png files here

Needs the [plot] extra (matplotlib).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

import cfstream
from cfstream.drivers.plant import PlantDrive
from cfstream.profiles.sampler import setpoints
from cfstream.sim.crane import crane_linear_model
from cfstream.sim.plotting import pyplot
from cfstream.sim.simulate import setpoint_input, simulate
from cfstream.streamer.config import parse_config

ROOT = Path(__file__).resolve().parents[2]
OUT = Path(__file__).resolve().parent / "sway-closed-form-vs-bcb.png"
STOP_OUT = Path(__file__).resolve().parent / "stop-ramp-vs-shaped.png"
#: When the operator stops the move in the stop figure (s): at full speed, on the plateau.
STOP_AT = 7.0
JOBS = (("trolley-4m.yaml", "closed-form", "tab:blue"),
        ("trolley-4m-bcb.yaml", "bang-coast-bang", "tab:red"))
#: Drawn until this time (s): the slower move (15.3 s) and some seconds of what remains.
T_END = 25.0


def sway(job_file: str) -> dict:
    """The job's planned move through the config's plant: time, trolley velocity and hook
    sway (m) over T_END, and the figures `cfstream simulate` reports (the public API's:
    arrival, residual sway, max sway)."""
    config = cfstream.load_config(ROOT / "config.yaml")
    move = cfstream.load_job(ROOT / "examples" / "jobs" / job_file, config).moves[0]
    planned = cfstream.plan_move(move)
    figures = cfstream.simulate(planned, config=config)
    # The time series the API does not return: the same setpoints through the same plant.
    drive = {k: v for k, v in config.axes[move.axis].drive.items() if k != "kind"}
    stepper = PlantDrive.from_settings(drive, period=config.period, key="drive").stepper
    inputs = setpoint_input(setpoints(planned.command, config.period), config.period,
                            stepper.drive)
    t = np.linspace(0.0, T_END, 5001)
    response = simulate(crane_linear_model(stepper.params), inputs, t)
    return {"t": t, "velocity": response.velocity[0], "sway": response.deflection[0],
            "arrival": figures.duration, "residual": figures.residual_vibration,
            "max": figures.max_deflection}


def stopped_sway(kind: str) -> dict:
    """The paper's 4 m move stopped at STOP_AT by ``kind`` (config.yaml's ``stops.operator``
    set so), as `cfstream simulate --stop-at` stops it: time, velocity and hook sway."""
    tree = yaml.safe_load((ROOT / "config.yaml").read_text())
    tree["stops"] = {"operator": kind}
    config = parse_config(tree, "config.yaml")
    move = cfstream.load_job(ROOT / "examples" / "jobs" / "trolley-4m.yaml", config).moves[0]
    figures = cfstream.simulate(cfstream.plan_move(move), config=config, stop_at=STOP_AT)
    assert figures.stop is not None and figures.stop.kind == kind
    drive = {k: v for k, v in config.axes[move.axis].drive.items() if k != "kind"}
    stepper = PlantDrive.from_settings(drive, period=config.period, key="drive").stepper
    inputs = setpoint_input(figures.stop.setpoints, config.period, stepper.drive)
    t = np.linspace(0.0, T_END, 5001)
    response = simulate(crane_linear_model(stepper.params), inputs, t)
    return {"t": t, "velocity": response.velocity[0], "sway": response.deflection[0],
            "rest": figures.stop.at_rest * config.period,
            "residual": figures.residual_vibration}


def draw(out: Path, title: str, curves: list[tuple[dict, str, str, str, float]],
         xlabel: str, ylim: float, requested: float | None = None) -> None:
    """Trolley velocity over hook sway, one curve per (series, colour, label, legend entry,
    time marked dotted); ``requested`` marked dashed."""
    plt = pyplot()
    fig, (top, bottom) = plt.subplots(2, 1, sharex=True, figsize=(8.0, 6.0),
                                      gridspec_kw={"height_ratios": [1, 2]})
    for r, colour, label, legend, marked in curves:
        top.plot(r["t"], r["velocity"], color=colour, lw=1.2, label=label)
        bottom.plot(r["t"], r["sway"] * 100, color=colour, lw=1.2, label=legend)
        for ax in (top, bottom):
            ax.axvline(marked, color=colour, lw=0.8, ls=":")
    for ax in (top, bottom):
        if requested is not None:
            ax.axvline(requested, color="k", lw=0.8, ls="--")
        ax.grid(alpha=0.3)
        ax.set_xlim(0.0, T_END)
    top.set_ylabel("trolley velocity (m/s)")
    top.legend(loc="upper right", fontsize=8)
    bottom.set_ylabel("hook sway (cm)")
    bottom.set_xlabel(xlabel)
    bottom.set_ylim(-ylim, ylim)
    bottom.legend(loc="upper center", bbox_to_anchor=(0.5, -0.2), fontsize=8, frameon=False)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    print(out.relative_to(ROOT))


def main() -> None:
    curves = []
    for job_file, label, colour in JOBS:
        r = sway(job_file)
        residual = (f"{r['residual'] * 1e3:.4f} mm" if r["residual"] < 1e-3
                    else f"{r['residual'] * 100:.1f} cm")
        curves.append((r, colour, label, f"{label}: at rest at {r['arrival']:.1f} s, max sway "
                                         f"{r['max'] * 100:.1f} cm, residual {residual}",
                       r["arrival"]))
    draw(OUT, "The paper's crane, trolley moved 4 m: 35 ms setpoints, simulated plant", curves,
         "time (s)   (dotted: the trolley stops at 4 m)", 32)
    curves = []
    for kind, label, colour in (("ramp", "a_max ramp", "tab:red"),
                                ("shaped", "shaped stop", "tab:blue")):
        r = stopped_sway(kind)
        residual = (f"{r['residual'] * 1e3:.2f} mm" if r["residual"] < 1e-2
                    else f"{r['residual'] * 100:.1f} cm")
        curves.append((r, colour, label, f"{label}: at rest {r['rest'] - STOP_AT:.2f} s after "
                                         f"the request, residual sway {residual}", r["rest"]))
    draw(STOP_OUT, "The paper's 4 m move stopped at full speed: 35 ms setpoints, simulated "
         "plant", curves, f"time (s)   (dashed: the stop is asked for at {STOP_AT:g} s; "
         "dotted: the trolley is at rest)", 25, requested=STOP_AT)


if __name__ == "__main__":
    main()
