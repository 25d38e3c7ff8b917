"""The drive contract: what a drive's author writes, and what the streamer relies on.

A drive moves one axis: one velocity setpoint (m/s) per tick in, the axis's feedback (SI
units) out. Subclass :class:`Drive`; the base keeps the lifecycle and its public methods
(``connect``, ``enable``, ``disable``, ``write``, ``read``, ``close``, the context manager)
check it, then call the hooks the author writes.

Required
    ``from_settings(settings, *, period, key)``
        Classmethod: build the drive from its config section (a mapping, ``kind`` removed) at
        the streamer's tick ``period`` (s). Validate every key here, before anything is
        opened: an unknown or bad one raises ConfigError naming ``f"{key}.{name}"``.
    ``_enable()``
        Power up until the drive follows setpoints; raise DriveError saying why not, leaving
        nothing powered. Called only when not enabled.
    ``_disable()``
        Stop following setpoints and remove power from the motion. Best effort: log what
        fails instead of raising, so that a controlled stop always completes.
    ``_write(velocity)``
        Hand over one setpoint (m/s). Called once per tick.
    ``_read()``
        The :class:`Feedback` of the last tick, or None when none has arrived (lost feedback:
        the watchdog counts it).
    ``fault``
        Property: the active fault as text, None without one. Read every tick.

Optional hooks: ``_connect()`` (open the transport, so that ``position_at_rest`` can answer),
``_close()`` (release threads and buses), ``describe()`` (the name in error messages),
``reports_sway`` (True when ``Feedback.deflection`` carries the hook's measured deflection).

Optional abilities: a drive that has one has the method (one shape each, the protocols
below); a caller checks ``isinstance(drive, SupportsX)`` and calls it, never ``getattr``.

    =========================  ================================================================
    SupportsHold               ``hold(ticks)``: the loop skipped ``ticks`` ticks (overrun); a
                               simulated drive keeps the last setpoint through them
    SupportsResidual           ``residual_sway() -> float | None``: the sway (m) left if the
                               axis stays at rest, known where the plant is simulated in this
                               process; None where this instance cannot know it
    SupportsPositionAtRest     ``position_at_rest() -> float``: the position (m) read before
                               enable, so a target move is planned, or refused, unpowered
    SupportsRestorePosition    ``restore_position(position)``: a simulated drive continues
                               from the daemon's journal after a restart (at rest)
    SupportsTrafficLog         ``record_traffic(path)``: record the bus traffic (``--log-can``);
                               called while OPENED, before any I/O
    SupportsHoist              ``hang(cable_length, payload_mass)``: a simulated crane carries
                               a move's hoist (None: the configured), told before the move
    SupportsVirtualTime        ``use_virtual_time(virtual)``: told before each move whether the
                               loop's clock is virtual (``--speed fast``), for a drive whose
                               ``_read`` waits on the wall clock for an answer from elsewhere
    =========================  ================================================================

Lifecycle (:class:`DriveState`; the base keeps it, hooks need not check it)::

    OPENED --connect()--> READY --enable()--> ENABLED --disable()--> DISABLED --enable()--> ...
    (enable() connects first; close(), from any state, disables and ends in CLOSED)

- ``write`` is refused (DriveError) unless ENABLED; ``read`` unless ENABLED or DISABLED (before
  the first enable a drive has reported nothing: the position at rest is the ability's).
  ``disable`` and ``close`` are idempotent and harmless in any state.
- ``enable`` on an ENABLED drive re-enables it: ``disable``, then enabled afresh (the daemon's
  resume after a stop does it; a CAN drive clears a latched fault that way). When
  ``_enable`` raises, the drive stays READY or DISABLED: nothing follows setpoints.
- ``disable`` sets DISABLED before calling ``_disable``: from then on no setpoint is taken,
  and the drive's own threads, which see ``enabled`` False, stop judging the motion.

Threading and real time: the public methods are called from one thread, the streamer's loop.
A drive's own threads (a bus reader) may read ``state``/``enabled`` and must not call them.
``_write``, ``_read``, ``fault`` and ``hold`` run inside the loop every tick: they never block on
I/O (``_read`` may wait a bounded time, well under one period, for this tick's answer; on
virtual time, where a tick has no wall-clock length, as long as the drive gives its node to
show it is alive: SupportsVirtualTime), log nothing but a fault once, and allocate little.
Report trouble through ``fault`` (latched until the next enable); raise DriveError from them
only when the drive cannot go on at all (the loop then trips and ramps down; a refused
setpoint counts as not taken). ``connect``, ``enable``, ``disable`` and ``close`` may block,
each wait bounded by a timeout.

Registering: built-ins are listed in :data:`cfstream.drivers.registry.DRIVERS`. A third-party
drive is an entry point in the ``cfstream.drivers`` group of its distribution, named by the
``kind`` a config gives (a built-in's name is not taken)::

    [project.entry-points."cfstream.drivers"]
    mydrive = "mypackage.drive:MyDrive"

It is imported only when a config asks for that kind.
"""

