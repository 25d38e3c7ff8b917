"""Simulating a planned move on a plant model: what ``cfstream simulate`` and
:func:`cfstream.simulate` report (DESIGN.md's simulate figures).

The crane takes its geometry and drive model from a config's axis (the ``plant`` drive's
settings, or the ``emulator: {plant: ...}`` section of a CAN drive emulating one; either
carries the axis's ``modes: {crane: ...}`` unless it names its own), else the paper's; a
``cable_length`` or ``payload_mass`` given re-hangs it. It is driven
by the streamer's sampled setpoints (the config period, else the paper's 35 ms) through the
drive model unless continuous; the continuous command's residual is reported beside. The
three-mass benchmark is driven by the on-off force directly unless a period samples it; its
springs are solved for the modes. The nonlinear crane is stepped through the setpoints as the
plant drive steps it (RK4, no closed form); a config's ``nonlinear: true`` applies where it can
(sampled, no plot), the exact linear model answers elsewhere, and ``model`` says which did.
``stop_at`` stops the sampled setpoints as the streamer does when the operator stops the move
then (profiles.stop.stop_sequence: the config's ``stops.operator``, shaped by default), and
the figures are those of the stopped move.

Errors name a parameter as the caller spells it (``names``; the command line passes its flags).
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import numpy as np

from cfstream.bounds import MODE, PERIOD
from cfstream.drivers.plant import PlantDrive
from cfstream.drivers.plant_settings import plant_settings
from cfstream.errors import ConfigError, InputError, ModelError, PlanError
from cfstream.outfile import check_writable
from cfstream.profiles.planner import Plan
from cfstream.profiles.sampler import RULES, SAMPLER_RULE, setpoints
from cfstream.profiles.stop import (
    StopModes,
    StoppedSequence,
    SwayState,
    check_stop_at,
    stop_sequence,
)
from cfstream.profiles.validate import positive, within
from cfstream.sim.crane import CraneParams, crane_linear_model, hung
from cfstream.sim.drive_model import DriveModel
from cfstream.sim.metrics import evaluate, residual_vibration
from cfstream.sim.modal import ModalModel
from cfstream.sim.plotting import check_plot_format, plot_response
from cfstream.sim.simulate import PiecewiseInput, command_input, setpoint_input, simulate
from cfstream.sim.stepper import CraneStepper, step_setpoints
from cfstream.sim.three_mass import ThreeMassParams, three_mass_linear_model
from cfstream.streamer.config import AxisConfig, Config

PLANTS = ("crane", "three-mass")
#: The paper's sampling time, used for the crane when no config gives a period.
PAPER_PERIOD = 0.035
#: At most this many setpoints are simulated (a 40 km crane move at 35 ms has 3.4e6 and
#: takes about 12 s); a tiny period would otherwise exhaust memory.
MAX_SETPOINTS = 5_000_000


@dataclass(frozen=True)
class Sampling:
    """How a sampled command reached the plant: a setpoint every ``period`` s by the sampler's
    ``rule``, through the drive's velocity loop ``drive``."""

    period: float
    rule: str
    drive: DriveModel


