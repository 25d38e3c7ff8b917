"""Helpers shared by the profiles tests: move strategies and reading a stated fuel limit."""

from __future__ import annotations

import itertools
import math
import re

from hypothesis import strategies as st

from profiles.errors import PlanError
from profiles.onoff import MERGE_TOLERANCE, OnOffCommand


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
