"""The streamer configuration: tick period, real-time options, watchdog limits and axes.

Loaded once, validated completely at load time (unknown keys are errors, every error names its
key path), then trusted: the result is frozen dataclasses. The schema, with defaults::

    period: 0.035                 # s, the tick period (required; 0.1 ms .. 1 s)
    realtime:                     # all off by default; each warns when the OS refuses
      sched_fifo: false           # SCHED_FIFO at `priority` (1..99) while streaming
      priority: 50
      cpu_affinity: []            # CPUs to pin the streaming thread to; [] leaves it free
      mlockall: false             # lock all memory (no page faults in the loop)
      hold_gc: false              # freeze and disable the garbage collector during motion
      cpu_dma_latency: null       # us: hold the CPUs' wake-up latency at most this (PM QoS)
    watchdog:
      missed_limit: 5             # trip when more than this many deadlines were missed ...
      missed_window: 50           # ... within the last this many ticks
      feedback_timeout: 3         # trip after this many ticks in a row without feedback
    axes:
      trolley:                    # any name; jobs refer to axes by it
        limits: {v_max: 0.339, a_max: 0.678, following_error: 0.05}   # m/s, m/s^2, m
        modes: [1.45, 2.61]       # rad/s, below pi/period; or {hz: [...]} or {crane: {...}}
        drive: {kind: plant, ...} # the Drive class named by `kind` validates the rest

The drive section is checked here only for its ``kind`` (a built-in driver or an installed
``cfstream.drivers`` entry point, :mod:`cfstream.drivers.registry`); the driver's
own keys are validated by its ``from_settings`` when :func:`streamer.loop.axes.open_drives` builds
it, which is still before anything moves. New drivers therefore need no change here.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

from cfstream.drivers.registry import drive_kinds, is_drive_kind

from cfstream.errors import ConfigError, ModelError
from cfstream.schema import Section, check_number
from cfstream.textfile import read_text
from cfstream.yamlfile import join, parse_yaml

#: The configuration used when none is named: the repository's, in the working directory.
DEFAULT_CONFIG = "config.yaml"
#: Shortest tick period accepted (s). Python's loop takes tens of microseconds per cycle; a
#: shorter period would miss every deadline and trip at the start of each move.
MIN_PERIOD = 1e-4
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


@dataclass(frozen=True)
class AxisConfig:
    """One axis: its limits, its design modes (rad/s) and its drive's config section."""

    name: str
    v_max: float
    a_max: float
    following_error: float
    modes: tuple[float, ...]
    drive: Mapping[str, Any]
    key: str = ""  # key path of the axis section, for errors raised later (drive settings)


@dataclass(frozen=True)
class Config:
    """The whole validated configuration."""

    period: float
    axes: Mapping[str, AxisConfig]
    realtime: RealtimeOptions = field(default_factory=RealtimeOptions)
    watchdog: WatchdogLimits = field(default_factory=WatchdogLimits)
    source: str = "<config>"

    @contextlib.contextmanager
    def naming_the_file(self) -> Iterator[None]:
        """Add the config file to a ConfigError raised inside, as the config's own errors
        carry it: a driver checks its axis's drive section itself and knows the key path,
        not the file."""
        try:
            yield
        except ConfigError as exc:
            raise ConfigError(exc.key, f"{exc.reason} ({self.source})") from None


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
    top = Section(mapping, "", source)
    period = top.number("period", above=0.0, at_least=MIN_PERIOD, at_most=1.0)
    realtime = _realtime(top.section("realtime"))
    watchdog = _watchdog(top.section("watchdog"))
    axes_section = top.section("axes", required=True)
    if not axes_section.names():
        raise top.error("axes", "at least one axis is needed")
    axes = {name: _axis(axes_section.section(name), name, period)
            for name in axes_section.names()}
    axes_section.done()
    top.done()
    return Config(period=period, axes=MappingProxyType(axes), realtime=realtime,
                  watchdog=watchdog, source=source)


def _realtime(section: Section) -> RealtimeOptions:
    cpus = section.raw("cpu_affinity", [])
    if not isinstance(cpus, list):
        raise section.error("cpu_affinity", "must be a list of CPU numbers")
    for i, cpu in enumerate(cpus):
        check_number(cpu, join(join(section.path, "cpu_affinity"), i), section.source,
                     at_least=0)
        if isinstance(cpu, float):
            raise section.error(f"cpu_affinity[{i}]", "must be a whole number")
    latency = section.raw("cpu_dma_latency", None)  # absent or null: not asked for
    options = RealtimeOptions(
        sched_fifo=section.flag("sched_fifo", False),
        priority=section.integer("priority", 50, at_least=1, at_most=99),
        cpu_affinity=tuple(cpus),
        mlockall=section.flag("mlockall", False),
        hold_gc=section.flag("hold_gc", False),
        cpu_dma_latency=None if latency is None else section.integer(
            "cpu_dma_latency", at_least=0, at_most=MAX_CPU_DMA_LATENCY_US),
    )
    section.done()
    return options