@dataclass(frozen=True)
class Simulation:
    """A simulated move: the figures, and the plan, plant and model that gave them.

    ``duration`` (s) lasts until the plant's input ends; ``max_deflection`` (m) is the largest
    deflection during the move, ``residual_vibration`` (m) the amplitude left after it, and
    ``final_position_error`` (m) the final position minus the planned distance (negative:
    short). ``model`` is ``linear`` (the exact linear model) or ``nonlinear`` (the crane's
    double pendulum, stepped). ``sampling`` is None for the continuous command; with it,
    ``residual_vibration_continuous`` is the continuous command's residual on the same plant.
    """

    plant: str
    model: str
    plan: Plan = field(repr=False)
    plant_modes: tuple[float, ...]
    duration: float
    max_deflection: float
    residual_vibration: float
    final_position_error: float
    sampling: Sampling | None = None
    residual_vibration_continuous: float | None = None
    stop: StoppedSequence | None = None

    def mismatch(self) -> str | None:
        """One line when the plant's modes are not those the plan was designed for (both
        given); None when they agree (1e-6 relative) or the plan has no modes."""
        design = sorted(self.plan.modes)
        if not design or (len(design) == len(self.plant_modes) and all(
                math.isclose(p, d, rel_tol=1e-6)
                for p, d in zip(self.plant_modes, design, strict=True))):
            return None
        return (f"the {self.plant} plant has modes "
                f"{', '.join(f'{w:.6g}' for w in self.plant_modes)} rad/s, the command is "
                f"designed for {', '.join(f'{w:.6g}' for w in design)} rad/s")

    def summary(self) -> dict[str, Any]:
        """The JSON-ready figures (``cfstream simulate --json``)."""
        summary: dict[str, Any] = {
            "plant": self.plant,
            "model": self.model,
            "profile": self.plan.profile,
            "plant_modes": list(self.plant_modes),
            "design_modes": list(self.plan.modes),
            "command_duration": self.plan.command.duration,
            "duration": self.duration,
            "max_deflection": self.max_deflection,
            "residual_vibration": self.residual_vibration,
            "final_position_error": self.final_position_error,
            "sampling": None,
        }
        if self.sampling is not None:
            drive = self.sampling.drive
            summary["sampling"] = {"period": self.sampling.period, "rule": self.sampling.rule,
                                   "accel_limit": drive.accel_limit, "lag": drive.lag,
                                   "dead_time": drive.dead_time}
            summary["residual_vibration_continuous"] = self.residual_vibration_continuous
        if self.stop is not None:
            assert self.sampling is not None  # a stop is one of the sampled setpoints
            period = self.sampling.period
            summary["status"] = "cancelled"
            summary["stop"] = {"kind": self.stop.kind, "requested_at": self.stop.tick * period,
                               "at_rest_at": self.stop.at_rest * period,
                               "reason": self.stop.reason}
        return summary


def simulate_plan(plan: Plan, *, plant: str = "crane", config: Config | None = None,
                  axis: str | None = None, period: float | None = None,
                  continuous: bool = False, sampler: str = SAMPLER_RULE,
                  payload_mass: float | None = None, cable_length: float | None = None,
                  plant_modes: Sequence[float] | None = None, nonlinear: bool = False,
                  plot: str | None = None, stop_at: float | None = None,
                  names: Mapping[str, str] = MappingProxyType({})) -> Simulation:
    """Simulate ``plan`` on ``plant`` (one of PLANTS); :func:`cfstream.simulate` documents the
    parameters. ``names`` maps a parameter to how errors name it (default: its own name).

    Raises an InputError (PlanError, ModelError, ConfigError) naming the parameter at fault; a
    ``plot`` that could not be written is refused before the simulation runs.
    """
    name = _spelled(names)
    _refuse_the_other_plants(plant, payload_mass, cable_length, plant_modes, nonlinear, name)
    if continuous and period is not None:
        raise PlanError(name("period"), f"samples the command: drop {name('continuous')}")
    if plot is not None:
        check_writable(plot, name("plot"))
        check_plot_format(plot, name("plot"))
    if sampler not in RULES:
        raise PlanError(name("sampler"), f"unknown rule {sampler!r}; known: {', '.join(RULES)}")
    if stop_at is not None:
        check_stop_at(stop_at, plan.command.duration, name("stop_at"))
        if continuous:
            raise PlanError(name("stop_at"), f"stops the sampled setpoints: drop "
                                             f"{name('continuous')}")
    params: CraneParams | None = None
    drive: DriveModel | None = None
    stepped = False
    period_name = name("period") if period is not None else "period"
    if plant == "crane":
        params, drive, period, nonlinear_plant = _crane(
            config, axis, plan.command.alpha, period, continuous,
            {"payload_mass": payload_mass, "cable_length": cable_length}, name)
        model = crane_linear_model(params)
        # The config's nonlinear plant applies where it can (sampled, no plot); there the
        # exact linear model answers instead ("model" says which): only the request is refused.
        stepped = nonlinear or (nonlinear_plant and period is not None and plot is None)
    else:
        model = _three_mass(plan, plant_modes, name)  # driven by the force unless sampled
    if nonlinear and (period is None or plot is not None):
        raise PlanError(name("nonlinear"), "is stepped through the sampled setpoints and has no "
                                           f"plot: drop {name('continuous')} and {name('plot')}")
    continuous_input = command_input(plan.command)
    inputs: PiecewiseInput = continuous_input
    sampling, held, stopped = None, None, None
    if period is not None:
        sampling = Sampling(_sample_period(plan, period, period_name), sampler,
                            drive or DriveModel(accel_limit=plan.command.alpha))
        held = setpoints(plan.command, sampling.period, sampler)
        if stop_at is not None:
            stopped = _stopped(held, stop_at, plan, sampling.period, config, axis, name)
            held = stopped.setpoints
        inputs = setpoint_input(held, sampling.period, sampling.drive)
    if stepped:
        assert params is not None and sampling is not None and held is not None
        figures = _nonlinear(params, sampling, held, plan)
    else:
        figures = _linear(model, inputs, plan)
    if plot is not None:
        try:
            _plot(plot, plant, model, inputs, plan, held, period)
        except OSError as exc:
            raise InputError(name("plot"), f"cannot write {exc.filename}: {exc.strerror}"
                             ) from None
        except ConfigError as exc:  # no longer a file to write (a FIFO swapped in)
            raise InputError(name("plot"), exc.reason) from None
    return Simulation(
        plant=plant, plan=plan, plant_modes=tuple(model.frequencies), sampling=sampling,
        residual_vibration_continuous=(None if sampling is None else float(
            residual_vibration(model, continuous_input)[0])),
        stop=stopped, **figures)


