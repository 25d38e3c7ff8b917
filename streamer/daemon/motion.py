"""The daemon's motion thread: runs one job at a time and keeps the systemd watchdog fed.

The supervisor hands a job over with :meth:`MotionWorker.start_job`; the thread runs it to its
end and leaves an :class:`Outcome`, then wakes the supervisor. While a job runs, the runner's
control loop calls ``on_cycle`` once per tick, which kicks the watchdog pinger and notes the
wake-up for the supervisor (:mod:`~cfstream.streamer.daemon.cadence`: it keeps off the GIL
around the next one) and nothing else; between jobs the thread's idle wait kicks it. The
runner's progress reports (immutable snapshots: fraction done, axis positions) are kept for
the supervisor to read, lock-free.
"""

from __future__ import annotations

import contextlib
import logging
import queue
import threading
from collections.abc import Callable, Mapping
from dataclasses import dataclass

from cfstream.drivers.base import Drive
from cfstream.streamer.config import Config
from cfstream.streamer.daemon.cadence import TickWindow
from cfstream.streamer.daemon.notify import WatchdogPinger
from cfstream.streamer.jobs import Job
from cfstream.streamer.loop.realtime import partner_section
from cfstream.streamer.loop.runner import JobResult, Progress
from cfstream.streamer.loop.sway import SwayTracker

log = logging.getLogger(__name__)

#: the idle wait's longest sleep when no watchdog is requested (s)
IDLE_WAIT_S = 1.0


@dataclass(frozen=True)
class Outcome:
    """How a job ended: the runner's result, or the error that ended it before a result."""

    result: JobResult | None = None
    error: BaseException | None = None


@dataclass(frozen=True)
class _Work:
    job: Job
    config: Config
    drives: Mapping[str, Drive]
    sway: SwayTracker


RunJob = Callable[..., JobResult]


class MotionWorker:
    """The thread that moves the machine; ``run_job`` is the streamer's runner."""

    def __init__(self, run_job: RunJob, pinger: WatchdogPinger, wake: Callable[[], None],
                 speed: str) -> None:
        self._run_job = run_job
        self._pinger = pinger
        self._wake = wake
        self._speed = speed
        self._inbox: queue.Queue[_Work | None] = queue.Queue(maxsize=1)
        self._thread = threading.Thread(target=self._serve, name="motion", daemon=True)
        self.cancel = threading.Event()
        self.progress: Progress | None = None
        self.outcome: Outcome | None = None
        #: the loop's wake-ups, for the supervisor to keep clear of
        self.ticks = TickWindow()
        self._partner = contextlib.ExitStack()  # the supervisor's priority while a job runs

    def start(self) -> None:
        self._thread.start()

    def start_job(self, job: Job, config: Config, drives: Mapping[str, Drive],
                  sway: SwayTracker) -> None:
        """Run ``job`` (``sway``: the drives' sway tracker, the thread's until the job ends);
        the thread must be idle (the previous outcome taken). Called by the supervisor, whose
        thread runs under SCHED_FIFO below the loop until the outcome is taken, when the
        config asks for SCHED_FIFO (:func:`~cfstream.streamer.loop.realtime.partner_section`)."""
        if self._speed == "realtime":
            self._partner.enter_context(partner_section(config.realtime))
        self.cancel.clear()
        self.progress, self.outcome = None, None
        self._inbox.put_nowait(_Work(job, config, drives, sway))

    def take_outcome(self) -> Outcome | None:
        """The finished job's outcome, once; None while it runs or when there is none."""
        outcome = self.outcome
        if outcome is not None:  # never clear blindly: the thread may be setting it now
            self.outcome = None
            self._partner.close()
        return outcome

    def shutdown(self) -> None:
        """End the thread; a job still running (the supervisor failed) is stopped first."""
        self.cancel.set()
        self._inbox.put(None)
        self._thread.join()

    def _serve(self) -> None:
        while True:
            # wait until the next ping is due, not a whole interval from now: after a job
            # that ended late in an interval that would stretch the gap to the full WatchdogSec
            self._pinger.kick()
            wait_s = self._pinger.wait_s()
            try:
                work = self._inbox.get(timeout=IDLE_WAIT_S if wait_s is None else wait_s)
            except queue.Empty:
                continue
            if work is None:
                return
            self.outcome = self._run(work)
            self._wake()

    def _run(self, work: _Work) -> Outcome:
        realtime = self._speed == "realtime"
        if realtime:
            self.ticks.start(work.config.period)
        try:
            result = self._run_job(work.job, work.config, work.drives, speed=self._speed,
                                   progress=self._on_progress, cancel=self.cancel,
                                   on_cycle=self._on_cycle if realtime else self._pinger.kick,
                                   sway=work.sway)
        except Exception as exc:  # the supervisor records it; the thread must live on
            return Outcome(error=exc)
        finally:
            self.ticks.stop()
        return Outcome(result=result)

    def _on_cycle(self) -> None:
        self._pinger.kick()
        self.ticks.woke()

    def _on_progress(self, progress: Progress) -> None:
        self.progress = progress  # immutable: the supervisor reads it without a lock
