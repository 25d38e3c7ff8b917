"""The cfstream daemon's supervisor: the main loop, signals, the control socket, systemd.

Two threads. The supervisor (this module, the main thread) owns every piece of state and all
I/O; it wires the daemon's parts together and runs them from one loop:

- :mod:`~cfstream.streamer.daemon.state`: the queue, the running job, the hold, the positions,
  and the operations that change them, each journalled;
- :mod:`~cfstream.streamer.daemon.recovery`: that state rebuilt from the journal and the spool
  at start-up;
- :mod:`~cfstream.streamer.daemon.intake`: ``incoming/`` scanned, each job admitted or
  rejected;
- :mod:`~cfstream.streamer.daemon.requests`: the control socket's operations;
- :mod:`~cfstream.streamer.daemon.machine`: the config in force and its drives, swapped on
  SIGHUP;
- :mod:`~cfstream.streamer.daemon.handoff`: jobs handed to the motion thread and their ends
  recorded.

The motion thread (:mod:`~cfstream.streamer.daemon.motion`) runs one job at a time and feeds
the systemd watchdog from the control loop. They meet at three points only: a job handed over,
a cancel event, and an outcome (plus a read-only progress snapshot). They share Python's GIL:
while a move streams in real time the supervisor waits clear of the loop's ticks before each
piece of work (:mod:`~cfstream.streamer.daemon.cadence`), and with ``realtime.sched_fifo``
runs SCHED_FIFO one priority below the loop.

Safety rules, which the journal makes survive a restart:

- A job is validated when it arrives; an invalid one is rejected into ``failed/`` and never
  reaches the drives.
- Jobs run one at a time in arrival order, and the queue goes on only after a job ended
  ``done``. Any other end (tripped, cancelled, stopped, shut down, failed, or aborted by a
  crash) holds the queue, because the load is not where the next job expects it; a person
  releases it with ``cfstream resume``.
- A job found ``started`` in the journal at start-up was interrupted by a crash: it is
  recorded ``aborted``, moved to ``failed/``, and never resumed.
- No move starts unless its ``started`` record is in the journal. A state directory that
  cannot be written (a full disk) holds the queue and refuses new work, and the daemon stays
  up saying so in its status; it is tried again every DISK_RETRY_S and the daemon goes on
  once it can be written (see :mod:`~cfstream.streamer.daemon.state`).
"""

from __future__ import annotations

import contextlib
import fcntl
import logging
import os
import resource
import selectors
import signal
import time
from collections.abc import Callable, Iterator, Mapping
from typing import Any

from cfstream.errors import CfstreamError, InputError
from cfstream.streamer.daemon import control, views
from cfstream.streamer.daemon.handoff import MotionHandOff
from cfstream.streamer.daemon.intake import Intake
from cfstream.streamer.daemon.journal import COMPACT_BYTES, Journal
from cfstream.streamer.daemon.machine import Machine, OpenDrives
from cfstream.streamer.daemon.motion import MotionWorker, RunJob
from cfstream.streamer.daemon.notify import Notifier, WatchdogPinger, watchdog_period_ns
from cfstream.streamer.daemon.recovery import Recovery
from cfstream.streamer.daemon.requests import ControlRequests
from cfstream.streamer.daemon.server import ControlServer
from cfstream.streamer.daemon.spool import Spool
from cfstream.streamer.daemon.state import LAST_RESULTS, DaemonState, progress_positions
from cfstream.streamer.daemon.telemetry import Totals, telemetry

log = logging.getLogger("cfstream.daemon")

JOURNAL_NAME = "journal.jsonl"
LOCK_NAME = "daemon.lock"
#: how often incoming/ is scanned (s)
SPOOL_POLL_S = 0.2
#: how often a state directory that could not be written is tried again (s)
DISK_RETRY_S = 1.0
_WAKE = b"\0"  # a byte on the wake pipe that is not a signal number
#: descriptors the daemon needs besides its control connections: the journal, the drives'
#: sockets, the selector, the wake pipe, log and notify sockets, a spool scan... (generous)
DESCRIPTORS_BESIDE_CONNECTIONS = 128