def _stopped(held: np.ndarray, stop_at: float, plan: Plan, period: float,
             config: Config | None, axis: str | None,
             name: Callable[[str], str]) -> StoppedSequence:
    """The setpoints stopped at the first tick at or after ``stop_at``, within the axis's
    limits (the plan's acceleration and peak velocity without a config) and by its operator
    stop (shaped without a config)."""
    tick = min(len(held) - 1, math.ceil(stop_at / period - 1e-9))
    v_max, a_max, shaped = plan.command.peak_velocity, plan.command.alpha, True
    modes = StopModes(plan.modes, 0.0, period)
    if config is not None:
        chosen = _axis(config, axis, name)
        v_max, a_max = chosen.v_max, chosen.a_max
        modes = StopModes.of_design(plan.modes, chosen.modes, chosen.damping_ratio, period)
        shaped = config.stops.operator == "shaped"
    return stop_sequence(held, tick, modes, v_max, a_max, shaped=shaped)


def _spelled(names: Mapping[str, str]) -> Callable[[str], str]:
    """How errors name a parameter: as ``names`` spells it, else by its own name."""
    return lambda parameter: names.get(parameter, parameter)


def _refuse_the_other_plants(plant: str, payload_mass: float | None,
                             cable_length: float | None, plant_modes: Sequence[float] | None,
                             nonlinear: bool, name: Callable[[str], str]) -> None:
    """A parameter of the other plant would be silently ignored: refuse it instead."""
    if plant not in PLANTS:
        raise PlanError(name("plant"), f"unknown plant {plant!r}; known: {', '.join(PLANTS)}")
    if plant == "crane" and plant_modes is not None:
        raise PlanError(name("plant_modes"), f"is for the three-mass plant ({name('plant')} "
                                             "three-mass); the crane's modes follow from its "
                                             "geometry")
    if plant == "three-mass" and nonlinear:
        raise PlanError(name("nonlinear"), "only the crane has a nonlinear model")
    for parameter, value in (("payload_mass", payload_mass), ("cable_length", cable_length)):
        if plant == "three-mass" and value is not None:
            raise PlanError(name(parameter), "is for the crane; the three-mass plant takes "
                                             f"{name('plant_modes')}")


