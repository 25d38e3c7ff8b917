"""``cfstream metrics``: the daemon's Prometheus metrics scraped and parsed by
prometheus-client's own parser, the values checked against the run's journalled result."""

from __future__ import annotations

import subprocess
import sys
import urllib.request

import pytest
from daemon_support import REPO, SHORT_JOB, DaemonProcess, wait_until
from opcua_support import free_port
from prometheus_client.parser import text_string_to_metric_families

from cfstream.errors import InputError
from cfstream.streamer.cli.metrics import listen_address
from cfstream.streamer.config import load_config

pytestmark = pytest.mark.slow


def scrape(port: int) -> dict[str, dict[tuple, float]]:
    """Each sample's value by metric name and its labels."""
    with urllib.request.urlopen(f"http://127.0.0.1:{port}/metrics", timeout=10) as reply:
        text = reply.read().decode()
    samples: dict[str, dict[tuple, float]] = {}
    for family in text_string_to_metric_families(text):
        for sample in family.samples:
            samples.setdefault(sample.name, {})[tuple(sorted(sample.labels.items()))] = (
                sample.value)
    return samples


@pytest.fixture
def exporter(tmp_path):
    daemon = DaemonProcess(tmp_path).start()
    port = free_port()
    process = subprocess.Popen(
        [sys.executable, "-m", "cfstream", "metrics", "--listen", f"127.0.0.1:{port}",
         "--state-dir", str(daemon.state_dir)], cwd=REPO, stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)

    def listening():
        try:
            return scrape(port)
        except OSError:
            assert process.poll() is None, process.stderr.read().decode()
            return None

    wait_until(listening, 30, "the metrics endpoint")
    yield daemon, port
    process.terminate()
    assert process.wait(15) == 0
    daemon.close()


def test_metrics_match_the_runs_result(exporter):
    daemon, port = exporter
    before = scrape(port)
    assert before["cfstream_up"][()] == 1
    assert before["cfstream_cycle_lateness_seconds_count"][()] == 0
    assert before["cfstream_jobs_total"][(("state", "done"),)] == 0

    done = daemon.wait_terminal(daemon.submit(SHORT_JOB.format(distance=0.6))["job"])
    assert done["event"] == "done"
    assert not daemon.submit("axis: gantry\ndistance: 1\n")["ok"]  # rejected, journalled
    after = scrape(port)
    period = load_config(REPO / "config.yaml").period
    ticks = round(done["duration"] / period) + 1  # fast mode: on virtual time, none late
    assert after["cfstream_cycle_lateness_seconds_count"][()] == ticks
    assert after["cfstream_cycle_lateness_seconds_bucket"][(("le", "+Inf"),)] == ticks
    assert after["cfstream_missed_cycles_total"][()] == 0
    assert after["cfstream_jobs_total"][(("state", "done"),)] == 1
    assert after["cfstream_jobs_total"][(("state", "rejected"),)] == 1
    assert sum(after["cfstream_trips_total"].values()) == 0
    assert after["cfstream_last_move_duration_seconds"][()] == pytest.approx(done["duration"])
    assert after["cfstream_last_move_residual_sway_meters"][()] == pytest.approx(
        done["residual_vibration"])
    axis = (("axis", "trolley"),)
    assert after["cfstream_axis_position_meters"][axis] == pytest.approx(
        done["positions"]["trolley"])
    assert after["cfstream_axis_velocity_meters_per_second"][axis] == 0.0
    assert after["cfstream_queue_length"][()] == 0
    assert after["cfstream_queue_held"][()] == 0


def test_a_daemon_gone_is_up_0(exporter):
    daemon, port = exporter
    daemon.close()
    assert scrape(port) == {"cfstream_up": {(): 0.0}}


@pytest.mark.parametrize("text", ["localhost:9464", "127.0.0.1", "127.0.0.1:0",
                                  "127.0.0.1:70000", "1.2.3:80"])
def test_a_bad_listen_address_is_refused(text):
    with pytest.raises(InputError, match="--listen"):
        listen_address(text)


def test_listen_addresses():
    assert listen_address("0.0.0.0:9464") == ("0.0.0.0", 9464)
    assert listen_address("[::1]:9100") == ("::1", 9100)
