"""The daemon stops a move the operator stops (cancel, stop, SIGTERM as systemctl stop sends
it) with the shaped stop: the journal and the filed result say so, and no sway is left."""

from __future__ import annotations

import json
import signal

import pytest

#: the paper's 4 m move: 15.3 s in real time, stopped at full speed
LONG_JOB = "axis: trolley\ndistance: 4.0\nvelocity_limit: 0.339\n"


def _moving(daemon) -> str:
    job = daemon.submit(LONG_JOB, "long.yaml")["job"]
    daemon.wait_event(job, "progress", timeout=30)
    return job


def _assert_shaped(daemon, end) -> None:
    assert end["event"] == "cancelled", end
    assert end["stop"]["kind"] == "shaped" and end["stop"]["reason"] is None, end
    assert 0.0 < end["stop"]["at_rest_at"] - end["stop"]["requested_at"] <= 4.0, end
    assert end["residual_vibration"] < 0.002, end  # the ramp leaves up to 37 cm
    (filed,) = (daemon.state_dir / "failed").glob("*.result.json")
    result = json.loads(filed.read_text())
    assert result["status"] == "cancelled" and result["stop"]["kind"] == "shaped"
    assert result["stop"]["cause"] == "operator"


@pytest.mark.parametrize("op", ["cancel", "stop"])
def test_cancel_and_stop_requests_give_a_shaped_stop(daemons, op):
    daemon = daemons(speed="realtime").start()
    job = _moving(daemon)
    assert daemon.request(op)["ok"] is True
    _assert_shaped(daemon, daemon.wait_terminal(job, timeout=60))


def test_sigterm_gives_a_shaped_stop_before_the_daemon_exits(daemons):
    daemon = daemons(speed="realtime").start()
    job = _moving(daemon)
    daemon.signal(signal.SIGTERM)
    assert daemon.wait_exit(timeout=60) == 0
    _assert_shaped(daemon, next(r for r in daemon.journal()
                                if r.get("job") == job and r["event"] == "cancelled"))
