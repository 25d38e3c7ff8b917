"""The identification test move (``cfstream identify --excite``): a short bang-coast-bang on
the configured drive, within the axis's limits and the stated travel, then the trolley held at
rest while the free swing is recorded, the sway read from the drive's own sensor.

The move is the bang-coast-bang of ``travel`` metres at a_max whose velocity cap (at most
v_max) leaves the configured modes swinging most evenly: a pulse of acceleration as long as a
mode's period leaves that mode nearly still, so of CAPS caps the one whose smallest residual V
over the modes is largest is taken. Like any job it is planned and checked before the drive is
enabled, and streamed by the same loop and watchdog (a trip ends it in a controlled stop,
WatchdogTrip, exit 3). A drive that reports no sway is refused before it is enabled.
"""

from __future__ import annotations

import threading
from dataclasses import replace

import numpy as np

from cfstream.bounds import POSITION, RECORD
from cfstream.errors import ConfigError, WatchdogTrip
from cfstream.profiles.planner import MoveRequest, plan
from cfstream.profiles.validate import nonzero, within
from cfstream.streamer.config import Config
from cfstream.streamer.jobs import Job, Move
from cfstream.streamer.loop.axes import open_drives
from cfstream.streamer.loop.runner import prepare, run_prepared, start_positions
from cfstream.streamer.records import Record, evenly_spaced

#: Velocity caps tried, as fractions of the largest the travel allows.
CAPS = np.linspace(0.4, 1.0, 25)


def excitation(config: Config, axis: str, travel: float) -> Move:
    """The test move of ``axis`` over ``travel`` m (either sign; module docstring)."""
    if axis not in config.axes:
        raise ConfigError("--axis", f"unknown axis {axis!r}; configured: "
                                    f"{', '.join(config.axes)}")
    within("--travel", nonzero("--travel", travel), POSITION)
    a = config.axes[axis]
    top = min(a.v_max, float(np.sqrt(abs(travel) * a.a_max)))  # the triangle's peak
    best, cap = -1.0, top
    for v in CAPS * top:
        p = plan("bang-coast-bang", MoveRequest(travel, a.a_max, a.modes, velocity_limit=v))
        least = float(np.min(p.residuals)) if a.modes else 0.0
        if least > best:
            best, cap = least, float(v)
    return Move(axis=axis, profile="bang-coast-bang", accel=a.a_max, modes=a.modes,
                distance=travel, velocity_limit=cap, key="--travel")


def excite(config: Config, axis: str, travel: float, record_seconds: float, *,
           speed: str = "realtime", cancel: threading.Event | None = None) -> Record:
    """Run the test move on the configured drive of ``axis`` and record ``record_seconds``
    of sway from its start; the record of trolley position, velocity and sway."""
    within("--record", record_seconds, RECORD)
    job = Job(name="identify", moves=(excitation(config, axis, travel),), source="--excite")
    prepared = prepare(job, config)
    hold = max(0, round(record_seconds / config.period) - prepared.ticks)
    moving = prepared.axes[0]
    prepared = replace(prepared, axes=(replace(moving, setpoints=np.concatenate(
        [moving.setpoints, np.zeros(hold)])),))
    with open_drives(config, [axis], enable=False) as drives:
        drive = drives[axis]
        if not drive.reports_sway:
            raise ConfigError(f"{config.axes[axis].key}.drive",
                              f"the {drive.kind or 'configured'} drive reports no sway: "
                              "identification needs the hook's deflection (a CAN drive's "
                              "sway_sensor: true)")
        drive.enable()
        result = run_prepared(prepared.starting_from(start_positions(job, drives)),
                              config, drives, speed=speed, cancel=cancel)
    if result.status != "done" or result.record is None:
        raise WatchdogTrip(result.reason or result.status)
    record = result.record
    cycles = record.cycles
    t = np.asarray(record.schedule.tick[:cycles], dtype=float) * config.period
    sway, position = record.deflection[:cycles, 0], record.position[:cycles, 0]
    lost = int((np.isnan(sway) | np.isnan(position)).sum())
    if lost:
        raise WatchdogTrip(f"the drive's feedback was lost in {lost} cycles: no record to fit")
    return evenly_spaced(t, position.copy(), sway.copy(),
                         record.velocity[:cycles, 0].copy(), "--excite")
