"""Plan a move: print the on-off command's switch times, multiples and residuals."""

from __future__ import annotations

import argparse
import json

from profiles.planner import POLICIES, PROFILES, MoveRequest, Plan, plan


def add_command_arguments(parser: argparse.ArgumentParser) -> None:
    """The flags that describe a command; shared by plan, simulate and run."""
    parser.add_argument("--modes", type=float, nargs="+", metavar="W",
                        help="design mode frequencies in rad/s")
    fuel = parser.add_mutually_exclusive_group()
    fuel.add_argument("--fuel", type=float, metavar="U", help="on-time in s (default: exact)")
    fuel.add_argument("--velocity-limit", type=float, metavar="V",
                      help="velocity cap in m/s, U <= 2V/accel (default: budget)")
    parser.add_argument("--accel", type=float, metavar="A", help="acceleration level, m/s^2")
    parser.add_argument("--distance", type=float, metavar="D", help="move distance, m")
    parser.add_argument("--profile", default="closed-form", choices=sorted(PROFILES),
                        help="command profile (default: closed-form)")
    parser.add_argument("--fuel-policy", choices=POLICIES,
                        help="exact: use U; budget: fastest with U' <= U")
    parser.add_argument("--robust", type=float, nargs="+", metavar="W", default=(),
                        help="design modes (rad/s, among --modes) to make robust (ZVD-like)")


def configure(parser: argparse.ArgumentParser) -> None:
    add_command_arguments(parser)
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")


def request_from_args(args: argparse.Namespace) -> MoveRequest:
    """A MoveRequest from command-line flags alone."""
    from profiles.errors import PlanError

    for name in ("distance", "accel", "modes"):
        if getattr(args, name) is None and not (name == "modes"
                                                and args.profile == "bang-coast-bang"):
            raise PlanError(f"--{name}", "is required")
    if args.fuel is None and args.velocity_limit is None:
        raise PlanError("--fuel", "give --fuel U or --velocity-limit V")
    return MoveRequest(distance=args.distance, alpha=args.accel, modes=tuple(args.modes or ()),
                       fuel=args.fuel, velocity_limit=args.velocity_limit,
                       policy=args.fuel_policy, robust_modes=tuple(args.robust))


def format_plan(p: Plan) -> str:
    """A readable table of the plan."""
    c = p.command
    lines = [
        f"profile        {p.profile}",
        f"modes (rad/s)  {', '.join(f'{w:.6g}' for w in p.modes) or '-'}",
        f"fuel           {c.fuel:.6g} s ({p.policy})",
        f"accel          {c.alpha:.6g}",
        f"distance       {c.distance:.6g}",
        f"duration       {c.duration:.6g} s",
        f"peak velocity  {c.peak_velocity:.6g}",
    ]
    if p.multiples:
        lines.append(f"odd multiples  {', '.join(str(k) for k in p.multiples)}"
                     f"  (delays {', '.join(f'{d:.6g}' for d in p.delays)} s)")
    if p.modes:
        lines.append("residual       " + ", ".join(
            f"V({w:.4g}) = {v:.2e}" for w, v in zip(p.modes, p.residuals, strict=True)))
    lines += ["", "   i   t_i (s)      level"]
    lines += [f"{i + 1:4d}   {t:10.6f}   {lv:+d}"
              for i, (t, lv) in enumerate(zip(c.switch_times, c.levels, strict=True))]
    lines += [f"note: {note}" for note in p.notes]
    return "\n".join(lines)


def execute(args: argparse.Namespace) -> int:
    result = plan(args.profile, request_from_args(args))
    print(json.dumps(result.summary(), indent=2) if args.json else format_plan(result))
    return 0