def _crane(config: Config | None, axis: str | None, alpha: float, period: float | None,
           continuous: bool, hoist: Mapping[str, float | None],
           name: Callable[[str], str]) -> tuple[CraneParams, DriveModel, float | None, bool]:
    """The crane and drive model of the axis (the paper's without a config), re-hung at the
    ``hoist`` values given (cable_length, payload_mass), the sampling period (None:
    continuous) and whether the config's plant is the nonlinear one."""
    params, drive = CraneParams(), DriveModel(accel_limit=alpha)
    sampled, nonlinear = PAPER_PERIOD, False
    if config is not None:
        sampled = config.period
        chosen = _axis(config, axis, name)
        plant = plant_settings(chosen.drive)
        if plant is not None:
            with config.naming_the_file():
                stepper = PlantDrive.from_settings(plant, period=config.period,
                                                   key=f"{chosen.key}.drive").stepper
            params, drive, nonlinear = stepper.params, stepper.drive, stepper.nonlinear
        else:
            drive = DriveModel(accel_limit=chosen.a_max)
    for parameter, value in hoist.items():
        if value is None:
            continue
        try:
            params = CraneParams(**{**params.__dict__, parameter: value})
        except ModelError as exc:
            raise ModelError(name(parameter), exc.reason) from None
    if continuous:
        return params, drive, None, nonlinear
    return params, drive, sampled if period is None else period, nonlinear


def _axis(config: Config, axis: str | None, name: Callable[[str], str]) -> AxisConfig:
    """The config's axis ``axis``; None names the only one."""
    if axis is None:
        if len(config.axes) != 1:
            raise ConfigError(name("axis"), f"the config has {len(config.axes)} axes; name one")
        axis = next(iter(config.axes))
    if axis not in config.axes:
        raise ConfigError(name("axis"), f"unknown axis {axis!r}; configured: "
                                        f"{', '.join(config.axes)}")
    return config.axes[axis]


def _three_mass(plan: Plan, plant_modes: Sequence[float] | None,
                name: Callable[[str], str]) -> ModalModel:
    """The benchmark with equal unit masses and springs solved for the (true) modes."""
    modes = tuple(plant_modes) if plant_modes else plan.modes
    if len(modes) != 2:
        raise PlanError(name("modes"), "the three-mass plant has two modes; give two "
                                       f"(or {name('plant_modes')} W1 W2)")
    key = name("plant_modes") if plant_modes else name("modes")
    w1, w2 = sorted(within(key, positive(key, w), MODE) for w in modes)
    try:
        return three_mass_linear_model(ThreeMassParams.from_modes(w1, w2 / w1))
    except ModelError as exc:  # its keys (w1, r) are the model's, not the caller's
        raise ModelError(key, exc.reason) from None


def _sample_period(plan: Plan, period: float, key: str) -> float:
    """The sampling period, checked: positive, and few enough setpoints for the command."""
    period = positive(key, period)
    if period > PERIOD.high:
        raise PlanError(key, f"must be <= {PERIOD.high:g} s (a config's period is), got "
                             f"{period!r}")
    duration = plan.command.duration
    count = duration / period + 1.0
    if count > MAX_SETPOINTS:
        raise PlanError(key, f"{period:g} s gives {count:.3g} setpoints for the "
                             f"{duration:.6g} s command; at most {MAX_SETPOINTS:g} are "
                             f"simulated (a period of at least "
                             f"{duration / (MAX_SETPOINTS - 1):.3g} s)")
    return period


def _nonlinear(params: CraneParams, sampling: Sampling, held: np.ndarray,
               plan: Plan) -> dict[str, Any]:
    """The figures of the nonlinear crane, stepped through the setpoints."""
    move = step_setpoints(CraneStepper(params, sampling.drive, nonlinear=True), held,
                          sampling.period)
    return {"model": "nonlinear", "duration": move.duration,
            "max_deflection": move.max_deflection, "residual_vibration": move.residual_sway,
            "final_position_error": move.position - plan.command.distance}


