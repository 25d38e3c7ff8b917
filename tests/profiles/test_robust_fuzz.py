"""The randomized attack on planning over an uncertainty box, short: a few dozen cases of
tests/robust_fuzz_support.py (random cranes and boxes, modes_percent boxes, moves and
tolerances), each planned with auto and robust and held to its invariants; the long run is
bench/fuzz_robust.py."""

from __future__ import annotations

import numpy as np
import pytest
from robust_fuzz_support import RESOLVED, draw, judge, phase_step

from cfstream.profiles.planner import MoveRequest, plan
from cfstream.profiles.uncertainty import Uncertainty, percent_grid, worst_residual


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
    ZVD where that meets it, the setpoints within v_max and a_max (where the grid resolves
    the move's residual: see the test below for where it does not)."""
    case = _case(seed)
    verdict = judge(case)
    assert not verdict.findings, case.label


def _aliased() -> MoveRequest:
    """A 19 m move at 0.21 m/s over a mode of 4.75 rad/s +-37 % (bench/fuzz_robust.py, seed
    0): the coast's factor |sin(w d / 2)| of the residual turns by 7 rad between neighbouring
    points of the 49-point exchange grid."""
    modes, gains = (4.75155,), (0.8297,)
    unc = Uncertainty(percent_grid(modes, gains, 37.43), (np.asarray([modes]), np.asarray([gains])),
                      6.59e-05, "modes +-37.43 %")
    return MoveRequest(-19.039, 2.285, modes, velocity_limit=0.2105, uncertainty=unc)


@pytest.mark.xfail(strict=True, reason="known limit, reported: the design and the checks "
                                       "evaluate the box on grids, and a long move's residual "
                                       "oscillates between their points (4.4 times the "
                                       "tolerance on 385 points here)")
def test_robust_is_within_the_tolerance_between_the_grid_points_of_a_long_move():
    p = plan("robust", _aliased())
    assert phase_step(p, 1) > RESOLVED
    assert worst_residual(p.command, p.uncertainty, 385) <= 6.59e-05
