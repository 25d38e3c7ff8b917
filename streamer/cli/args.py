"""The arguments that describe a move, shared by plan, simulate and run, and the move, job
and config they name (a JOB file, the config's axis, or the flags alone)."""

from __future__ import annotations

import argparse
import dataclasses
import math
from typing import Any

from pydantic_core import PydanticCustomError

from cfstream.bounds import ACCEL, FUEL, LENGTH, MODE, PAYLOAD, POSITION, SPEED, SWAY
from cfstream.errors import ConfigError, PlanError
from cfstream.profiles.planner import POLICIES, PROFILES, Plan, plan
from cfstream.profiles.validate import nonzero, positive, sorted_modes, within
from cfstream.streamer.config import DEFAULT_CONFIG, Config, check_below_nyquist, load_config
from cfstream.streamer.jobs import (
    DEFAULT_PROFILE,
    Job,
    Move,
    damping_for,
    hoist_problem,
    load_job,
)
from cfstream.streamer.loop.runner import AT_TARGET, prepare
from cfstream.streamer.uncertainty import UncertaintySection, build_uncertainty
from cfstream.yamlfile import join


def add_command_arguments(parser: argparse.ArgumentParser, *, job_required: bool = False) -> None:
    """The arguments that describe a move; shared by plan, simulate and run.

    A JOB file (validated against the config) supplies the move; flags override its values.
    Without a JOB or --config the flags alone describe the move (plan and simulate; ``run``
    passes ``job_required``: it moves the drives a job's config names).
    """
    parser.add_argument("job", nargs=None if job_required else "?", metavar="JOB.yaml",
                        help="move job file; the flags below override its values")
    parser.add_argument("--config", metavar="FILE",
                        help=f"configuration (default: ./{DEFAULT_CONFIG}"
                             + (")" if job_required else " when a JOB is given)"))
    parser.add_argument("--axis", metavar="NAME",
                        help="the job's axis the flags apply to (needed when it moves several)"
                        if job_required else "the axis the flags apply to (a job moving "
                                             "several axes, or the config's axis without a job)")
    parser.add_argument("--modes", type=float, nargs="+", metavar="W",
                        help="design mode frequencies in rad/s")
    fuel = parser.add_mutually_exclusive_group()
    fuel.add_argument("--fuel", type=float, metavar="U", help="on-time in s (default: exact)")
    fuel.add_argument("--velocity-limit", type=float, metavar="V",
                      help="velocity cap in m/s, U <= 2V/accel (default: budget)")
    parser.add_argument("--accel", type=float, metavar="A", help="acceleration level, m/s^2")
    parser.add_argument("--distance", type=float, metavar="D", help="move distance, m")
    parser.add_argument("--profile", choices=sorted(PROFILES),
                        help=f"command profile (default: the job's, else {DEFAULT_PROFILE})")
    parser.add_argument("--fuel-policy", choices=POLICIES,
                        help="exact: use U; budget: fastest with U' <= U")
    parser.add_argument("--robust", type=float, nargs="+", metavar="W", default=(),
                        help="design modes (rad/s, among --modes) to make robust: the robust "
                             "design over the uncertainty")
    parser.add_argument("--damping", type=float, nargs="+", metavar="Z",
                        help="design damping ratio: one for every mode, or one per mode "
                             "(default: the axis's damping)")
    parser.add_argument("--modes-percent", type=float, metavar="P",
                        help="uncertainty: every design mode off by up to P %% (instead of the "
                             "job's or axis's uncertainty)")
    parser.add_argument("--residual-tolerance", type=float, metavar="M",
                        help="worst residual sway (m) allowed over the uncertainty "
                             "(profile auto, robust)")


def add_stop_at(parser: argparse.ArgumentParser) -> None:
    """``--stop-at SECONDS``: the operator's stop, asked for that long after the start
    (run and simulate)."""
    parser.add_argument("--stop-at", type=float, metavar="SECONDS",
                        help="stop the move that long after its start, as Ctrl-C would "
                             "(the config's stops.operator: shaped by default); exit 130")


def config_from_args(args: argparse.Namespace) -> Config | None:
    """The configuration named by --config (./config.yaml when a JOB is given), else None."""
    path = args.config or (DEFAULT_CONFIG if args.job else None)
    return load_config(path) if path else None