def _linear(model: ModalModel, inputs: PiecewiseInput, plan: Plan) -> dict[str, Any]:
    """The figures of the exact linear model."""
    ev = evaluate(model, inputs, plan.command.distance)
    return {"model": "linear", "duration": float(ev.duration[0]),
            "max_deflection": float(ev.max_deflection[0]),
            "residual_vibration": float(ev.residual_vibration[0]),
            "final_position_error": float(ev.final_position_error[0])}


def _plot(path: str, plant: str, model: ModalModel, inputs: PiecewiseInput, plan: Plan,
          held: np.ndarray | None, period: float | None) -> None:
    """Command, velocity, position and deflection of the linear model over the move and half
    as long again (the sampled setpoints drawn as steps)."""
    end = float(inputs.end[0])
    t = np.linspace(0.0, end + 0.5 * (end + 1.0), 3000)
    r = simulate(model, inputs, t)
    steps = None if held is None or period is None else (np.arange(len(held)) * period, held)
    plot_response(path, t, {
        "accel (m/s²)": r.acceleration[0],
        "velocity (m/s)": r.velocity[0],
        "position (m)": r.position[0],
        "deflection (m)": r.deflection[0],
    }, f"{plan.profile}: a {plan.command.distance:g} move on the {plant}", setpoints=steps)


@dataclass(frozen=True)
class StepSetpoints:
    """One step of a job of steps, for one axis: its ``setpoints`` (zeros where the axis
    rests: a dwell, a step moving other axes), the position it is planned to end at (m), and
    the ``hoist`` (cable_length, payload_mass; None each: as configured) its move hangs the
    crane at and the ``modes`` its move is planned for (rad/s), each None where the axis rests
    and keeps the crane it carries (as ``run`` re-hangs a simulated plant)."""

    key: str
    kind: str
    setpoints: np.ndarray
    target: float
    hoist: tuple[float | None, float | None] | None = None
    modes: tuple[float, ...] | None = None


@dataclass(frozen=True)
class SteppedSimulation:
    """A job of steps simulated on one axis's crane, its state carried from step to step:
    the whole job's figures (as :class:`Simulation`'s) and one summary per step."""

    axis: str
    model: str
    plant_modes: tuple[float, ...]
    period: float
    steps: tuple[Mapping[str, Any], ...]
    duration: float
    max_deflection: float
    residual_vibration: float
    final_position_error: float
    #: the stop (``stop_at``): the stopped step's setpoints, and (s) when that step began
    stop: StoppedSequence | None = None
    stop_offset: float = 0.0

    def summary(self) -> dict[str, Any]:
        """The JSON-ready figures (``cfstream simulate --json`` of a job of steps)."""
        summary = {"plant": "crane", "model": self.model, "axis": self.axis,
                   "plant_modes": list(self.plant_modes), "period": self.period,
                   "duration": self.duration, "max_deflection": self.max_deflection,
                   "residual_vibration": self.residual_vibration,
                   "final_position_error": self.final_position_error,
                   "steps": [dict(step) for step in self.steps]}
        if self.stop is not None:
            offset, period = self.stop_offset, self.period
            stopped = next(s["step"] for s in self.steps if s["status"] == "cancelled")
            summary["status"] = "cancelled"
            summary["stop"] = {"kind": self.stop.kind, "step": stopped,
                               "requested_at": offset + self.stop.tick * period,
                               "at_rest_at": offset + self.stop.at_rest * period,
                               "reason": self.stop.reason}
        return summary