from __future__ import annotations

import enum
from abc import ABC, abstractmethod
from collections.abc import Mapping
from typing import Any, ClassVar, NamedTuple, Protocol, Self, runtime_checkable

from cfstream.errors import DriveError


class Feedback(NamedTuple):
    """What a drive reports back after a tick (immutable).

    A NamedTuple rather than a frozen dataclass: one is built every cycle, and a tuple is
    built in a third of the time.

    ``deflection`` is the hook's horizontal offset from the trolley (m) where the drive can
    know it (a simulated plant, a sway sensor: :attr:`Drive.reports_sway`); None otherwise.
    ``status`` is the drive's raw status (e.g. a CiA 402 statusword), 0 when it has none.
    """

    position: float
    velocity: float
    deflection: float | None = None
    status: int = 0


class DriveState(enum.Enum):
    """Where a drive is in its lifecycle (see the module's docstring)."""

    OPENED = "opened"      # built from its settings, nothing opened yet
    READY = "ready"        # transport open, position readable at rest, nothing powered
    ENABLED = "enabled"    # follows setpoints
    DISABLED = "disabled"  # was enabled, follows no setpoints; position still readable
    CLOSED = "closed"      # resources released; every call but close is refused


#: The states the tick path tests, as globals: a member looked up on its Enum class costs
#: about 0.4 us in Python 3.11 (measured), a global a tenth of that.
_ENABLED, _DISABLED = DriveState.ENABLED, DriveState.DISABLED


class Drive(ABC):
    """One axis drive. Setpoints are velocities in m/s; feedback is in SI units."""

    #: registry name of the implementation (set by subclasses)
    kind: ClassVar[str] = ""
    #: a class default, so that a subclass's ``__init__`` need not call the base's
    _state: DriveState = DriveState.OPENED

    @classmethod
    @abstractmethod
    def from_settings(cls, settings: Mapping[str, Any], *, period: float, key: str) -> Drive:
        """Build the drive from its config section (a plain mapping, ``kind`` removed).

        The class validates its own settings: an unknown or bad key raises ConfigError naming
        ``f"{key}.{name}"``. ``period`` is the streamer's tick period in s.
        """

    # -- the hooks an implementation writes ---------------------------------------------------

    def _connect(self) -> None:  # noqa: B027 (optional: no transport by default)
        """Open the transport so that the position can be read (default: nothing to open)."""

    @abstractmethod
    def _enable(self) -> None:
        """Power up to follow setpoints; DriveError (nothing powered) if the drive will not."""

    @abstractmethod
    def _disable(self) -> None:
        """Stop following setpoints, remove power from the motion; log failures, not raise."""

    @abstractmethod
    def _write(self, velocity: float) -> None:
        """Hand over one velocity setpoint (m/s); once per tick, never blocks on I/O."""

    @abstractmethod
    def _read(self) -> Feedback | None:
        """The feedback for the last tick, or None when none has arrived (lost feedback)."""

    def _close(self) -> None:  # noqa: B027 (optional: nothing to release by default)
        """Release the drive's resources (bus, threads); called once, after disabling."""

    @property
    @abstractmethod
    def fault(self) -> str | None:
        """A description of the drive's active fault, or None."""

    @property
    def reports_sway(self) -> bool:
        """Whether :attr:`Feedback.deflection` carries the hook's deflection (default no)."""
        return False

    def describe(self) -> str:
        """The drive as error messages name it."""
        return f"{self.kind or type(self).__name__} drive"

    # -- the lifecycle, kept here -------------------------------------------------------------

    @property
    def state(self) -> DriveState:
        return self._state

    @property
    def enabled(self) -> bool:
        """Whether the drive follows setpoints."""
        return self._state is _ENABLED

    def connect(self) -> None:
        """OPENED -> READY: open the transport (once; later calls find it open)."""
        if self._state is DriveState.OPENED:
            self._connect()
            self._state = DriveState.READY
        elif self._state is DriveState.CLOSED:
            raise self._refused("connect")

    def enable(self) -> None:
        """-> ENABLED, connecting first or disabling first if needed; on DriveError the drive
        stays READY or DISABLED."""
        self.connect()
        self.disable()
        self._enable()
        self._state = DriveState.ENABLED

    def disable(self) -> None:
        """ENABLED -> DISABLED, removing power; nothing in any other state."""
        if self._state is DriveState.ENABLED:
            self._state = DriveState.DISABLED
            self._disable()

    def write(self, velocity: float) -> None:
        """Send one velocity setpoint (m/s); DriveError unless ENABLED."""
        if self._state is not _ENABLED:
            raise self._refused("setpoint written")
        self._write(velocity)

    def read(self) -> Feedback | None:
        """The feedback for the last tick, None when lost; DriveError before the first enable."""
        state = self._state
        if state is not _ENABLED and state is not _DISABLED:
            raise self._refused("feedback read")
        return self._read()

    def close(self) -> None:
        """Disable and release the drive (idempotent): CLOSED."""
        if self._state is DriveState.CLOSED:
            return
        try:
            self.disable()
        finally:
            self._state = DriveState.CLOSED
            self._close()

    def _refused(self, what: str) -> DriveError:
        return DriveError(f"{self.describe()}: {what} while {self._state.value}")

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


