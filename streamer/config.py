"""The streamer configuration: tick period, real-time options, watchdog limits and axes.

Loaded once, validated completely at load time by the schema below (unknown keys are errors,
every error names its key path; every key, with its unit, default and bounds, is listed in
docs/reference/config.md, generated from the schema), then trusted: the result is frozen
dataclasses. In short::

    period: 0.035                 # s, the tick period (required; 0.1 ms .. 1 s)
    realtime: {sched_fifo: false, priority: 50, cpu_affinity: [], mlockall: false,
               hold_gc: false, cpu_dma_latency: null}     # all off by default
    watchdog: {missed_limit: 5, missed_window: 50, feedback_timeout: 3}   # ticks
    stops: {operator: shaped, watchdog: ramp, drive_fault: ramp, feedback: ramp}
    daemon: {queue_limit: 500, failed_keep: 1000, connections_per_user: 16, connections: 256,
             request_timeout: 2}  # the daemon's bounds (cfstream daemon only)
    axes:
      trolley:                    # any name; jobs refer to axes by it
        limits: {v_max: 0.339, a_max: 0.678, following_error: 0.05}   # m/s, m/s^2, m
        modes: [1.45, 2.61]       # rad/s, below pi/period; or {hz: [...]} or {crane: {...}}
        damping: 0.02             # optional: design damping ratio, one for all or per mode
        hoist: {min_length: 2, max_length: 8, max_payload: 1000}   # optional: m, m, kg
        drive: {kind: plant, ...} # the Drive class named by `kind` validates the rest
        residual_tolerance: 0.005 # m, the sway a move may start and end with (the worst case
                                  # over the uncertainty, for profile auto and robust)
        uncertainty: {cable_length: [3.42, 4.18], payload_mass: [5, 30]}  # or {modes_percent: P}

A simulated plant (``kind: plant``, a CAN drive's ``emulator: {plant: ...}``) that names no
``crane`` of its own carries the axis's ``modes: {crane: ...}``: the crane is described once.

The drive section is checked here only for its ``kind`` (a built-in driver or an installed
``cfstream.drivers`` entry point, :mod:`cfstream.drivers.registry`); the driver's own keys are
validated by its ``from_settings`` (with the driver's own schema) when
:func:`cfstream.streamer.loop.axes.open_drives` builds it, which is still before anything
moves. New drivers therefore need no change here.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Annotated, Any

from pydantic import (
    BeforeValidator,
    ConfigDict,
    Discriminator,
    Field,
    PrivateAttr,
    Tag,
    field_validator,
    model_validator,
)

from cfstream.bounds import (
    ACCEL,
    FOLLOWING_ERROR,
    LENGTH,
    MAX_STOP_TICKS,
    MODE,
    MODE_HZ,
    PAYLOAD,
    PERIOD,
    SPEED,
    SWAY,
)
from cfstream.drivers.plant_settings import CraneSection, plant_settings, with_crane
from cfstream.drivers.registry import drive_kinds, is_drive_kind
from cfstream.errors import ConfigError
from cfstream.profiles.uncertainty import Uncertainty
from cfstream.schema import (
    CHECK,
    MAX_WHOLE,
    NOT_NULL,
    OneOf,
    Section,
    mapping,
    problem,
    setting,
    tagged,
    validate,
)
from cfstream.sim.crane import CraneParams, crane_linear_model
from cfstream.streamer.uncertainty import UncertaintySection, build_uncertainty
from cfstream.textfile import read_text
from cfstream.yamlfile import join, parse_yaml

#: The configuration used when none is named: the repository's, in the working directory.
DEFAULT_CONFIG = "config.yaml"
#: Shortest tick period accepted (s). Python's loop takes tens of microseconds per cycle; a
#: shorter period would miss every deadline and trip at the start of each move.
MIN_PERIOD = PERIOD.low
#: The sway (m) an axis may carry at the start and the end of a move: 0.5 cm. The paper's
#: 4 m move, sampled at 35 ms, leaves 0.00065 cm on the linear and on the nonlinear crane
#: (measured), so a shaped move is never reported swaying; a load stopped by an a_max ramp
#: carries 20-37 cm, far above it; and half a centimetre is well inside what a load is
#: placed to by hand. Above it a move first cancels the sway (streamer.loop.sequence).
DEFAULT_RESIDUAL_TOLERANCE = 0.005
#: Largest PM QoS CPU latency (us) the kernel takes: its "no constraint" default, 2000 s.
MAX_CPU_DMA_LATENCY_US = 2_000_000_000


@dataclass(frozen=True)
class RealtimeOptions:
    """OS real-time measures for the streaming loop; each is off unless configured."""

    sched_fifo: bool = False
    priority: int = 50
    cpu_affinity: tuple[int, ...] = ()
    mlockall: bool = False
    hold_gc: bool = False
    #: us, the PM QoS CPU latency held while streaming (streamer.loop.realtime); None: not asked
    cpu_dma_latency: int | None = None


@dataclass(frozen=True)
class WatchdogLimits:
    """When the watchdog trips on timing and feedback (counts of ticks)."""

    missed_limit: int = 5
    missed_window: int = 50
    feedback_timeout: int = 3


#: How a move can be stopped: ``shaped`` (profiles/stop.py: to rest leaving no sway at the
#: modes) or ``ramp`` (at a_max, from the next tick: no planning, no reliance on the model).
STOP_KINDS = ("shaped", "ramp")
#: What can stop a move, for :class:`StopPolicy`: the operator (Ctrl-C, SIGTERM, SIGHUP,
#: ``cfstream cancel``/``stop``, ``systemctl stop``, ``--stop-at``), the watchdog (a setpoint
#: beyond a limit, missed deadlines, the following error), the drive's fault (its fault flag,
#: an EMCY, a refused write) and lost feedback (no feedback or heartbeat).
STOP_CAUSES = ("operator", "watchdog", "drive_fault", "feedback")


@dataclass(frozen=True)
class StopPolicy:
    """Which stop (one of STOP_KINDS) each cause of STOP_CAUSES gets. A shaped stop relies on
    the drive following its setpoints, so only the operator's gets one by default."""

    operator: str = "shaped"
    watchdog: str = "ramp"
    drive_fault: str = "ramp"
    feedback: str = "ramp"

    def kind(self, cause: str) -> str:
        """The stop for ``cause``."""
        kind: str = getattr(self, cause)
        return kind


