"""profiles benchmark: planning a two-mode command, a 10 000-point sensitivity curve, and the
same zero-vibration on-off problem solved numerically, side by side.

1. Planning: ``plan("closed-form", ...)`` (the seed's closed form, validation and the
   OnOffCommand included; target < 50 us median) and ``plan("multi-mode", ...)`` (the
   search over odd multiples) for the cases below.
2. A 10 000-point sensitivity curve (0.5 .. 1.5 w0): ``sensitivity_curve`` (one complex matrix
   product; target < 5 ms) against its peer, the direct sum ``residual`` on the same grid.
3. The peers of the closed form: the seed's pulse structure (4 accelerating then 4
   decelerating pulses of width U/8, the fuel fixed) with its 7 free start times solved by
   ``scipy.optimize.minimize(method="SLSQP")``: minimize the duration subject to zero
   vibration at both modes (the real and imaginary parts of the step transform), the distance
   x_d, and no overlap; started from evenly spaced pulses (a period T1 of the slow mode apart
   in all) with the deceleration placed by the centroid rule (so the start already moves x_d;
   only the vibration is left to fix). A solution counts only if it meets the constraints
   (V < 1e-6, distance to 1e-6). Two peers, both timed in this run:

   * ``SLSQP default``: scipy's default, the gradients of the objective and the constraints
     by finite differences (what calling ``minimize`` without ``jac`` gives). The target
     "closed form >= 1000x faster than the optimizer" is judged against this one.
   * ``SLSQP exact``: the same with exact gradients written out by hand for this problem
     (more than scipy gives for free; several times faster than the default), reported
     alongside because it is the stronger peer: against it the closed form is two orders of
     magnitude faster, not three.

   The closed form and the two peers take turns over several rounds, and each speed ratio
   is the median over the rounds of the ratio within each round: this machine's speed
   changes by half from one second to the next, and a ratio of two medians taken at
   different moments would carry that change. Printed per case: median times, the speed
   ratios SLSQP / closed form against both peers, and the duration ratio SLSQP / closed
   form (below 1: the optimizer found a shorter command than the closed form's structure).
   The last lines say PASS or MISS per target.

    .venv/bin/python bench/bench_profiles.py [--repeats 2100] [--optimizer-repeats 4] [--rounds 7]
"""

from __future__ import annotations

import argparse
import math
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass

import cfstream.streamer  # noqa: F401  # before numpy: one BLAS thread, as cfstream runs

# isort: split

import numpy as np
from scipy.optimize import minimize

from cfstream.profiles.closed_form import closed_form_two_mode
from cfstream.profiles.onoff import OnOffCommand
from cfstream.profiles.planner import MoveRequest, plan
from cfstream.profiles.residual import residual, sensitivity_curve


@dataclass(frozen=True)
class Case:
    name: str
    w1: float
    w2: float
    fuel: float
    alpha: float
    distance: float


PAPER_W1 = math.sqrt(2.0)
CASES = (
    Case("paper U=3", PAPER_W1, 4.4 * PAPER_W1, 3.0, 0.5, 20.0),
    Case("paper U=5", PAPER_W1, 4.4 * PAPER_W1, 5.0, 0.5, 20.0),
    Case("paper U=6", PAPER_W1, 4.4 * PAPER_W1, 6.0, 0.5, 20.0),
    Case("paper r=2", PAPER_W1, 2.0 * PAPER_W1, 5.0, 0.5, 10.0),
    Case("crane 4 m", 1.45, 2.61, 1.0, 0.678, 4.0),
    Case("crane 15 m", 1.45, 2.61, 1.0, 0.678, 15.0),
)


