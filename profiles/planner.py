"""From a move request to a planned command: the profile registry and the fuel policies.

A request gives the fuel either as U (s of on-time, ``fuel``) or as a velocity limit V
(U = 2 V / alpha: the peak velocity of every command here is alpha U / 2). Policy ``exact``
uses U as given (the paper's specified fuel); ``budget`` treats it as a cap and returns the
fastest command with U' <= U. The default is ``exact`` for a fuel and ``budget`` for a velocity
limit (a limit is a ceiling, not a target).
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable
from dataclasses import dataclass, replace
from functools import cached_property
from typing import Any, NamedTuple

import numpy as np

from cfstream.errors import PlanError
from cfstream.profiles.bang_coast_bang import bang_coast_bang
from cfstream.profiles.branches import max_fuel
from cfstream.profiles.closed_form import (
    ClosedFormCommand,
    closed_form_single_mode,
    closed_form_two_mode,
    fastest_two_mode,
)
from cfstream.profiles.multimode import multi_mode
from cfstream.profiles.onoff import OnOffCommand
from cfstream.profiles.pulse_train import Factor
from cfstream.profiles.residual import damped_residual, insensitivity, residual
from cfstream.profiles.shapers import CLASSICAL, Shaper, convolve, shaped
from cfstream.profiles.shapers import insensitivity as standard_insensitivity
from cfstream.profiles.uncertainty import Uncertainty, nominal_residual, worst_residual
from cfstream.profiles.validate import nonzero, positive, robust_indices, sorted_modes

POLICIES = ("exact", "budget")

#: A zero-vibration plan must leave at most this V at every design mode. The closed forms
#: cancel exactly; what they leave is rounding, about 1e-16 * w * duration per step, which
#: reaches this only for modes or moves far outside any machine (w2 = 1e9 rad/s, or a 1e6 s
#: move with w = 1e4 rad/s): those are refused rather than returned vibrating.
ZERO_VIBRATION_LIMIT = 1e-6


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
    #: Damping ratio per mode of ``modes`` (empty: undamped); the classical shapers design
    #: for it, the other profiles for the damped frequencies (see :func:`plan`).
    damping: tuple[float, ...] = ()
    #: the plants a robust design and ``auto`` plan for, and the tolerance over them
    uncertainty: Uncertainty | None = None

    def fuel_and_policy(self) -> tuple[float, str]:
        """The fuel U (s) this request names, and the policy that applies to it."""
        alpha = positive("accel", self.alpha)
        if self.fuel is not None and self.velocity_limit is None:
            fuel, default = positive("fuel", self.fuel), "exact"
        elif self.velocity_limit is not None and self.fuel is None:
            fuel = 2.0 * positive("velocity-limit", self.velocity_limit) / alpha
            default = "budget"
        else:
            raise PlanError("fuel", "give exactly one of a fuel or a velocity limit")
        policy = self.policy or default
        if policy not in POLICIES:
            raise PlanError("fuel-policy", f"must be one of {', '.join(POLICIES)}, got {policy!r}")
        return fuel, policy


class Candidate(NamedTuple):
    """One family ``auto`` planned: its duration (s), worst residual sway over the
    uncertainty (m) and peak sway during the move (m, on the nominal plant; None when the
    plan has no uncertainty to take the plant from), or why it could not be planned."""

    profile: str
    duration: float | None
    worst_residual: float | None
    peak_sway: float | None
    refused: str | None = None


@dataclass(frozen=True)
class Plan:
    """A planned command and the choices behind it.

    ``factors`` are the two-impulse factors of pulse-train profiles (their names, odd
    multiples and delays; ``multiples`` and ``delays`` list them in that order).
    ``without_robust`` is, for a plan with ``robust_modes``, the same move planned without
    them: what robustness costs in duration and buys in insensitivity.
    """

    profile: str
    command: OnOffCommand
    fuel: float
    policy: str
    modes: tuple[float, ...]
    factors: tuple[Factor, ...] = ()
    notes: tuple[str, ...] = ()
    robust_modes: tuple[float, ...] = ()
    without_robust: Plan | None = None
    #: Damping ratio of each design mode (empty: undamped); an on-off plan's delays were
    #: then placed at the damped frequencies, a classical shaper's impulses designed for it,
    #: and ``residuals`` are what the damping leaves.
    damping_ratios: tuple[float, ...] = ()
    shaper: Shaper | None = None
    uncertainty: Uncertainty | None = None
    candidates: tuple[Candidate, ...] = ()

    @property
    def multiples(self) -> tuple[int, ...]:
        """The factors' odd-multiple indices (the paper's m, n for the closed form)."""
        return tuple(f.multiple for f in self.factors)

    @property
    def delays(self) -> tuple[float, ...]:
        """The factors' delays (s): (2k+1) T/2 each."""
        return tuple(f.delay for f in self.factors)

    @cached_property
    def residuals(self) -> np.ndarray:
        """V(w) at each design mode (fraction of a step's vibration), with its damping."""
        if self.damping_ratios:
            return np.array([damped_residual(self.command, w, z)
                             for w, z in zip(self.modes, self.damping_ratios, strict=True)])
        return residual(self.command, np.asarray(self.modes, dtype=float))

    @cached_property
    def insensitivities(self) -> tuple[float, ...]:
        """5 % insensitivity at each design mode (band width / mode frequency): the paper's
        scale, V relative to one acceleration step over the whole command."""
        return tuple(insensitivity(self.command, w) for w in self.modes)

    @cached_property
    def standard_insensitivities(self) -> tuple[float, ...]:
        """5 % insensitivity on the standard scale: V of the shaping part alone (the residual
        relative to the unshaped reference's), where ZV is 0.064, ZVD 0.287, EI 0.40.

        A pulse train's shaping part is its factors, each {0, d} with weights 1/2; a shaped
        trapezoid's is its shaper; bang-coast-bang has none (0: it is the reference)."""
        shaper = self.shaper
        if shaper is None and self.factors:
            shaper = convolve([Shaper("factor", (0.5, 0.5), (0.0, f.delay))
                               for f in self.factors], "factors")
        if shaper is None:
            return tuple(0.0 for _ in self.modes)
        return tuple(standard_insensitivity(shaper, w) for w in self.modes)

    @cached_property
    def worst_residual(self) -> float | None:
        """Worst residual sway (m) over the uncertainty (its check grid), if one was given."""
        return None if self.uncertainty is None else worst_residual(self.command,
                                                                    self.uncertainty)

    @cached_property
    def nominal_residual(self) -> float | None:
        """Residual sway (m) on the uncertainty's nominal plant, if one was given."""
        return None if self.uncertainty is None else nominal_residual(self.command,
                                                                      self.uncertainty)

    def summary(self) -> dict[str, Any]:
        """The JSON-ready description: DESIGN.md's plan contract keys, then the factors and
        the per-mode 5 % insensitivity (with and without robustness, when asked for)."""
        c = self.command
        extra: dict[str, Any] = {
            "factors": [{"name": f.name, "mode": f.mode, "multiple": f.multiple,
                         "delay": f.delay, "cancels": list(f.cancels)} for f in self.factors],
            "insensitivity": list(self.insensitivities),
            "insensitivity_standard": list(self.standard_insensitivities),
            "robust_modes": list(self.robust_modes),
        }
        if self.shaper is not None:
            extra["shaper"] = {"name": self.shaper.name, "amplitudes": list(self.shaper.amplitudes),
                               "times": list(self.shaper.times)}
        if self.uncertainty is not None:
            extra |= {"uncertainty": self.uncertainty.label,
                      "residual_tolerance": self.uncertainty.tolerance,
                      "nominal_residual": self.nominal_residual,
                      "worst_residual": self.worst_residual}
        if self.candidates:
            extra["candidates"] = [c._asdict() for c in self.candidates]
        if self.without_robust is not None:
            extra["insensitivity_without_robust"] = list(self.without_robust.insensitivities)
            extra["duration_without_robust"] = self.without_robust.command.duration
        return {
            "profile": self.profile,
            "switch_times": [float(t) for t in c.switch_times],
            "levels": [int(lv) if float(lv).is_integer() else float(lv) for lv in c.levels],
            "accel": c.alpha,
            "duration": c.duration,
            "fuel": c.fuel,
            "fuel_policy": self.policy,
            "peak_velocity": c.peak_velocity,
            "distance": c.distance,
            "modes": list(self.modes),
            "multiples": list(self.multiples),
            "residual": [float(v) for v in self.residuals],
            "damping_ratios": list(self.damping_ratios),
            "notes": list(self.notes),
        } | extra