@dataclass(frozen=True)
class DaemonLimits:
    """The daemon's bounds on what its clients may make it hold (``cfstream daemon`` only)."""

    #: jobs queued or running at once; a submit beyond is refused, naming this key
    queue_limit: int = 500
    #: jobs kept in failed/; the oldest beyond are deleted with their notes
    failed_keep: int = 1000
    #: control connections one user (peer uid) may hold open; a new one closes its oldest
    connections_per_user: int = 16
    #: control connections open at once, all users together
    connections: int = 256
    #: s, a connection that has not sent its whole request by then is closed
    request_timeout: float = 2.0


@dataclass(frozen=True)
class HoistRange:
    """The hoist's range (m, kg): a job's cable_length and payload_mass must lie within it
    (None: no bound on that side)."""

    min_length: float | None = None
    max_length: float | None = None
    max_payload: float | None = None


@dataclass(frozen=True)
class AxisConfig:
    """One axis: its limits, its design modes (rad/s) and damping ratios (one per mode), the
    crane its modes were derived from (None: given as frequencies), its hoist range and its
    drive's config section (carrying the axis's crane where its plant names none)."""

    name: str
    v_max: float
    a_max: float
    following_error: float
    modes: tuple[float, ...]
    drive: Mapping[str, Any]
    key: str = ""  # key path of the axis section, for errors raised later (drive settings)
    residual_tolerance: float = DEFAULT_RESIDUAL_TOLERANCE  # m, see the constant
    #: of the modes, from ``modes: {crane: {damping_ratio: ...}}``; the shaped stop uses it
    damping_ratio: float = 0.0
    #: the hook's deflection per unit of each mode (m/m), from ``modes: {crane: ...}``; None
    #: when the modes are given as numbers. The sway observer needs them (loop/sway.py)
    sway_gains: tuple[float, ...] | None = None
    damping: tuple[float, ...] = ()  # empty: undamped
    crane: Mapping[str, Any] | None = None
    hoist: HoistRange = field(default_factory=HoistRange)
    #: what the crane may really be, its worst residual within residual_tolerance
    uncertainty: Uncertainty | None = None
    #: the ``uncertainty:`` key it came from: a job's hoist rebuilds it around its crane
    uncertainty_section: UncertaintySection | None = None

    def crane_modes(self, cable_length: float | None = None,
                    payload_mass: float | None = None) -> tuple[float, ...]:
        """The modes (rad/s) of the axis's crane at this cable length and payload (each
        default: the configured); ValueError when the modes were not given by a crane."""
        if self.crane is None:
            raise ValueError(f"axis {self.name!r} has no crane")
        return hung(self.crane, cable_length, payload_mass).modes()

    def crane_params(self, cable_length: float | None = None,
                     payload_mass: float | None = None) -> CraneParams | None:
        """The axis's crane as the crane model takes it, at this cable length and payload
        (each default: the configured); None when the modes were not given by a crane."""
        if self.crane is None:
            return None
        return hung(self.crane, cable_length, payload_mass).params()

    def plant_modes(self, cable_length: float | None = None,
                    payload_mass: float | None = None) -> tuple[float, ...] | None:
        """The modes (rad/s) of the crane the axis's simulated plant carries, re-hung at this
        cable length and payload; None for a real drive (or a plant whose crane the driver
        will refuse when it is opened)."""
        plant = plant_settings(self.drive)
        crane = {} if plant is None else plant.get("crane") or {}
        if plant is None or not isinstance(crane, Mapping):  # the driver refuses the latter
            return None
        try:
            return hung(crane, cable_length, payload_mass).modes()
        except ConfigError:
            return None

    def mismatch(self, design: Sequence[float], cable_length: float | None = None,
                 payload_mass: float | None = None) -> str | None:
        """One line saying that the simulated plant's crane has other modes than ``design``
        (those the commands are planned for), giving both; None when they agree (1e-6
        relative) or nothing is simulated."""
        plant = self.plant_modes(cable_length, payload_mass)
        if plant is None or (len(plant) == len(design) and all(
                math.isclose(p, d, rel_tol=1e-6) for p, d in zip(plant, sorted(design),
                                                                 strict=True))):
            return None
        return (f"axis {self.name}: the plant simulates modes {_listed(plant)} rad/s, the "
                f"commands are designed for {_listed(sorted(design))} rad/s")


