"""Randomized attack on planning over an uncertainty box (``auto`` and ``robust``): the cases
and the invariants, shared by the short test (tests/profiles/test_robust_fuzz.py) and the long
run (bench/fuzz_robust.py).

A case is a crane (or bare modes), an uncertainty (ranges of the crane's cable and payload
around the hung crane, narrow to wide, or ``modes_percent`` of 1-3 modes), a move (distance,
v_max, a_max) and a tolerance drawn from far below what any family reaches to loose. Each is
planned with ``auto`` and ``robust`` and judged (:func:`judge`):

- a refusal is an InputError in one line; auto's "no family meets it" names the best
  reachable worst-case residual, and a tolerance a little above that figure is met (and one
  a little below it is not);
- robust's and auto's plan are within the tolerance on a grid FINER than any the planner
  uses (97 x 97 for two parameters, 385 for one, 33^3 for three modes);
- auto is on the front: no candidate it lists is both shorter and within the tolerance;
- robust is no longer than ZVD x ZVD (plus one design grid step) when ZVD meets the tolerance;
- the setpoints at 35 ms keep v_max and a_max and integrate to the distance.
"""

from __future__ import annotations

import itertools
import math
import re
import time
from dataclasses import dataclass, field

import numpy as np

from cfstream.errors import InputError, PlanError
from cfstream.profiles.planner import MoveRequest, Plan, plan
from cfstream.profiles.sampler import setpoints
from cfstream.profiles.uncertainty import (
    DESIGN_POINTS,
    EXCHANGE_POINTS,
    Uncertainty,
    grid_spread,
    percent_grid,
    worst_residual,
)
from cfstream.sim.crane import CraneParams, crane_linear_model, crane_linear_plants, crane_modes
from cfstream.sim.uncertainty import box_uncertainty

#: The streamer's tick (s): the setpoints are checked at it, and a box with a mode at or
#: above its Nyquist frequency is refused before planning (so not drawn).
PERIOD = 0.035
#: Grid points per parameter of the finer check, by the number of parameters: finer than the
#: plan's check (25) and the design's exchange grid (49).
FINER = {1: 385, 2: 97, 3: 33}
#: A tolerance this much above the figure a refusal names must be met; this much below, not.
REACHABLE_SLACK = 0.05
#: The phase step (rad, :func:`phase_step`) up to which the exchange grid resolves a plan's
#: residual, for the report: beyond it the worst case takes the coast factor at its crest
#: around each grid point (residual.UNSAMPLED); before that was done, the design left up to
#: 5.3 times the tolerance between the points there.
RESOLVED = 0.5
#: Relative rounding allowed on the limits and the distance.
ROUNDING = 1e-12


@dataclass(frozen=True)
class Case:
    """One randomized request: what varies is in ``label``; ``params`` the finer grid's
    points per parameter."""

    label: str
    #: what the box is: "crane, N parameters" or "modes_percent, N modes"
    kind: str
    request: MoveRequest
    #: the uncertain parameters (the box's ranges, or the modes off by a percentage)
    parameters: int
    points: int
    make: object = field(repr=False, compare=False)  # () -> Uncertainty, a fresh box

    def fresh(self, tolerance: float | None = None) -> MoveRequest:
        """The request with a fresh box (no cached grid), at ``tolerance`` if given."""
        u: Uncertainty = self.make()  # type: ignore[operator]
        if tolerance is not None:
            u = Uncertainty(u.grid, u.nominal, tolerance, u.label)
        return MoveRequest(self.request.distance, self.request.alpha, self.request.modes,
                           velocity_limit=self.request.velocity_limit, uncertainty=u)


def _log_uniform(rng: np.random.Generator, low: float, high: float) -> float:
    return float(math.exp(rng.uniform(math.log(low), math.log(high))))


def _crane(rng: np.random.Generator) -> CraneParams:
    """A physically sensible crane: cable 0.5-20 m, rigging 0-3 m, hook 5-200 kg, payload
    0-2000 kg (0 for an empty hook or a load at the hook, now and then)."""
    rigging = 0.0 if rng.random() < 0.1 else _log_uniform(rng, 0.05, 3.0)
    payload = 0.0 if rng.random() < 0.1 else _log_uniform(rng, 1.0, 2000.0)
    return CraneParams(cable_length=_log_uniform(rng, 0.5, 20.0), rigging_length=rigging,
                       hook_mass=_log_uniform(rng, 5.0, 200.0), payload_mass=payload)


