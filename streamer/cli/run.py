"""Run a move job on the configured drives, in real time (or fast, on virtual time).

Exit codes: 0 done, 1 done but the --log could not be written (the summary is printed, then the
reason in one line), 2 invalid input (nothing moved), 3 tripped (controlled stop carried out),
130 cancelled by Ctrl-C, SIGTERM, SIGHUP or ``--stop-at`` (controlled stop carried out: the
config's ``stops.operator``, shaped by default; a second Ctrl-C, SIGTERM or SIGHUP during a
shaped stop turns it into the a_max ramp from there). Nothing is powered
before the job has passed its plan-time checks (:mod:`cfstream.streamer.loop.session`). The
live progress line (:mod:`cfstream.streamer.cli.progress`) goes to stderr on a terminal.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import signal
import sys
import threading
from collections.abc import Iterator, Mapping
from typing import Any

from cfstream.outfile import check_writable
from cfstream.profiles.stop import check_stop_at
from cfstream.streamer.cli.args import add_command_arguments, add_stop_at, job_from_args
from cfstream.streamer.cli.progress import progress_line
from cfstream.streamer.loop.runner import SPEEDS, JobResult
from cfstream.streamer.loop.sequence import PreparedSequence, run_sequence
from cfstream.streamer.loop.session import ready_job
from cfstream.streamer.loop.stopping import StopReport

EXIT_DONE, EXIT_TRIPPED, EXIT_CANCELLED = 0, 3, 130
#: The move was done but its --log could not be written: an error (1), not invalid input (2,
#: which says nothing moved); a trip or a cancel keeps its own code, being the graver news.
EXIT_LOG_FAILED = 1


def configure(parser: argparse.ArgumentParser) -> None:
    add_command_arguments(parser, job_required=True)
    parser.add_argument("--speed", choices=SPEEDS, default="realtime",
                        help="realtime (default) or fast: the same schedule on virtual time")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    parser.add_argument("--log", metavar="FILE", help="write every cycle as CSV after the move")
    parser.add_argument("--log-can", metavar="FILE",
                        help="record the drives' bus traffic (CAN drives only)")
    add_stop_at(parser)


def execute(args: argparse.Namespace) -> int:
    stop_at: float | None = args.stop_at
    if stop_at is not None:
        check_stop_at(stop_at, math.inf, "--stop-at")
    config, job = job_from_args(args)
    if args.log is not None:
        check_writable(args.log, "--log")
    cancel, hurry = threading.Event(), threading.Event()
    live = sys.stderr.isatty() and not args.json

    def check(prepared: PreparedSequence) -> None:
        if stop_at is not None:
            check_stop_at(stop_at, prepared.planned_duration, "--stop-at")

    with (ready_job(job, config, traffic_log=args.log_can,
                    once_open=_signals_cancel(cancel, hurry), check=check) as (prepared, drives),
          progress_line(sys.stderr, live) as progress):
        result = run_sequence(prepared, config, drives, speed=args.speed, progress=progress,
                              cancel=cancel, log_path=args.log, stop_at=stop_at, hurry=hurry)
    print(result.to_json() if args.json else format_summary(result))
    if result.log_error is not None:  # after the move: the summary above, then one line
        print(f"cfstream run: error: --log: {result.log_error}", file=sys.stderr)
    if result.status == "tripped":
        print(f"cfstream run: tripped: {result.reason}", file=sys.stderr)
        return EXIT_TRIPPED
    if result.status == "cancelled":
        return EXIT_CANCELLED
    return EXIT_LOG_FAILED if result.log_error is not None else EXIT_DONE


def format_summary(result: JobResult) -> str:
    """The human-readable end-of-run summary."""
    t = result.timing
    swaying = ", still swaying" if result.sway_exceeded else ""
    lines = [f"{result.job}: {result.status}{swaying}"
             + (f" ({result.reason})" if result.reason else ""),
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
    if result.sway_cancel is not None:
        lines += _cancel_lines(result.sway_cancel)
    lines += [_step_line(step) for step in result.steps]
    lines.append(f"  max sway        {_cm(result.max_deflection, 'no sway sensor')}")
    tolerances = [a.residual_tolerance for a in result.axes.values()
                  if a.sway_exceeded and a.residual_tolerance is not None]
    above = f" (above the residual_tolerance {min(tolerances) * 100:.3f} cm)" if tolerances else ""
    lines.append(f"  residual sway   "
                 f"{_cm(result.residual_vibration, 'known only for a simulated plant')}{above}")
    if result.stop is not None:
        lines.append(f"  stop            {format_stop(result.stop)}")
    lines.append(f"  lateness        p50 {t['late_p50_us']:.0f} us, p99 {t['late_p99_us']:.0f} us,"
                 f" max {t['late_max_us']:.0f} us")
    lines.append(f"  missed cycles   {t['missed']} of {t['cycles'] + t['missed']}")
    lines += [f"  warning: {w}" for w in result.warnings]
    return "\n".join(lines)


def _cancel_lines(cancel: Mapping[str, Any], indent: str = "  ") -> list[str]:
    """The cancelling motion that ran before a move: per axis the sway before and after."""
    return [f"{indent}sway cancelled  {name} {a['amplitude_before'] * 100:.3f} cm -> "
            f"{a['amplitude_after'] * 100:.3f} cm, moved "
            f"{_m(a['position_change'])} in {cancel['duration']:.3f} s"
            for name, a in cancel["axes"].items()]


def _step_line(step: Mapping[str, Any]) -> str:
    """One step of a job of steps: what it was, how it ended, how far it got."""
    what = f"dwell {step['dwell']:g} s" if step["kind"] == "dwell" else step["kind"]
    head = f"  step {step['step']:<2} {step['key']:<10} {what}: {step['status']}"
    if step["status"] == "not-run":
        return head
    if step["status"] != "done":
        head += f" at {100 * step['reached']:.0f} %"
    if step.get("sway_exceeded"):
        head += ", still swaying"
    at = ", ".join(f"{name} {_m(a['position'])}" for name, a in (step.get("axes") or {}).items())
    duration = f", {step['duration']:.3f} s" if "duration" in step else ""
    cancelled = "".join("\n" + line for line in _cancel_lines(step["sway_cancel"], "    ")
                        ) if step.get("sway_cancel") else ""
    return head + (f", {at}" if at else "") + duration + cancelled


def _m(value: float | None) -> str:
    return "unknown" if value is None else f"{value:+.4f} m"


def format_stop(stop: StopReport) -> str:
    """One line on how the move was stopped (the summary's ``stop``)."""
    rest = "never reached" if stop.at_rest_at is None else f"at rest {stop.at_rest_at:.3f} s"
    line = f"{stop.kind} ({stop.cause}), asked at {stop.requested_at:.3f} s, {rest}"
    if stop.reason:
        line += f"; {stop.asked} asked: {stop.reason}"
    return line


def _cm(value: float | None, missing: str) -> str:
    return f"- ({missing})" if value is None else f"{value * 100:.3f} cm"


#: Signals that ask a running move for a controlled stop instead of killing the process (the
#: default action of each would leave a CAN drive holding its last setpoint).
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


@contextlib.contextmanager
def _signals_cancel(event: threading.Event,
                    hurry: threading.Event | None = None) -> Iterator[None]:
    """While moving, Ctrl-C, SIGTERM and SIGHUP (the terminal closed) set ``event``: the
    move ends in a controlled stop instead of being aborted; a second one sets ``hurry``
    (a shaped stop in progress ramps from there). A signal the process was started
    ignoring stays ignored (``nohup`` ignores SIGHUP; a shell's background job, SIGINT)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def stop(*_: object) -> None:
        (hurry if hurry is not None and event.is_set() else event).set()

    previous = {signum: signal.signal(signum, stop)
                for signum in STOP_SIGNALS if signal.getsignal(signum) is not signal.SIG_IGN}
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