# -- optional abilities: callers test isinstance(drive, SupportsX) ----------------------------

@runtime_checkable
class SupportsHold(Protocol):
    """A drive that must be told about ticks the loop skipped (a simulated plant, whose clock
    is the count of setpoints): it keeps the last setpoint through them."""

    def hold(self, ticks: int) -> None:
        """Keep the last setpoint for ``ticks`` more periods (no-op unless enabled)."""


@runtime_checkable
class SupportsResidual(Protocol):
    """A drive whose plant is simulated in this process, so the sway it is left with is known."""

    def residual_sway(self) -> float | None:
        """Amplitude (m) of the hook's swing left if the axis stays at rest from now; None
        where this instance cannot know it (its plant is elsewhere)."""


@runtime_checkable
class SupportsPositionAtRest(Protocol):
    """A drive whose position can be read before it is enabled."""

    def position_at_rest(self) -> float:
        """The axis position (m), read without powering anything; DriveError while enabled."""


@runtime_checkable
class SupportsRestorePosition(Protocol):
    """A simulated drive, starting from scratch in each process, that continues from the last
    position the daemon's journal knows (a real drive measures its own and has no such)."""

    def restore_position(self, position: float) -> None:
        """Continue from ``position`` (m), at rest."""


@runtime_checkable
class SupportsTrafficLog(Protocol):
    """A bus drive that can record its traffic (``--log-can``)."""

    def record_traffic(self, path: str) -> None:
        """Record the bus traffic to ``path``; called while OPENED. ConfigError naming
        ``--log-can`` for a path or a bus that cannot be recorded."""


@runtime_checkable
class SupportsHoist(Protocol):
    """A drive whose crane is simulated (the plant, an in-process emulator): a job's
    ``cable_length`` and ``payload_mass`` re-hang it for that move (a real crane's hoist is
    the crane's own)."""

    def hang(self, cable_length: float | None, payload_mass: float | None) -> None:
        """Carry the configured crane at this cable length (m) and payload (kg), each None
        for the configured one; told at rest, before a move."""


@runtime_checkable
class SupportsVirtualTime(Protocol):
    """A drive whose feedback comes from another thread or process and is waited for on the
    wall clock (a bus drive). On virtual time (``--speed fast``) a tick has no wall-clock
    length: such a drive waits for each tick's answer instead of a share of a tick, so that
    a node the OS schedules late (``cfstream emulate``, another process) is not lost feedback."""

    def use_virtual_time(self, virtual: bool) -> None:
        """Whether the coming move runs on virtual time (told before its first tick)."""
