"""Simulate a move on a plant model: duration, max deflection, residual vibration, final error.

The crane (default) takes its geometry and drive model from the config's axis (the ``plant``
drive's settings) and, unless ``--continuous``, is driven by the streamer's sampled setpoints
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
from collections.abc import Mapping

import numpy as np
from cfstream.drivers.plant import PlantDrive
from cfstream.profiles.planner import Plan, plan
from cfstream.profiles.sampler import RULES, SAMPLER_RULE, setpoints
from cfstream.profiles.validate import positive
from cfstream.sim.crane import CraneParams, crane_linear_model
from cfstream.sim.drive_model import DriveModel
from cfstream.sim.metrics import evaluate, residual_vibration
from cfstream.sim.modal import ModalModel
from cfstream.sim.plotting import check_plot_format, plot_response
from cfstream.sim.simulate import PiecewiseInput, command_input, setpoint_input, simulate
from cfstream.sim.stepper import CraneStepper, step_setpoints
from cfstream.sim.three_mass import ThreeMassParams, three_mass_linear_model
from cfstream.streamer.cli.args import add_command_arguments, config_from_args, move_from_args
from cfstream.streamer.config import Config
from cfstream.streamer.durable import check_writable

from cfstream.errors import InputError, ModelError, PlanError

PLANTS = ("crane", "three-mass")
#: The paper's sampling time, used for the crane when no config gives a period.
PAPER_PERIOD = 0.035
#: At most this many setpoints are simulated (a 40 km crane move at 35 ms has 3.4e6 and
#: takes about 12 s); a tiny --period would otherwise exhaust memory.
MAX_SETPOINTS = 5_000_000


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
    parser.add_argument("--plant-modes", type=float, nargs=2, metavar="W",
                        help="three-mass: the true modes in rad/s (default: the design modes)")
    parser.add_argument("--nonlinear", action="store_true",
                        help="crane: the full nonlinear double pendulum (RK4) instead of the "
                             "exact linear model (the default unless the config's plant "
                             "drive says nonlinear: true)")
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")
    parser.add_argument("--plot", metavar="FILE.png",
                        help="also draw command, velocity, position and deflection")


def execute(args: argparse.Namespace) -> int:
    _refuse_other_plants_flags(args)
    if args.plot:
        check_writable(args.plot, "--plot")
        check_plot_format(args.plot, "--plot")
    move = move_from_args(args)
    config = config_from_args(args)
    result = plan(move.profile, move.request())
    nonlinear = False
    if args.plant == "crane":
        params, drive, period, nonlinear_plant = _crane(args, config, move.axis,
                                                        result.command.alpha)
        model = crane_linear_model(params)
        # The config's nonlinear plant applies where it can (sampled, no plot); there the
        # exact linear model answers instead ("model" says which): only the flag is refused.
        nonlinear = args.nonlinear or (nonlinear_plant and period is not None and not args.plot)
    else:
        model, drive, period = _three_mass(args, result), None, args.period
    if args.nonlinear and (period is None or args.plot):
        raise PlanError("--nonlinear", "is stepped through the sampled setpoints and has no "
                                       "plot: drop --continuous and --plot")
    continuous = command_input(result.command)
    if period is None:
        inputs, held = continuous, None
    else:
        drive = drive or DriveModel(accel_limit=result.command.alpha)
        held = setpoints(result.command, _sample_period(args, period, result), args.sampler)
        inputs = setpoint_input(held, period, drive)
    measures = (_nonlinear(params, drive, held, period, result) if nonlinear
                else _linear(model, inputs, result))
    summary = _summary(args, result, model, measures, continuous, period, drive)
    if args.plot:
        try:
            _plot(args.plot, args.plant, model, inputs, result, held, period)
        except OSError as exc:
            raise InputError("--plot", f"cannot write {exc.filename}: {exc.strerror}") from None
    print(json.dumps(summary, indent=2) if args.json else _table(summary))
    return 0


def _refuse_other_plants_flags(args: argparse.Namespace) -> None:
    """A flag of the other plant would be silently ignored: refuse it instead."""
    if args.plant == "crane" and args.plant_modes is not None:
        raise PlanError("--plant-modes", "is for the three-mass plant (--plant three-mass); "
                                         "the crane's modes follow from its geometry")
    if args.plant == "three-mass" and args.nonlinear:
        raise PlanError("--nonlinear", "only the crane has a nonlinear model")
    if args.plant == "three-mass" and args.payload_mass is not None:
        raise PlanError("--payload-mass", "is for the crane; the three-mass plant takes "
                                          "--plant-modes")


def _crane(args: argparse.Namespace, config: Config | None, axis: str,
           alpha: float) -> tuple[CraneParams, DriveModel, float | None, bool]:
    """The crane and drive model of the axis (the paper's without a config), the sampling
    period (None: continuous) and whether the config's plant is the nonlinear one."""
    params, drive = CraneParams(), DriveModel(accel_limit=alpha)
    period, nonlinear = PAPER_PERIOD, False
    if config is not None:
        period = config.period
        settings = config.axes[axis].drive
        plant_settings = _plant_settings(settings)
        if plant_settings is not None:
            key = f"{config.axes[axis].key}.drive"
            with config.naming_the_file():
                stepper = PlantDrive.from_settings(plant_settings, period=period,
                                                   key=key).stepper
            params, drive, nonlinear = stepper.params, stepper.drive, stepper.nonlinear
        else:
            drive = DriveModel(accel_limit=config.axes[axis].a_max)
    if args.payload_mass is not None:
        try:
            params = CraneParams(**{**params.__dict__, "payload_mass": args.payload_mass})
        except ModelError as exc:
            raise ModelError("--payload-mass", exc.reason) from None
    if args.continuous:
        period = None
    elif args.period is not None:
        period = args.period
    return params, drive, period, nonlinear


def _nonlinear(params: CraneParams, drive: DriveModel, held: np.ndarray, period: float,
               result: Plan) -> dict:
    """The summary's measures from the nonlinear crane, stepped through the setpoints."""
    move = step_setpoints(CraneStepper(params, drive, nonlinear=True), held, period)
    return {"model": "nonlinear", "duration": move.duration,
            "max_deflection": move.max_deflection, "residual_vibration": move.residual_sway,
            "final_position_error": move.position - result.command.distance}


def _plant_settings(settings: Mapping) -> Mapping | None:
    """The plant drive's settings of an axis: its drive section when ``kind: plant``, or the
    ``plant`` section of a drive emulating one; None for a real drive."""
    if settings.get("kind") == "plant":
        return {k: v for k, v in settings.items() if k != "kind"}
    nested = settings.get("plant")
    return nested if isinstance(nested, Mapping) else None


def _three_mass(args: argparse.Namespace, result: Plan) -> ModalModel:
    """The benchmark with equal unit masses and springs solved for the (true) modes."""
    modes = tuple(args.plant_modes) if args.plant_modes else result.modes
    if len(modes) != 2:
        raise PlanError("--modes", "the three-mass plant has two modes; give two "
                                   "(or --plant-modes W1 W2)")
    name = "--plant-modes" if args.plant_modes else "--modes"
    w1, w2 = sorted(positive(name, w) for w in modes)
    try:
        return three_mass_linear_model(ThreeMassParams.from_modes(w1, w2 / w1))
    except ModelError as exc:  # its keys (w1, r) are the model's, not the command line's
        raise ModelError(name, exc.reason) from None


def _sample_period(args: argparse.Namespace, period: float, result: Plan) -> float:
    """The sampling period, checked: positive, and few enough setpoints for the command."""
    name = "--period" if args.period is not None else "period"
    period = positive(name, period)
    count = result.command.duration / period + 1.0
    if count > MAX_SETPOINTS:
        raise PlanError(name, f"{period:g} s gives {count:.3g} setpoints for the "
                              f"{result.command.duration:.6g} s command; at most "
                              f"{MAX_SETPOINTS:g} are simulated (a period of at least "
                              f"{result.command.duration / (MAX_SETPOINTS - 1):.3g} s)")
    return period


def _linear(model: ModalModel, inputs: PiecewiseInput, result: Plan) -> dict:
    """The summary's measures from the exact linear model."""
    ev = evaluate(model, inputs, result.command.distance)
    return {"model": "linear", "duration": float(ev.duration[0]),
            "max_deflection": float(ev.max_deflection[0]),
            "residual_vibration": float(ev.residual_vibration[0]),
            "final_position_error": float(ev.final_position_error[0])}


def _summary(args: argparse.Namespace, result: Plan, model: ModalModel, measures: dict,
             continuous: PiecewiseInput, period: float | None,
             drive: DriveModel | None) -> dict:
    summary = {
        "plant": args.plant,
        "model": measures["model"],
        "profile": result.profile,
        "plant_modes": list(model.frequencies),
        "design_modes": list(result.modes),
        "command_duration": result.command.duration,
        **{key: measures[key] for key in ("duration", "max_deflection", "residual_vibration",
                                          "final_position_error")},
        "sampling": None,
    }
    if period is not None and drive is not None:
        summary["sampling"] = {"period": period, "rule": args.sampler,
                               "accel_limit": drive.accel_limit, "lag": drive.lag,
                               "dead_time": drive.dead_time}
        summary["residual_vibration_continuous"] = float(
            residual_vibration(model, continuous)[0])
    return summary


def _table(summary: dict) -> str:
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
    return "\n".join(lines)


def _plot(path: str, plant: str, model: ModalModel, inputs: PiecewiseInput, result: Plan,
          held: np.ndarray | None, period: float | None) -> None:
    end = float(inputs.end[0])
    t = np.linspace(0.0, end + 0.5 * (end + 1.0), 3000)
    r = simulate(model, inputs, t)
    steps = None if held is None else (np.arange(len(held)) * period, held)
    plot_response(path, t, {
        "accel (m/s²)": r.acceleration[0],
        "velocity (m/s)": r.velocity[0],
        "position (m)": r.position[0],
        "deflection (m)": r.deflection[0],
    }, f"{result.profile}: a {result.command.distance:g} move on the {plant}", setpoints=steps)
