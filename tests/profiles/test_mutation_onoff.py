"""On-off command construction that mutation testing found unpinned: the switch-merge
tolerance scales with the command's end (the latest pulse end), with 1 s as its floor, in
both builders (from_pulses and from_pulse_train)."""

from __future__ import annotations

import pytest
from cfstream.profiles.onoff import MERGE_TOLERANCE, OnOffCommand

from cfstream.errors import PlanError

#: Two pulses of each sign, the second of each starting ``gap`` after the first one ends;
#: the last ends at 230 s, so touching means within MERGE_TOLERANCE * 230 s.
STARTS = (0.0, 40.0, 150.0, 190.0)
WIDTH = 40.0
SIGNS = (1, 1, -1, -1)
END = 230.0


def _train(gap: float) -> tuple[list[float], list[float], list[int]]:
    starts = [STARTS[0], STARTS[1] + gap, STARTS[2], STARTS[3] + gap]
    return starts, [WIDTH] * 4, list(SIGNS)


def _build(builder: str, starts, widths, signs) -> OnOffCommand:
    if builder == "pulses":
        return OnOffCommand.from_pulses(starts, widths, signs, 0.5)
    return OnOffCommand.from_pulse_train(starts, widths[0], signs, 0.5)


@pytest.mark.parametrize("builder", ["pulses", "pulse_train"])
def test_a_gap_within_the_tolerance_of_a_long_command_merges(builder):
    """A gap of 0.9 * 1e-12 * 230 s is far more than 1e-12 s, and than 1e-12 times any one
    pulse's start or end but the last: only the command's end makes it a touch."""
    gap = 0.9 * MERGE_TOLERANCE * END
    c = _build(builder, *_train(gap))
    assert c.levels == (1, 0, -1, 0)
    assert c.switch_times == pytest.approx((0.0, 80.0, 150.0, 230.0), abs=1e-9)
    assert c.fuel == pytest.approx(160.0, abs=1e-9)


@pytest.mark.parametrize("builder", ["pulses", "pulse_train"])
def test_a_gap_beyond_the_tolerance_of_a_long_command_is_a_coast(builder):
    gap = 1.5 * MERGE_TOLERANCE * END
    c = _build(builder, *_train(gap))
    assert c.levels == (1, 0, 1, 0, -1, 0, -1, 0)
    assert len(c.switch_times) == 8


@pytest.mark.parametrize("builder", ["pulses", "pulse_train"])
def test_an_overlap_within_the_tolerance_of_a_long_command_merges(builder):
    starts, widths, signs = _train(-0.9 * MERGE_TOLERANCE * END)
    assert _build(builder, starts, widths, signs).levels == (1, 0, -1, 0)
    starts, widths, signs = _train(-1.5 * MERGE_TOLERANCE * END)
    with pytest.raises(PlanError, match="overlap"):
        _build(builder, starts, widths, signs)


@pytest.mark.parametrize("builder", ["pulses", "pulse_train"])
def test_the_tolerance_of_a_short_command_is_that_of_one_second(builder):
    """A 20 ms command: gaps and overlaps of 0.5e-12 s are touches (the floor is 1e-12 s,
    not 1e-12 times the 20 ms), so the four pulses are one bang-bang."""
    gap = 0.5 * MERGE_TOLERANCE
    starts = [0.0, 0.005 + gap, 0.010, 0.015 + gap]  # the third starts gap before the 2nd ends
    c = _build(builder, starts, [0.005] * 4, [1, 1, -1, -1])
    assert c.levels == (1, -1, 0)
    assert c.switch_times == pytest.approx((0.0, 0.010, 0.020), abs=1e-11)


@pytest.mark.parametrize("builder", ["pulses", "pulse_train"])
def test_a_pulse_touching_one_of_the_other_sign_switches_level_there(builder):
    """+1 on [0, 1], -1 on [2, 3], +1 on [3, 4]: the third touches the second, whose sign is
    not its own (though it is the first pulse's): a switch from -1 to +1 at 3, no extension."""
    c = _build(builder, [0.0, 2.0, 3.0], [1.0] * 3, [1, -1, 1])
    assert c.switch_times == (0.0, 1.0, 2.0, 3.0, 4.0)
    assert c.levels == (1, 0, -1, 1, 0)
    assert c.fuel == 3.0


@pytest.mark.parametrize("builder", ["pulses", "pulse_train"])
def test_a_pulse_touching_one_of_its_sign_extends_it_after_a_sign_change(builder):
    """+1 on [0, 1], -1 on [1, 2] and -1 on [2, 3]: one switch to -1 at 1, none at 2."""
    c = _build(builder, [0.0, 1.0, 2.0], [1.0] * 3, [1, -1, -1])
    assert c.switch_times == (0.0, 1.0, 3.0)
    assert c.levels == (1, -1, 0)
    assert c.velocity(3.0) == pytest.approx(-0.5)
