"""The motion hand-off: jobs handed over one at a time, checkpointed, and each end recorded with
the hold it brings (only ``done`` lets the queue go on; a plan refused before motion is
rejected without a hold)."""

from __future__ import annotations

import threading
from types import SimpleNamespace

import pytest
from daemon_support import journalled, queued_file

from cfstream.errors import DriveError, PlanError
from cfstream.streamer.daemon.handoff import CHECKPOINT_S, MotionHandOff
from cfstream.streamer.daemon.motion import Outcome
from cfstream.streamer.daemon.state import DaemonState
from cfstream.streamer.daemon.telemetry import Totals
from cfstream.streamer.loop.runner import AxisState, Progress


class _Worker:
    """The motion thread's side of the hand-off, run by hand."""

    def __init__(self) -> None:
        self.cancel = threading.Event()
        self.started: list[object] = []
        self.progress: Progress | None = None
        self.outcome: Outcome | None = None

    def start_job(self, job, config, drives, sway):
        self.started.append(job)

    def take_outcome(self):
        outcome, self.outcome = self.outcome, None
        return outcome


class _Machine:
    """Drives that read the trolley at 2.0 m, counting the reads."""

    def __init__(self) -> None:
        self.config, self.drives, self.sway = "the config", {}, "the sway tracker"
        self.reads = 0

    def update_positions(self, positions):
        self.reads += 1
        positions["trolley"] = 2.0


def _result(status, reason="", position=1.5):
    summary = {"status": status, "reason": reason, "duration": 3.0,
               "axes": {"trolley": {"position": position}}}
    return SimpleNamespace(to_dict=lambda: summary, status=status, reason=reason, duration=3.0,
                           timing={"missed": 0}, record=None, residual_vibration=None,
                           max_deflection=None)


@pytest.fixture
def handoff(state):
    worker = _Worker()
    state = DaemonState(state.journal, state.spool, worker.cancel)
    return MotionHandOff(state, _Machine(), worker, Totals())


def _run_one(handoff, outcome):
    """Queue a job, hand it over, and let it end with ``outcome``; the journal's new
    records."""
    state = handoff.state
    item = state.accept(queued_file(state, "a.yaml"), via="spool")
    handoff.start_next()
    assert handoff.worker.started[-1] is item.job and state.current is item
    before = len(journalled(state))
    handoff.worker.outcome = outcome
    handoff.take_outcome()
    assert state.current is None
    return [(r["event"], r.get("reason")) for r in journalled(state)[before:]]


def test_done_lets_the_queue_go_on(handoff):
    assert _run_one(handoff, Outcome(result=_result("done"))) == [("done", None)]
    assert handoff.state.held is None and handoff.state.positions == {"trolley": 1.5}


@pytest.mark.parametrize("status", ["tripped", "cancelled", "failed", "something else"])
def test_any_other_end_of_a_move_holds_the_queue(handoff, status):
    ended = status if status != "something else" else "failed"
    assert _run_one(handoff, Outcome(result=_result(status, "why"))) == [
        (ended, "why"), ("held", f"{ended}: why (job 000001 a.yaml)")]


def test_a_cancelled_job_ends_with_the_reason_it_was_cancelled_for(handoff):
    state = handoff.state
    item = state.accept(queued_file(state, "a.yaml"), via="spool")
    handoff.start_next()
    state.cancel_current("daemon shutdown (SIGTERM)")
    assert handoff.worker.cancel.is_set()
    handoff.worker.outcome = Outcome(result=_result("cancelled", "cancel requested"))
    handoff.take_outcome()
    assert journalled(state)[-2]["reason"] == "daemon shutdown (SIGTERM)"
    assert state.held == f"cancelled: daemon shutdown (SIGTERM) (job {item.label()})"


def test_a_plan_refused_before_motion_is_rejected_without_a_hold(handoff):
    refused = PlanError("distance", "beyond the rail")
    assert _run_one(handoff, Outcome(error=refused)) == [
        ("rejected", f"refused before motion: {refused}")]
    assert handoff.state.held is None and handoff.machine.reads == 1  # only at the start


def test_an_error_during_the_move_fails_the_job_and_holds_at_the_positions_read(handoff):
    error = DriveError("no feedback for 3 ticks")
    assert _run_one(handoff, Outcome(error=error)) == [
        ("failed", str(error)), ("held", f"failed: {error} (job 000001 a.yaml)")]
    assert handoff.machine.reads == 2  # at the start and after the error


def test_nothing_starts_while_the_queue_is_held(handoff):
    state = handoff.state
    state.accept(queued_file(state), via="spool")
    state.hold("stopped by request")
    handoff.start_next()
    assert handoff.worker.started == [] and state.current is None


def test_progress_is_checkpointed_once_per_interval(handoff, monkeypatch):
    state = handoff.state
    state.accept(queued_file(state), via="spool")
    monkeypatch.setattr("time.monotonic", lambda: 100.0)
    handoff.start_next()
    handoff.worker.progress = Progress(fraction=0.5, t=1.0, duration=2.0,
                                       axes={"trolley": AxisState(0.4, 0.1, None)})
    for now in (100.0, 100.0 + CHECKPOINT_S / 2, 100.0 + CHECKPOINT_S,
                100.0 + 1.5 * CHECKPOINT_S):
        handoff.checkpoint(now)
    assert [r["event"] for r in journalled(state)] == ["accepted", "started", "progress"]
    handoff.checkpoint(100.0 + 2 * CHECKPOINT_S)
    assert journalled(state)[-1] == {"event": "progress", "job": "000001", "fraction": 0.5,
                                     "positions": {"trolley": 0.4}}
