"""Fuel-branch arithmetic (cfstream.profiles.branches), on the two-mode branches: the move
duration the budget search ranks candidates by, feasibility at t9 = t8 exactly, t9 when alpha U
underflows, the largest feasible fuel below the branch holding U = 1, and where the budget walk
stops. Mutation testing found each of these unpinned by the builders' tests."""

from __future__ import annotations

import math

import pytest

from cfstream.errors import PlanError
from cfstream.profiles import branches as branches_module
from cfstream.profiles.branches import (
    Branch,
    coast_start,
    duration,
    fits,
    largest_feasible,
)
from cfstream.profiles.closed_form import closed_form_two_mode, fastest_two_mode, two_mode_branch
from cfstream.profiles.planner import MoveRequest, plan


def test_duration_is_t9_plus_the_delays_plus_the_pulse_width():
    branch = Branch(0.0, 10.0, c=2.0, width=0.125, key=(0, 0))
    # t9 = 2 * 4 / (0.5 * 8) = 2, c = 2, w U = 1
    assert duration(branch, 8.0, 0.5, 4.0) == 5.0


def test_feasible_when_t9_equals_t8_exactly():
    assert coast_start(8.0, 0.5, 4.0) == 2.0
    assert fits(1.0, 0.125, 8.0, 0.5, 4.0)  # t8 = 1 + 0.125 * 8 = 2 = t9
    assert not fits(1.0 + 1e-12, 0.125, 8.0, 0.5, 4.0)


def test_t9_is_infinite_when_alpha_u_underflows():
    # alpha U = 1e-400 underflows to 0.0
    assert coast_start(1e-200, 1e-200, 1.0) == math.inf
    assert fits(0.0, 0.125, 1e-200, 1e-200, 1.0)  # inf >= t8: it "fits" ...
    with pytest.raises(PlanError):  # ... but the builders refuse the never-ending move
        plan("closed-form", MoveRequest(1.0, 1e-200, (1.0, 3.0), fuel=1e-200))


def test_the_budget_picks_a_branch_top_below_the_cap_when_that_is_faster():
    """w = (6.2, 24.7) rad/s, 84.8 m at 1.65 m/s^2, cap 11.5 s: the cap itself lands on branch
    (6, 3); the top of branch (5, 3), U = 11.19 s, is 48 ms faster. Ranking the candidates by
    anything but t9 + c + w U picks the cap."""
    w1, w2, cap, alpha, distance = 6.2, 24.7, 11.5, 1.65, 84.8
    at_cap = closed_form_two_mode(w1, w2, cap, alpha, distance)
    best = fastest_two_mode(w1, w2, cap, alpha, distance)
    assert at_cap.multiples == (6, 3)
    assert best.multiples == (5, 3)
    assert best.fuel == pytest.approx(11.1927, abs=1e-4)
    assert best.command.duration < at_cap.command.duration - 0.04


def test_the_largest_feasible_fuel_below_the_branch_of_u_one():
    """w = (10, 40) rad/s, 1 cm at 1 m/s^2: no fuel above 2 sqrt(0.01) = 0.2 s works, while
    U = 1 s already sits on branch m = 1. The answer lies on the branch of U = 0."""
    w1, w2, alpha, distance = 10.0, 40.0, 1.0, 0.01

    def branch_at(u):
        return two_mode_branch(w1, w2, u)

    assert branch_at(1.0).key != branch_at(0.0).key
    choice = largest_feasible(branch_at, alpha, distance)
    assert choice.branch.key == branch_at(0.0).key
    assert 0.0 < choice.fuel < 0.2
    on = branch_at(choice.fuel)
    assert fits(on.c, on.width, choice.fuel, alpha, distance)
    above = choice.fuel * 1.0001
    b = branch_at(above)
    assert not fits(b.c, b.width, above, alpha, distance)


def test_the_budget_walk_stops_at_the_cap(monkeypatch):
    """w2 = 1e4 rad/s: a branch every 5 ms of fuel. A 0.1 s cap spans 20 of them; the move
    (20 m at 0.5 m/s^2) stays feasible to 12.6 s, 2500 branches on: walking past the cap
    would hit MAX_BRANCHES and refuse a budget that is fine."""
    monkeypatch.setattr(branches_module, "MAX_BRANCHES", 50)
    best = fastest_two_mode(1.0, 1e4, 0.1, 0.5, 20.0)
    assert best.fuel <= 0.1


def test_the_budget_walk_stops_at_the_first_infeasible_branch(monkeypatch):
    """1 mm at 0.5 m/s^2 allows at most 2 sqrt(0.002) = 0.089 s of fuel, about 18 branches of
    a 1e4 rad/s mode; the 5 s cap is 1000 branches away and is never reached."""
    monkeypatch.setattr(branches_module, "MAX_BRANCHES", 100)
    best = fastest_two_mode(1.0, 1e4, 5.0, 0.5, 0.001)
    assert 0.0 < best.fuel < 0.09
    assert best.command.distance == pytest.approx(0.001, rel=1e-9)


def test_a_subnormal_distance_is_refused_not_divided_by_zero():
    # Found by the fuzzer (plan --distance 5e-324): the refusal's stated fuel was rounded
    # down by a quantum that underflowed to 0: ZeroDivisionError
    with pytest.raises(PlanError) as info:
        plan("closed-form", MoveRequest(distance=5e-324, alpha=0.678, modes=(1.45, 2.61),
                                        fuel=1.0))
    assert info.value.key == "fuel" and "the largest fuel that works is" in str(info.value)
