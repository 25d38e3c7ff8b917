"""The journal: durable JSON lines, a torn last line tolerated, and replay after a crash."""

from __future__ import annotations

import errno
import json
import os

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cfstream.streamer.daemon.journal import Journal, compacted, read_records, replay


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


_JOB_EVENTS = ["accepted", "started", "progress", "done", "tripped", "rejected", "aborted"]


@st.composite
def journals(draw):
    """Random daemon journals: jobs arriving, moving and ending in any order, holds, positions."""
    records, next_job = [], 1
    for _ in range(draw(st.integers(0, 40))):
        kind = draw(st.sampled_from(["new", "event", "held", "released"]))
        if kind == "new" or next_job == 1:
            job = f"{next_job:06d}"
            next_job += draw(st.integers(1, 3))  # ids may have gaps (a dropped submission)
            records.append({"event": "accepted", "job": job, "name": f"j{job}",
                            "file": f"queue/{job}-j.yaml"})
        elif kind == "event":
            job = f"{draw(st.integers(1, next_job - 1)):06d}"
            record = {"event": draw(st.sampled_from(_JOB_EVENTS[1:])), "job": job}
            if draw(st.booleans()):
                record["positions"] = {draw(st.sampled_from(["trolley", "bridge"])):
                                       draw(st.floats(-10, 10))}
            records.append(record)
        else:
            records.append({"event": kind, "reason": "r"} if kind == "held" else
                           {"event": kind})
    return records


@settings(max_examples=150, deadline=None)
@given(records=journals(), keep=st.integers(0, 5))
def test_a_compacted_journal_replays_to_the_same_state(records, keep):
    from cfstream.streamer.daemon.journal import compacted

    before = replay(records)
    after = replay(compacted(before, keep))
    assert after.next_id == before.next_id
    assert after.positions == before.positions
    assert after.held == before.held
    assert [(h.job, h.name, h.file, h.state) for h in after.unfinished()] == \
        [(h.job, h.name, h.file, h.state) for h in before.unfinished()]
    kept = list(before.results())[-keep:] if keep else []
    assert [(h.job, h.name, h.state, h.record) for h in after.results()] == \
        [(h.job, h.name, h.state, {**h.record, "name": h.name}) for h in kept]  # named


def test_compact_keeps_the_old_file_and_goes_on_appending_to_the_new_one(tmp_path):
    path = str(tmp_path / "journal.jsonl")
    with Journal(path) as journal:
        for i in range(1, 201):
            job = f"{i:06d}"
            journal.append("accepted", job=job, name=f"m{i}", file=f"queue/{job}-m.yaml")
            journal.append("started", job=job, positions={"trolley": i - 1.0})
            journal.append("done", job=job, name=f"m{i}", positions={"trolley": float(i)})
        journal.append("accepted", job="000201", name="waiting", file="queue/000201-w.yaml")
        journal.append("held", reason="tripped: test")
        old = (tmp_path / "journal.jsonl").read_bytes()
        size = journal.size
        assert journal.compact(keep_results=3) == 601 + 1 - 6
        assert journal.size < size / 50
        journal.append("released")
    assert (tmp_path / "journal.jsonl.1").read_bytes() == old
    records, skipped = read_records(path)
    assert skipped == 0
    assert [r["event"] for r in records] == ["done"] * 3 + ["accepted", "compacted", "held",
                                                             "released"]
    state = replay(records)
    assert state.next_id == 202 and state.positions == {"trolley": 200.0}
    assert [h.job for h in state.unfinished()] == ["000201"] and state.held is None
    assert not list((tmp_path).glob("*.tmp")) and not list(tmp_path.glob(".*.tmp"))


def test_results_come_in_the_order_the_jobs_ended_before_and_after_compaction():
    """A job queued behind a running one can end first (rejected on a reload, say): status
    lists results in the order they ended, and a compacted journal keeps that order."""
    from cfstream.streamer.daemon.journal import compacted

    records = [{"event": "accepted", "job": "000001", "name": "long"},
               {"event": "accepted", "job": "000002", "name": "short"},
               {"event": "started", "job": "000001"},
               {"event": "rejected", "job": "000002", "reason": "v_max"},
               {"event": "done", "job": "000001"},
               {"event": "accepted", "job": "000003", "name": "next"}]
    for state in (replay(records), replay(compacted(replay(records), keep_results=10))):
        assert [h.job for h in state.results()] == ["000002", "000001"]
        assert [h.job for h in state.unfinished()] == ["000003"]
    assert [h.job for h in replay(compacted(replay(records), 1)).results()] == ["000001"]


def test_a_hand_edited_nan_is_skipped_like_a_torn_line(tmp_path):
    """The journal is strict JSON: a NaN read back would make the next compaction fail to
    write it (ValueError at every start, the journal being still too big)."""
    path = tmp_path / "journal.jsonl"
    path.write_text('{"event": "done", "job": "000001", "duration": NaN}\n'
                    '{"event": "done", "job": "000002", "duration": 1.5}\n')
    records, skipped = read_records(str(path))
    assert skipped == 1 and [r["job"] for r in records] == ["000002"]