def _range(rng: np.random.Generator, nominal: float, low: float, high: float
           ) -> tuple[float, float]:
    """A range around ``nominal``, from +-0.5 % to a factor 2 wide, skewed now and then,
    clipped to [low, high]."""
    width = _log_uniform(rng, 0.005, 0.6)
    skew = rng.uniform(-0.8, 0.8) if rng.random() < 0.5 else 0.0
    lo = max(low, nominal * (1.0 - width * (1.0 + skew)))
    hi = min(high, nominal * (1.0 + width * (1.0 - skew)))
    return lo, max(hi, lo * 1.001)


def draw(rng: np.random.Generator, most_modes: int = 3) -> Case | None:
    """A random case (None: drawn above the streamer's Nyquist frequency, refused before
    planning, or a modes_percent box of more than ``most_modes`` modes, left out)."""
    distance = _log_uniform(rng, 0.05, 50.0) * (1.0 if rng.random() < 0.7 else -1.0)
    v_max, a_max = _log_uniform(rng, 0.05, 4.0), _log_uniform(rng, 0.05, 3.0)
    if rng.random() < 0.7:
        crane = _crane(rng)
        box = {}
        which = rng.integers(3)  # 0 cable, 1 payload, 2 both
        if which != 1:
            box["cable_length"] = _range(rng, crane.cable_length, 0.3, 25.0)
        if which != 0 and crane.payload_mass > 0.0:
            box["payload_mass"] = _range(rng, crane.payload_mass, 0.5, 3000.0)
        if not box:
            box["cable_length"] = _range(rng, crane.cable_length, 0.3, 25.0)

        def make() -> Uncertainty:
            return box_uncertainty(crane, box, crane_linear_model, 1.0, crane_linear_plants)

        modes = crane_modes(crane)
        label = (f"crane(cable={crane.cable_length:.4g}, rigging={crane.rigging_length:.4g}, "
                 f"hook={crane.hook_mass:.4g}, payload={crane.payload_mass:.4g}) box "
                 + ", ".join(f"{k}=[{lo:.4g}, {hi:.4g}]" for k, (lo, hi) in box.items()))
        parameters = len(box)
        kind = f"crane, {parameters} parameters"
    else:
        count = int(rng.choice([1, 2, 3], p=[0.45, 0.45, 0.1]))  # three: slow, fewer
        if count > most_modes:
            return None
        modes = tuple(sorted(_log_uniform(rng, 0.3, 30.0) for _ in range(count)))
        if any(b <= a * 1.02 for a, b in itertools.pairwise(modes)):
            modes = tuple(modes[0] * 1.6**i for i in range(count))
        percent = _log_uniform(rng, 0.5, 40.0)
        gains = tuple(_log_uniform(rng, 0.1, 2.0) for _ in modes)

        def make() -> Uncertainty:
            nominal = np.asarray([modes]), np.asarray([gains])
            return Uncertainty(percent_grid(modes, gains, percent), nominal, 1.0,
                               f"modes +-{percent:g} %")

        label = (f"modes {[round(w, 5) for w in modes]} gains {[round(g, 4) for g in gains]} "
                 f"+-{percent:.4g} %")
        parameters = count
        kind = f"modes_percent, {count} modes"
    probe = make()
    if float(probe.grid(DESIGN_POINTS)[0].max()) >= math.pi / PERIOD:
        return None
    request = MoveRequest(distance, a_max, tuple(modes), velocity_limit=v_max, uncertainty=probe)
    # the tolerance, relative to the unshaped trapezoid's worst case: 1e-4 of it to 2 times
    unshaped = plan("bang-coast-bang", request).worst_residual
    assert unshaped is not None
    tolerance = min(10.0, unshaped * 10.0 ** rng.uniform(-4.0, 0.3))
    label += (f"; distance {distance:.5g} m, v_max {v_max:.4g} m/s, a_max {a_max:.4g} m/s^2,"
              f" tolerance {tolerance:.4g} m")
    case = Case(label, kind, request, parameters, FINER[parameters], make)
    return Case(label, kind, case.fresh(tolerance), parameters, FINER[parameters], make)