def median_seconds(run: Callable[[], object], repeats: int) -> float:
    """Median wall time (s) of one call of ``run`` over ``repeats`` calls."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        run()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def paired_rounds(
    *runs: tuple[Callable[[], object], int], rounds: int
) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """Time each ``(run, repeats)`` in turn, ``rounds`` times over: the median over the rounds
    of each one's median time (s), and of each one's time relative to the first's in the same
    round. Shared machines change speed by half within seconds; taking turns puts both sides
    of a ratio under the same conditions. The order rotates from round to round, so that
    none always comes first (after idle) or after another."""
    per_round = []
    indices = list(range(len(runs)))
    for k in range(rounds):
        first = k % len(runs)
        row = [0.0] * len(runs)
        for i in indices[first:] + indices[:first]:
            run, repeats = runs[i]
            row[i] = median_seconds(run, repeats)
        per_round.append(row)
    times = tuple(statistics.median(column) for column in zip(*per_round, strict=True))
    ratios = tuple(statistics.median(row[i] / row[0] for row in per_round)
                   for i in range(len(runs)))
    return times, ratios


# -- the numerical peer ------------------------------------------------------------------------


def optimized_command(case: Case, analytic: bool = True) -> tuple[OnOffCommand | None, float]:
    """SLSQP on the seed's pulse structure: the command (None unless it meets the
    constraints) and its duration. ``analytic``: exact gradients, else finite differences."""
    tau = case.fuel / 8.0
    signs = np.array([1.0] * 4 + [-1.0] * 4)
    modes = np.array([case.w1, case.w2])

    def starts(x: np.ndarray) -> np.ndarray:
        return np.concatenate(([0.0], x))

    def zero_vibration(x: np.ndarray) -> np.ndarray:
        # Steps: +sign at s, -sign at s + tau; sum_i A_i exp(j w t_i), real and imaginary.
        s = starts(x)
        phase = np.multiply.outer(modes, s)
        factor = (np.exp(1j * phase) * (1.0 - np.exp(1j * np.outer(modes, [tau])))) @ signs
        return np.concatenate((factor.real, factor.imag))

    def zero_vibration_jac(x: np.ndarray) -> np.ndarray:
        s = starts(x)
        terms = (1j * modes[:, None] * np.exp(1j * np.multiply.outer(modes, s))
                 * (1.0 - np.exp(1j * modes * tau))[:, None] * signs)[:, 1:]
        return np.vstack((terms.real, terms.imag))

    def distance(x: np.ndarray) -> np.ndarray:
        # Equal pulses of opposite signs: x(T) = alpha tau sum_k (-sign_k) s_k.
        return np.array([case.alpha * tau * -(signs @ starts(x)) - case.distance])

    distance_jac = np.array([case.alpha * tau * -signs[1:]])
    # Non-overlap: s_{k+1} - s_k - tau >= 0 for consecutive pulses (their order is fixed).
    gaps = np.eye(8)[1:] - np.eye(8)[:-1]
    overlap = {"type": "ineq", "fun": lambda x: gaps @ starts(x) - tau,
               "jac": lambda x: gaps[:, 1:]}
    span = 2.0 * math.pi / case.w1
    accelerating = np.arange(4) * max(span / 3.0, 1.5 * tau)
    t9 = 2.0 * case.distance / (case.alpha * case.fuel)  # the centroid rule (Eq. (13))
    start = np.concatenate((accelerating, max(t9, accelerating[-1] + 2 * tau) + accelerating))
    constraints = [{"type": "eq", "fun": zero_vibration, "jac": zero_vibration_jac},
                   {"type": "eq", "fun": distance, "jac": lambda x: distance_jac}, overlap]
    if not analytic:
        constraints = [{"type": c["type"], "fun": c["fun"]} for c in constraints]
    result = minimize(lambda x: x[-1] + tau, start[1:], method="SLSQP",
                      jac=(lambda x: np.eye(7)[-1]) if analytic else None,
                      constraints=constraints, options={"maxiter": 500, "ftol": 1e-12})
    s = starts(result.x)
    if not result.success or np.any(np.diff(s) < tau * (1 - 1e-9)):
        return None, math.nan
    # Checked independently of the optimizer's own constraint functions.
    command = OnOffCommand.from_pulses(s, [tau] * 8, signs, case.alpha)
    ok = (np.max(residual(command, modes)) < 1e-6
          and abs(command.distance - case.distance) < 1e-6 * case.distance)
    return (command, command.duration) if ok else (None, math.nan)


# -- report -----------------------------------------------------------------------------------


#: Targets of issue 2.
PLAN_TARGET_US = 50.0
CURVE_TARGET_MS = 5.0
SPEED_RATIO_TARGET = 1000.0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=2100,
                        help="closed-form calls (split over the rounds)")
    parser.add_argument("--optimizer-repeats", type=int, default=4,
                        help="optimizer calls per round")
    parser.add_argument("--rounds", type=int, default=7,
                        help="rounds in which the closed form and the optimizers take turns")
    args = parser.parse_args()
    if not 1 <= args.rounds <= args.repeats or args.optimizer_repeats < 1:
        parser.error("needs 1 <= --rounds <= --repeats and --optimizer-repeats >= 1")

    print("1+3. two-mode planning: closed form vs scipy SLSQP on the same pulse structure")
    print(f"{'':<11} {'-- median time per plan --':^47} {'-- speed ratio --':^17} "
          f"{'-- duration (s) --':^29}")
    print(f"{'case':<11} {'closed-form':>11} {'multi-mode':>11} {'SLSQP dflt':>11} "
          f"{'SLSQP exact':>11} {'dflt':>8} {'exact':>8} {'closed':>9} {'multi':>9} "
          f"{'SLSQP':>9} {'dur. ratio':>10}")
    closed_times, default_ratios, exact_ratios, duration_ratios = [], [], [], []
    for case in CASES:
        request = MoveRequest(distance=case.distance, alpha=case.alpha,
                              modes=(case.w1, case.w2), fuel=case.fuel)
        closed = plan("closed-form", request)
        multi = plan("multi-mode", request)
        median_seconds(lambda r=request: plan("closed-form", r), args.repeats)  # warm-up
        t_multi = median_seconds(lambda r=request: plan("multi-mode", r), args.repeats // 4)
        rounds = paired_rounds(
            (lambda r=request: plan("closed-form", r), args.repeats // args.rounds),
            (lambda c=case: optimized_command(c), args.optimizer_repeats),
            (lambda c=case: optimized_command(c, analytic=False), args.optimizer_repeats),
            rounds=args.rounds)
        (t_closed, t_exact, t_default), (_, r_exact, r_default) = rounds
        optimized, opt_duration = optimized_command(case)
        closed_times.append(t_closed)
        default_ratios.append(r_default)
        exact_ratios.append(r_exact)
        ratio = opt_duration / closed.command.duration
        if optimized is not None:
            duration_ratios.append(ratio)
        print(f"{case.name:<11} {t_closed * 1e6:9.1f}us {t_multi * 1e6:9.1f}us "
              f"{t_default * 1e3:9.2f}ms {t_exact * 1e3:9.2f}ms {r_default:7.0f}x "
              f"{r_exact:7.0f}x {closed.command.duration:9.3f} "
              f"{multi.command.duration:9.3f} {opt_duration:9.3f} {ratio:10.3f}"
              + ("" if optimized is not None else "  (SLSQP missed the constraints)"))
    print(f"speed ratio = SLSQP time / closed-form time, the median of {args.rounds} rounds "
          "in which the closed form and both peers take turns (so a change in the machine's "
          "speed reaches both sides of a ratio); times are medians over the rounds. dflt = "
          "scipy's default finite-difference gradients, exact = hand-written exact gradients; "
          "dur. ratio = SLSQP duration / closed-form duration (median "
          f"{statistics.median(duration_ratios) if duration_ratios else math.nan:.3f})")

    print()
    print("2. 10 000-point sensitivity curve (0.5 .. 1.5 w0), paper case U=5, w0 = w1")
    case = CASES[1]
    command = closed_form_two_mode(case.w1, case.w2, case.fuel, case.alpha,
                                   case.distance).command
    ratios, curve = sensitivity_curve(command, case.w1, points=10_000)
    direct = residual(command, ratios * case.w1)
    t_curve = median_seconds(lambda: sensitivity_curve(command, case.w1, points=10_000), 200)
    t_direct = median_seconds(lambda: residual(command, ratios * case.w1), 200)
    print(f"sensitivity_curve {t_curve * 1e3:.3f} ms (target < {CURVE_TARGET_MS:g} ms); direct "
          f"sum {t_direct * 1e3:.3f} ms; ratio {t_direct / t_curve:.1f}x; largest difference "
          f"{np.max(np.abs(curve - direct)):.1e}")

    slowest = max(closed_times) * 1e6
    verdicts = [
        (f"plan < {PLAN_TARGET_US:g} us median", slowest < PLAN_TARGET_US,
         f"slowest case {slowest:.1f} us, fastest {min(closed_times) * 1e6:.1f} us"),
        (f"curve < {CURVE_TARGET_MS:g} ms", t_curve * 1e3 < CURVE_TARGET_MS,
         f"{t_curve * 1e3:.3f} ms"),
    ]
    for peer, speed in (("SLSQP default (finite-difference gradients)", default_ratios),
                        ("SLSQP with hand-written exact gradients", exact_ratios)):
        verdicts.append((f">= {SPEED_RATIO_TARGET:g}x vs {peer}",
                         statistics.median(speed) >= SPEED_RATIO_TARGET,
                         f"median over the cases {statistics.median(speed):.0f}x "
                         f"(range {min(speed):.0f}-{max(speed):.0f}x)"))
    print()
    for what, ok, detail in verdicts:
        print(f"{'PASS' if ok else 'MISS'}  {what:<63} {detail}")


if __name__ == "__main__":
    main()