def _refuse_robust(request: MoveRequest, profile: str) -> None:
    """Robust modes are the robust design's (ROBUST_ROUTES); a profile of a fixed shape (the
    paper's closed form, bang-coast-bang, a classical shaper) refuses them rather than
    silently ignore them."""
    if request.robust_modes:
        raise PlanError("robust", f"the {profile} profile has no robust option; robust modes "
                                    "are the robust design's (profile robust, auto or "
                                    "multi-mode)")


def _closed_form_factors(cf: ClosedFormCommand) -> tuple[Factor, ...]:
    """The seed's multiples as factors: m (t3, mode 2) and n (t5, mode 1); one mode: n.
    Written out, not zipped from a table: every closed-form plan builds these."""
    if len(cf.modes) == 1:
        (w,), (n,), (d,) = cf.modes, cf.multiples, cf.delays
        return (Factor("n", w, n, d, (w,)),)
    (w1, w2), (m, n), (t3, t5) = cf.modes, cf.multiples, cf.delays
    return Factor("m", w2, m, t3, (w2,)), Factor("n", w1, n, t5, (w1,))


def _from_closed_form(profile: str, cf: ClosedFormCommand, policy: str) -> Plan:
    return _cancels_its_modes(Plan(profile, cf.command, cf.fuel, policy, cf.modes,
                                   _closed_form_factors(cf)))