@dataclass
class Verdict:
    """What one case showed: its findings (empty: none), the figures the run reports."""

    findings: list[str] = field(default_factory=list)
    auto_ms: float = 0.0
    #: worst residual on the finer grid over the tolerance, per planned profile
    ratios: dict[str, float] = field(default_factory=dict)
    #: :func:`phase_step` of each, the same keys
    phases: dict[str, float] = field(default_factory=dict)
    chosen: str = "refused"
    #: the invariants that applied beyond every plan's: auto's refusal judged ("refusal"),
    #: robust held to ZVD x ZVD's duration ("zvd")
    checked: set[str] = field(default_factory=set)


def _attempt(case: Case, profile: str, request: MoveRequest, verdict: Verdict
             ) -> Plan | PlanError | None:
    """``plan(profile, request)``; an InputError in one line is returned, anything else is
    a finding."""
    try:
        return plan(profile, request)
    except InputError as exc:
        if "\n" in str(exc) or not str(exc):
            verdict.findings.append(f"{profile}: refusal not one line: {exc!r}")
        return exc if isinstance(exc, PlanError) else None
    except Exception as exc:  # any other exception is what is looked for
        verdict.findings.append(f"{profile}: {type(exc).__name__}: {exc}")
        return None


def _within_limits(p: Plan, request: MoveRequest, verdict: Verdict) -> None:
    assert request.velocity_limit is not None
    v = setpoints(p.command, PERIOD)
    peak, step = float(np.max(np.abs(v))), float(np.max(np.abs(np.diff(np.concatenate(([0.0],
                                                                                        v))))))
    if peak > request.velocity_limit * (1 + ROUNDING):
        verdict.findings.append(f"{p.profile}: setpoint {peak:.9g} m/s above v_max "
                                f"{request.velocity_limit:.9g}")
    if step > request.alpha * PERIOD * (1 + ROUNDING):
        verdict.findings.append(f"{p.profile}: setpoint step {step / PERIOD:.9g} m/s^2 above "
                                f"a_max {request.alpha:.9g}")
    travelled = float(np.sum(v)) * PERIOD
    if not math.isclose(travelled, request.distance, rel_tol=1e-9, abs_tol=1e-12):
        verdict.findings.append(f"{p.profile}: setpoints travel {travelled!r} m, not "
                                f"{request.distance!r}")


def _finer(who: str, p: Plan, case: Case, tolerance: float, verdict: Verdict) -> None:
    assert p.uncertainty is not None
    ratio = worst_residual(p.command, p.uncertainty, case.points) / tolerance
    verdict.ratios[who] = ratio
    verdict.phases[who] = phase_step(p)
    if ratio > 1.0:
        verdict.findings.append(f"{who} ({p.profile}): worst residual on {case.points}^n is "
                                f"{ratio:.6f} x the tolerance (phase step "
                                f"{verdict.phases[who]:.3g} rad)")


def phase_step(p: Plan) -> float:
    """How far (rad) the phase w t of the plan's last step moves between neighbouring points
    of the design's exchange grid, the most over the modes and parameters: where it is a good
    part of a turn, V(w) (the move's own residual, the trapezoid's coast above all) oscillates
    between the points the design and the checks evaluate."""
    assert p.uncertainty is not None
    w = p.uncertainty.grid(EXCHANGE_POINTS)[0]
    # grid_spread is half the largest step to a neighbour
    return 2.0 * float(np.max(grid_spread(w, EXCHANGE_POINTS))) * p.command.duration


def _best_named(exc: PlanError) -> float | None:
    found = re.search(r"best reachable worst-case residual is ([0-9.e+-]+) m", exc.reason)
    return float(found.group(1)) if found else None


