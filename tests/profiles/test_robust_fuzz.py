"""The randomized attack on planning over an uncertainty box, short: a few dozen cases of
tests/robust_fuzz_support.py (random cranes and boxes, modes_percent boxes, moves and
tolerances), each planned with auto and robust and held to its invariants; the long run is
bench/fuzz_robust.py."""

from __future__ import annotations

import numpy as np
import pytest
from robust_fuzz_support import draw, judge


def _case(seed: int):
    """The first case seed ``seed`` draws that plans in well under a second: three modes are
    left to the long run (a wide three-mode box takes auto up to 80 s)."""
    rng = np.random.default_rng(seed)
    while (case := draw(rng, most_modes=2)) is None:
        pass
    return case


@pytest.mark.parametrize("seed", range(60))
def test_auto_and_robust_keep_their_invariants(seed):
    """No traceback, refusals in one line naming a best reachable that is met just above it,
    auto on the front, robust within the tolerance on a finer grid and no longer than ZVD x
    ZVD where that meets it, the setpoints within v_max and a_max; a long move over a wide
    box included (test_auto's long move is the case that found it)."""
    case = _case(seed)
    verdict = judge(case)
    assert not verdict.findings, case.label