def job_from_args(args: argparse.Namespace) -> tuple[Config, Job]:
    """The config and the JOB with the flags applied to its selected move (for ``run``, whose
    parser requires the JOB)."""
    config = config_from_args(args)
    assert config is not None  # a JOB always brings a config
    job = load_job(args.job, config)
    if args.axis is None and not _overrides(args):
        return config, job
    if job.steps:
        _refuse_overrides(args)
        return config, job
    chosen = _select(job, args.axis)  # an --axis the job does not move is refused
    moves = tuple(_apply(move, args, config) if move is chosen else move for move in job.moves)
    return config, dataclasses.replace(job, moves=moves)


def steps_from_args(args: argparse.Namespace) -> tuple[Config, Job, str] | None:
    """The config, the JOB and the axis to show when the JOB is a job of steps (plan and
    simulate show one axis at a time, as for a job of several axes); None for any other.

    A flag that changes a move is refused: it would not say which step's move it changes."""
    config = config_from_args(args)
    if config is None or not args.job:
        return None
    job = load_job(args.job, config)
    if not job.steps:
        return None
    _refuse_overrides(args)
    if args.axis is not None and args.axis not in job.axes:
        raise ConfigError("--axis", f"the job does not move {args.axis!r}; it moves "
                                    f"{', '.join(job.axes)}")
    if args.axis is None and len(job.axes) > 1:
        raise ConfigError("--axis", f"the job moves {len(job.axes)} axes "
                                    f"({', '.join(job.axes)}); name one")
    return config, job, args.axis or job.axes[0]


def move_from_args(args: argparse.Namespace) -> Move:
    """The one move that plan and simulate work on: :func:`move_and_config`'s move."""
    return move_and_config(args)[0]


def move_and_config(args: argparse.Namespace) -> tuple[Move, Config | None]:
    """The one move that plan and simulate work on (job, else config axis, else flags
    alone), re-hung at ``--cable-length``/``--payload-mass`` where plan gives them, and the
    config it came from (None: the flags alone).

    Flags override the job's values, the job the axis defaults. A job's ``target`` is taken
    as a distance from 0 here (the axis is assumed at 0; ``run`` reads the drive's position).
    """
    config = config_from_args(args)
    hoist = {k: getattr(args, f"move_{k}", None) for k in ("cable_length", "payload_mass")}
    if config is None:
        for name, value in hoist.items():
            if value is not None:
                raise ConfigError(f"--{name.replace('_', '-')}",
                                  "moves the modes of a configured crane: give a JOB or "
                                  "--config whose axis has {crane: ...} modes")
        if args.axis is not None:
            raise ConfigError("--axis", "names an axis of a JOB or --config; without them the "
                                        "flags alone describe the move")
        return _apply(_move_from_flags(args), args, None), None
    return _hung(_configured_move(args, config), config, **hoist), config


def plan_and_config(args: argparse.Namespace) -> tuple[Move, Plan, Config | None]:
    """:func:`move_and_config`'s move, its plan and config. A JOB's move is planned and
    checked as ``run`` plans and checks the job (:func:`cfstream.streamer.loop.runner.prepare`:
    every axis's setpoints within its v_max and a_max, PlanError naming the limit), so that
    plan and simulate never accept a job that run refuses, and refuse it with run's line."""
    move, config = move_and_config(args)
    if config is None or not args.job:
        return move, plan(move.profile, move.request()), config
    job = load_job(args.job, config)
    moves = tuple(move if m.axis == move.axis else m for m in job.moves)
    prepared = prepare(dataclasses.replace(job, moves=moves), config)
    found = next(a.plan for a in prepared.axes if a.name == move.axis)
    assert found is not None  # a target move at 0 m was refused by move_and_config
    return move, found, config


def _configured_move(args: argparse.Namespace, config: Config) -> Move:
    """The move of the JOB, else of the config's axis, with the flags applied."""
    if args.job:
        move = _apply(_select(load_job(args.job, config), args.axis), args, config)
        if move.target is not None and abs(move.target) <= AT_TARGET:
            raise PlanError(join(move.key, "target"),
                            f"{move.target:g} m: plan and simulate start a target move at 0 m, "
                            "so this one has nothing to move (run starts it from where the "
                            "drive is)")
        return move
    name = args.axis or next(iter(config.axes))
    if name not in config.axes:
        raise ConfigError("--axis", f"unknown axis {name!r}; configured: {', '.join(config.axes)}")
    if args.axis is None and len(config.axes) > 1:
        raise ConfigError("--axis", f"the config has {len(config.axes)} axes; name one")
    if args.distance is None:
        raise PlanError("--distance", "is required")
    axis = config.axes[name]
    base = Move(axis=name, profile=DEFAULT_PROFILE, accel=axis.a_max, modes=axis.modes,
                distance=args.distance, velocity_limit=axis.v_max, damping=axis.damping,
                uncertainty=axis.uncertainty, uncertainty_section=axis.uncertainty_section)
    return _apply(base, args, config)