def _listed(modes: Sequence[float]) -> str:
    return ", ".join(f"{w:.6g}" for w in modes) or "none"


def hung(crane: Mapping[str, Any], cable_length: float | None = None,
         payload_mass: float | None = None) -> CraneSection:
    """The crane ``crane`` (a crane section's keys) with the hoist at ``cable_length`` and
    ``payload_mass`` where given, validated (ConfigError naming the key)."""
    changed = {k: v for k, v in (("cable_length", cable_length),
                                 ("payload_mass", payload_mass)) if v is not None}
    return validate(CraneSection, {**crane, **changed})


@dataclass(frozen=True)
class Config:
    """The whole validated configuration."""

    period: float
    axes: Mapping[str, AxisConfig]
    realtime: RealtimeOptions = field(default_factory=RealtimeOptions)
    watchdog: WatchdogLimits = field(default_factory=WatchdogLimits)
    stops: StopPolicy = field(default_factory=StopPolicy)
    daemon: DaemonLimits = field(default_factory=DaemonLimits)
    source: str = "<config>"

    @contextlib.contextmanager
    def naming_the_file(self) -> Iterator[None]:
        """Add the config file to a ConfigError raised inside, as the config's own errors
        carry it: a driver checks its axis's drive section itself and knows the key path,
        not the file."""
        try:
            yield
        except ConfigError as exc:
            raise ConfigError(exc.key, f"{exc.reason} ({self.source})",
                              [ConfigError(o.key, f"{o.reason} ({self.source})")
                               for o in exc.others]) from None


def load_config(path: str | Path) -> Config:
    """Read and validate a configuration file (size-limited, safe YAML)."""
    return read_config(path)[0]


def read_config(path: str | Path) -> tuple[Config, str]:
    """:func:`load_config`, and the very text it validated (read once: the daemon records
    its digest)."""
    text = read_text(path, "config")
    return parse_config(parse_yaml(text, str(path)), str(path)), text


def parse_config(mapping: Any, source: str) -> Config:
    """Validate an already parsed configuration tree; ``source`` is quoted in errors."""
    return validate(ConfigFile, mapping, source=source).config(source)


