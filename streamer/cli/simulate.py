"""Simulate a move on a plant model: duration, max deflection, residual vibration, final error.

The crane (default) takes its geometry and drive model from the config's axis (the ``plant``
drive's settings, carrying the axis's crane unless they name their own; a job's cable_length and
payload_mass re-hang it, ``--cable-length`` and ``--payload-mass`` simulate other values than
planned for) and, unless ``--continuous``, is driven by the streamer's sampled setpoints
at the config period (35 ms without a config) through the drive model; the residual of the
continuous command is reported beside it. The three-mass benchmark is driven by the on-off
force directly (``--period`` to sample it instead); its springs are solved for the modes.

``--nonlinear`` (or ``nonlinear: true`` in the config's plant drive) drives the full nonlinear
double pendulum instead, period by period as the plant drive does (sim.stepper.step_setpoints;
RK4, no closed form): duration to period resolution, deflection sampled four times a period,
residual sway from the final state's modal content. The config's ``nonlinear: true`` has no
say under ``--continuous`` or ``--plot`` (no stepping, no plot of it): the exact linear model
answers there, and ``model`` in the output says which one did.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from cfstream.errors import PlanError
from cfstream.profiles.sampler import RULES, SAMPLER_RULE
from cfstream.streamer.cli.args import (
    add_command_arguments,
    add_stop_at,
    plan_and_config,
    steps_from_args,
)
from cfstream.streamer.cli.stepwise import axis_steps
from cfstream.streamer.config import Config
from cfstream.streamer.jobs import Job
from cfstream.streamer.simulation import PLANTS, simulate_plan, simulate_steps

#: How the simulation's errors name its parameters: by this command's flags.
FLAGS = {parameter: "--" + parameter.replace("_", "-")
         for parameter in ("plant", "period", "continuous", "sampler", "payload_mass",
                           "cable_length", "plant_modes", "nonlinear", "plot", "modes",
                           "axis", "stop_at")}
#: The exit code of a simulated move stopped by --stop-at (as ``cfstream run``'s cancelled).
EXIT_CANCELLED = 130


def configure(parser: argparse.ArgumentParser) -> None:
    add_command_arguments(parser)
    parser.add_argument("--plant", choices=PLANTS, default="crane",
                        help="plant model (default: crane)")
    sampling = parser.add_mutually_exclusive_group()
    sampling.add_argument("--period", type=float, metavar="TS",
                          help="sample the command at TS s through the drive model "
                               "(crane default: the config period)")
    sampling.add_argument("--continuous", action="store_true",
                          help="apply the command's acceleration directly (no sampling)")
    parser.add_argument("--sampler", choices=RULES, default=SAMPLER_RULE,
                        help=f"sampling rule (default: the streamer's, {SAMPLER_RULE})")
    parser.add_argument("--payload-mass", type=float, metavar="KG",
                        help="crane: the true payload mass (robustness: plan for the "
                             "configured one, simulate this one)")
    parser.add_argument("--cable-length", type=float, metavar="M",
                        help="crane: the true cable length (plan for the job's, simulate "
                             "this one)")
    parser.add_argument("--plant-modes", type=float, nargs=2, metavar="W",
                        help="three-mass: the true modes in rad/s (default: the design modes)")
    parser.add_argument("--nonlinear", action="store_true",
                        help="crane: the full nonlinear double pendulum (RK4) instead of the "
                             "exact linear model (the default unless the config's plant "
                             "drive says nonlinear: true)")
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")
    parser.add_argument("--plot", metavar="FILE.png",
                        help="also draw command, velocity, position and deflection")
    add_stop_at(parser)


def execute(args: argparse.Namespace) -> int:
    stepwise = steps_from_args(args)
    if stepwise is not None:
        return _simulate_steps(args, *stepwise)
    move, planned, config = plan_and_config(args)
    result = simulate_plan(
        planned, plant=args.plant, config=config,
        axis=move.axis, period=args.period, continuous=args.continuous,
        sampler=args.sampler, payload_mass=_given(args.payload_mass, move.payload_mass),
        cable_length=_given(args.cable_length, move.cable_length),
        plant_modes=args.plant_modes, nonlinear=args.nonlinear, plot=args.plot,
        stop_at=args.stop_at, names=FLAGS)
    if (warning := result.mismatch()) is not None:
        print(f"cfstream simulate: warning: {warning}", file=sys.stderr)
    summary = result.summary()
    print(json.dumps(summary, indent=2) if args.json else _table(summary))
    return EXIT_CANCELLED if result.stop is not None else 0


def _given(flag: float | None, job: float | None) -> float | None:
    """The plant's hoist value: the flag's (the truth to simulate), else the job's."""
    return job if flag is None else flag


