"""Randomized attack on planning over an uncertainty box, the long run: random cranes and
boxes, modes_percent boxes of 1-3 modes, random moves and tolerances (the cases and the
invariants of tests/robust_fuzz_support.py, whose short run is
tests/profiles/test_robust_fuzz.py), each planned with ``auto`` and ``robust``.

Prints the cases run, auto's choices, the largest ratio of a plan's worst residual on the finer
grid to its tolerance (robust's and auto's; apart where the grid resolves the move's residual,
a phase step of at most RESOLVED, and where it does not), auto's CPU time per plan (median,
p95, max, the slowest case; per kind of box) and every finding at once. Exits 1 when anything
was found.

    nice -n 10 .venv/bin/python bench/fuzz_robust.py [--cases 2000] [--seed 0] [--minutes M]
        [--most-modes 3]
"""

from __future__ import annotations

import argparse
import collections
import sys
import time
from pathlib import Path

import cfstream.streamer  # noqa: F401  # before numpy: one BLAS thread, as cfstream runs

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import numpy as np
from robust_fuzz_support import RESOLVED, Case, Verdict, draw, judge

#: Cases between two progress lines (a run cut short still tells what it did).
EVERY = 100


def summary(verdicts: list[tuple[Case, Verdict]], seconds: float) -> None:
    """The figures of the cases so far."""
    ms = np.array([v.auto_ms for _, v in verdicts])
    kinds = collections.Counter(c.kind for c, _ in verdicts)
    choices = collections.Counter(v.chosen for _, v in verdicts)
    found = sum(bool(v.findings) for _, v in verdicts)
    print(f"{len(verdicts)} cases in {seconds:.0f} s; auto chose {dict(choices.most_common())}"
          f"; cases with findings {found}; auto's refusal judged in "
          f"{sum('refusal' in v.checked for _, v in verdicts)}, robust held to ZVD x ZVD in "
          f"{sum('zvd' in v.checked for _, v in verdicts)}", flush=True)
    for who in ("robust", "auto"):
        for resolved in (True, False):
            ratios = [(v.ratios[who], c.label) for c, v in verdicts if who in v.ratios
                      and (v.phases[who] <= RESOLVED) == resolved]
            if not ratios:
                continue
            worst, label = max(ratios)
            values = np.array([r for r, _ in ratios])
            print(f"  {who}, phase step {'<=' if resolved else '>'} {RESOLVED} rad: "
                  f"{len(ratios)} plans, worst / tolerance on the finer grid: max {worst:.6f}, "
                  f"median {np.median(values):.4f}, above 1: {int(np.sum(values > 1.0))}; "
                  f"the max at {label}")
    slowest = max(range(len(verdicts)), key=lambda i: verdicts[i][1].auto_ms)
    print(f"  auto CPU per plan: median {np.median(ms):.1f} ms, p95 "
          f"{np.percentile(ms, 95):.1f} ms, max {ms.max():.1f} ms at "
          f"{verdicts[slowest][0].label}", flush=True)
    for kind in sorted(kinds):
        of = np.array([v.auto_ms for c, v in verdicts if c.kind == kind])
        print(f"    {kind}: {of.size} cases, median {np.median(of):.1f} ms, p95 "
              f"{np.percentile(of, 95):.1f} ms, max {of.max():.1f} ms", flush=True)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", type=int, default=2000, help="cases in all")
    parser.add_argument("--seed", type=int, default=0, help="numpy RNG seed (default 0)")
    parser.add_argument("--minutes", type=float, default=None, help="stop after this long")
    parser.add_argument("--most-modes", type=int, default=3, choices=(1, 2, 3),
                        help="modes_percent boxes of at most this many modes (three: slow)")
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    verdicts: list[tuple[Case, Verdict]] = []
    start = time.perf_counter()
    skipped = 0
    while len(verdicts) < args.cases:
        if args.minutes is not None and time.perf_counter() - start > 60.0 * args.minutes:
            print(f"stopped after {args.minutes:g} min")
            break
        case = draw(rng, args.most_modes)
        if case is None:
            skipped += 1
            continue
        verdict = judge(case)
        verdicts.append((case, verdict))
        for finding in verdict.findings:  # at once: a run cut short still shows it
            print(f"--- finding: {finding}\n    case: {case.label}", flush=True)
        if len(verdicts) % EVERY == 0:
            summary(verdicts, time.perf_counter() - start)
    print(f"seed {args.seed}; {skipped} drawn above Nyquist (refused before planning) or with "
          f"more than {args.most_modes} modes, skipped")
    summary(verdicts, time.perf_counter() - start)
    return 1 if any(v.findings for _, v in verdicts) else 0


if __name__ == "__main__":
    sys.exit(main())