def _watchdog(section: Section) -> WatchdogLimits:
    limits = WatchdogLimits(
        missed_limit=section.integer("missed_limit", WatchdogLimits.missed_limit, at_least=0),
        missed_window=section.integer("missed_window", WatchdogLimits.missed_window,
                                      at_least=1),
        feedback_timeout=section.integer("feedback_timeout", WatchdogLimits.feedback_timeout,
                                         at_least=1),
    )
    if limits.missed_limit >= limits.missed_window:
        raise section.error("missed_limit", f"must be < missed_window ({limits.missed_window})")
    section.done()
    return limits


def _axis(section: Section, name: str, period: float) -> AxisConfig:
    limits = section.section("limits", required=True)
    v_max = limits.number("v_max", above=0.0)
    a_max = limits.number("a_max", above=0.0)
    following_error = limits.number("following_error", 0.05, above=0.0)
    limits.done()
    modes = parse_modes(section.raw("modes"), join(section.path, "modes"), section.source,
                        period)
    drive = section.section("drive", required=True)
    kind = drive.text("kind")
    if not is_drive_kind(kind):
        raise drive.error("kind", f"must be one of {', '.join(drive_kinds())}, got {kind!r}")
    settings = {key: drive.raw(key) for key in drive.names()}
    settings["kind"] = kind
    section.done()
    return AxisConfig(name=name, v_max=v_max, a_max=a_max, following_error=following_error,
                      modes=modes, drive=MappingProxyType(settings), key=section.path)


def parse_modes(value: Any, key: str, source: str, period: float) -> tuple[float, ...]:
    """Design modes in rad/s from a list (rad/s), ``{hz: [...]}`` or ``{crane: {...}}``.

    ``crane`` takes any field of :class:`sim.crane.CraneParams` (defaults: the paper's crane)
    and derives the two pendulum frequencies with :func:`cfstream.sim.crane.crane_modes`. Every mode
    must lie below the Nyquist frequency pi / ``period`` of the setpoint stream: setpoints
    held for a period cannot shape a faster mode (and the planner's search over odd
    multiples grows with the frequency).
    """
    if isinstance(value, list):
        modes, where = _mode_list(value, key, source), f"{key}[{{}}]"
    else:
        section = Section(value, key, source)
        given = [name for name in ("hz", "crane") if section.has(name)]
        if len(given) != 1:
            raise ConfigError(key, f"give a list in rad/s, or exactly one of hz, crane "
                                   f"({source})")
        if given[0] == "hz":
            hz = _mode_list(section.raw("hz"), join(key, "hz"), source)
            modes, where = tuple(math.tau * f for f in hz), f"{join(key, 'hz')}[{{}}]"
        else:
            modes, where = crane_modes_from(section.section("crane")), key
        section.done()
    check_below_nyquist(modes, where, source, period)
    return modes


def check_below_nyquist(modes: Sequence[float], where: str, source: str,
                        period: float) -> None:
    """Refuse (ConfigError at ``where``, formatted with the mode's index when it has a ``{}``)
    a mode at or above the Nyquist frequency pi / ``period`` of the setpoint stream."""
    nyquist = math.pi / period
    for i, w in enumerate(modes):
        if w >= nyquist:
            raise ConfigError(where.format(i), f"mode {w:.6g} rad/s is not below the Nyquist "
                                               f"frequency pi/period = {nyquist:.6g} rad/s "
                                               f"({source})")


def crane_modes_from(section: Section) -> tuple[float, float]:
    """The crane's two pendulum modes (rad/s) from a ``crane:`` section of CraneParams keys."""
    from cfstream.sim.crane import CraneParams, crane_modes

    values = {f.name: section.number(f.name, f.default) for f in dataclasses.fields(CraneParams)}
    section.done()
    try:
        return crane_modes(CraneParams(**values))
    except ModelError as exc:
        raise section.error(exc.key, exc.reason) from None


def _mode_list(value: Any, key: str, source: str) -> tuple[float, ...]:
    if not isinstance(value, list) or not value:
        raise ConfigError(key, f"must be a non-empty list of frequencies ({source})")
    return tuple(check_number(w, join(key, i), source, above=0.0) for i, w in enumerate(value))
