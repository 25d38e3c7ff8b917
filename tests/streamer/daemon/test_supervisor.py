"""The daemon as a systemd service: notify protocol, signals, reload, compaction when idle."""

from __future__ import annotations

import itertools
import json
import signal
import statistics
import time

from daemon_support import REPO, SHORT_JOB, wait_until

#: Ask for a ping every 0.5 s. The pings' times are the daemon's (the kernel stamps them as
#: they are sent), but the daemon itself may be scheduled late on a loaded machine: the pacing
#: is measured in intervals long enough for that lateness (tens of ms, now and then more) to
#: be small beside what each test tells apart (0.1 s intervals failed under load).
WATCHDOG_USEC = 1_000_000
INTERVAL = WATCHDOG_USEC / 2e6


def _intervals(times):
    return [b - a for a, b in itertools.pairwise(times)]


def _pings(daemon, count):
    """The times of the daemon's watchdog pings once there are ``count`` (a generous
    deadline)."""
    def enough():
        pings = daemon.notify.times_of("WATCHDOG=1")
        return pings if len(pings) >= count else None
    return wait_until(enough, count * INTERVAL + 20, f"{count} watchdog pings")


def test_notify_ready_status_watchdog_and_stopping(daemons):
    daemon = daemons(watchdog_usec=WATCHDOG_USEC).start()
    ready = next(text for _, text in daemon.notify.messages if text.startswith("READY=1"))
    assert ready == "READY=1\nSTATUS=idle"
    _pings(daemon, 4)  # idle: pings from the motion thread's idle wait
    reply = daemon.submit(SHORT_JOB.format(distance=0.2), "a.yaml")
    assert daemon.wait_terminal(reply["job"])["event"] == "done"
    _pings(daemon, len(daemon.notify.times_of("WATCHDOG=1")) + 2)  # idle again
    daemon.signal(signal.SIGTERM)
    assert daemon.wait_exit() == 0
    pings = daemon.notify.times_of("WATCHDOG=1")
    gaps = _intervals(pings)
    assert len(pings) >= 6, pings
    # half of WATCHDOG_USEC: a loaded machine may delay a ping, nothing makes one early
    assert 0.8 * INTERVAL <= statistics.median(gaps) <= 1.4 * INTERVAL, gaps
    assert min(gaps) >= 0.9 * INTERVAL, gaps
    assert max(gaps) < WATCHDOG_USEC / 1e6, gaps  # never a gap systemd would act on
    stopping = daemon.notify.times_of("STOPPING=1")
    assert len(stopping) == 1 and stopping[0] >= pings[-1] - 0.2
    assert "idle" in daemon.notify.statuses() and "stopping" in daemon.notify.statuses()


def test_a_job_ending_late_in_an_interval_does_not_stretch_the_pings(daemons):
    """After a job, the idle wait began a whole interval from the job's end instead of from
    the last ping: gaps up to the full WatchdogSec (4.998-5.000 s at WatchdogSec=5)."""
    daemon = daemons(watchdog_usec=WATCHDOG_USEC).start()
    first = None
    for _ in range(8):
        ping = _pings(daemon, len(daemon.notify.times_of("WATCHDOG=1")) + 1)[-1]
        first = first or ping
        time.sleep(max(0.0, ping + 0.7 * INTERVAL - time.monotonic()))
        job = daemon.submit(SHORT_JOB.format(distance=0.01))["job"]  # fast: a few ms
        assert daemon.wait_terminal(job)["event"] == "done"
    gaps = _intervals([t for t in daemon.notify.times_of("WATCHDOG=1") if t >= first])
    assert max(gaps) < 1.5 * INTERVAL, gaps  # they were 1.7-1.8 intervals


def test_sigterm_mid_move_is_a_controlled_stop_and_exit_0(daemons):
    daemon = daemons(speed="realtime", watchdog_usec=WATCHDOG_USEC).start()
    job = daemon.submit(SHORT_JOB.format(distance=0.3), "slow.yaml")["job"]
    daemon.wait_event(job, "progress", timeout=10)
    wait_until(lambda: any(s.startswith("running slow ") and s.endswith(" %")
                           for s in daemon.notify.statuses()), 5, "STATUS=running ... %")
    _pings(daemon, len(daemon.notify.times_of("WATCHDOG=1")) + 2)  # from the control loop
    daemon.signal(signal.SIGTERM)
    assert daemon.wait_exit(timeout=10) == 0, daemon.log()
    end = daemon.wait_terminal(job)
    assert end["event"] == "cancelled" and "SIGTERM" in end["reason"]
    assert 0.0 < end["positions"]["trolley"] < 0.3
    result = json.loads(next((daemon.state_dir / "failed").glob("*.result.json")).read_text())
    assert result["status"] == "cancelled"
    assert result["timing"]["missed"] >= 0 and result["duration"] < 6.0
    assert daemon.events_of(job) == ["accepted", "started", *["progress"] * (
        len(daemon.events_of(job)) - 3), "cancelled"]
    assert [r["event"] for r in daemon.journal()][-1] == "held"
    assert daemon.notify.times_of("STOPPING=1")
    # the pings kept coming from the control loop during the move
    assert max(_intervals(daemon.notify.times_of("WATCHDOG=1"))) < WATCHDOG_USEC / 1e6
    assert "controlled stop" in daemon.log()