class Daemon:
    """One daemon serving one state directory (an exclusive lock keeps it that way).

    Parameters
    ----------
    config_path
        The configuration file; re-read on SIGHUP.
    state_dir
        Holds the spool, the control socket and the journal; it must exist by :meth:`run`
        (``cfstream daemon`` checks and creates it, once the config is found valid).
    speed
        ``realtime`` or ``fast`` (virtual time), passed to the runner.
    open_drives, run_job
        The streamer's drive opener and runner (injected so the supervisor stays small).
    environ
        Where ``NOTIFY_SOCKET`` and ``WATCHDOG_USEC`` are read.
    """

    def __init__(self, config_path: str, state_dir: str, speed: str, *,
                 open_drives: OpenDrives, run_job: RunJob, environ: Mapping[str, str]) -> None:
        self.machine = Machine(config_path, open_drives)  # InputError: refused here
        self.state_dir = state_dir
        self.speed = speed
        self.notifier = Notifier.from_environment(environ)
        self.pinger = WatchdogPinger(self.notifier, watchdog_period_ns(environ, os.getpid()))
        self.selector = selectors.DefaultSelector()
        self._wake_r, self._wake_w = os.pipe2(os.O_NONBLOCK | os.O_CLOEXEC)
        self.worker = MotionWorker(run_job, self.pinger, self._wake, speed)
        self.reload_pending = False
        self.totals = Totals()
        self._status_sent = ""
        self._next_scan = 0.0
        self._next_disk_retry = 0.0
        self._compact_above = COMPACT_BYTES

    # -- life cycle ---------------------------------------------------------------------------

    def run(self) -> int:
        """Serve until SIGTERM/SIGINT; 0 after a clean, controlled shutdown."""
        with contextlib.ExitStack() as stack:
            try:
                stack.enter_context(exclusive_lock(self.state_dir))
                # what lives in the state directory is opened once its lock is held
                spool = Spool(self.state_dir)
                journal = stack.enter_context(Journal(os.path.join(self.state_dir,
                                                                   JOURNAL_NAME)))
            except OSError as exc:  # one line, exit 2: a restart would meet it again
                raise InputError("--state-dir", f"cannot use {exc.filename or self.state_dir}: "
                                                f"{exc.strerror or exc}") from None
            self.state = DaemonState(journal, spool, self.worker.cancel)
            self.state.limits = self.machine.config.daemon  # recovery prunes failed/ by them
            self.intake = Intake(self.state, self.machine)
            self.handoff = MotionHandOff(self.state, self.machine, self.worker, self.totals)
            Recovery(self.state, self.intake).recover()  # before the drives: their positions
            stack.callback(self.machine.close)
            self.machine.open(self.state.positions)
            requests = ControlRequests(self.state, self.machine, self.intake.validate,
                                       self.snapshot, self.telemetry, self._views())
            self.server = ControlServer(control.socket_path(self.state_dir), requests.handle,
                                        self.selector)
            stack.callback(self.server.close)
            self._adopt_limits()
            self.selector.register(self._wake_r, selectors.EVENT_READ, self._on_wake)
            self._install_signals()
            self.worker.start()
            stack.callback(self.worker.shutdown)
            self.intake.admit_arrivals()
            log.info("ready: %s, state in %s, config %s (%s speed)%s", self._status_text(),
                     self.state_dir, self.machine.config_path, self.speed,
                     f", watchdog ping every {self.pinger.interval_s:.3g} s"
                     if self.pinger.interval_s else "")
            self.notifier.ready(self._status_text())
            self._status_sent = self._status_text()
            self._serve()
        log.info("stopped: drives disabled")
        return 0

    def _serve(self) -> None:
        while not (self.state.stopping and self.state.current is None):
            self.pinger.heartbeat()
            for key, mask in self.selector.select(self._select_timeout()):
                self.worker.ticks.wait_clear()  # never hold the GIL when a tick is due
                key.data(mask)
            self.worker.ticks.wait_clear()
            self.server.expire()
            self.handoff.take_outcome()
            now = time.monotonic()
            if self.state.disk_fault is not None and now >= self._next_disk_retry:
                self._next_disk_retry = now + DISK_RETRY_S
                self.state.retry_disk()
            if now >= self._next_scan and not self.state.stopping:
                self._next_scan = now + SPOOL_POLL_S
                self.intake.admit_arrivals()
            self.handoff.checkpoint(now)
            if self.reload_pending and self.state.current is None and not self.state.stopping:
                self._reload()
            if (self.state.current is None and self.state.disk_fault is None
                    and self.state.journal.size > self._compact_above):
                self._compact_journal()
            if not self.reload_pending:
                self.handoff.start_next()
            self._report_status()

    def _select_timeout(self) -> float:
        timeout = SPOOL_POLL_S
        if self.pinger.interval_s is not None:
            timeout = min(timeout, self.pinger.interval_s / 2)
        return timeout

    # -- configuration and journal -----------------------------------------------------------

    def _reload(self) -> None:
        """SIGHUP: adopt the new config between jobs; an invalid one is refused, the old kept."""
        self.reload_pending = False
        if self.machine.reload(self.state.positions):
            self._adopt_limits()
            self.intake.revalidate_queue()

    def _adopt_limits(self) -> None:
        """Put the config's ``daemon:`` bounds in force (at start and on a reload), with room
        in the process's descriptor limit for the connections they allow."""
        limits = self.machine.config.daemon
        self.state.limits = self.server.limits = limits
        raise_descriptor_limit(limits.connections + DESCRIPTORS_BESIDE_CONNECTIONS)

    def _compact_journal(self) -> None:
        """Compact the journal (between jobs: it reads and rewrites the whole file, which a
        move's control loop should not compete with). A failure leaves the journal as it
        was and is logged."""
        try:
            self.state.journal.compact(LAST_RESULTS)
        except OSError as exc:
            log.warning("journal: compaction failed (%s); tried again once it has doubled", exc)
        # Next time at twice what is left (or the limit): a journal that stays large after
        # compacting (many queued jobs), or that could not be compacted, is not rewritten on
        # every pass of the loop.
        self._compact_above = max(COMPACT_BYTES, 2 * self.state.journal.size)

    # -- signals --------------------------------------------------------------------------------

    def _install_signals(self) -> None:
        signal.set_wakeup_fd(self._wake_w, warn_on_full_buffer=False)
        for signum in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP):
            signal.signal(signum, _ignore)  # the wakeup fd carries the signal to the loop

    def _wake(self) -> None:
        with contextlib.suppress(BlockingIOError):
            os.write(self._wake_w, _WAKE)

    def _on_wake(self, _mask: int) -> None:
        try:
            data = os.read(self._wake_r, 512)
        except BlockingIOError:
            return
        for signum in data:
            if signum in (signal.SIGTERM, signal.SIGINT):
                self._shutdown(signal.Signals(signum).name)
            elif signum == signal.SIGHUP:
                log.info("SIGHUP: reloading the configuration %s",
                         "after the current job" if self.state.current else "now")
                self.reload_pending = True

    def _shutdown(self, why: str) -> None:
        if self.state.stopping:
            log.info("%s: already stopping", why)
            return
        self.state.stopping = True
        self.notifier.stopping("stopping")
        current = self.state.current
        if current is not None:
            log.info("%s: controlled stop of job %s, then shutdown", why, current.label())
            self.state.cancel_current(f"daemon shutdown ({why})")
        else:
            log.info("%s: shutting down", why)

    # -- status ---------------------------------------------------------------------------------

    def _status_text(self) -> str:
        """The STATUS= line: idle, running <job> 42 %, tripped: <reason>, ..."""
        phase = self.state.phase()
        current = self.state.current
        if phase == "running" and current is not None:
            progress = self.worker.progress
            percent = 0 if progress is None else int(100 * progress.fraction)
            return f"running {current.name} {percent} %"
        if phase == "held":
            reasons = (reason for reason in (self.state.disk_fault, self.state.held) if reason)
            return f"{'; '.join(reasons)}; queue held"
        return phase

    def _report_status(self) -> None:
        text = self._status_text()
        if text != self._status_sent:
            self._status_sent = text
            self.notifier.status(text)

    def snapshot(self) -> dict[str, Any]:
        """What ``cfstream status`` shows."""
        current = None
        if self.state.current is not None:
            progress = self.worker.progress
            current = {"job": self.state.current.job_id, "name": self.state.current.name,
                       "progress": 0.0 if progress is None else round(progress.fraction, 4)}
            if progress is not None:
                self.state.positions.update(progress_positions(progress))
        elif not self.state.stopping:
            self.machine.update_positions(self.state.positions)
        return {
            "ok": True, "state": self.state.phase(), "status": self._status_text(),
            "held": self.state.held, "disk_fault": self.state.disk_fault, "current": current,
            "queue": [{"job": q.job_id, "name": q.name} for q in self.state.queue],
            "last_results": list(self.state.last_results),
            "positions": dict(self.state.positions),
            "positions_restored": self.state.positions_restored,
            "config": {"path": self.machine.config_path, "sha256": self.machine.config_digest},
            "speed": self.speed, "pid": os.getpid(),
        }

    def _views(self) -> dict[str, Callable[[dict[str, Any]], dict[str, Any]]]:
        """The read-only requests of an operator's page (:mod:`.views`): the running move's
        plan, the last move's figures and its cycle log."""
        return {
            "plan": lambda _request: views.plan(
                None if self.state.current is None else self.state.current.job_id,
                self.worker.progress),
            "move": lambda request: views.last_move(self.totals, request),
            "cycle_log": lambda request: views.cycle_log(self.totals, request)}

    def telemetry(self) -> dict[str, Any]:
        """What gateways poll (``telemetry``): compact, from what the supervisor holds, the
        drives not read (see :mod:`~cfstream.streamer.daemon.telemetry`)."""
        return telemetry(self.state, self.machine.config, bool(self.machine.drives),
                         self.worker.progress if self.state.current is not None else None,
                         self.totals, self._rest_sway)

    def _rest_sway(self, axis: str) -> float | None:
        """How much ``axis`` sways at rest (the sway tracker is the motion thread's while a
        job runs: asked only between jobs); None without a drive."""
        drive = self.machine.drives.get(axis)
        if drive is None or self.state.current is not None:
            return None
        return self.machine.sway.state(axis, drive).amplitude


