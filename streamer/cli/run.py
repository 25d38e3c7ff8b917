"""Run a move job on the configured drives, in real time (or fast, on virtual time).

Exit codes: 0 done, 2 invalid input (nothing moved), 3 tripped (controlled stop carried out),
130 cancelled by Ctrl-C, SIGTERM or SIGHUP (controlled stop carried out). The live progress
line goes to stderr when it is a terminal, printed by its own thread a few times a second: the
control loop only hands it the latest state.
"""

from __future__ import annotations

import argparse
import contextlib
import signal
import sys
import threading
from collections.abc import Iterator, Mapping
from typing import TextIO

from cfstream.drivers.base import Drive
from cfstream.streamer.cli.plan import add_command_arguments, job_from_args
from cfstream.streamer.config import Config
from cfstream.streamer.durable import check_writable
from cfstream.streamer.jobs import Job
from cfstream.streamer.loop.axes import open_drives
from cfstream.streamer.loop.runner import (
    SPEEDS,
    JobResult,
    PreparedJob,
    Progress,
    prepare,
    run_prepared,
    start_positions,
)

EXIT_DONE, EXIT_TRIPPED, EXIT_CANCELLED = 0, 3, 130
#: Seconds between two refreshes of the live progress line.
PROGRESS_REFRESH = 0.25


def configure(parser: argparse.ArgumentParser) -> None:
    add_command_arguments(parser, job_required=True)
    parser.add_argument("--speed", choices=SPEEDS, default="realtime",
                        help="realtime (default) or fast: the same schedule on virtual time")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    parser.add_argument("--log", metavar="FILE", help="write every cycle as CSV after the move")
    parser.add_argument("--log-can", metavar="FILE",
                        help="record the drives' bus traffic (CAN drives only)")


def execute(args: argparse.Namespace) -> int:
    config, job = job_from_args(args)
    # Nothing is enabled until the job has passed its plan-time checks (a CAN drive's enable
    # powers the motor and releases its brake). Relative moves plan the same from any
    # position: they are planned before a drive is even opened. Target moves are planned from
    # the positions the drives report while still unpowered (position_at_rest).
    relative = all(move.target is None for move in job.moves)
    prepared = prepare(job, config) if relative else None
    if args.log is not None:
        check_writable(args.log, "--log")
    cancel = threading.Event()
    live = sys.stderr.isatty() and not args.json
    with (open_drives(config, [m.axis for m in job.moves], traffic_log=args.log_can,
                      enable=False) as drives,
          _signals_cancel(cancel), _progress_line(sys.stderr, live) as progress):
        if prepared is None:
            prepared = _plan_unpowered(job, config, drives)
        for drive in drives.values():
            drive.enable()
        prepared = _at_measured_start(prepared, relative, job, config, drives)
        result = run_prepared(prepared, config, drives, speed=args.speed, progress=progress,
                              cancel=cancel, log_path=args.log)
    print(result.to_json() if args.json else format_summary(result))
    if result.status == "tripped":
        print(f"cfstream run: tripped: {result.reason}", file=sys.stderr)
        return EXIT_TRIPPED
    return EXIT_CANCELLED if result.status == "cancelled" else EXIT_DONE


def _plan_unpowered(job: Job, config: Config, drives: Mapping[str, Drive]) -> PreparedJob | None:
    """The job planned from the positions its drives report before they are enabled (a bad
    target is refused with nothing powered); None when a drive can tell its position only
    once enabled: the job is planned then."""
    starts = {m.axis: drives[m.axis].position_at_rest() for m in job.moves}
    if any(position is None for position in starts.values()):
        return None
    return prepare(job, config, starts)


