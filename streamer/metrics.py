"""The daemon's Prometheus metrics (``cfstream metrics``): a process of its own, on loopback.

Like the OPC UA gateway, the exporter is a client of the daemon's control socket and nothing
more (DESIGN.md: gateways are separate processes; no client reaches the real-time loop): each
scrape is one ``telemetry`` request, answered by the daemon's supervisor from what it already
holds, so Prometheus' pull is the only polling and the loop is not in the path. The daemon
keeps the totals (:mod:`cfstream.streamer.daemon.telemetry`: cycle lateness histogram, missed
cycles, trips by cause, jobs by end state) from its start; a counter starting again at zero
after a daemon restart is what Prometheus' ``rate`` expects. The exporter keeps nothing.

Metrics (``cfstream_up`` 0 and nothing else while the daemon does not answer):

=========================================== ======= =========================================
cfstream_up                                 gauge   1 when the daemon answered this scrape
cfstream_cycle_lateness_seconds             histo   wake-up past each cycle's deadline
cfstream_missed_cycles_total                counter ticks skipped (never sent late)
cfstream_trips_total{cause}                 counter trips, by cause
cfstream_jobs_total{state}                  counter job ends, by terminal state
cfstream_axis_position_meters{axis}         gauge   position
cfstream_axis_velocity_meters_per_second    gauge   velocity
cfstream_axis_sway_meters{axis}             gauge   the hook's deflection (NaN: not known)
cfstream_queue_length                       gauge   jobs waiting
cfstream_queue_held                         gauge   1 while the queue is held
cfstream_job_running                        gauge   1 while a job runs
cfstream_job_progress_ratio                 gauge   the running job's fraction done
cfstream_last_move_duration_seconds         gauge   the last move's measured duration
cfstream_last_move_residual_sway_meters     gauge   the sway it left (NaN: not known)
=========================================== ======= =========================================
"""

from __future__ import annotations

import logging
import signal
import threading
from collections.abc import Iterator, Mapping
from typing import Any

from prometheus_client import CollectorRegistry, start_http_server
from prometheus_client.core import (
    CounterMetricFamily,
    GaugeMetricFamily,
    HistogramMetricFamily,
    Metric,
)
from prometheus_client.registry import Collector

from cfstream.errors import CfstreamError
from cfstream.streamer.daemon.client import ask
from cfstream.streamer.daemon.journal import TERMINAL_EVENTS
from cfstream.streamer.daemon.telemetry import TRIP_CAUSES

log = logging.getLogger("cfstream.metrics")

DEFAULT_ADDRESS, DEFAULT_PORT = "127.0.0.1", 9464
#: a scrape waits this long for the daemon (Prometheus' default scrape timeout is 10 s)
SCRAPE_TIMEOUT_S = 5.0
#: every cause and state is exported from the start (at 0), so rate() sees the first one
CAUSES = sorted({cause for _, cause in TRIP_CAUSES} | {"other"})
NAN = float("nan")


class DaemonCollector(Collector):
    """Collects the metrics of the daemon serving ``state_dir``, one request per scrape."""

    def __init__(self, state_dir: str) -> None:
        self.state_dir = state_dir

    def collect(self) -> Iterator[Metric]:
        try:
            telemetry = ask(self.state_dir, "telemetry", timeout=SCRAPE_TIMEOUT_S)
        except CfstreamError as exc:
            log.warning("metrics: the daemon does not answer: %s", exc)
            yield GaugeMetricFamily("cfstream_up", "1 when the daemon answered", value=0)
            return
        yield GaugeMetricFamily("cfstream_up", "1 when the daemon answered", value=1)
        yield from metrics(telemetry)


def metrics(telemetry: Mapping[str, Any]) -> Iterator[Metric]:
    """The metric families in a ``telemetry`` reply."""
    totals = telemetry["totals"]
    late = totals["lateness"]
    cumulative, buckets = 0, []
    for bound, count in zip([*late["bounds_s"], "+Inf"], late["counts"], strict=True):
        cumulative += count
        buckets.append((str(bound) if bound == "+Inf" else repr(float(bound)), cumulative))
    yield HistogramMetricFamily(
        "cfstream_cycle_lateness_seconds", "how late each cycle of the moves woke up past its "
        "deadline", buckets=buckets, sum_value=late["sum_s"], unit="seconds")
    yield CounterMetricFamily("cfstream_missed_cycles", "ticks skipped (never sent late)",
                              value=totals["missed"])
    trips = CounterMetricFamily("cfstream_trips", "trips, by cause", labels=["cause"])
    for cause in CAUSES:
        trips.add_metric([cause], totals["trips"].get(cause, 0))
    yield trips
    jobs = CounterMetricFamily("cfstream_jobs", "job ends, by terminal state", labels=["state"])
    for state in sorted(TERMINAL_EVENTS):
        jobs.add_metric([state], totals["jobs"].get(state, 0))
    yield jobs
    for quantity, unit, doc in (("position", "meters", "the axis's position"),
                                ("velocity", "meters_per_second", "the axis's velocity"),
                                ("sway", "meters", "the hook's deflection (NaN: not known)")):
        gauge = GaugeMetricFamily(f"cfstream_axis_{quantity}_{unit}", doc, labels=["axis"])
        for axis, state in telemetry["axes"].items():
            gauge.add_metric([axis], _number(state.get(quantity)))
        yield gauge
    current = telemetry.get("current") or {}
    last = telemetry.get("last_move") or {}
    for name, doc, value in (
            ("cfstream_queue_length", "jobs waiting", telemetry["queue"]),
            ("cfstream_queue_held", "1 while the queue is held", telemetry["held"] is not None),
            ("cfstream_job_running", "1 while a job runs", bool(current)),
            ("cfstream_job_progress_ratio", "the running job's fraction done",
             current.get("progress", 0.0)),
            ("cfstream_last_move_duration_seconds", "the last move's measured duration",
             _number(last.get("duration"))),
            ("cfstream_last_move_residual_sway_meters", "the sway the last move left "
             "(NaN: not known)", _number(last.get("residual_sway")))):
        yield GaugeMetricFamily(name, doc, value=float(value))


def _number(value: Any) -> float:
    return NAN if value is None else float(value)


def serve(address: str, port: int, state_dir: str) -> int:
    """Serve the metrics on ``address``:``port`` until SIGTERM or SIGINT."""
    registry = CollectorRegistry(auto_describe=False)
    registry.register(DaemonCollector(state_dir))
    try:
        server, thread = start_http_server(port, address, registry=registry)
    except OSError as exc:
        raise CfstreamError(f"cannot listen on {address}:{port}: {exc.strerror or exc}"
                            ) from None
    stop = threading.Event()
    for signum in (signal.SIGTERM, signal.SIGINT):
        signal.signal(signum, lambda _signum, _frame: stop.set())
    log.info("metrics: serving http://%s:%d/metrics for the daemon on %s", address, port,
             state_dir)
    stop.wait()
    server.shutdown()
    server.server_close()
    thread.join()
    log.info("metrics: stopped")
    return 0