# -- the schema ---------------------------------------------------------------------------------

class RealtimeSection(Section):
    """OS real-time measures for the streaming loop: each is off unless configured, and logs a
    warning when the OS refuses it."""

    sched_fifo: bool = setting("SCHED_FIFO at `priority` while streaming, the daemon's "
                               "supervisor thread at `priority` - 1 (needs CAP_SYS_NICE or an "
                               "rtprio limit)", RealtimeOptions.sched_fifo)
    priority: int = setting("the SCHED_FIFO priority", RealtimeOptions.priority, ge=1, le=99)
    cpu_affinity: list[Annotated[int, Field(ge=0, le=MAX_WHOLE)]] = setting(
        "CPUs to pin the streaming thread to; [] leaves it free",
        list(RealtimeOptions.cpu_affinity))
    mlockall: bool = setting("lock all memory: no page faults in the loop (needs a memlock "
                             "limit)", RealtimeOptions.mlockall)
    hold_gc: bool = setting("freeze and disable Python's garbage collector during a move",
                            RealtimeOptions.hold_gc)
    cpu_dma_latency: Annotated[int, Field(ge=0, le=MAX_CPU_DMA_LATENCY_US)] | None = setting(
        "while streaming, hold the CPUs' wake-up latency at most this (PM QoS; 0: idle CPUs "
        "poll; needs write access to /dev/cpu_dma_latency); null: not asked",
        RealtimeOptions.cpu_dma_latency, unit="us")

    def options(self) -> RealtimeOptions:
        return RealtimeOptions(**{**self.model_dump(), "cpu_affinity": tuple(self.cpu_affinity)})


class WatchdogSection(Section):
    """When the watchdog trips on timing and feedback (counts of ticks)."""

    missed_limit: int = setting("trip when more than this many deadlines are missed ...",
                                WatchdogLimits.missed_limit, ge=0, le=MAX_WHOLE)
    missed_window: int = setting("... within the last this many ticks",
                                 WatchdogLimits.missed_window, ge=1, le=MAX_WHOLE)
    feedback_timeout: int = setting("trip after this many ticks in a row without drive "
                                    "feedback", WatchdogLimits.feedback_timeout, ge=1,
                                    le=MAX_WHOLE)

    @model_validator(mode="after")
    def _limit_within_window(self) -> WatchdogSection:
        if self.missed_limit >= self.missed_window:
            raise problem(f"must be < missed_window ({self.missed_window})", "missed_limit")
        return self

    def limits(self) -> WatchdogLimits:
        return WatchdogLimits(**self.model_dump())


StopKind = Annotated[str, OneOf(STOP_KINDS)]


class StopsSection(Section):
    """Which stop each cause of a stop gets: ``shaped`` (to rest with no sway left at the
    axis's modes, planned in the tick the stop is asked for; the ramp where none exists) or
    ``ramp`` (to zero at a_max). A shaped stop relies on the drive following its setpoints."""

    operator: StopKind = setting("Ctrl-C, SIGTERM, SIGHUP, cfstream cancel and stop, "
                                 "systemctl stop, --stop-at", StopPolicy.operator)
    watchdog: StopKind = setting("a setpoint beyond a limit, missed deadlines, the "
                                 "following error", StopPolicy.watchdog)
    drive_fault: StopKind = setting("the drive's fault flag (an EMCY), a refused setpoint",
                                    StopPolicy.drive_fault)
    feedback: StopKind = setting("no feedback (or heartbeat) for feedback_timeout ticks",
                                 StopPolicy.feedback)

    def policy(self) -> StopPolicy:
        return StopPolicy(**self.model_dump())


