"""systemd's notify protocol (sd_notify(3)), written from the protocol, no python-systemd.

The service manager passes ``NOTIFY_SOCKET``: a filesystem path (``/run/...``) or an abstract
socket name (``@...``, the ``@`` standing for a leading NUL byte). Each message is one
AF_UNIX datagram of newline-separated ``KEY=VALUE`` assignments (``READY=1``, ``STATUS=...``,
``WATCHDOG=1``, ``STOPPING=1``). ``WATCHDOG_USEC`` asks for a keep-alive at least that often;
systemd recommends sending it at half that period. ``WATCHDOG_PID``, when set, names the one
process the request is for.

Sending is a non-blocking ``sendto`` on a datagram socket, so a watchdog ping is cheap enough to
come from the real-time loop itself: a hung loop stops the pings and systemd restarts us.
"""

from __future__ import annotations

import logging
import os
import socket
import time
from collections.abc import Callable, Mapping

log = logging.getLogger(__name__)


def notify_address(value: str | None) -> str | bytes | None:
    """The socket address named by a ``NOTIFY_SOCKET`` value, or None when not usable.

    ``/path`` is a filesystem socket; ``@name`` is the abstract name ``b"\\0name"``. Other
    forms (e.g. ``vsock:``) are not supported by this implementation and are ignored.
    """
    if not value:
        return None
    if value.startswith("@"):
        return b"\0" + value[1:].encode()
    if value.startswith("/"):
        return value
    return None


def watchdog_period_ns(environ: Mapping[str, str], pid: int) -> int | None:
    """The watchdog timeout in ns requested by ``WATCHDOG_USEC``, or None when not requested.

    ``WATCHDOG_PID`` set to another process means the request is not ours.
    """
    usec = environ.get("WATCHDOG_USEC")
    owner = environ.get("WATCHDOG_PID")
    if not usec or (owner and owner.strip() != str(pid)):
        return None
    try:
        period_ns = int(usec) * 1000
    except ValueError:
        log.warning("ignoring WATCHDOG_USEC=%r: not an integer", usec)
        return None
    return period_ns if period_ns > 0 else None


class Notifier:
    """Sends notify messages to the service manager; does nothing when not run under one.

    A failed send never raises: the service keeps working without its supervisor, and the
    first failure is logged once.
    """

    def __init__(self, address: str | bytes | None) -> None:
        self.address = address
        self._socket: socket.socket | None = None
        self._warned = False
        if address is not None:
            self._socket = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
            self._socket.setblocking(False)

    @classmethod
    def from_environment(cls, environ: Mapping[str, str] | None = None) -> Notifier:
        """The notifier for ``NOTIFY_SOCKET`` in ``environ`` (default: the process env)."""
        env = os.environ if environ is None else environ
        value = env.get("NOTIFY_SOCKET")
        address = notify_address(value)
        if value and address is None:
            log.warning("ignoring NOTIFY_SOCKET=%r: only paths and @abstract names", value)
        return cls(address)

    @property
    def enabled(self) -> bool:
        """True when a service manager listens."""
        return self._socket is not None

    def send(self, *assignments: str) -> bool:
        """Send ``KEY=VALUE`` assignments in one datagram; True when it left."""
        if self._socket is None or self.address is None:  # (both are None, or neither)
            return False
        try:
            self._socket.sendto("\n".join(assignments).encode(), self.address)
        except OSError as exc:
            if not self._warned:
                self._warned = True
                log.warning("notify socket %r: %s (further failures not logged)",
                            self.address, exc.strerror or exc)
            return False
        return True

    def ready(self, status: str) -> None:
        """READY=1 with the first STATUS line."""
        self.send("READY=1", f"STATUS={status}")

    def status(self, status: str) -> None:
        """One STATUS line (shown by ``systemctl status``)."""
        self.send(f"STATUS={status}")

    def stopping(self, status: str) -> None:
        """STOPPING=1: shutdown has begun."""
        self.send("STOPPING=1", f"STATUS={status}")

    def close(self) -> None:
        if self._socket is not None:
            self._socket.close()
            self._socket = None


class WatchdogPinger:
    """Sends WATCHDOG=1 at half the requested period, but only while the supervisor lives.

    ``kick()`` is called only by the motion thread: from the control loop (once per tick,
    through the runner's ``on_cycle``) and from its idle wait between jobs. It pings only when
    half the period has passed and the supervisor thread (signals, control socket, spool,
    journal) has called ``heartbeat()`` within that half period, so a hang in either thread
    stops the pings.
    """

    def __init__(self, notifier: Notifier, period_ns: int | None,
                 clock_ns: Callable[[], int] = time.monotonic_ns) -> None:
        self.notifier = notifier
        self.interval_ns = period_ns // 2 if period_ns and notifier.enabled else None
        self._clock_ns = clock_ns
        self._next_ns = 0
        self._supervisor_ns = clock_ns()

    @property
    def interval_s(self) -> float | None:
        """Seconds between pings, or None when no watchdog was requested."""
        return None if self.interval_ns is None else self.interval_ns / 1e9

    def heartbeat(self) -> None:
        """The supervisor is alive (called once per supervisor loop iteration)."""
        self._supervisor_ns = self._clock_ns()

    def kick(self) -> None:
        """Ping if due and the supervisor is alive; cheap when not due (one clock read and two
        comparisons: the control loop calls it every tick)."""
        if self.interval_ns is None:
            return
        now_ns = self._clock_ns()
        if now_ns >= self._next_ns and now_ns - self._supervisor_ns <= self.interval_ns:
            self._next_ns = now_ns + self.interval_ns
            self.notifier.send("WATCHDOG=1")

    def wait_s(self) -> float | None:
        """How long a caller that waits between kicks (the motion thread between jobs) may
        wait before kicking again (None: no watchdog): the time until the next ping is due.
        Waiting longer stretches the gap between pings by what it overslept, up to a whole
        interval after a job that ended just after a ping. While the supervisor is late it
        is a tenth of the interval (the supervisor is polled, not waited for)."""
        if self.interval_ns is None:
            return None
        now_ns = self._clock_ns()
        if now_ns >= self._next_ns:  # due, and not sent: the supervisor is late
            return self.interval_ns / 10 / 1e9
        return (self._next_ns - now_ns) / 1e9