def _hung(move: Move, config: Config, cable_length: float | None,
          payload_mass: float | None) -> Move:
    """``move`` with the hoist at these values (None: the move's own), its modes those of the
    axis's crane hung so; refused, naming the flag, as a job's values are."""
    if cable_length is None and payload_mass is None:
        return move
    axis = config.axes[move.axis]
    given = "--cable-length" if cable_length is not None else "--payload-mass"
    if axis.crane is None:
        raise ConfigError(given, f"moves the modes of a crane, but axis {axis.name!r} gives "
                                 "its modes as frequencies: give them as {crane: ...}")
    if cable_length is not None:
        within("--cable-length", cable_length, LENGTH)
    if payload_mass is not None:
        within("--payload-mass", payload_mass, PAYLOAD)
    cable_length = move.cable_length if cable_length is None else cable_length
    payload_mass = move.payload_mass if payload_mass is None else payload_mass
    if (problem := hoist_problem(axis, cable_length, payload_mass)) is not None:
        raise PlanError(f"--{problem[1].replace('_', '-')}", problem[0])
    modes = axis.crane_modes(cable_length, payload_mass)
    check_below_nyquist(modes, given, "command line", config.period)
    uncertainty = move.uncertainty
    if uncertainty is not None and move.uncertainty_section is not None:
        # the plants were around the crane before the flags re-hung it
        try:
            uncertainty = build_uncertainty(move.uncertainty_section,
                                            axis.crane_params(cable_length, payload_mass),
                                            modes, (axis.residual_tolerance
                                                    if uncertainty.tolerance is None
                                                    else uncertainty.tolerance), config.period)
        except PydanticCustomError as exc:  # a non-physical or above-Nyquist plant
            raise PlanError(given, str(exc)) from None
    return dataclasses.replace(move, cable_length=cable_length, payload_mass=payload_mass,
                               modes=modes, damping=damping_for(axis.damping, modes),
                               uncertainty=uncertainty)


def _move_from_flags(args: argparse.Namespace) -> Move:
    for name in ("distance", "accel", "modes"):
        if getattr(args, name) is None and not (name == "modes"
                                                and args.profile == "bang-coast-bang"):
            raise PlanError(f"--{name}", "is required")
    if args.fuel is None and args.velocity_limit is None:
        raise PlanError("--fuel", "give --fuel U or --velocity-limit V")
    return Move(axis="", profile=DEFAULT_PROFILE, accel=args.accel, modes=(),
                distance=args.distance)


def _select(job: Job, axis: str | None) -> Move:
    if axis is not None:
        try:
            return job.move_for(axis)
        except KeyError:
            raise ConfigError("--axis", f"the job does not move {axis!r}; it moves "
                                        f"{', '.join(m.axis for m in job.moves)}") from None
    if len(job.moves) > 1:
        raise ConfigError("--axis", f"the job moves {len(job.moves)} axes "
                                    f"({', '.join(m.axis for m in job.moves)}); name one")
    return job.moves[0]


_OVERRIDE_FLAGS = ("distance", "accel", "modes", "fuel", "velocity_limit", "fuel_policy",
                   "robust", "profile", "damping", "modes_percent", "residual_tolerance")


def _overrides(args: argparse.Namespace) -> bool:
    return any(getattr(args, name) not in (None, ()) for name in _OVERRIDE_FLAGS)


def _refuse_overrides(args: argparse.Namespace) -> None:
    """Refuse a flag that changes a move, for a job of steps: which step's would it be?"""
    for name in _OVERRIDE_FLAGS:
        if getattr(args, name) not in (None, ()):
            raise ConfigError("--" + name.replace("_", "-"),
                              "changes one move; a job of steps is changed in its file")