class DaemonSection(Section):
    """The daemon's bounds on what its clients may make it hold; read by `cfstream daemon`
    only, and adopted on a reload (SIGHUP)."""

    queue_limit: int = setting("jobs queued or running at once; a submit beyond is refused "
                               "naming this key, a file in incoming/ waits there",
                               DaemonLimits.queue_limit, ge=1, le=100_000)
    failed_keep: int = setting("jobs kept in failed/ (with their .error and result); the "
                               "oldest beyond are deleted", DaemonLimits.failed_keep, ge=1,
                               le=MAX_WHOLE)
    connections_per_user: int = setting(
        "control-socket connections one user (the peer's uid) may hold open; a new one "
        "beyond closes that user's oldest", DaemonLimits.connections_per_user, ge=1, le=65_536)
    connections: int = setting("control-socket connections open at once, all users "
                               "together; a new one beyond closes the oldest of the user "
                               "holding most", DaemonLimits.connections, ge=1, le=65_536)
    request_timeout: float = setting("a control connection that has not sent its whole "
                                     "request by then is closed", DaemonLimits.request_timeout,
                                     unit="s", ge=0.05, le=60.0)

    @model_validator(mode="after")
    def _per_user_within_total(self) -> DaemonSection:
        if self.connections_per_user > self.connections:
            raise problem(f"must be <= connections ({self.connections})",
                          "connections_per_user")
        return self

    def limits(self) -> DaemonLimits:
        return DaemonLimits(**self.model_dump())


class LimitsSection(Section):
    """An axis's limits: the planned setpoints are checked against them, the watchdog trips
    on them while moving."""

    v_max: float = setting("velocity limit", unit="m/s", **SPEED.field())
    a_max: float = setting("acceleration limit; also a job's default acceleration",
                           unit="m/s^2", **ACCEL.field())
    following_error: float = setting("|position - commanded position| that trips the "
                                     "watchdog", 0.05, unit="m", **FOLLOWING_ERROR.field())


#: Mode frequencies: non-empty lists within their sane ranges (cfstream.bounds), in rad/s and Hz.
RadList = Annotated[list[Annotated[float, Field(**MODE.field())]], Field(min_length=1)]
HzList = Annotated[list[Annotated[float, Field(**MODE_HZ.field())]], Field(min_length=1)]


class HzModes(Section):
    """Design modes given in Hz."""

    hz: HzList = setting("the mode frequencies", unit="Hz")


class CraneModes(Section):
    """Design modes derived from a crane's geometry: its two pendulum modes."""

    crane: CraneSection = setting("the crane (any subset of its keys; the paper's by default)")


def _modes_form(value: Any) -> str | None:
    return "rad/s" if isinstance(value, list) else tagged(value, ("hz", "crane"))


#: Design modes: a list in rad/s, ``{hz: [...]}``, or ``{crane: {...}}``.
Modes = Annotated[
    Annotated[RadList, Tag("rad/s")] | Annotated[HzModes, Tag("hz")]
    | Annotated[CraneModes, Tag("crane")],
    Discriminator(_modes_form, custom_error_type=CHECK,
                  custom_error_message="give a list in rad/s, or exactly one of hz, crane"),
]
#: What the key ``modes`` says, once (config and job alike).
MODES_HELP = ("a list in rad/s, {hz: [...]}, or {crane: {...}} (the crane's two pendulum "
              "modes); each below the Nyquist frequency pi/period")


def mode_values(modes: HzModes | CraneModes | list[float]) -> tuple[float, ...]:
    """Design modes in rad/s, whichever form gave them."""
    if isinstance(modes, HzModes):
        return tuple(math.tau * f for f in modes.hz)
    if isinstance(modes, CraneModes):
        return modes.crane.modes()
    return tuple(modes)


def check_modes(modes: HzModes | CraneModes | list[float], period: float,
                *at: str | int) -> None:
    """Refuse, at the key path ``at`` of the modes (at the mode itself where it was listed), a
    mode at or above the Nyquist frequency pi / ``period`` of the setpoint stream: setpoints
    held for a period cannot shape a faster mode (and the planner's search over odd multiples
    grows with the frequency)."""
    for i, w in enumerate(mode_values(modes)):
        if (reason := above_nyquist(w, period)) is not None:
            where = (*at, "hz", i) if isinstance(modes, HzModes) else (
                at if isinstance(modes, CraneModes) else (*at, i))
            raise problem(reason, *where)


def check_below_nyquist(modes: Sequence[float], where: str, source: str,
                        period: float) -> None:
    """Refuse (ConfigError at ``where``, formatted with the mode's index when it has a ``{}``)
    a mode at or above the Nyquist frequency (:func:`check_modes`) given outside a file."""
    for i, w in enumerate(modes):
        if (reason := above_nyquist(w, period)) is not None:
            raise ConfigError(where.format(i), f"{reason} ({source})")


def above_nyquist(w: float, period: float) -> str | None:
    nyquist = math.pi / period
    if w < nyquist:
        return None
    return f"mode {w:.6g} rad/s is not below the Nyquist frequency pi/period = {nyquist:.6g} rad/s"


