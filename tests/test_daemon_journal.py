"""The journal: durable JSON lines, a torn last line tolerated, and replay after a crash."""

from __future__ import annotations

import json

from hypothesis import given, settings
from hypothesis import strategies as st

from streamer.journal import Journal, read_records, replay


def test_records_are_appended_as_one_json_line_each(tmp_path):
    path = str(tmp_path / "journal.jsonl")
    with Journal(path) as journal:
        journal.append("accepted", job="000001", name="a")
        journal.append("done", job="000001", positions={"trolley": 4.0})
    lines = (tmp_path / "journal.jsonl").read_text().splitlines()
    assert [json.loads(line)["event"] for line in lines] == ["accepted", "done"]
    assert json.loads(lines[1])["positions"] == {"trolley": 4.0}
    assert json.loads(lines[0])["ts"].endswith("Z")


def test_a_torn_last_line_is_skipped_and_the_next_append_starts_a_fresh_line(tmp_path):
    path = str(tmp_path / "journal.jsonl")
    with Journal(path) as journal:
        journal.append("accepted", job="000001", name="a")
    with open(path, "ab") as handle:
        handle.write(b'{"ts":"2024","event":"star')  # power lost mid-write
    records, skipped = read_records(path)
    assert [r["event"] for r in records] == ["accepted"] and skipped == 1
    with Journal(path) as journal:
        journal.append("started", job="000001")
    records, skipped = read_records(path)
    assert [r["event"] for r in records] == ["accepted", "started"] and skipped == 1


@settings(max_examples=60, deadline=None)
@given(events=st.lists(st.sampled_from(["accepted", "started", "progress", "done"]),
                       min_size=1, max_size=8),
       cut=st.floats(min_value=0.0, max_value=1.0))
def test_any_truncation_leaves_a_prefix_of_the_records(tmp_path_factory, events, cut):
    path = str(tmp_path_factory.mktemp("j") / "journal.jsonl")
    with Journal(path) as journal:
        written = [journal.append(event, job="000001") for event in events]
    with open(path, "rb") as handle:
        data = handle.read()
    with open(path, "wb") as handle:
        handle.write(data[:int(cut * len(data))])
    records, skipped = read_records(path)
    assert records == written[:len(records)]
    assert skipped <= 1
    with Journal(path) as journal:
        last = journal.append("aborted", job="000001")
    assert read_records(path)[0] == [*written[:len(records)], last]


def test_replay_finds_the_interrupted_job_the_queue_and_the_positions():
    records = [
        {"event": "accepted", "job": "000001", "name": "a", "file": "queue/000001-a.yaml"},
        {"event": "accepted", "job": "000002", "name": "b", "file": "queue/000002-b.yaml"},
        {"event": "accepted", "job": "000003", "name": "c", "file": "queue/000003-c.yaml"},
        {"event": "started", "job": "000001", "positions": {"trolley": 0.0}},
        {"event": "done", "job": "000001", "positions": {"trolley": 4.0}},
        {"event": "started", "job": "000002", "positions": {"trolley": 4.0}},
        {"event": "progress", "job": "000002", "positions": {"trolley": 2.5}},
        {"event": "held", "reason": "stop requested"},
    ]
    state = replay(records)
    assert [h.job for h in state.unfinished()] == ["000002", "000003"]
    assert state.jobs["000002"].state == "progress"
    assert state.jobs["000003"].state == "accepted"
    assert state.jobs["000003"].file == "queue/000003-c.yaml"
    assert [h.job for h in state.results()] == ["000001"]
    assert state.positions == {"trolley": 2.5}
    assert state.held == "stop requested"
    assert state.next_id == 4
    assert replay([*records, {"event": "released"}]).held is None


def test_a_terminal_event_is_final():
    state = replay([{"event": "accepted", "job": "000007", "name": "x"},
                    {"event": "rejected", "job": "000007", "reason": "bad"},
                    {"event": "started", "job": "000007"}])
    assert state.jobs["000007"].state == "rejected" and state.unfinished() == []
    assert state.next_id == 8


def test_unknown_positions_never_reach_the_journal(tmp_path):
    """A tick without feedback leaves NaN in a progress report, and an axis that never
    reported leaves None in a result: the daemon keeps the last known position instead of
    writing them (strict JSON refuses NaN, and the supervisor must not fail on it)."""
    from streamer.daemon import _progress_positions, _result_positions
    from streamer.runner import AxisState, Progress

    progress = Progress(fraction=0.5, t=1.0, duration=2.0, axes={
        "trolley": AxisState(float("nan"), 0.3, None), "bridge": AxisState(1.5, 0.0, None)})
    summary = {"axes": {"trolley": {"position": None}, "bridge": {"position": 2.0}}}
    positions = {"trolley": 3.0}
    positions.update(_progress_positions(progress))
    positions.update(_result_positions(summary))
    assert positions == {"trolley": 3.0, "bridge": 2.0}
    with Journal(str(tmp_path / "journal.jsonl")) as journal:
        journal.append("progress", job="000001", positions=positions)