def _cancels_its_modes(p: Plan) -> Plan:
    """``p``, after checking that it leaves no vibration at its design modes (to
    ZERO_VIBRATION_LIMIT): double precision cannot place a delay finely enough for a mode
    whose period is tiny against the whole move."""
    c = p.command
    # Each switch time is a sum of a few rounded delays, off by a few eps * t: V is off by at
    # most about 3 eps w t per switch. Far below the limit there is nothing to compute.
    if 8.0 * len(c.switch_times) * sys.float_info.epsilon * max(p.modes) * c.duration \
            < ZERO_VIBRATION_LIMIT:
        return p
    worst = int(np.argmax(p.residuals))
    if p.residuals[worst] > ZERO_VIBRATION_LIMIT:
        raise PlanError("modes", f"{p.modes[worst]:g} rad/s is too fast for a "
                                 f"{p.command.duration:.3g} s command: rounding of the switch "
                                 f"times leaves V = {p.residuals[worst]:.2g} there (limit "
                                 f"{ZERO_VIBRATION_LIMIT:g})")
    return p


def plan_closed_form(request: MoveRequest) -> Plan:
    """The paper's closed form: one mode (two pulses) or two modes (four pulses)."""
    _refuse_robust(request, "closed-form")
    fuel, policy = request.fuel_and_policy()
    # The builders check and sort the modes (sorted_modes) first thing; checking them here
    # as well would do it twice per plan. Other counts are checked here so that a bad mode is
    # named before the count, as the builders would.
    modes = request.modes
    if len(modes) == 1:
        cf = closed_form_single_mode(modes[0], fuel, request.alpha, request.distance,
                                     budget=policy == "budget")
    elif len(modes) == 2:
        build = fastest_two_mode if policy == "budget" else closed_form_two_mode
        cf = build(modes[0], modes[1], fuel, request.alpha, request.distance)
    else:
        sorted_modes(modes)
        raise PlanError("modes", f"closed-form takes one or two modes, got {len(modes)}; "
                                 "use the multi-mode profile")
    return _from_closed_form("closed-form", cf, policy)


def plan_bang_coast_bang(request: MoveRequest) -> Plan:
    """Eq. (15). Under ``budget`` the fastest is the cap or the largest feasible fuel
    2 sqrt(x_d / alpha), whichever is smaller (the duration falls with U while feasible)."""
    _refuse_robust(request, "bang-coast-bang")
    fuel, policy = request.fuel_and_policy()
    distance = nonzero("distance", request.distance)
    if policy == "budget":
        fuel = min(fuel, max_fuel(request.alpha, abs(distance)))
    modes = sorted_modes(request.modes) if request.modes else ()
    command = bang_coast_bang(fuel, request.alpha, distance)
    return Plan("bang-coast-bang", command, fuel, policy, modes)