def test_sighup_with_a_bad_config_keeps_the_old_one(daemons):
    daemon = daemons().start()
    before = daemon.request("status")["config"]["sha256"]
    good_text = daemon.config_path.read_text()
    daemon.config_path.write_text(good_text.replace("period: 0.035", "period: -1"))
    daemon.signal(signal.SIGHUP)
    wait_until(lambda: "reload refused" in daemon.log(), 10, "the refusal in the log")
    assert "period" in daemon.log()
    assert daemon.request("status")["config"]["sha256"] == before
    job = daemon.submit(SHORT_JOB.format(distance=0.1))["job"]
    assert daemon.wait_terminal(job)["event"] == "done"

    daemon.config_path.write_text(good_text.replace("v_max: 0.339", "v_max: 0.2"))
    daemon.signal(signal.SIGHUP)
    wait_until(lambda: daemon.request("status")["config"]["sha256"] != before, 10,
               "the good config adopted")
    refused = daemon.submit("axis: trolley\ndistance: 3.0\nvelocity_limit: 0.3\n")
    assert refused["ok"] is False and "v_max" in refused["error"] + refused.get("key", "")


def test_a_trip_holds_the_queue_until_resume(daemons, tmp_path):
    text = (REPO / "config.yaml").read_text()
    (tmp_path / "config.yaml").write_text(text.replace("lag: 0.0 ", "lag: 1.0 "))
    daemon = daemons().start()
    tripping = daemon.submit(SHORT_JOB.format(distance=0.3))["job"]
    queued = daemon.submit(SHORT_JOB.format(distance=0.1))["job"]
    end = daemon.wait_terminal(tripping)
    assert end["event"] == "tripped" and "following" in end["reason"]
    wait_until(lambda: any(s.startswith("tripped: ") for s in daemon.notify.statuses()), 5)
    time.sleep(0.3)
    assert daemon.events_of(queued) == ["accepted"]
    assert daemon.request("status")["state"] == "held"
    assert daemon.request("resume")["released"]
    assert daemon.wait_terminal(queued)["event"] in ("done", "tripped")


def test_a_large_journal_is_compacted_when_idle_and_the_state_goes_on(daemons, tmp_path):
    from cfstream.streamer.daemon.journal import COMPACT_BYTES

    state = tmp_path / "state"
    state.mkdir()
    jobs = 25_000  # a few years of moves: about 9 MB of journal
    stamp = "2026-01-01T00:00:00.000Z"
    with open(state / "journal.jsonl", "w", encoding="utf-8") as journal:
        for i in range(1, jobs + 1):
            job = f"{i:06d}"
            for record in ({"event": "accepted", "job": job, "name": f"m{i}.yaml",
                            "file": f"queue/{job}-m{i}.yaml"},
                           {"event": "started", "job": job, "positions": {"trolley": 0.5}},
                           {"event": "done", "job": job, "name": f"m{i}.yaml",
                            "positions": {"trolley": 1.0}}):
                journal.write(json.dumps({"ts": stamp, **record}) + "\n")
    before = (state / "journal.jsonl").read_bytes()
    assert len(before) > COMPACT_BYTES

    daemon = daemons(state_dir=state).start()
    # the old file gets its second name first, then the compacted one is swapped in
    wait_until(lambda: (state / "journal.jsonl").stat().st_size < 5_000, 120,
               "the compacted journal")
    assert (state / "journal.jsonl.1").read_bytes() == before
    status = daemon.request("status")
    assert [r["job"] for r in status["last_results"]] == [
        f"{i:06d}" for i in range(jobs - 9, jobs + 1)]
    assert status["positions"] == {"trolley": 1.0}
    after = daemon.submit(SHORT_JOB.format(distance=0.1), "after.yaml")["job"]
    assert after == f"{jobs + 1:06d}"  # ids go on where the old journal ended
    assert daemon.wait_terminal(after)["event"] == "done"
    assert [r["event"] for r in daemon.journal()][:11] == ["done"] * 10 + ["compacted"]
