"""The control server's book of open connections, and its log of the ones it closed.

The book finds, in constant or logarithmic time whatever the number open, what the server
needs on each accept and each pass of the loop: how many connections a user (peer uid)
holds and which is that user's oldest, the user holding most, and the connections past their
deadline. With 1 000 connections open the loop still answers a request at once (issue 19,
B6: 32 places, and every further connection queued behind idle ones for 5 s each).

A flood closes connections by the hundred: one log line each would drown the log (and fill
its disk). :class:`ClosedLog` logs the first of each kind in a minute in full and the rest
as one summary line when the minute is over.
"""

from __future__ import annotations

import heapq
import itertools
import logging
import time
from collections import Counter
from typing import Generic, Protocol, TypeVar

log = logging.getLogger("cfstream.daemon.control")

#: a summary of closed connections is logged at most this often (s)
SUMMARY_PERIOD_S = 60.0


class Open(Protocol):
    """What the book needs of a connection: its user and its deadline (monotonic s)."""

    uid: int
    deadline: float


C = TypeVar("C", bound=Open)


class Connections(Generic[C]):
    """The open connections, by user in order of arrival and by deadline."""

    def __init__(self) -> None:
        self._by_user: dict[int, dict[C, None]] = {}  # a dict keeps the order of arrival
        self._deadlines: list[tuple[float, int, C]] = []  # a heap; stale entries skipped
        self._order = itertools.count()
        self.total = 0

    def add(self, conn: C) -> None:
        self._by_user.setdefault(conn.uid, {})[conn] = None
        self.total += 1
        self.reschedule(conn)

    def reschedule(self, conn: C) -> None:
        """``conn.deadline`` has been set (again): it is due then."""
        heapq.heappush(self._deadlines, (conn.deadline, next(self._order), conn))

    def remove(self, conn: C) -> None:
        """Forget ``conn`` (nothing if it is not open); its heap entry goes stale."""
        held = self._by_user.get(conn.uid)
        if held is None or conn not in held:
            return
        del held[conn]
        if not held:
            del self._by_user[conn.uid]
        self.total -= 1

    def held_by(self, uid: int) -> int:
        return len(self._by_user.get(uid, ()))

    def oldest(self, uid: int | None = None) -> C | None:
        """The oldest connection of ``uid``, or of the user holding most when None."""
        if uid is None:
            if not self._by_user:
                return None
            uid = max(self._by_user, key=lambda user: len(self._by_user[user]))
        return next(iter(self._by_user.get(uid, {})), None)

    def due(self, now: float) -> list[C]:
        """The open connections whose deadline is before ``now``."""
        found = []
        while self._deadlines and self._deadlines[0][0] < now:
            deadline, _, conn = heapq.heappop(self._deadlines)
            if conn.deadline == deadline and conn in self._by_user.get(conn.uid, {}):
                found.append(conn)
        return found

    def __iter__(self) -> itertools.chain[C]:
        return itertools.chain.from_iterable(list(held) for held in self._by_user.values())

    def __len__(self) -> int:
        return self.total


class ClosedLog:
    """Counts the connections the server closed or refused, by kind and user, and logs them:
    the first of each kind in a summary period at once, in full; the rest in one line at the
    end of the period."""

    def __init__(self, period_s: float = SUMMARY_PERIOD_S) -> None:
        self.period_s = period_s
        self._counts: dict[str, Counter[int]] = {}
        self._since: float | None = None

    def note(self, kind: str, uid: int, detail: str) -> None:
        """Count one connection of ``kind`` ("closed idle", ...) from ``uid``; ``detail`` is
        the line logged if it is the first of its kind in this period."""
        if self._since is None:
            self._since = time.monotonic()
        counts = self._counts.setdefault(kind, Counter())
        if not counts:
            log.warning("control: %s%s", detail, " (further ones are counted, and summed up "
                        f"every {self.period_s:.0f} s)")
        counts[uid] += 1

    def flush(self, now: float | None = None, *, force: bool = False) -> None:
        """Log the summary of a period that is over (``force``: whatever has been counted)."""
        if self._since is None:
            return
        now = time.monotonic() if now is None else now
        if not force and now - self._since < self.period_s:
            return
        parts = []
        for kind, counts in self._counts.items():
            users = ", ".join(f"uid {uid}: {n}" for uid, n in counts.most_common(3))
            more = "" if len(counts) <= 3 else f", {len(counts) - 3} more users"
            parts.append(f"{counts.total()} {kind} ({users}{more})")
        log.warning("control: in the last %.0f s: %s", now - self._since, "; ".join(parts))
        self._counts.clear()
        self._since = None