#: What a job of steps is not simulated with: it runs on the crane, sampled as ``run`` samples.
_NOT_FOR_STEPS = (("plant", "crane"), ("period", None), ("continuous", False),
                  ("sampler", SAMPLER_RULE), ("plant_modes", None), ("plot", None),
                  ("cable_length", None))


def _simulate_steps(args: argparse.Namespace, config: Config, job: Job, axis: str) -> int:
    """``simulate`` of a job of steps: the axis's crane stepped through every step, its
    position and sway carried from one to the next."""
    for parameter, default in _NOT_FOR_STEPS:
        if getattr(args, parameter) != default:
            raise PlanError(FLAGS[parameter], "a job of steps is simulated on the crane, "
                                              "sampled at the config's period as run streams it")
    result = simulate_steps([s.setpoints_for(axis) for s in axis_steps(job, config, axis)],
                            config=config, axis=axis, payload_mass=args.payload_mass,
                            nonlinear=args.nonlinear, stop_at=args.stop_at, names=FLAGS)
    summary = result.summary()
    print(json.dumps(summary, indent=2) if args.json else _steps_table(summary))
    return EXIT_CANCELLED if result.stop is not None else 0


def _steps_table(summary: dict[str, Any]) -> str:
    """A job of steps' simulation as ``cfstream simulate`` prints it."""
    lines = [f"plant                 crane, {summary['model']} "
             f"(modes {', '.join(f'{w:.5g}' for w in summary['plant_modes'])} rad/s), "
             f"axis {summary['axis']}, sampled {summary['period'] * 1e3:g} ms"]
    for s in summary["steps"]:
        if s.get("status") == "not-run":
            lines.append(f"step {s['step']:<3} {s['key']:<10} {s['kind']:<6} not run")
            continue
        lines.append(f"step {s['step']:<3} {s['key']:<10} {s['kind']:<6} at "
                     f"{s['position']:9.4f} m  {s['duration']:8.3f} s  max deflection "
                     f"{s['max_deflection'] * 1e3:8.3f} mm  residual "
                     f"{s['residual_vibration'] * 1e3:.4f} mm")
    lines += [f"duration              {summary['duration']:.4f} s",
              f"max deflection        {summary['max_deflection'] * 1e3:.3f} mm",
              f"residual vibration    {summary['residual_vibration'] * 1e3:.4f} mm",
              f"final position error  {summary['final_position_error'] * 1e3:.4f} mm"]
    return "\n".join(lines + _stop_line(summary))


def _table(summary: dict[str, Any]) -> str:
    """The summary as the table ``cfstream simulate`` prints."""
    lines = [
        f"plant                 {summary['plant']}, {summary['model']} "
        f"(modes {', '.join(f'{w:.5g}' for w in summary['plant_modes'])} rad/s)",
        f"profile               {summary['profile']}",
        f"duration              {summary['duration']:.4f} s "
        f"(command {summary['command_duration']:.4f} s)",
        f"max deflection        {summary['max_deflection'] * 1e3:.3f} mm",
        f"residual vibration    {summary['residual_vibration'] * 1e3:.4f} mm",
        f"final position error  {summary['final_position_error'] * 1e3:.4f} mm",
    ]
    if summary["sampling"]:
        s = summary["sampling"]
        lines.append(f"sampling              {s['period'] * 1e3:g} ms, rule {s['rule']}, drive "
                     f"accel {s['accel_limit']:g}, lag {s['lag']:g} s, dead {s['dead_time']:g} s")
        lines.append(f"residual, continuous  "
                     f"{summary['residual_vibration_continuous'] * 1e3:.4f} mm")
    return "\n".join(lines + _stop_line(summary))


def _stop_line(summary: dict[str, Any]) -> list[str]:
    """The stop of a stopped simulation (``--stop-at``), as a table's last line; [] without."""
    if "stop" not in summary:
        return []
    stop = summary["stop"]
    step = f" in step {stop['step']}" if "step" in stop else ""
    return [f"stop                  {stop['kind']}{step}, asked at {stop['requested_at']:.3f} "
            f"s, at rest {stop['at_rest_at']:.3f} s"
            + (f" ({stop['reason']})" if stop["reason"] else "")]
