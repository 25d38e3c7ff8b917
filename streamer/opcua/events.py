"""The gateway's events, found by comparing one telemetry reply with the one before.

- ``JobEndEventType`` for every job's end (done, tripped, cancelled, rejected, failed...),
  once: the daemon lists its recent ends, and a job ends once, so its id tells which are new;
- ``TripEventType`` for an end ``tripped``, with the trip's cause and the watchdog's reason;
- ``StopEventType`` when the queue becomes held for anything but a trip (a Stop, a cancel, a
  failure): the machine stands until someone resumes it.

Ends already listed when the gateway starts are not reported again.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from cfstream.streamer.daemon.telemetry import trip_cause

#: OPC UA severities (1..1000)
SEVERITY = {"TripEventType": 900, "StopEventType": 600, "JobEndEventType": 300}


@dataclass(frozen=True)
class Event:
    """One event to emit: its type's name, message and fields."""

    kind: str
    message: str
    fields: Mapping[str, str]


class EventFinder:
    """Remembers what was reported; :meth:`changes` gives the events a new reply brings."""

    def __init__(self) -> None:
        self._seen: set[str] | None = None  # job ids whose end was seen; None before the first
        self._held: str | None = None

    def changes(self, telemetry: Mapping[str, Any]) -> list[Event]:
        ends = [end for end in telemetry.get("ends", []) if isinstance(end.get("job"), str)]
        held = telemetry.get("held")
        if self._seen is None:  # the first reply: what is already there is not news
            self._seen = {end["job"] for end in ends}
            self._held = held
            return []
        found: list[Event] = []
        tripped = False
        for end in ends:
            if end["job"] in self._seen:
                continue
            self._seen.add(end["job"])
            status, reason = str(end.get("event")), str(end.get("reason") or "")
            found.append(Event("JobEndEventType", f"job {end['job']} {status}",
                               {"JobId": end["job"], "JobName": str(end.get("name") or ""),
                                "Status": status, "Reason": reason}))
            if status == "tripped":
                tripped = True
                found.append(Event("TripEventType", f"job {end['job']} tripped: {reason}",
                                   {"JobId": end["job"], "Cause": trip_cause(reason),
                                    "Reason": reason}))
        if held is not None and self._held is None and not tripped:
            last = ends[-1]["job"] if ends else ""
            found.append(Event("StopEventType", f"stopped: {held}",
                               {"JobId": last, "Reason": str(held)}))
        self._held = held
        return found