def simulate_steps(steps: Sequence[StepSetpoints], *, config: Config, axis: str,
                   start: float = 0.0, payload_mass: float | None = None,
                   nonlinear: bool = False, stop_at: float | None = None,
                   names: Mapping[str, str] = MappingProxyType({})) -> SteppedSimulation:
    """Simulate ``steps`` one after the other on the crane of ``config``'s ``axis`` (its plant
    drive's geometry and drive model), from ``start`` (m) at rest: the setpoints at the
    config's period, each step's last one held until the drive loop settles (as the runner
    waits for rest), and the crane's position and sway carried into the next step. Linear
    (exact) unless ``nonlinear`` or the config's plant says so.

    ``stop_at`` (s of the job's command time, every step counted until it settled, as ``run``
    counts it) stops the step running then as the streamer does (:func:`_stopped`'s stop,
    planned from the sway the steps before left in the axis's modes); the later steps are
    ``not-run``, and each step has a ``status``. Each step's ``hoist`` re-hangs the crane (at
    rest) as ``run`` re-hangs the plant drive, ``payload_mass`` given overriding the steps'."""
    name = _spelled(names)
    chosen = _axis(config, axis, name)
    if stop_at is not None:
        check_stop_at(stop_at, sum((len(s.setpoints) - 1) for s in steps) * config.period,
                      name("stop_at"))
    params, drive, _, nonlinear_plant = _crane(config, axis, chosen.a_max, None, False,
                                               {"payload_mass": payload_mass}, name)
    stepper = CraneStepper(params, drive, nonlinear=nonlinear or nonlinear_plant,
                           position=start)
    modes = StopModes(chosen.modes, chosen.damping_ratio, config.period)
    sway = SwayState(modes)  # what the steps so far left in the axis's modes
    summaries: list[dict[str, Any]] = []
    peak, moved, elapsed, stopped = 0.0, None, 0.0, None
    for i, step in enumerate(steps):
        if step.hoist is not None:
            cable_length, load = step.hoist
            crane = hung(params, cable_length, load if payload_mass is None else payload_mass)
            if crane != stepper.params:
                # re-hung at rest: the sway so far is gone, and a stop shapes the modes the
                # step's move is planned for (as run's stop does)
                stepper.rehang(crane)
                modes = StopModes.of_design(step.modes or chosen.modes, chosen.modes,
                                            chosen.damping_ratio, config.period)
                sway = SwayState(modes)
        began, before = stepper.time, copy.deepcopy(stepper) if stop_at is not None else None
        moved = step_setpoints(stepper, step.setpoints, config.period)
        status = None if stop_at is None else "done"
        if before is not None and stop_at is not None and (
                stop_at < elapsed + moved.duration - began or i == len(steps) - 1):
            tick = min(len(step.setpoints) - 1,
                       math.ceil((stop_at - elapsed) / config.period - 1e-9))
            stopped = stop_sequence(step.setpoints, tick, modes, chosen.v_max, chosen.a_max,
                                    shaped=config.stops.operator == "shaped", start=sway)
            stepper, status = before, "cancelled"
            moved = step_setpoints(stepper, stopped.setpoints, config.period)
        peak = max(peak, moved.max_deflection)
        summaries.append({"step": i + 1, "key": step.key, "kind": step.kind,
                          "plant_modes": list(crane_linear_model(stepper.params).frequencies),
                          "duration": moved.duration - began,
                          "max_deflection": moved.max_deflection,
                          "residual_vibration": moved.residual_sway,
                          "position": moved.position, "target": step.target,
                          "final_position_error": moved.position - step.target,
                          **({} if status is None else {"status": status})})
        if stopped is not None:
            summaries += [{"step": j + 1, "key": later.key, "kind": later.kind,
                           "status": "not-run"} for j, later in enumerate(steps[i + 1:], i + 1)]
            break
        for v in step.setpoints:
            sway.send(float(v))
        if (settling := round((moved.duration - began) / config.period) - len(step.setpoints)):
            sway.send(sway.velocity, settling)
        elapsed += moved.duration - began
    assert moved is not None, "a job has at least one step"
    return SteppedSimulation(
        axis=chosen.name, model="nonlinear" if stepper.nonlinear else "linear",
        plant_modes=tuple(crane_linear_model(params).frequencies), period=config.period,
        steps=tuple(summaries), duration=moved.duration, max_deflection=peak,
        residual_vibration=moved.residual_sway,
        final_position_error=moved.position - steps[-1].target, stop=stopped,
        stop_offset=elapsed)
