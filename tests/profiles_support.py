"""Helpers shared by the profiles tests: move strategies and reading a stated fuel limit."""

from __future__ import annotations

import itertools
import math
import re

import numpy as np
import pytest
from hypothesis import strategies as st

from cfstream.errors import PlanError
from cfstream.profiles.multimode import pulse_width
from cfstream.profiles.onoff import MERGE_TOLERANCE, OnOffCommand
from cfstream.profiles.pulse_train import subset_sums
from cfstream.profiles.residual import residual


def switch_rounding(c: OnOffCommand) -> float:
    """How far the on-time measured from switch times may be off: touching pulses merge when
    within MERGE_TOLERANCE (relative to the duration), once per pulse at most."""
    return MERGE_TOLERANCE * max(c.duration, 1.0) * len(c.switch_times)


def stated_limit(error: PlanError) -> tuple[float, bool]:
    """The fuel a PlanError states as the largest that works, and whether it says 'just under'."""
    found = re.search(r"largest fuel that works is (just under )?([0-9.e+-]+) s", str(error))
    assert found, str(error)
    return float(found.group(2)), bool(found.group(1))


def fuel_below_bcb_limit(draw, distance: float, alpha: float, low: float = 0.01) -> float:
    """A fuel as a fraction of the bang-coast-bang limit 2 sqrt(|x_d| / alpha), beyond which no
    rest-to-rest on-off command exists."""
    return draw(st.floats(low, 0.9)) * 2.0 * math.sqrt(abs(distance) / alpha)


@st.composite
def moves(draw, mode_count: int | tuple[int, int] = 2):
    """(modes, fuel, alpha, distance): modes in 0.1..20 rad/s, either direction."""
    low, high = (mode_count, mode_count) if isinstance(mode_count, int) else mode_count
    count = draw(st.integers(low, high))
    modes = sorted(draw(st.lists(st.floats(0.1, 20.0), min_size=count, max_size=count)))
    if any(b <= a * (1 + 1e-6) for a, b in itertools.pairwise(modes)):
        modes = [modes[0] * 1.3**i for i in range(count)]  # distinct, still random
    alpha = draw(st.floats(0.1, 5.0))
    distance = draw(st.floats(0.5, 100.0)) * draw(st.sampled_from([1.0, -1.0]))
    return tuple(modes), fuel_below_bcb_limit(draw, distance, alpha), alpha, distance


def check_command(mm, fuel: float, distance: float, *, exact: bool) -> None:
    """Zero vibration, rest to rest at x_d, the fuel, and non-overlapping pulses."""
    c = mm.command
    assert np.max(residual(c, mm.modes)) < 1e-9
    assert abs(c.final_velocity) <= 1e-9 * c.peak_velocity
    assert c.distance == pytest.approx(distance, rel=1e-9)
    if exact:
        assert mm.fuel == fuel
    else:
        assert mm.fuel <= fuel
    assert c.fuel == pytest.approx(mm.fuel, rel=1e-12, abs=switch_rounding(c))
    starts = sorted(subset_sums(tuple(f.delay for f in mm.factors)))
    gaps = np.diff(starts)
    tau = pulse_width(len(mm.factors)) * mm.fuel
    if exact:
        assert np.all(gaps > tau)  # strictly apart, as the seed's Eq. (6)
    else:
        assert np.all(gaps >= tau * (1 - 1e-12))  # may touch at a branch top
    for f in mm.factors:  # each factor's delay is an odd multiple of its mode's half period
        assert f.delay == pytest.approx((2 * f.multiple + 1) * math.pi / f.mode, rel=1e-15)
        assert f.mode in f.cancels
