"""Sampler contracts that mutation testing found unpinned: interval_means is exact on any
ascending grid (also one ending inside the command, with a switch in its last interval), and
align's padded sequences are read-only like the setpoints they come from, and a period that
is not a positive finite number is refused naming it."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from scipy.integrate import quad

from profiles.errors import PlanError
from profiles.onoff import OnOffCommand
from streamer.sampler import align, interval_means, setpoints

COMMAND = OnOffCommand((0.0, 1.0, 3.0, 4.0), (1, 0, -1, 0), 0.5)


def exact_means(t):
    return [quad(lambda s: float(COMMAND.velocity(s)), a, b, points=[1.0, 3.0, 4.0])[0]
            / (b - a) for a, b in itertools.pairwise(t)]


@pytest.mark.parametrize("grid", [
    [0.0, 0.4, 0.8, 1.2],  # ends inside the command: the switch at 1.0 is in the last interval
    [0.5, 1.5, 2.95, 3.05],  # uneven, the switch at 3.0 in the last interval
    [0.0, 1.0, 2.0, 3.0, 4.0, 4.5],  # switches on grid points
])
def test_interval_means_are_exact_on_any_ascending_grid(grid):
    t = np.array(grid)
    np.testing.assert_allclose(interval_means(COMMAND, t), exact_means(t), atol=1e-12)


def test_aligned_sequences_are_read_only():
    short, long_ = setpoints(COMMAND, 0.5), setpoints(COMMAND, 0.25)
    for padded in align([short, long_]):
        assert not padded.flags.writeable
        with pytest.raises(ValueError):
            padded[-1] = 1.0


@pytest.mark.parametrize("period", [0.0, -0.035, math.nan, math.inf])
def test_a_period_that_is_not_positive_and_finite_is_refused(period):
    with pytest.raises(PlanError) as refused:
        setpoints(COMMAND, period)
    assert refused.value.key == "period"


def test_an_unknown_rule_is_refused_not_sampled_as_another():
    with pytest.raises(ValueError, match="unknown sampler rule 'middle'"):
        setpoints(COMMAND, 0.5, "middle")
