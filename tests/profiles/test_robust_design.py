"""The numerical shaper design (profiles/robust.py): why a symmetric shaper loses nothing, that
the designs are symmetric, and that the shortest one found is the shortest, checked against a
program that does not assume the symmetry."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog

from cfstream.errors import PlanError
from cfstream.profiles.planner import MoveRequest, _trapezoid, plan
from cfstream.profiles.robust import (
    SI_MARGIN,
    SI_POINTS,
    design_for,
    unit_specified_insensitivity,
)
from cfstream.profiles.shapers import Shaper
from cfstream.profiles.uncertainty import Uncertainty, percent_grid
from cfstream.sim.paper.front import CASES, request


def _transform(amplitudes: np.ndarray, dt: float, w: np.ndarray) -> np.ndarray:
    return np.exp(1j * np.multiply.outer(w, np.arange(amplitudes.size) * dt)) @ amplitudes


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(0.0, 1.0), min_size=2, max_size=40).filter(lambda a: sum(a) > 0.01),
       st.lists(st.floats(0.1, 20.0), min_size=1, max_size=20))
def test_a_shaper_reversed_keeps_its_residual_and_the_average_of_both_is_no_worse(a, w):
    """The module docstring's reason the design may take its shapers symmetric."""
    a, w = np.asarray(a) / math.fsum(a), np.asarray(w)
    forward = np.abs(_transform(a, 0.1, w))
    assert np.abs(_transform(a[::-1], 0.1, w)) == pytest.approx(forward, abs=1e-12)
    average = np.abs(_transform(0.5 * (a + a[::-1]), 0.1, w))
    assert np.all(average <= forward + 1e-12)


def _second_box_design() -> Shaper:
    """The robust design of the front's second case (sim.paper.front: a shorter crane)."""
    r = request(CASES[1])
    assert r.uncertainty is not None
    shaper, worst = design_for(_trapezoid(r).command, r.uncertainty)
    assert shaper is not None and worst <= CASES[1].tolerance  # on the grid it was checked on
    return shaper


@pytest.mark.parametrize("shaper", [unit_specified_insensitivity(0.3, 0.05),
                                    _second_box_design()], ids=["si", "box"])
def test_designs_are_symmetric_and_their_residual_is_the_direct_sum(shaper):
    assert shaper.amplitudes == pytest.approx(shaper.amplitudes[::-1], abs=1e-12)
    times = np.asarray(shaper.times)
    assert times == pytest.approx(shaper.duration - times[::-1], abs=1e-12)
    assert min(shaper.amplitudes) > 0.0 and math.fsum(shaper.amplitudes) == pytest.approx(1.0)
    w = np.linspace(0.2, 12.0, 997)
    direct = np.abs(np.exp(1j * np.multiply.outer(w, times)) @ np.asarray(shaper.amplitudes))
    assert shaper.residual(w) == pytest.approx(direct, abs=1e-12)


def test_the_shortest_si_shaper_is_the_shortest_of_any_shape():
    """One impulse fewer, no positive shaper (symmetric or not) keeps V within the level on
    the design's frequencies: a relaxation (|S| bounded below by 64 of its projections)
    solved without the symmetry already exceeds it."""
    band, level = 0.3, 0.05
    shaper = unit_specified_insensitivity(band, level)
    dt = 2.0 * math.pi / 24.0
    count = round(shaper.duration / dt)  # one impulse fewer than the design's
    w = np.linspace(1.0 - band / 2.0, 1.0 + band / 2.0, SI_POINTS)
    phasors = np.exp(1j * np.multiply.outer(w, np.arange(count) * dt))
    angles = np.arange(64) * (2.0 * math.pi / 64)
    rows = (phasors[:, None, :] * np.exp(-1j * angles)[None, :, None]).real.reshape(-1, count)
    # variables: the impulses, then r; minimize r with each projection <= r and sum A = 1
    result = linprog(np.append(np.zeros(count), 1.0),
                     A_ub=np.hstack((rows, -np.ones((rows.shape[0], 1)))),
                     b_ub=np.zeros(rows.shape[0]),
                     A_eq=np.append(np.ones(count), 0.0)[None, :], b_eq=[1.0],
                     bounds=[(0.0, None)] * count + [(None, None)], method="highs")
    assert result.status == 0
    assert result.fun > level * SI_MARGIN
    # and the design itself is within it on those frequencies
    assert float(np.max(shaper.residual(w))) <= level * SI_MARGIN * (1 + 1e-9)


def _percent_request(tolerance: float, scale: float = 1.0) -> MoveRequest:
    """A move of one mode +-24.6 % whose sway gain is ``scale`` times 0.1254 m (a case the
    randomized attack, bench/fuzz_robust.py, found)."""
    modes, gains = (15.13886,), (0.1254 * scale,)
    unc = Uncertainty(percent_grid(modes, gains, 24.6), (np.asarray([modes]), np.asarray([gains])),
                      tolerance, "modes +-24.6 %")
    return MoveRequest(0.44426, 0.346, modes, velocity_limit=0.436, uncertainty=unc)


@pytest.mark.parametrize("scale", [1e-6, 1e3])
def test_the_design_does_not_depend_on_the_unit_of_the_sway(scale):
    """Sway gains and tolerance scaled alike give the same shaper: the program is written in
    units of the unshaped residual, not in metres, where HiGHS's absolute feasibility
    tolerance (1e-7) swallowed tolerances of 1e-7 m."""
    reference = _trapezoid(_percent_request(1.2e-7)).command
    shaper, _ = design_for(reference, _percent_request(1.2e-7).uncertainty)
    scaled, _ = design_for(reference, _percent_request(1.2e-7 * scale, scale).uncertainty)
    assert shaper is not None and scaled is not None
    assert scaled.duration == pytest.approx(shaper.duration, rel=1e-9)


def test_the_best_reachable_named_is_met_just_above_and_not_below():
    """A tolerance below reach is refused naming the same best reachable residual however
    far below it was asked (it was the 9-point design grid's, 8.2e-8 m, or 1.07e-7 m, where
    1.17e-7 m was still refused), and the best named is met 2 % above it, not 2 % below."""
    bests = []
    for tolerance in (1e-9, 1e-7):
        with pytest.raises(PlanError, match="best reachable") as refused:
            plan("robust", _percent_request(tolerance))
        bests.append(refused.value.best)
    assert bests[0] == pytest.approx(bests[1], rel=1e-6)
    met = plan("auto", _percent_request(bests[0] * 1.02))
    assert met.worst_residual <= bests[0] * 1.02
    with pytest.raises(PlanError, match="best reachable"):
        plan("auto", _percent_request(bests[0] * 0.98))