def _at_measured_start(prepared: PreparedJob | None, relative: bool, job: Job, config: Config,
                       drives: Mapping[str, Drive]) -> PreparedJob:
    """The job from where the enabled drives report their axes: a relative job's plan moved
    there, a target job's kept if no axis has moved since it was planned, else planned now."""
    starts = start_positions(job, drives)
    if relative:
        return prepared.starting_from(starts)
    if prepared is not None and all(a.start == starts[a.name] for a in prepared.axes):
        return prepared
    return prepare(job, config, starts)


def format_summary(result: JobResult) -> str:
    """The human-readable end-of-run summary."""
    t = result.timing
    lines = [f"{result.job}: {result.status}" + (f" ({result.reason})" if result.reason else ""),
             f"  duration        {result.duration:.3f} s (planned {result.planned_duration:.3f} s,"
             f" {result.speed})"]
    for name, axis in result.axes.items():
        error = ("unknown" if axis.final_position_error is None
                 else f"{axis.final_position_error * 1e3:+.3f} mm")
        position = "unknown (no feedback)" if axis.position is None else f"{axis.position:.4f} m"
        if axis.position is not None and axis.final_position_error is None:
            position += f" (its last feedback, at {axis.position_time:.3f} s)"
        lines.append(f"  {name:<15} at {position} (target {axis.target + 0.0:.4f} m), "
                     f"error {error}")  # + 0.0: a target of -0.0 prints as 0.0000
    lines.append(f"  max sway        {_cm(result.max_deflection, 'no sway sensor')}")
    lines.append(f"  residual sway   "
                 f"{_cm(result.residual_vibration, 'known only for a simulated plant')}")
    lines.append(f"  lateness        p50 {t['late_p50_us']:.0f} us, p99 {t['late_p99_us']:.0f} us,"
                 f" max {t['late_max_us']:.0f} us")
    lines.append(f"  missed cycles   {t['missed']} of {t['cycles'] + t['missed']}")
    lines += [f"  warning: {w}" for w in result.warnings]
    return "\n".join(lines)


def _cm(value: float | None, missing: str) -> str:
    return f"- ({missing})" if value is None else f"{value * 100:.3f} cm"


#: Signals that ask a running move for a controlled stop instead of killing the process (the
#: default action of each would leave a CAN drive holding its last setpoint).
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


@contextlib.contextmanager
def _signals_cancel(event: threading.Event) -> Iterator[None]:
    """While moving, Ctrl-C, SIGTERM and SIGHUP (the terminal closed) set ``event``: the
    move ends in a controlled stop instead of being aborted. A signal the process was started
    ignoring stays ignored (``nohup`` ignores SIGHUP; a shell's background job, SIGINT)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {signum: signal.signal(signum, lambda *_: event.set())
                for signum in STOP_SIGNALS if signal.getsignal(signum) is not signal.SIG_IGN}
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)


@contextlib.contextmanager
def _progress_line(stream: TextIO, enabled: bool) -> Iterator[object]:
    """Yield the runner's progress callback; a thread prints the latest state on ``stream``."""
    if not enabled:
        yield None
        return
    latest: list[Progress | None] = [None]
    done = threading.Event()

    def show() -> None:
        while not done.wait(PROGRESS_REFRESH):
            if latest[0] is not None:
                stream.write("\r" + format_progress(latest[0]) + "\033[K")
                stream.flush()
        stream.write("\r\033[K")
        stream.flush()

    def keep(progress: Progress) -> None:  # called from the control loop: store only
        latest[0] = progress

    printer = threading.Thread(target=show, name="cfstream-progress", daemon=True)
    printer.start()
    try:
        yield keep
    finally:
        done.set()
        printer.join()


def format_progress(p: Progress) -> str:
    """One line: elapsed / total command time, then each axis's position, velocity, sway."""
    parts = [f"{p.t:6.2f} / {p.duration:.2f} s"]
    for name, s in p.axes.items():
        sway = "" if s.deflection is None else f"  sway {s.deflection * 100:+5.1f} cm"
        parts.append(f"{name} {s.position:8.4f} m  {s.velocity:+.3f} m/s{sway}")
    return "   ".join(parts)