def _unreachable(case: Case, exc: PlanError, tolerance: float, verdict: Verdict) -> None:
    """auto refused the tolerance: the figure it names is above the tolerance, met a little
    above, and not met a little below."""
    best = _best_named(exc)
    if exc.key != "residual_tolerance" or best is None:
        verdict.findings.append(f"auto refused without naming the best reachable: {exc}")
        return
    if best <= tolerance:
        verdict.findings.append(f"auto refused {tolerance:.4g} m naming a best of {best:.4g}")
        return
    above = plan_or_refusal(case.fresh(best * (1 + REACHABLE_SLACK)))
    if not isinstance(above, Plan):
        verdict.findings.append(f"auto names {best:.4g} m reachable but refuses "
                                f"{best * (1 + REACHABLE_SLACK):.4g} m: {above}")
    below = plan_or_refusal(case.fresh(best * (1 - REACHABLE_SLACK)))
    if isinstance(below, Plan):
        verdict.findings.append(f"auto names {best:.4g} m the best reachable but meets "
                                f"{best * (1 - REACHABLE_SLACK):.4g} m ({below.profile})")
    verdict.checked.add("refusal")


def plan_or_refusal(request: MoveRequest) -> Plan | PlanError:
    """auto's plan of ``request``, or its refusal."""
    try:
        return plan("auto", request)
    except PlanError as exc:
        return exc


def _on_the_front(p: Plan, tolerance: float, verdict: Verdict) -> None:
    within = [c for c in p.candidates if c.duration is not None
              and c.worst_residual is not None and c.worst_residual <= tolerance]
    faster = [c.profile for c in within if c.duration < p.command.duration]  # type: ignore[operator]
    if faster:
        verdict.findings.append(f"auto's {p.profile} ({p.command.duration:.6g} s) beaten by "
                                f"{faster}")
    if p.worst_residual is None or p.worst_residual > tolerance:
        verdict.findings.append(f"auto's {p.profile} leaves {p.worst_residual} m on its own "
                                f"check")


def _robust_against_zvd(p: Plan, auto: Plan | PlanError | None, tolerance: float,
                        verdict: Verdict) -> None:
    """robust, the shortest positive shaper on its grid, is no longer than ZVD x ZVD when
    that meets the tolerance (up to one grid step: ZVD's impulses may be off the grid)."""
    if not isinstance(auto, Plan):
        return
    zvd = next(c for c in auto.candidates if c.profile == "zvd")
    if zvd.duration is None or zvd.worst_residual is None or zvd.worst_residual > tolerance:
        return
    assert p.uncertainty is not None
    verdict.checked.add("zvd")
    step = 2.0 * math.pi / float(np.max(p.uncertainty.grid(DESIGN_POINTS)[0])) / 24.0
    if p.command.duration > zvd.duration + step * (1 + 1e-9):
        verdict.findings.append(f"robust {p.command.duration:.6g} s longer than ZVD x ZVD "
                                f"{zvd.duration:.6g} s (+ a grid step {step:.3g} s), which "
                                f"leaves {zvd.worst_residual:.4g} <= {tolerance:.4g} m")


def judge(case: Case) -> Verdict:
    """Plan ``case`` with auto (timed, CPU) and robust and check the invariants (module
    docstring)."""
    verdict = Verdict()
    request = case.request
    assert request.uncertainty is not None and request.uncertainty.tolerance is not None
    tolerance = request.uncertainty.tolerance
    start = time.process_time()
    auto = _attempt(case, "auto", request, verdict)
    if isinstance(auto, Plan):
        auto.worst_residual  # noqa: B018  (computed, as plan --json does)
    verdict.auto_ms = (time.process_time() - start) * 1000.0
    if isinstance(auto, Plan):
        verdict.chosen = auto.profile
        _on_the_front(auto, tolerance, verdict)
        _finer("auto", auto, case, tolerance, verdict)
        _within_limits(auto, request, verdict)
    elif isinstance(auto, PlanError):
        _unreachable(case, auto, tolerance, verdict)
    robust = _attempt(case, "robust", request, verdict)
    if isinstance(robust, Plan):
        _finer("robust", robust, case, tolerance, verdict)
        _within_limits(robust, request, verdict)
        _robust_against_zvd(robust, auto, tolerance, verdict)
        if not isinstance(auto, Plan):
            verdict.findings.append("robust plans the tolerance but auto refuses it")
    return verdict