def _check_flag_values(args: argparse.Namespace) -> None:
    """Refuse a bad number given on the command line naming its flag (the planner would name
    its own parameter, ``fuel`` for ``--fuel``, and a job's key path for a job's value)."""
    if args.distance is not None:
        within("--distance", nonzero("--distance", args.distance), POSITION)
    for flag, bounds in (("fuel", FUEL), ("velocity_limit", SPEED), ("accel", ACCEL)):
        if getattr(args, flag) is not None:
            option = f"--{flag.replace('_', '-')}"
            within(option, positive(option, getattr(args, flag)), bounds)
    if args.modes:
        for w in args.modes:
            within("--modes", positive("--modes", w), MODE)
        sorted_modes(args.modes, "--modes")
    for w in args.robust or ():  # must be among the design modes, so within their range
        positive("--robust", w)
    for z in args.damping or ():
        if not (math.isfinite(z) and 0.0 <= z < 1.0):
            raise PlanError("--damping", f"must be in [0, 1), got {z:g}")


def _apply(move: Move, args: argparse.Namespace, config: Config | None) -> Move:
    """``move`` with every value given on the command line replaced. With a ``config``, modes
    given as flags must lie below its stream's Nyquist frequency, as a job's must."""
    _check_flag_values(args)
    if config is not None:  # robust modes must be design modes, so these cover them too
        check_below_nyquist(args.modes or (), "--modes", "command line", config.period)
    changes: dict[str, Any] = {}
    if args.distance is not None:
        changes.update(distance=args.distance, target=None)
    if args.fuel is not None:
        changes.update(fuel=args.fuel, velocity_limit=None)
    if args.velocity_limit is not None:
        changes.update(velocity_limit=args.velocity_limit, fuel=None)
    for flag, field_name in (("accel", "accel"), ("fuel_policy", "policy"),
                             ("profile", "profile")):
        if getattr(args, flag) is not None:
            changes[field_name] = getattr(args, flag)
    if args.modes:
        changes["modes"] = tuple(args.modes)
    modes = changes.get("modes", move.modes)
    if args.damping:
        if len(args.damping) not in (1, len(modes)):
            raise PlanError("--damping", f"give one ratio, or one per mode ({len(modes)}), "
                                         f"got {len(args.damping)}")
        changes["damping"] = damping_for(tuple(args.damping), modes)
    elif args.modes:
        changes["damping"] = damping_for(move.damping, modes)
    if args.robust:
        changes["robust_modes"] = tuple(args.robust)
    moved = dataclasses.replace(move, **changes)
    uncertainty, section = _uncertainty(moved, args, config)
    return dataclasses.replace(moved, uncertainty=uncertainty, uncertainty_section=section)


def _uncertainty(move: Move, args: argparse.Namespace, config: Config | None) -> Any:
    """The move's uncertainty with --modes-percent and --residual-tolerance applied, and the
    section it is built from."""
    if args.modes_percent is None and args.residual_tolerance is None:
        return move.uncertainty, move.uncertainty_section
    axis = config.axes.get(move.axis) if config is not None else None
    tolerance = args.residual_tolerance
    if tolerance is None:
        tolerance = move.uncertainty.tolerance if move.uncertainty is not None else (
            axis.residual_tolerance if axis is not None else None)
    else:
        within("--residual-tolerance", tolerance, SWAY)
    if args.modes_percent is None:
        if move.uncertainty is None:
            raise PlanError("--residual-tolerance", "needs an uncertainty (--modes-percent, "
                                                    "or the job's or axis's uncertainty)")
        return (dataclasses.replace(move.uncertainty, tolerance=tolerance),
                move.uncertainty_section)
    if not 0.0 < args.modes_percent < 100.0:
        raise PlanError("--modes-percent", f"must be in (0, 100), got {args.modes_percent!r}")
    if not move.modes:
        raise PlanError("--modes", "an uncertainty of the modes needs modes")
    crane = (axis.crane_params(move.cable_length, move.payload_mass)
             if axis is not None and not args.modes else None)
    section = UncertaintySection(modes_percent=args.modes_percent)
    try:
        return build_uncertainty(section, crane, move.modes, tolerance,
                                 config.period if config else 1e-9), section
    except PydanticCustomError as exc:  # a mode of the range above Nyquist
        raise PlanError("--modes-percent", str(exc)) from None