def _shared_factor_notes(factors: tuple[Factor, ...]) -> tuple[str, ...]:
    return tuple(
        f"factor {f.name} (delay {f.delay:.6g} s) also cancels "
        f"{', '.join(f'{w:.6g}' for w in f.cancels if w != f.mode)} rad/s: one factor, "
        f"{len(f.cancels)} modes"
        for f in factors if len(f.cancels) > 1)


def _robust_notes(robust: Plan, plain: Plan) -> tuple[str, ...]:
    changes = ", ".join(
        f"{w:.6g} rad/s {before:.4g} -> {after:.4g}"
        for w, before, after in zip(robust.modes, plain.insensitivities,
                                    robust.insensitivities, strict=True))
    return (f"robust modes buy 5% insensitivity {changes}; duration "
            f"{plain.command.duration:.6g} -> {robust.command.duration:.6g} s",)


def plan_multi_mode(request: MoveRequest) -> Plan:
    """Any number of modes, the shortest choice of odd multiples (profiles.multimode). Robust
    modes are routed to the robust design before this (:func:`plan`)."""
    fuel, policy = request.fuel_and_policy()
    mm = multi_mode(request.modes, fuel, request.alpha, request.distance,
                    budget=policy == "budget")
    return _cancels_its_modes(Plan("multi-mode", mm.command, mm.fuel, policy, mm.modes,
                                   mm.factors, _shared_factor_notes(mm.factors)))


#: The profiles whose robust modes are routed to the robust design: multi-mode's, whose
#: second on-off factor per robust mode the shapers dominated (the issue's box: 27.01 s for
#: 1.10 cm against ZVD x ZVD's 19.04 s for 0.44 cm), auto's (the default) and robust's own.
ROBUST_ROUTES = frozenset({"multi-mode", "auto", "robust"})


def _plan_robust_modes(request: MoveRequest) -> Plan:
    """``--robust W ...``: the robust design over the move's uncertainty (the shortest
    positive shaper within its residual_tolerance), the named modes matched to the design
    modes by relative tolerance; with the same move planned by the default without them as
    ``without_robust`` (what robustness costs in duration and buys in insensitivity)."""
    modes = tuple(request.modes)
    named = tuple(modes[i] for i in sorted(robust_indices(modes, request.robust_modes)))
    unc = request.uncertainty
    if unc is None or unc.tolerance is None:
        raise PlanError("robust", "robust modes are designed over an uncertainty: give the "
                                  "move an uncertainty (job or axis; or --modes-percent P) "
                                  "and a residual_tolerance")
    plain_request = replace(request, robust_modes=())
    robust = plan("robust", plain_request)
    plain = plan("auto", replace(plain_request, uncertainty=None))
    return replace(robust, robust_modes=named, without_robust=plain,
                   notes=(*robust.notes, *_robust_notes(robust, plain)))


def _trapezoid(request: MoveRequest) -> Plan:
    """The fastest trapezoid within the fuel (velocity) and alpha: bang-coast-bang."""
    _refuse_robust(request, "shaped")
    if not request.modes:
        raise PlanError("modes", "at least one mode is needed")
    return plan_bang_coast_bang(request)


def _shaped_plan(profile: str, reference: Plan, shaper: Shaper, request: MoveRequest,
                 notes: tuple[str, ...] = ()) -> Plan:
    return Plan(profile, shaped(reference.command, shaper), reference.fuel, reference.policy,
                reference.modes, notes=notes, shaper=shaper, uncertainty=request.uncertainty)


def _classical(name: str) -> Callable[[MoveRequest], Plan]:
    def build(request: MoveRequest) -> Plan:
        reference = _trapezoid(request)
        modes, damping = (_damped_modes(request) if request.damping
                          else (reference.modes, (0.0,) * len(reference.modes)))
        shaper = convolve([CLASSICAL[name](w, z) for w, z in zip(modes, damping, strict=True)],
                          name)
        return _shaped_plan(name, reference, shaper, request)

    build.__doc__ = f"The {name.upper()} shaper of every mode, convolved, on the trapezoid."
    return build


def plan_si(request: MoveRequest) -> Plan:
    """Specified insensitivity: per mode the shortest positive shaper with V <= 5 % over
    w (1 +- SI_BAND / 2) (designed numerically, cfstream.profiles.robust), convolved."""
    from cfstream.profiles.robust import specified_insensitivity

    reference = _trapezoid(request)
    shaper = convolve([specified_insensitivity(w, SI_BAND) for w in reference.modes], "si")
    return _shaped_plan("si", reference, shaper, request,
                        (f"si: V <= 5% over +-{SI_BAND / 2:.0%} of each mode",))


