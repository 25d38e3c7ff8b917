"""The gateway's events, found from one telemetry reply to the next."""

from __future__ import annotations

from cfstream.streamer.opcua.events import EventFinder


def reply(*ends, held=None):
    return {"ends": [{"job": job, "name": f"{job}.yaml", "event": event, "reason": reason}
                     for job, event, reason in ends], "held": held}


def test_what_was_there_at_start_is_not_news():
    finder = EventFinder()
    assert finder.changes(reply(("000001", "tripped", "x"), held="tripped: x")) == []
    assert finder.changes(reply(("000001", "tripped", "x"), held="tripped: x")) == []


def test_a_job_end_once_and_a_trip_with_its_cause():
    finder = EventFinder()
    finder.changes(reply())
    done = finder.changes(reply(("000001", "done", "")))
    assert [(e.kind, e.fields["Status"]) for e in done] == [("JobEndEventType", "done")]
    reason = "axis trolley: following error +0.06 m beyond 0.05 m"
    tripped = finder.changes(reply(("000001", "done", ""), ("000002", "tripped", reason),
                                   held=f"tripped: {reason} (job 000002 j)"))
    assert [e.kind for e in tripped] == ["JobEndEventType", "TripEventType"]  # no Stop
    assert tripped[1].fields == {"JobId": "000002", "Cause": "following_error",
                                 "Reason": reason}
    assert finder.changes(reply(("000002", "tripped", reason), held="tripped")) == []


def test_a_stop_when_the_queue_becomes_held_otherwise():
    finder = EventFinder()
    finder.changes(reply())
    events = finder.changes(reply(("000003", "cancelled", "stopped by request"),
                                  held="cancelled: stopped by request (job 000003 j)"))
    assert [e.kind for e in events] == ["JobEndEventType", "StopEventType"]
    assert events[1].fields["JobId"] == "000003"
    assert finder.changes(reply(held=None)) == []  # resumed
    held = finder.changes(reply(held="stopped by request"))  # Stop with nothing running
    assert [e.kind for e in held] == ["StopEventType"]