class DriveSection(Section):
    """An axis's drive: ``kind`` names the driver, whose own schema takes the other keys."""

    model_config = ConfigDict(extra="allow")

    kind: str = setting("the driver: plant, can, or an installed `cfstream.drivers` entry "
                        "point")

    @field_validator("kind")
    @classmethod
    def _registered(cls, kind: str) -> str:
        if not is_drive_kind(kind):
            raise problem(f"must be one of {', '.join(drive_kinds())}, got {kind!r}")
        return kind

    def settings(self) -> dict[str, Any]:
        """The section as given, for the driver to validate."""
        return {"kind": self.kind, **(self.model_extra or {})}


class HoistSection(Section):
    """The hoist's range: a job's ``cable_length`` and ``payload_mass`` are refused outside it."""

    min_length: Annotated[float | None, NOT_NULL] = setting(
        "the shortest cable the hoist reaches", None, unit="m", **LENGTH.field(),
        derived="no bound")
    max_length: Annotated[float | None, NOT_NULL] = setting(
        "the longest cable the hoist pays out", None, unit="m", **LENGTH.field(),
        derived="no bound")
    max_payload: Annotated[float | None, NOT_NULL] = setting(
        "the heaviest payload the crane lifts (0: only the empty hook)", None, unit="kg",
        **PAYLOAD.field(), derived="no bound")

    @model_validator(mode="after")
    def _ordered(self) -> HoistSection:
        if (self.min_length is not None and self.max_length is not None
                and self.min_length > self.max_length):
            raise problem(f"must be >= min_length ({self.min_length:g} m)", "max_length")
        return self

    def range(self) -> HoistRange:
        return HoistRange(self.min_length, self.max_length, self.max_payload)


#: A damping ratio of a design mode; the key ``damping`` takes one, or a list of one per mode.
DampingRatio = Annotated[float, Field(ge=0, lt=1)]
Damping = Annotated[DampingRatio | list[DampingRatio], Field(union_mode="left_to_right")]


class AxisSection(Section):
    """One axis: its limits, the modes its commands are designed for, their damping, the
    hoist's range, and its drive."""

    limits: LimitsSection = setting("the axis's limits")
    modes: Modes = setting(MODES_HELP, unit="rad/s")
    damping: Annotated[Damping | None, NOT_NULL] = setting(
        "damping ratio of the design modes, one for all or one per mode (measured: cfstream "
        "identify); the planner places its delays at the damped frequencies and reports the "
        "residual the damping leaves", None,
        derived="the crane's damping_ratio with {crane: ...} modes, else 0")
    hoist: HoistSection = setting("the hoist's range, for a job's cable_length and "
                                  "payload_mass", HoistSection())
    drive: DriveSection = setting("the axis's drive")
    residual_tolerance: float = setting(
        "the sway a move may start and end with: above it a move first cancels it, and a "
        "move ending above it is reported swaying (sway_exceeded); with an uncertainty, also "
        "the worst case over it that profile auto and robust plan to",
        DEFAULT_RESIDUAL_TOLERANCE, unit="m", **SWAY.field())
    uncertainty: Annotated[UncertaintySection | None, NOT_NULL] = setting(
        "what the crane may really be: ranges of its parameters or modes_percent; "
        "residual_tolerance is then the worst case over it (profile auto, robust)", None)

    @model_validator(mode="after")
    def _damping_per_mode(self) -> AxisSection:
        count = len(mode_values(self.modes))
        if isinstance(self.damping, list) and len(self.damping) != count:
            raise problem(f"give one damping ratio, or one per mode ({count}), got "
                          f"{len(self.damping)}", "damping")
        return self

    def damping_ratios(self) -> tuple[float, ...]:
        """One damping ratio per design mode; empty when all are 0."""
        count = len(mode_values(self.modes))
        if isinstance(self.damping, list):
            ratios = tuple(self.damping)
        elif self.damping is not None:
            ratios = (self.damping,) * count
        elif isinstance(self.modes, CraneModes):
            ratios = (self.modes.crane.damping_ratio,) * count
        else:
            ratios = ()
        return ratios if any(ratios) else ()

    def drive_settings(self) -> dict[str, Any]:
        """The drive section, its simulated plant carrying the axis's crane unless it names
        its own."""
        settings = self.drive.settings()
        if isinstance(self.modes, CraneModes):
            return with_crane(settings, self.modes.crane.model_dump())
        return settings


