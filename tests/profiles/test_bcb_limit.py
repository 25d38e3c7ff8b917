"""Bang-coast-bang at its feasibility limit U = 2 sqrt(x_d / alpha): no coast, no refusal."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from cfstream.errors import PlanError
from cfstream.profiles.bang_coast_bang import bang_coast_bang


@given(distance=st.floats(1e-3, 1e3), alpha=st.floats(1e-2, 10.0))
def test_the_largest_fuel_is_accepted_and_moves_exactly(distance, alpha):
    fuel = 2.0 * math.sqrt(distance / alpha)
    command = bang_coast_bang(fuel, alpha, distance)
    assert command.levels == (1, -1, 0)
    assert command.distance == pytest.approx(distance, rel=1e-9)
    assert abs(command.final_velocity) <= 1e-9 * alpha * fuel


def test_a_fuel_above_the_limit_is_refused_with_the_limit():
    with pytest.raises(PlanError, match=r"largest fuel that works is 2\.82843"):
        bang_coast_bang(2.9, 1.0, 2.0)