@contextlib.contextmanager
def exclusive_lock(state_dir: str) -> Iterator[None]:
    """Hold ``state_dir``'s lock file for as long as the context lasts; CfstreamError when
    another daemon holds it (two daemons on one state directory would share its journal)."""
    fd = os.open(os.path.join(state_dir, LOCK_NAME), os.O_RDWR | os.O_CREAT | os.O_CLOEXEC,
                 0o640)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise CfstreamError(f"another daemon already serves {state_dir}") from None
        yield
    finally:
        os.close(fd)


def raise_descriptor_limit(needed: int) -> None:
    """Raise the soft limit on open descriptors to ``needed`` if it is lower, as far as the
    hard limit allows (systemd's default soft limit is 1024, its hard one far above); a
    limit that stays short is logged: the connection limits then meet EMFILE first, which the
    control server survives by closing its oldest connection."""
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    if soft == resource.RLIM_INFINITY or soft >= needed:
        return
    target = needed if hard == resource.RLIM_INFINITY else min(needed, hard)
    with contextlib.suppress(ValueError, OSError):
        resource.setrlimit(resource.RLIMIT_NOFILE, (target, hard))
        soft = target
    if soft < needed:
        log.warning("open-file limit %d is below the %d the connection limits need "
                    "(daemon.connections); raise LimitNOFILE", soft, needed)


def _ignore(_signum: int, _frame: object) -> None:
    """Signal handler that does nothing: the wakeup fd has already told the loop."""
