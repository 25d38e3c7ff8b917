"""Read-only replies for an operator's view (``cfstream hmi``): the running move's plan, the
last move's figures and its cycle log.

They are answered by the supervisor's thread from what it already holds (the motion thread's
latest progress snapshot refers to the prepared move; the totals keep the last move's result),
never by the control loop, and move nothing: no group membership beyond the socket's is
asked of them.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from cfstream.profiles.validate import finite_real
from cfstream.streamer.daemon import control
from cfstream.streamer.daemon.telemetry import Totals
from cfstream.streamer.loop.cycle_log import cycle_log_text
from cfstream.streamer.loop.runner import Progress

#: most points per axis a ``plan`` reply carries (every n-th setpoint beyond that): a page
#: draws a few thousand points, and 2000 floats per axis keep the reply near 50 kB
MAX_PLAN_POINTS = 2000
#: room left in a reply for what wraps the cycle log's CSV text (its JSON escaping included)
_REPLY_MARGIN = 64 * 1024


def plan(current_job: str | None, progress: Progress | None) -> dict[str, Any]:
    """The running move's planned velocity setpoints per axis (m/s, every ``stride``-th
    tick of ``period`` s from ``start_t``, the command time its move starts at: after 0 in a
    later step of a job of steps) and each axis's start (m); ``job`` is None between moves
    (no axes then)."""
    prepared = progress.prepared if progress is not None else None
    if current_job is None or prepared is None:
        return {"ok": True, "job": None, "period": None, "stride": 1, "axes": {}}
    stride = max(1, math.ceil(prepared.ticks / MAX_PLAN_POINTS))
    axes = {a.name: {"start": finite_real(a.start), "target": finite_real(a.target),
                     "velocity": [float(v) for v in a.setpoints[::stride]]}
            for a in prepared.axes}
    return {"ok": True, "job": current_job, "period": prepared.period, "stride": stride,
            "start_t": progress.plan_start if progress is not None else 0.0,
            "duration": prepared.planned_duration, "axes": axes}


def last_move(totals: Totals, request: Mapping[str, Any]) -> dict[str, Any]:
    """The last move's result (the runner's summary: duration, error, sway, timing with
    lateness and missed cycles, per axis), if ``job`` (default: the last) names it."""
    found = _last(totals, request)
    if "error" in found:
        return found
    job_id, summary = found["job"], found["result"].to_dict()
    return {"ok": True, "job": job_id, "result": _strict(summary)}


def cycle_log(totals: Totals, request: Mapping[str, Any]) -> dict[str, Any]:
    """The last job's cycle log as CSV text (the columns of ``cfstream run --log``, every
    step of a job of steps), if ``job`` (default: the last) names it; refused when it would
    not fit in one reply."""
    found = _last(totals, request)
    if "error" in found:
        return found
    result = found["result"]
    runs = result.runs or ((("", result.record),) if result.record is not None else ())
    if not runs:
        return control.refusal(f"job {found['job']} has no cycle log", key="job")
    axes = list(dict.fromkeys(axis for _, record in runs for axis in record.axes))
    text = cycle_log_text(runs, axes)
    if len(text) > control.MAX_REPLY_BYTES - _REPLY_MARGIN:
        return control.refusal(f"the cycle log of job {found['job']} is {len(text)} bytes, "
                               "more than one reply carries", key="job")
    return {"ok": True, "job": found["job"], "csv": text}


def _last(totals: Totals, request: Mapping[str, Any]) -> dict[str, Any]:
    """``{"job", "result"}`` of the last move, or a refusal naming ``job``."""
    wanted = request.get("job")
    if wanted is not None and not isinstance(wanted, str):
        return control.refusal("job must be a job id (a string)", key="job")
    if totals.last_result is None:
        return control.refusal("no move has ended since the daemon started", key="job")
    job_id, result = totals.last_result
    if wanted is not None and wanted != job_id:
        return control.refusal(f"only the last move's figures are kept (job {job_id}), "
                               f"not job {wanted}'s", key="job")
    return {"job": job_id, "result": result}


def _strict(value: Any) -> Any:
    """``value`` with every non-finite float made None (the control socket's JSON is strict)."""
    if isinstance(value, float):
        return finite_real(value)
    if isinstance(value, Mapping):
        return {key: _strict(item) for key, item in value.items()}
    if isinstance(value, list | tuple):
        return [_strict(item) for item in value]
    return value
