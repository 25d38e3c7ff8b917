"""The daemon's state: the positions it journals, and its operations' journal records."""

from __future__ import annotations

import pytest
from cfstream.streamer.daemon.journal import Journal, read_records
from cfstream.streamer.daemon.state import progress_positions, result_positions
from cfstream.streamer.loop.runner import AxisState, Progress


def test_unknown_positions_never_reach_the_journal(tmp_path):
    """A tick without feedback leaves NaN in a progress report, and an axis that never
    reported leaves None in a result: the daemon keeps the last known position instead of
    writing them (strict JSON refuses NaN, and the supervisor must not fail on it)."""
    progress = Progress(fraction=0.5, t=1.0, duration=2.0, axes={
        "trolley": AxisState(float("nan"), 0.3, None), "bridge": AxisState(1.5, 0.0, None)})
    summary = {"axes": {"trolley": {"position": None}, "bridge": {"position": 2.0}}}
    positions = {"trolley": 3.0}
    positions.update(progress_positions(progress))
    positions.update(result_positions(summary))
    assert positions == {"trolley": 3.0, "bridge": 2.0}
    with Journal(str(tmp_path / "journal.jsonl")) as journal:
        with pytest.raises(ValueError):  # why the guard matters: strict JSON refuses NaN
            journal.append("progress", job="000001", positions={"trolley": float("nan")})
        journal.append("progress", job="000001", positions=positions)
    assert read_records(str(tmp_path / "journal.jsonl"))[0][-1]["positions"] == positions
