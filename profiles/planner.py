"""From a move request to a planned command: the profile registry and the fuel policies.

A request gives the fuel either as U (s of on-time, ``fuel``) or as a velocity limit V
(U = 2 V / alpha: the peak velocity of every command here is alpha U / 2). Policy ``exact``
uses U as given (the paper's specified fuel); ``budget`` treats it as a cap and returns the
fastest command with U' <= U. The default is ``exact`` for a fuel and ``budget`` for a velocity
limit (a limit is a ceiling, not a target).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from profiles.bang_coast_bang import bang_coast_bang
from profiles.closed_form import (
    ClosedFormCommand,
    closed_form_single_mode,
    closed_form_two_mode,
    fastest_two_mode,
)
from profiles.errors import PlanError
from profiles.onoff import OnOffCommand
from profiles.residual import residual
from profiles.validate import nonzero, positive, sorted_modes

POLICIES = ("exact", "budget")


@dataclass(frozen=True)
class MoveRequest:
    """What to plan. Exactly one of ``fuel`` (s) and ``velocity_limit`` (m/s) is given."""

    distance: float
    alpha: float
    modes: tuple[float, ...] = ()
    fuel: float | None = None
    velocity_limit: float | None = None
    policy: str | None = None
    robust_modes: tuple[float, ...] = ()

    def fuel_and_policy(self) -> tuple[float, str]:
        """The fuel U (s) this request names, and the policy that applies to it."""
        alpha = positive("accel", self.alpha)
        if (self.fuel is None) == (self.velocity_limit is None):
            raise PlanError("fuel", "give exactly one of a fuel or a velocity limit")
        if self.fuel is not None:
            fuel, default = positive("fuel", self.fuel), "exact"
        else:
            fuel = 2.0 * positive("velocity-limit", self.velocity_limit) / alpha
            default = "budget"
        policy = self.policy or default
        if policy not in POLICIES:
            raise PlanError("fuel-policy", f"must be one of {', '.join(POLICIES)}, got {policy!r}")
        return fuel, policy


@dataclass(frozen=True)
class Plan:
    """A planned command and the choices behind it."""

    profile: str
    command: OnOffCommand
    fuel: float
    policy: str
    modes: tuple[float, ...]
    multiples: tuple[int, ...] = ()
    delays: tuple[float, ...] = ()
    notes: tuple[str, ...] = field(default=())

    @property
    def residuals(self) -> np.ndarray:
        """V(w) at each design mode (fraction of a step's vibration)."""
        return residual(self.command, np.asarray(self.modes, dtype=float))

    def summary(self) -> dict:
        """The JSON-ready description (keys fixed by DESIGN.md's plan contract)."""
        c = self.command
        return {
            "profile": self.profile,
            "switch_times": [float(t) for t in c.switch_times],
            "levels": [int(lv) for lv in c.levels],
            "accel": c.alpha,
            "duration": c.duration,
            "fuel": c.fuel,
            "fuel_policy": self.policy,
            "peak_velocity": c.peak_velocity,
            "distance": c.distance,
            "modes": list(self.modes),
            "multiples": list(self.multiples),
            "residual": [float(v) for v in self.residuals],
            "notes": list(self.notes),
        }


def _from_closed_form(profile: str, cf: ClosedFormCommand, policy: str) -> Plan:
    return Plan(profile, cf.command, cf.fuel, policy, cf.modes, cf.multiples, cf.delays)


def plan_closed_form(request: MoveRequest) -> Plan:
    """The paper's closed form: one mode (two pulses) or two modes (four pulses)."""
    fuel, policy = request.fuel_and_policy()
    modes = sorted_modes(request.modes)
    if len(modes) == 1:
        cf = closed_form_single_mode(modes[0], fuel, request.alpha, request.distance,
                                     budget=policy == "budget")
    elif len(modes) == 2:
        build = fastest_two_mode if policy == "budget" else closed_form_two_mode
        cf = build(modes[0], modes[1], fuel, request.alpha, request.distance)
    else:
        raise PlanError("modes", f"closed-form takes one or two modes, got {len(modes)}; "
                                 "use the multi-mode profile")
    return _from_closed_form("closed-form", cf, policy)


def plan_bang_coast_bang(request: MoveRequest) -> Plan:
    """Eq. (15). Under ``budget`` the fastest is the cap or the largest feasible fuel
    2 sqrt(x_d / alpha), whichever is smaller (the duration falls with U while feasible)."""
    fuel, policy = request.fuel_and_policy()
    distance = nonzero("distance", request.distance)
    if policy == "budget":
        fuel = min(fuel, 2.0 * math.sqrt(abs(distance) / request.alpha))
    modes = sorted_modes(request.modes) if request.modes else ()
    command = bang_coast_bang(fuel, request.alpha, distance)
    return Plan("bang-coast-bang", command, fuel, policy, modes)


#: name -> (builder, one-line description). Later profiles register here.
PROFILES: dict[str, tuple[Callable[[MoveRequest], Plan], str]] = {
    "closed-form": (plan_closed_form, "the paper's closed form, one or two modes (Eqs. 3-14)"),
    "bang-coast-bang": (plan_bang_coast_bang, "baseline: accelerate, coast, decelerate (Eq. 15)"),
}


def plan(profile: str, request: MoveRequest) -> Plan:
    """Plan ``request`` with the named profile (see PROFILES)."""
    try:
        builder, _ = PROFILES[profile]
    except KeyError:
        raise PlanError("profile", f"unknown profile {profile!r}; known: "
                                   f"{', '.join(PROFILES)}") from None
    return builder(request)
