"""The public API for notebooks and scripts: plan a command, simulate it, load a config and a
job, run a job on drives.

Each function is a thin, typed front of the code the ``cfstream`` command runs (the planner,
:mod:`cfstream.streamer.simulation`, the config and job validators, the runner), so a script
gets the command line's results and its checks; they return the same objects (:class:`Plan`
with its :class:`OnOffCommand`, :class:`Simulation`, :class:`JobResult`). Units are SI: m, s,
m/s, m/s^2, rad/s. Invalid input raises an :class:`InputError` (:class:`PlanError`,
:class:`ConfigError`, :class:`ModelError`) whose ``key`` names the parameter or the key path.

Examples
--------
From the repository's root (the paper's crane: ``config.yaml`` and ``examples/jobs/``):

>>> import cfstream
>>> p = cfstream.plan(distance=4.0, accel=0.678, modes=(1.45, 2.61), velocity_limit=0.339)
>>> s = cfstream.simulate(p)  # the paper's crane, sampled every 35 ms
>>> f"{s.max_deflection * 100:.1f} cm of sway, {s.residual_vibration * 1e3:.2f} mm left"
'5.5 cm of sway, 0.32 mm left'
>>> config = cfstream.load_config("config.yaml")
>>> job = cfstream.load_job("examples/jobs/trolley-4m.yaml", config)
>>> cfstream.run_job(job, config, speed="fast").status
'done'
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

from cfstream.drivers.base import Drive
from cfstream.errors import (
    CfstreamError,
    ConfigError,
    DriveError,
    InputError,
    ModelError,
    PlanError,
    WatchdogTrip,
)
from cfstream.outfile import check_writable
from cfstream.profiles.onoff import OnOffCommand
from cfstream.profiles.planner import MoveRequest, Plan
from cfstream.profiles.planner import plan as _plan
from cfstream.profiles.sampler import SAMPLER_RULE
from cfstream.profiles.stop import check_stop_at
from cfstream.streamer import config as _config
from cfstream.streamer import jobs as _jobs
from cfstream.streamer.config import Config
from cfstream.streamer.jobs import DEFAULT_PROFILE, Job, Move
from cfstream.streamer.loop import sequence as _sequence
from cfstream.streamer.loop.runner import JobResult, Progress, start_positions
from cfstream.streamer.loop.session import run_configured
from cfstream.streamer.simulation import Sampling, Simulation, simulate_plan

__all__ = [
    "CfstreamError",
    "Config",
    "ConfigError",
    "Drive",
    "DriveError",
    "InputError",
    "Job",
    "JobResult",
    "ModelError",
    "Move",
    "OnOffCommand",
    "Plan",
    "PlanError",
    "Progress",
    "Sampling",
    "Simulation",
    "WatchdogTrip",
    "load_config",
    "load_job",
    "plan",
    "plan_move",
    "run_job",
    "simulate",
]


def plan(*, distance: float, accel: float, modes: Sequence[float] = (),
         fuel: float | None = None, velocity_limit: float | None = None,
         profile: str = DEFAULT_PROFILE, policy: str | None = None,
         robust_modes: Sequence[float] = ()) -> Plan:
    """Plan a rest-to-rest on-off command, as ``cfstream plan`` does.

    Parameters
    ----------
    distance : float
        Signed move distance (m).
    accel : float
        Acceleration level alpha (m/s^2) of the on pulses.
    modes : sequence of float
        Design mode frequencies (rad/s, distinct) the command cancels; ``bang-coast-bang``
        needs none.
    fuel, velocity_limit : float, optional
        Exactly one: the on-time U (s), or a velocity cap V (m/s, U <= 2 V / accel).
    profile : str
        ``auto`` (the default: ``closed-form`` here, where no uncertainty is given;
        ``multi-mode`` beyond two modes), ``closed-form`` (the paper's, one or two modes),
        ``bang-coast-bang``, ``multi-mode`` or a shaper (docs/shaping.md).
    policy : {"exact", "budget"}, optional
        ``exact`` uses U as given, ``budget`` the fastest command with U' <= U (default:
        exact for a fuel, budget for a velocity limit).
    robust_modes : sequence of float
        Design modes to make robust: the robust design over an uncertainty, which this
        call cannot give, so it refuses them (PlanError); plan a job's move with
        :func:`plan_move`, whose uncertainty comes from the job and its axis.

    Returns
    -------
    Plan
        ``command`` is the :class:`OnOffCommand` (switch times, levels, alpha); ``summary()``
        is ``cfstream plan --json``.

    Examples
    --------
    >>> import cfstream
    >>> p = cfstream.plan(distance=4.0, accel=0.678, modes=(1.45, 2.61), velocity_limit=0.339)
    >>> p.profile, round(p.command.duration, 3), len(p.command.switch_times)
    ('closed-form', 15.295, 16)
    >>> p.command.levels[:4]
    (1, 0, 1, 0)
    """
    return _plan(profile, MoveRequest(distance=distance, alpha=accel, modes=tuple(modes),
                                      fuel=fuel, velocity_limit=velocity_limit, policy=policy,
                                      robust_modes=tuple(robust_modes)))


def plan_move(move: Move, start: float = 0.0) -> Plan:
    """Plan one move of a job, its axis starting at ``start`` (m; matters for a ``target``).

    Examples
    --------
    >>> import cfstream
    >>> config = cfstream.load_config("config.yaml")
    >>> job = cfstream.load_job("examples/jobs/trolley-4m.yaml", config)
    >>> round(cfstream.plan_move(job.moves[0]).command.peak_velocity, 3)
    0.339
    """
    return _plan(move.profile, move.request(start))


def simulate(plan: Plan, *, plant: str = "crane", config: Config | None = None,
             axis: str | None = None, period: float | None = None, continuous: bool = False,
             sampler: str = SAMPLER_RULE, payload_mass: float | None = None,
             cable_length: float | None = None,
             plant_modes: Sequence[float] | None = None, nonlinear: bool = False,
             plot: str | None = None, stop_at: float | None = None) -> Simulation:
    """Simulate a planned command on a plant model, as ``cfstream simulate`` does.

    Parameters
    ----------
    plan : Plan
        The command, from :func:`plan` or :func:`plan_move`.
    plant : {"crane", "three-mass"}
        The crane's double pendulum, or the paper's three-mass benchmark (its springs solved
        for the design modes, or ``plant_modes``).
    config : Config, optional
        The crane's geometry and drive model come from the ``plant`` drive of this config's
        ``axis`` (None: its only one; the axis's crane where the plant names none), its period
        samples the command; else the paper's crane at 35 ms.
    period : float, optional
        Sample the command every ``period`` s through the drive model (three-mass: default
        continuous).
    continuous : bool
        Apply the command's acceleration directly, no sampling.
    sampler : {"mean", "start", "end"}
        The sampling rule (default: the streamer's).
    payload_mass : float, optional
        Crane: the true payload mass (kg; 0: the empty hook), to see what an error in it
        costs.
    cable_length : float, optional
        Crane: the true cable length (m), likewise.
    plant_modes : pair of float, optional
        Three-mass: the true modes (rad/s).
    nonlinear : bool
        Crane: the full nonlinear double pendulum stepped through the setpoints (RK4) instead
        of the exact linear model; a config's ``nonlinear: true`` has it whenever sampled.
    plot : str, optional
        Also draw command, velocity, position and deflection into this figure file (needs
        the ``[plot]`` extra).
    stop_at : float, optional
        Stop the sampled setpoints this many seconds after the start, as the streamer does
        when the operator stops the move then (the config's ``stops.operator``: shaped by
        default); ``stop`` of the result says how, and the figures are the stopped move's.

    Returns
    -------
    Simulation
        ``duration`` (s), ``max_deflection``, ``residual_vibration`` and
        ``final_position_error`` (m), the ``model`` that answered; ``summary()`` is
        ``cfstream simulate --json``.

    Examples
    --------
    >>> import cfstream
    >>> p = cfstream.plan(distance=4.0, accel=0.678, modes=(1.45, 2.61), velocity_limit=0.339)
    >>> s = cfstream.simulate(p, continuous=True)
    >>> s.model, s.sampling, round(s.max_deflection, 3)
    ('linear', None, 0.055)
    >>> cfstream.simulate(p, period=0.01).sampling.period
    0.01
    """
    return simulate_plan(plan, plant=plant, config=config, axis=axis, period=period,
                         continuous=continuous, sampler=sampler, payload_mass=payload_mass,
                         cable_length=cable_length, plant_modes=plant_modes,
                         nonlinear=nonlinear, plot=plot, stop_at=stop_at)


def load_config(path: str | Path) -> Config:
    """Read and validate a configuration file (ConfigError naming the key path and the file).

    Examples
    --------
    >>> import cfstream
    >>> config = cfstream.load_config("config.yaml")
    >>> config.period, list(config.axes)
    (0.035, ['trolley'])
    """
    return _config.load_config(path)


def load_job(path: str | Path, config: Config) -> Job:
    """Read and validate a job file against ``config`` (its axes, limits and period).

    Examples
    --------
    >>> import cfstream
    >>> config = cfstream.load_config("config.yaml")
    >>> job = cfstream.load_job("examples/jobs/trolley-4m.yaml", config)
    >>> job.name, [(m.axis, m.distance) for m in job.moves]
    ('trolley-4m', [('trolley', 4.0)])
    """
    return _jobs.load_job(path, config)


def run_job(job: Job, config: Config, *, speed: str = "realtime",
            drives: Mapping[str, Drive] | None = None,
            progress: Callable[[Progress], None] | None = None,
            cancel: threading.Event | None = None, log_path: str | None = None,
            traffic_log: str | None = None, stop_at: float | None = None) -> JobResult:
    """Run a job on drives, as ``cfstream run`` does.

    Parameters
    ----------
    job, config : Job, Config
        From :func:`load_job` and :func:`load_config`.
    speed : {"realtime", "fast"}
        ``fast`` runs the same schedule on virtual time, for a simulated plant or an
        emulator.
    drives : mapping of axis name to Drive, optional
        Enabled drives to stream to, left open. Without them the config's drives are opened,
        enabled only once the job has passed its plan-time checks, and closed after.
    progress : callable, optional
        Receives a :class:`Progress` about every 0.1 s of command time from inside the
        control loop: it must be cheap (store it; show it from another thread).
    cancel : threading.Event, optional
        Once set, the move ends in a controlled stop with status ``cancelled``.
    log_path : str, optional
        Write every cycle as CSV there after the move (refused before it when it could not
        be written).
    traffic_log : str, optional
        Record the bus traffic of the config's CAN drives (not with ``drives``).
    stop_at : float, optional
        Ask for the operator's stop this many seconds of command time after the start (as
        ``--stop-at``; refused, InputError, when negative, not finite or beyond the move's
        planned duration); the result's ``stop`` says how it stopped.

    Returns
    -------
    JobResult
        ``status`` (done, tripped or cancelled), the figures and the timing; ``to_dict()`` is
        ``cfstream run --json``. A job of steps runs every step on the same drives (``steps``:
        one result per step); ``sway_exceeded`` and ``sway_cancel`` say how the load's sway
        was found and left (docs/cli.md). Each call starts a new model of the axes' sway:
        on given drives after a stopped move, a simulated plant's measured sway that the new
        model cannot explain refuses the move (SwayError, nothing moved), as the daemon,
        which keeps the model from job to job, would hold its queue.

    Examples
    --------
    >>> import cfstream
    >>> config = cfstream.load_config("config.yaml")  # the trolley on the crane plant
    >>> job = cfstream.load_job("examples/jobs/trolley-4m.yaml", config)
    >>> result = cfstream.run_job(job, config, speed="fast")
    >>> f"{result.status} in {result.duration:.2f} s, {result.final_position_error * 1e3:+.4f} mm"
    'done in 15.33 s, -0.0004 mm'
    """
    if log_path is not None:
        check_writable(log_path, "log_path")
    if stop_at is not None:
        check_stop_at(stop_at, math.inf, "stop_at")
    if drives is None:
        return run_configured(job, config, speed=speed, progress=progress, cancel=cancel,
                              log_path=log_path, traffic_log=traffic_log, stop_at=stop_at)
    if traffic_log is not None:
        raise InputError("traffic_log", "records the config's drives that run_job opens; "
                                        "given drives record their own (record_traffic)")
    prepared = _sequence.prepare_sequence(job, config, start_positions(job, drives))
    if stop_at is not None:
        check_stop_at(stop_at, prepared.planned_duration, "stop_at")
    return _sequence.run_sequence(prepared, config, drives, speed=speed, progress=progress,
                                  cancel=cancel, log_path=log_path, stop_at=stop_at)
