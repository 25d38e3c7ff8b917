"""The three-mass benchmark: spring solver, its r >= sqrt(3) limit, and the modal model."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from cfstream.errors import ModelError
from cfstream.sim.modal import ModalModel
from cfstream.sim.three_mass import (
    ThreeMassParams,
    minimum_mode_ratio,
    three_mass_linear_model,
    three_mass_matrices,
    three_mass_modes,
    three_mass_springs,
)

masses = st.tuples(*[st.floats(0.2, 5.0)] * 3)


@settings(max_examples=80, deadline=None)
@given(masses, st.floats(0.1, 10.0), st.floats(1.0, 3.0))
def test_springs_round_trip_to_the_requested_modes(m, w1, stretch):
    r = minimum_mode_ratio(m) * stretch
    assume(stretch > 1.0 + 1e-6)
    params = ThreeMassParams(m, three_mass_springs(m, w1, r))
    mass, stiffness = three_mass_matrices(params)
    eig = np.sort(np.linalg.eigvals(np.linalg.solve(mass, stiffness)).real)
    assert abs(eig[0]) < 1e-9 * eig[2]  # the rigid-body mode
    assert_allclose(np.sqrt(eig[1:]), (w1, r * w1), rtol=1e-7)
    assert_allclose(three_mass_modes(params), (w1, r * w1), rtol=1e-9)


def test_equal_masses_need_a_mode_ratio_of_at_least_sqrt3():
    assert minimum_mode_ratio((1.0, 1.0, 1.0)) == pytest.approx(math.sqrt(3.0), rel=1e-12)
    k1, k2 = three_mass_springs((2.0, 2.0, 2.0), 1.0, math.sqrt(3.0))  # the double root
    assert k1 == pytest.approx(k2, rel=1e-6)
    with pytest.raises(ModelError, match=r"r >= 1\.73205 \(sqrt\(3\) when equal\)") as err:
        three_mass_springs((1.0, 1.0, 1.0), math.sqrt(2.0), 1.7)
    assert err.value.key == "r"


@pytest.mark.parametrize(("bad", "key"), [((0.0, 2.0), "w1"), ((math.nan, 2.0), "w1"),
                                          ((1.0, 1.0), "r"), ((1.0, 0.5), "r")])
def test_bad_mode_arguments_are_named(bad, key):
    with pytest.raises(ModelError) as refused:
        three_mass_springs((1.0, 1.0, 1.0), *bad)
    assert refused.value.key == key


def test_paper_benchmark_springs():
    params = ThreeMassParams.from_modes(math.sqrt(2.0), 4.4)
    assert_allclose(params.springs, (19.0015, 1.3585), atol=1e-4)
    assert_allclose(three_mass_modes(params), (math.sqrt(2.0), 4.4 * math.sqrt(2.0)))


@settings(max_examples=40, deadline=None)
@given(masses, st.floats(0.5, 50.0), st.floats(0.5, 50.0))
def test_quasi_static_deflection_matches_the_force_balance(m, k1, k2):
    # Under a steady acceleration a the springs carry (m2 + m3) a and m3 a, so
    # x3 - x1 = -(m2 + m3) a / k1 - m3 a / k2 and x3 - x_cm follows from the same balance.
    model = three_mass_linear_model(ThreeMassParams(m, (k1, k2)))
    w = np.array(model.frequencies)
    deflection = np.dot(model.deflection_gains, 1.0 / w**2)
    assert_allclose(deflection, -(m[1] + m[2]) / k1 - m[2] / k2, rtol=1e-7)
    x2 = -(m[1] + m[2]) / k1
    x3 = x2 - m[2] / k2
    centre = (m[1] * x2 + m[2] * x3) / sum(m)
    assert_allclose(np.dot(model.observed_gains, 1.0 / w**2), x3 - centre, rtol=1e-7,
                    atol=1e-12)


def test_overdamped_modes_are_refused():
    with pytest.raises(ModelError, match="damping_ratio"):
        ModalModel((1.0,), 1.0, (1.0,), (1.0,))