class Unreachable(PlanError):
    """A residual tolerance the robust design cannot meet; ``best`` (m) is what it reaches."""

    def __init__(self, best: float, reason: str) -> None:
        super().__init__("residual_tolerance", reason)
        self.best = best


def plan_robust(request: MoveRequest) -> Plan:
    """The shortest positive shaper whose worst residual sway over the request's uncertainty
    is within its tolerance (designed on a coarse grid, checked on a finer one)."""
    from cfstream.profiles.robust import design_for

    reference = _trapezoid(request)
    unc = request.uncertainty
    if unc is None or unc.tolerance is None:
        raise PlanError("uncertainty", "the robust profile designs for an uncertainty and a "
                                       "residual_tolerance; give both")
    shaper, best = design_for(reference.command, unc)
    if shaper is None:
        raise Unreachable(best, f"{unc.tolerance:g} m cannot be met over {unc.label}: the "
                                f"best reachable worst-case residual is {best:.3g} m")
    return _shaped_plan("robust", reference, shaper, request)


#: Width of the band (relative to the mode) over which the si profile keeps V <= 5 %:
#: EI's insensitivity, so si is the shortest shaper as insensitive as EI.
SI_BAND = 0.4

#: The families auto plans, in the order it lists them.
AUTO_FAMILIES = ("closed-form", "multi-mode", "zv", "zvd", "ei", "ei2", "si", "robust")


def plan_auto(request: MoveRequest) -> Plan:
    """Plan every family and pick the fastest whose worst residual over the uncertainty is
    within its tolerance. Without an uncertainty (or a tolerance) it is the default profile,
    closed-form (multi-mode beyond two modes)."""
    unc = request.uncertainty
    if unc is None or unc.tolerance is None:
        return plan("closed-form" if len(request.modes) <= 2 else "multi-mode", request)
    plans: list[Plan] = []
    candidates: list[Candidate] = []
    for family in AUTO_FAMILIES:
        try:
            p = plan(family, request)
        except PlanError as exc:
            candidates.append(Candidate(family, None,
                                        exc.best if isinstance(exc, Unreachable) else None,
                                        None, exc.reason))
            continue
        plans.append(p)
        candidates.append(Candidate(family, p.command.duration, p.worst_residual,
                                    _peak_sway(p, unc)))
    within = [p for p in plans if p.worst_residual is not None
              and p.worst_residual <= unc.tolerance]
    if not within:
        best = min((c.worst_residual for c in candidates if c.worst_residual is not None),
                   default=math.inf)
        raise PlanError("residual_tolerance",
                        f"{unc.tolerance:g} m cannot be met over {unc.label} by any family: the "
                        f"best reachable worst-case residual is {best:.3g} m")
    chosen = min(within, key=lambda p: p.command.duration)
    return replace(chosen, candidates=tuple(candidates),
                   notes=(*chosen.notes, f"auto: {chosen.profile}, the fastest of "
                                         f"{len(within)} within {unc.tolerance:g} m"))


def _peak_sway(p: Plan, unc: Uncertainty) -> float:
    """Largest sway (m) during the move on the nominal plant, the modes superposed: sampled
    on a grid of a twentieth of the fastest mode's period.

    Each mode's response to the steps A_i at t_i is alpha/w^2 sum_(t_i < t) A_i (1 - cos w
    (t - t_i)) = alpha/w^2 (P(t) - Re(exp(j w t) Q(t))), P and Q the running sums of A_i and
    A_i exp(-j w t_i) over the steps before t: one pass over the steps and one over the
    samples, where summing every step at every sample takes their product."""
    w, g = unc.nominal
    c = p.command
    step = 2.0 * math.pi / float(np.max(w)) / 20.0
    t = np.arange(0.0, c.duration + step, step)
    a_steps, t_steps = c.steps()
    before = np.searchsorted(t_steps, t, side="left")  # the steps with t_i < t
    running = np.concatenate(([0.0], np.cumsum(a_steps)))[before]
    sway = np.zeros_like(t)
    for wk, gk in zip(w[0], g[0], strict=True):
        turning = np.concatenate(([0.0], np.cumsum(a_steps * np.exp(-1j * wk * t_steps))))
        resp = running - (np.exp(1j * wk * t) * turning[before]).real
        sway += gk * c.alpha * resp / (wk * wk)
    return float(np.max(np.abs(sway)))


