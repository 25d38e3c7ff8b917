"""Plan a move: print the on-off command's switch times, multiples and residuals."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from cfstream.profiles.planner import Plan
from cfstream.profiles.uncertainty import nominal_residual, sway_residuals, worst_residual
from cfstream.streamer.cli.args import add_command_arguments, plan_and_config, steps_from_args
from cfstream.streamer.cli.stepwise import AxisStep, axis_steps, describe


def configure(parser: argparse.ArgumentParser) -> None:
    add_command_arguments(parser)
    parser.add_argument("--cable-length", type=float, metavar="M", dest="move_cable_length",
                        help="plan at this hoist cable length (the axis's crane modes follow)")
    parser.add_argument("--payload-mass", type=float, metavar="KG", dest="move_payload_mass",
                        help="plan for this payload (0: the empty hook, one mode)")
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")


def _factor_rows(p: Plan) -> list[str]:
    """One row per two-impulse factor: its name (m, n or k_j), mode, odd multiple, delay."""
    rows = ["", "factor  mode (rad/s)  multiple   delay (s)  cancels (rad/s)"]
    rows += [f"{f.name:<6}  {f.mode:12.6g}  {f.multiple:8d}  {f.delay:10.6f}  "
             f"{', '.join(f'{w:.6g}' for w in f.cancels)}" for f in p.factors]
    return rows


def _mode_rows(p: Plan) -> list[str]:
    """One row per design mode: residual V(w), 5 % insensitivity on the paper's scale and on
    the standard one (docs/shaping.md), robust: the paper's before/after."""
    plain = p.without_robust
    head = ("mode (rad/s)      V(w)  5% insens.  standard" +
            ("  without robust" if plain else ""))
    rows = ["", head + ("  damping" if p.damping_ratios else "")]
    before = plain.insensitivities if plain else (None,) * len(p.modes)
    damping = p.damping_ratios or (None,) * len(p.modes)
    for w, v, width, std, was, z in zip(p.modes, p.residuals, p.insensitivities,
                                        p.standard_insensitivities, before, damping,
                                        strict=True):
        mark = "  (robust)" if w in p.robust_modes else ""
        row = f"{w:12.6g}  {v:8.1e}  {width:10.4f}  {std:8.4f}"
        row += (f"  {was:14.4f}" if was is not None else "") + (f"  {z:7.4f}" if z is not None
                                                                 else "")
        rows.append(row + mark)
    return rows


#: Frequency errors of the residual table (every mode off by the same fraction).
FREQUENCY_ERRORS = (-0.2, -0.1, -0.05, 0.0, 0.05, 0.1, 0.2)


def _uncertainty_rows(p: Plan) -> list[str]:
    """The worst and nominal residual sway over the uncertainty, the residual against a
    frequency error of the nominal plant's modes, and auto's candidates."""
    unc = p.uncertainty
    if unc is None:
        return []
    nominal_w, gains = unc.nominal
    tolerance = "-" if unc.tolerance is None else f"{unc.tolerance * 100:.3g} cm"
    rows = ["", f"uncertainty    {unc.label}",
            f"residual       nominal {nominal_residual(p.command, unc) * 100:.3g} cm, worst "
            f"{worst_residual(p.command, unc) * 100:.3g} cm (tolerance {tolerance})",
            "", "freq. error   residual (cm)"]
    for error in FREQUENCY_ERRORS:
        sway = sway_residuals(p.command, (nominal_w * (1.0 + error), gains))[0]
        rows.append(f"{error:+10.0%}   {sway * 100:12.4f}")
    if p.candidates:
        rows += ["", "candidate     duration (s)  worst (cm)  peak sway (cm)"]
        for c in p.candidates:
            if c.duration is None or c.worst_residual is None or c.peak_sway is None:
                rows.append(f"{c.profile:<12}  refused: {c.refused}")
                continue
            mark = "  <- chosen" if c.profile == p.profile else ""
            rows.append(f"{c.profile:<12}  {c.duration:12.4f}  {c.worst_residual * 100:10.4f}"
                        f"  {c.peak_sway * 100:14.4f}{mark}")
    return rows


def format_plan(p: Plan) -> str:
    """A readable table of the plan: the command's figures, its factors (odd multiples),
    residual and insensitivity per design mode, and the switch times."""
    c = p.command
    lines = [
        f"profile        {p.profile}",
        f"modes (rad/s)  {', '.join(f'{w:.6g}' for w in p.modes) or '-'}",
        f"fuel           {c.fuel:.6g} s ({p.policy})",
        f"accel          {c.alpha:.6g} m/s^2",
        f"distance       {c.distance:.6g} m",
        f"duration       {c.duration:.6g} s",
        f"peak velocity  {c.peak_velocity:.6g} m/s",
    ]
    if p.without_robust is not None:
        lines.append(f"  without robust modes: duration {p.without_robust.command.duration:.6g} s")
    if p.factors:
        lines += _factor_rows(p)
    if p.modes:
        lines += _mode_rows(p)
    lines += _uncertainty_rows(p)
    lines += ["", "   i   t_i (s)      level"]
    lines += [f"{i + 1:4d}   {t:10.6f}   {_level(lv)}"
              for i, (t, lv) in enumerate(zip(c.switch_times, c.levels, strict=True))]
    lines += [f"note: {note}" for note in p.notes]
    if p.damping_ratios and p.shaper is None:  # a shaper's impulses take the damping
        lines.append(f"note: the modes' damping leaves V = "
                     f"{', '.join(f'{v:.3g}' for v in p.residuals)} (equal on-off pulses "
                     "cannot cancel a damped mode; delays placed at the damped frequencies)")
    return "\n".join(lines)


def _level(level: float) -> str:
    """An on-off level as +1 / -1 / 0 (as always); a shaped one as a signed fraction."""
    if not level:
        return " 0"
    return f"{level:+d}" if float(level).is_integer() and isinstance(level, int) else (
        f"{level:+.6f}")


def execute(args: argparse.Namespace) -> int:
    stepwise = steps_from_args(args)
    if stepwise is not None:
        steps_config, job, axis = stepwise
        steps = axis_steps(job, steps_config, axis)
        print(json.dumps({"axis": axis, "steps": [_step_summary(s) for s in steps]}, indent=2)
              if args.json else "\n\n".join(_step_table(s, axis) for s in steps))
        return 0
    move, result, config = plan_and_config(args)
    if config is not None and (warning := config.axes[move.axis].mismatch(
            result.modes, move.cable_length, move.payload_mass)) is not None:
        print(f"cfstream plan: warning: {warning}", file=sys.stderr)
    print(json.dumps(result.summary(), indent=2) if args.json else format_plan(result))
    return 0


def _step_summary(step: AxisStep) -> dict[str, Any]:
    """One step of a job of steps in ``plan --json``: where the axis starts and is to end,
    and the plan's summary (none while the axis rests)."""
    entry: dict[str, Any] = {"step": step.index + 1, "key": step.step.key, "kind": step.kind,
                             "start": step.start, "target": step.target}
    if step.step.dwell is not None:
        entry["dwell"] = step.step.dwell
    return {**entry, "plan": None if step.plan is None else step.plan.summary()}


def _step_table(step: AxisStep, axis: str) -> str:
    """One step of a job of steps as ``plan`` prints it."""
    head = describe(step, axis)
    return head if step.plan is None else f"{head}\n{format_plan(step.plan)}"
