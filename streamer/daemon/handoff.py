"""The supervisor's side of the motion thread: jobs handed over, checkpointed and ended.

The supervisor and the motion thread (:mod:`~cfstream.streamer.daemon.motion`) meet at three
points only: a job handed over (:meth:`MotionHandOff.start_next`), a cancel event
(:meth:`~cfstream.streamer.daemon.state.DaemonState.cancel_current`) and an outcome
(:meth:`MotionHandOff.take_outcome`), plus a read-only progress snapshot. Everything here
runs on the supervisor's thread.

Jobs run one at a time in arrival order, and the queue goes on only after a job ended
``done``. Any other end of a move (tripped, cancelled, stopped, shut down, failed) holds the
queue, because the load is not where the next job expects it; a person releases it with
``cfstream resume``. So does a load that sways above its axis's residual_tolerance in a way
no cancelling motion can calm (:func:`~cfstream.streamer.loop.sequence.sway_refusal`): the
next job stays queued, and the hold names the amplitude.
"""

from __future__ import annotations

import logging
import time

from cfstream.errors import CfstreamError, InputError
from cfstream.streamer.daemon.journal import TERMINAL_EVENTS
from cfstream.streamer.daemon.machine import Machine
from cfstream.streamer.daemon.motion import MotionWorker
from cfstream.streamer.daemon.spool import QueuedJob
from cfstream.streamer.daemon.state import DaemonState, result_positions
from cfstream.streamer.daemon.telemetry import Totals
from cfstream.streamer.loop.runner import JobResult
from cfstream.streamer.loop.sequence import sway_refusal

log = logging.getLogger("cfstream.daemon")

#: how often a running job's position is checkpointed into the journal (s)
CHECKPOINT_S = 0.5


class MotionHandOff:
    """Hands ``state``'s queued jobs to ``worker`` to run on ``machine``'s drives; each
    finished move's figures are added to ``totals``."""

    def __init__(self, state: DaemonState, machine: Machine, worker: MotionWorker,
                 totals: Totals) -> None:
        self.state = state
        self.machine = machine
        self.worker = worker
        self.totals = totals
        self._next_checkpoint = 0.0

    def start_next(self) -> None:
        """Start the next queued job, if one may start (see
        :meth:`~cfstream.streamer.daemon.state.DaemonState.may_start_next`)."""
        if not self.state.may_start_next():
            return
        self.machine.update_positions(self.state.positions)
        refusal = self._sway_refusal(self.state.queue[0])
        if refusal is not None:
            self.state.hold(f"{refusal} (job {self.state.queue[0].label()} waits)")
            return
        item = self.state.start_next()
        if item is None:  # the start could not be journalled: the job waits (disk fault)
            return
        self._next_checkpoint = time.monotonic() + CHECKPOINT_S
        self.worker.start_job(item.job, self.machine.config, self.machine.drives,
                              self.machine.sway)

    def _sway_refusal(self, item: QueuedJob) -> str | None:
        """Why ``item`` may not start into the sway its axes carry; None when it may. A
        check that fails (no feedback, say) is left to the job, whose run fails the same."""
        try:
            return sway_refusal(item.job, self.machine.config, self.machine.drives,
                                self.machine.sway)
        except CfstreamError:
            return None

    def checkpoint(self, now: float) -> None:
        """Journal the running job's progress, once every CHECKPOINT_S (``now`` on the
        monotonic clock)."""
        if self.state.current is None or now < self._next_checkpoint:
            return
        self._next_checkpoint = now + CHECKPOINT_S
        progress = self.worker.progress
        if progress is not None:
            self.state.checkpoint(progress)

    def take_outcome(self) -> None:
        """Record how the running job ended, once it has."""
        outcome = self.worker.take_outcome()
        if outcome is None:
            return
        item = self.state.end_current()
        if item is None:
            return
        if outcome.error is not None:
            self._ended_with_error(item, outcome.error)
            return
        assert outcome.result is not None  # an outcome holds a result or an error
        self._ended_with_result(item, outcome.result)

    def _ended_with_result(self, item: QueuedJob, result: JobResult) -> None:
        self.totals.move_ended(item.job_id, result)
        summary = result.to_dict()
        self.state.positions.update(result_positions(summary))
        status = str(summary.get("status", "failed"))
        if status not in TERMINAL_EVENTS:
            status = "failed"
        cancel_reason = self.state.cancel_reason
        reason = cancel_reason if status == "cancelled" and cancel_reason else (
            summary.get("reason") or "")
        self.state.terminal(status, item.job_id, item.name, item.path, reason, summary)
        if status != "done":
            self.state.hold(f"{status}: {reason} (job {item.label()})")

    def _ended_with_error(self, item: QueuedJob, error: BaseException) -> None:
        if isinstance(error, InputError):  # refused at plan time: nothing moved, no hold
            self.state.terminal("rejected", item.job_id, item.name, item.path,
                                f"refused before motion: {error}")
            return
        if not isinstance(error, CfstreamError):
            log.error("job %s: unexpected error", item.label(), exc_info=error)
        self.machine.update_positions(self.state.positions)
        self.state.terminal("failed", item.job_id, item.name, item.path, str(error))
        self.state.hold(f"failed: {error} (job {item.label()})")