#: name -> (builder, one-line description). Later profiles register here.
PROFILES: dict[str, tuple[Callable[[MoveRequest], Plan], str]] = {
    "closed-form": (plan_closed_form, "the paper's closed form, one or two modes (Eqs. 3-14)"),
    "bang-coast-bang": (plan_bang_coast_bang, "baseline: accelerate, coast, decelerate (Eq. 15)"),
    "multi-mode": (plan_multi_mode, "any number of modes, shortest odd multiples, shared "
                                    "factors (--robust: the robust design)"),
    "zv": (_classical("zv"), "ZV shaper of every mode, convolved, on the fastest trapezoid"),
    "zvd": (_classical("zvd"), "ZVD shaper of every mode on the fastest trapezoid"),
    "ei": (_classical("ei"), "EI shaper (5 %) of every mode on the fastest trapezoid"),
    "ei2": (_classical("ei2"), "two-hump EI shaper (5 %) of every mode on the trapezoid"),
    "si": (plan_si, "specified-insensitivity shaper (5 % over +-20 % of each mode), numerical"),
    "robust": (plan_robust, "shortest positive shaper within residual_tolerance over the "
                            "uncertainty box"),
    "auto": (plan_auto, "fastest family within residual_tolerance over the uncertainty "
                        "(closed-form without one)"),
}


#: The profiles that take the damping themselves: the classical shapers design their
#: impulses for it, si and robust are designed on the undamped modes, and auto plans each
#: family through :func:`plan` (a second transformation would damp the modes twice).
OWN_DAMPING = frozenset({*CLASSICAL, "si", "robust", "auto"})


def plan(profile: str, request: MoveRequest) -> Plan:
    """Plan ``request`` with the named profile (see PROFILES). With ``damping``, the on-off
    command is built for the damped frequencies w sqrt(1 - zeta^2) (the free swing's, where a
    delay of an odd multiple of half its period puts equal pulses in antiphase), the
    shapers (OWN_DAMPING) take the ratios themselves, and the plan reports each mode's
    residual with its damping (what equal pulses cannot cancel). With an uncertainty, every
    profile's plan carries it (its worst residual over it is reported)."""
    try:
        builder, _ = PROFILES[profile]
    except KeyError:
        raise PlanError("profile", f"unknown profile {profile!r}; known: "
                                   f"{', '.join(PROFILES)}") from None
    if request.robust_modes and profile in ROBUST_ROUTES:
        return _plan_robust_modes(request)
    result = _damped(profile, builder, request)
    if request.uncertainty is not None and result.uncertainty is None:
        return replace(result, uncertainty=request.uncertainty)
    return result


def _damped(profile: str, builder: Callable[[MoveRequest], Plan], request: MoveRequest) -> Plan:
    """``builder``'s plan of ``request`` with its damping (see :func:`plan`)."""
    if not any(request.damping):
        return builder(replace(request, damping=()))
    modes, damping = _damped_modes(request)
    if profile in OWN_DAMPING:
        result = builder(replace(request, modes=modes, damping=damping))
        return replace(result, damping_ratios=damping if result.modes else ())
    damped = {w: w * math.sqrt(1.0 - z * z) for w, z in zip(modes, damping, strict=True)}
    # (robust modes never get here: they are routed to the robust design or refused)
    result = builder(replace(request, modes=tuple(damped.values()), damping=()))
    return replace(result, modes=modes if result.modes else (),
                   damping_ratios=damping if result.modes else ())


def _damped_modes(request: MoveRequest) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """The request's modes, ascending, with their damping ratios (checked)."""
    if len(request.damping) != len(request.modes):
        raise PlanError("damping", f"give one damping ratio per mode ({len(request.modes)}), "
                                   f"got {len(request.damping)}")
    for z in request.damping:
        if not (math.isfinite(z) and 0.0 <= z < 1.0):
            raise PlanError("damping", f"must be in [0, 1), got {z!r}")
    sorted_modes(request.modes)  # refuses a bad mode by name
    pairs = sorted(zip(request.modes, request.damping, strict=True))
    return tuple(w for w, _ in pairs), tuple(z for _, z in pairs)