def _axes(value: Any) -> Any:
    value = mapping(value)
    if value == {}:
        raise problem("at least one axis is needed")
    return value


class ConfigFile(Section):
    """A config file: the tick period, the real-time options, the watchdog, the stops, the
    daemon's bounds and the axes."""

    _uncertainties: dict[str, Uncertainty] = PrivateAttr(default_factory=dict)

    period: float = setting("the tick period: one setpoint per axis per period", unit="s",
                            **PERIOD.field())
    realtime: RealtimeSection = setting("OS real-time measures", RealtimeSection())
    watchdog: WatchdogSection = setting("when the watchdog trips", WatchdogSection())
    stops: StopsSection = setting("which stop each cause of a stop gets", StopsSection())
    daemon: DaemonSection = setting("the daemon's bounds (cfstream daemon only)",
                                    DaemonSection())
    axes: Annotated[dict[str, AxisSection], BeforeValidator(_axes)] = setting(
        "the axes, by a name of your choice (jobs refer to an axis by it)",
        min_length=1)  # refused first by _axes, in its words; this shows in the JSON Schema

    @model_validator(mode="after")
    def _modes_below_nyquist(self) -> ConfigFile:
        for name, axis in self.axes.items():
            check_modes(axis.modes, self.period, "axes", name, "modes")
        return self

    @model_validator(mode="after")
    def _stop_fits(self) -> ConfigFile:
        """A controlled stop from v_max at a_max, one a_max period step a tick, takes
        ceil(v_max / (a_max period)) ticks, for which the loop allocates its records before
        the move: refuse a stop longer than MAX_STOP_TICKS (v_max: 1e7 once sized 19.8 GB)."""
        for name, axis in self.axes.items():
            limits = axis.limits
            ticks = math.ceil(limits.v_max / (limits.a_max * self.period))
            if ticks > MAX_STOP_TICKS:
                raise problem(f"a stop from {limits.v_max:g} m/s at a_max {limits.a_max:g} "
                              f"m/s^2 takes {ticks} ticks of {self.period:g} s, more than "
                              f"{MAX_STOP_TICKS}: lower v_max or raise a_max",
                              "axes", name, "limits", "v_max")
        return self

    @model_validator(mode="after")
    def _build_uncertainties(self) -> ConfigFile:
        """Each axis's uncertainty as plants (refused here, naming its key, when a range is
        non-physical or reaches a mode above Nyquist)."""
        self._uncertainties = {
            name: build_uncertainty(axis.uncertainty,
                                    (axis.modes.crane.params()
                                     if isinstance(axis.modes, CraneModes) else None),
                                    mode_values(axis.modes), axis.residual_tolerance, self.period,
                                    "axes", name, "uncertainty")
            for name, axis in self.axes.items() if axis.uncertainty is not None}
        return self

    def config(self, source: str) -> Config:
        """The validated configuration, ``source`` being the file it came from."""
        axes = {name: AxisConfig(
            name=name, v_max=axis.limits.v_max, a_max=axis.limits.a_max,
            following_error=axis.limits.following_error, modes=mode_values(axis.modes),
            drive=MappingProxyType(axis.drive_settings()), key=join("axes", name),
            residual_tolerance=axis.residual_tolerance,
            damping_ratio=(axis.modes.crane.damping_ratio
                           if isinstance(axis.modes, CraneModes) else 0.0),
            sway_gains=(crane_linear_model(axis.modes.crane.params()).deflection_gains
                        if isinstance(axis.modes, CraneModes) else None),
            damping=axis.damping_ratios(),
            crane=(MappingProxyType(axis.modes.crane.model_dump())
                   if isinstance(axis.modes, CraneModes) else None),
            hoist=axis.hoist.range(), uncertainty=self._uncertainties.get(name),
            uncertainty_section=axis.uncertainty)
            for name, axis in self.axes.items()}
        return Config(period=self.period, axes=MappingProxyType(axes),
                      realtime=self.realtime.options(), watchdog=self.watchdog.limits(),
                      stops=self.stops.policy(), daemon=self.daemon.limits(),
                      source=source)