def test_a_move_that_ended_other_than_done_holds_the_queue_without_its_held_record():
    """The daemon journals a move's end, then ``held``: a crash between the two left a
    journal whose replay let the queue go on after a trip (the next job ran by itself)."""
    moved = [{"event": "accepted", "job": "000001", "name": "a"},
             {"event": "started", "job": "000001"}]
    tripped = {"event": "tripped", "job": "000001", "reason": "following error"}
    held = "tripped: following error (job 000001 a)"  # the daemon's own wording
    assert replay([*moved, tripped]).held == held
    assert replay([*moved, tripped, {"event": "held", "reason": held}]).held == held
    assert replay([*moved, tripped, {"event": "released"}]).held is None
    for event in ("cancelled", "failed", "aborted"):
        assert replay([*moved, {"event": event, "job": "000001"}]).held == (
            f"{event}:  (job 000001 a)")
    for event in ("done", "rejected"):  # rejected after started: refused before motion
        assert replay([*moved, {"event": event, "job": "000001"}]).held is None
    queued = [moved[0], {"event": "cancelled", "job": "000001", "reason": "dropped"}]
    assert replay(queued).held is None  # it never moved
    assert replay([*moved, {"event": "done", "job": "000001"}, tripped]).held is None  # final


def _failing_after(monkeypatch, calls: int, error: int = errno.ENOSPC):
    """os.write writes half of what it is given; the ``calls``-th call and later fail."""
    write, made = os.write, []

    def torn(fd, data):
        made.append(fd)
        if len(made) >= calls:
            raise OSError(error, os.strerror(error))
        return write(fd, memoryview(data)[:max(1, len(data) // 2)])

    monkeypatch.setattr(os, "write", torn)


@pytest.mark.parametrize("calls", [1, 2, 5])
def test_a_failed_append_is_cut_back_off_and_the_next_record_is_whole(tmp_path, monkeypatch,
                                                                       calls):
    """B2: a write torn by a full disk stayed in the file, and the next record was appended
    to it: both lost as one unreadable line."""
    path = str(tmp_path / "journal.jsonl")
    with Journal(path) as journal:
        first = journal.append("accepted", job="000001", name="a")
        size = journal.size
        with monkeypatch.context() as patched:
            _failing_after(patched, calls)
            with pytest.raises(OSError, match="No space"):
                journal.append("accepted", job="000002", name="b")
        assert journal.size == size
        last = journal.append("accepted", job="000003", name="c")
    assert read_records(path) == ([first, last], 0)


def test_an_append_whose_cut_back_fails_too_leaves_the_next_record_on_its_own_line(
        tmp_path, monkeypatch):
    path = str(tmp_path / "journal.jsonl")
    with Journal(path) as journal:
        first = journal.append("accepted", job="000001", name="a")
        with monkeypatch.context() as patched:
            _failing_after(patched, 2)
            patched.setattr(os, "ftruncate", lambda fd, size: (_ for _ in ()).throw(
                OSError(errno.EIO, "I/O error")))
            with pytest.raises(OSError):
                journal.append("accepted", job="000002", name="b")
        last = journal.append("started", job="000001")
    assert read_records(path) == ([first, last], 1)  # the torn half is one line, skipped


def test_a_failed_fsync_is_cut_back_off_too(tmp_path, monkeypatch):
    path = str(tmp_path / "journal.jsonl")
    fsync, calls = os.fsync, []

    def fails_once(fd):
        calls.append(fd)
        if len(calls) == 1:
            raise OSError(errno.EIO, "I/O error")
        fsync(fd)

    with Journal(path) as journal:
        first = journal.append("accepted", job="000001", name="a")
        monkeypatch.setattr(os, "fsync", fails_once)
        with pytest.raises(OSError, match="I/O error"):
            journal.append("started", job="000001")
    assert read_records(path) == ([first], 0)


def test_compaction_keeps_every_finished_job_left_unfiled():
    """B3: a finished job's file left in queue/ must stay known to the journal after any
    number of compactions, or a restart takes it for a new job."""
    records = [{"event": "accepted", "job": "000001", "name": "a",
                "file": "queue/000001-a.yaml"},
               {"event": "done", "job": "000001", "unfiled": True}]
    for n in range(2, 30):
        job = f"{n:06d}"
        records += [{"event": "accepted", "job": job, "name": "x", "file": f"queue/{job}-x.yaml"},
                    {"event": "done", "job": job}]
    again = replay(compacted(replay(records), 10))
    assert again.jobs["000001"].file == "queue/000001-a.yaml"
    assert again.jobs["000001"].record.get("unfiled") is True
    assert len(list(again.results())) == 11
