"""The paper's evaluation reproduced in simulation: PNG figures and summary.md.

``write_report`` runs the benchmark figures (cfstream.sim.paper.benchmark, Figs. 5-19) and the crane
figures (cfstream.sim.paper.crane, Figs. 22-24) and writes, for each, the paper's claim beside ours;
then the front beyond the paper (cfstream.sim.paper.front: every family's duration against its
worst-case residual on issue 16's box and on a second crane's, front.png and a table each).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from pathlib import Path

from cfstream.outfile import open_output
from cfstream.sim.metrics import Sampler
from cfstream.sim.paper import benchmark, crane
from cfstream.sim.paper import front as fronts
from cfstream.sim.paper.benchmark import Context, Entry
from cfstream.sim.plotting import pyplot

#: Sweep points per curve for the full report (the paper-like resolution).
FULL_POINTS = 200


def write_report(out: str | Path, sampler: Sampler, rule: str, *, points: int = FULL_POINTS,
                 progress: Callable[[str], None] = lambda _: None) -> list[Entry]:
    """Draw every figure into ``out`` and write ``out/summary.md``; returns the entries.
    ``out`` is made if missing, its parent must exist (FileNotFoundError otherwise).

    ``sampler`` and ``rule`` turn the crane's commands into 35 ms setpoints (the streamer's);
    ``points`` is the resolution of each sweep.
    """
    pyplot()  # fail early, before any work, when matplotlib is missing
    out = Path(out)
    out.mkdir(exist_ok=True)  # as mkdir(1) without -p: a typo in a parent is not created
    ctx = Context(str(out), points, progress)
    steps: list[tuple[str, Callable[[], Entry | list[Entry]]]] = [
        (f.__name__, functools.partial(f, ctx)) for f in benchmark.FIGURES]
    steps += [(f.__name__, functools.partial(f, ctx, sampler, rule)) for f in crane.FIGURES]
    entries: list[Entry] = []
    total = len(steps) + 1
    for i, (name, run) in enumerate(steps, 1):
        progress(f"[{i}/{total}] {name}")
        result = run()
        entries += result if isinstance(result, list) else [result]
    progress(f"[{total}/{total}] front")
    found = [fronts.front(case) for case in fronts.CASES]
    fronts.draw([(f, []) for f in found], str(out / "front.png"))
    with open_output(str(out / "summary.md"), "summary.md") as stream:
        stream.write(summary(entries, rule, points, found).encode())
    return entries


def summary(entries: list[Entry], rule: str, points: int, found: list[fronts.Front]) -> str:
    """summary.md: parameters, then one row per figure, the paper's claim beside ours, the
    figures we disagree with, and the front of every family on the two boxes (``found``)."""
    lines = [
        "# cfstream report: the paper's evaluation in simulation",
        "",
        "Benchmark (Figs. 5-19): three equal unit masses, springs solved for w1 = sqrt(2) rad/s"
        " and r = 4.4 (k1 = 19.0015, k2 = 1.3585), alpha = 0.5, undamped, x_d = 20; U = 5 s "
        "when x_d varies; x_d = 10 when U or r varies. Deflection = x3 - x1, evaluated exactly "
        f"(matrix-exponential closed form); {points} points per sweep.",
        "",
        "Crane (Figs. 22-24): l1 = 3.8 m, l2 = 2.3 m, 50 kg hook, 15 kg payload (modes 1.4515 "
        "and 2.6065 rad/s), linearized, undamped, behind an ideal rate-limited drive at "
        f"0.678 m/s^2, setpoints at 35 ms by the streamer's rule ({rule}). Fuel U = 2 V / alpha"
        " = 1 s: the paper's U = 2 s is not possible at 0.339 m/s and 0.678 m/s^2 (peak "
        "velocity alpha U / 2 would be 0.678 m/s); U = 1 s reproduces its CF-BCB arrival gap.",
        "",
        "Residual amplitudes are the modal amplitudes after the move, summed over modes with "
        "their deflection gains (the largest swing the free oscillation reaches).",
        "",
        "Verdict: agree when our numbers bear out every part of the claim, partly when some, "
        "disagree when none; the reason names the parts and the tolerance each was held to.",
        "",
        "| Fig. | what | paper | ours | verdict | why |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    ordered = sorted(entries, key=lambda e: int(e.figure))
    lines += [f"| {e.figure} | {e.title} | {e.claim} | {e.ours} | {e.verdict} | {e.why} |"
              for e in ordered]
    flagged = [e for e in ordered if e.verdict != "agree"]
    lines += ["", "Where our numbers disagree with the paper, in whole or in part: "
              + (", ".join(f"Fig. {e.figure} ({e.verdict})" for e in flagged) or "nowhere")
              + "."]
    lines += ["", "## The front (beyond the paper): duration against worst-case residual",
              "", "Every family auto offers, and bang-coast-bang, planned with the box as its "
              "uncertainty; the worst residual hook sway over the box on the plan's check grid "
              "and on a finer one (front.png; the robust design's swept front in "
              "docs/figures/front.png, by bench/front.py)."]
    for f in found:
        lines += ["", *fronts.table(f)]
    return "\n".join(lines) + "\n"
