"""Move jobs: what to move, how far, with which command, validated against the config.

A job moves one axis (its keys at the top level), several at once (a ``moves`` list, all
streamed on the same tick), or runs a sequence of ``steps``, each one such move, such a group or
a dwell; every key is listed in docs/reference/jobs.md, generated from the schema below::

    name: trolley-4m              # optional; default: derived from the file's stem
    axis: trolley                 # an axis of the config
    distance: 4.0                 # m, relative; or `target: 4.0`, an absolute position
    profile: auto                 # default (closed-form without an uncertainty); any PROFILES name
    velocity_limit: 0.339         # m/s cap; or `fuel: 1.0` (s of on-time); default: v_max
    fuel_policy: budget           # optional: exact | budget (planner default otherwise)
    accel: 0.678                  # optional, m/s^2; default: the axis's a_max
    modes: [1.45, 2.61]           # optional override of the axis's modes (same forms)
    robust: [2.61]                # optional: modes to make robust (the robust design)
    cable_length: 4.5             # optional, m: the hoist for this move (a {crane} axis)
    payload_mass: 0               # optional, kg: this move's load (0: the empty hook)
    uncertainty: {cable_length: [3.42, 4.18], payload_mass: [5, 30]}  # or {modes_percent: 10}
    residual_tolerance: 0.0044    # m, worst case over the uncertainty; default: the axis's

    moves:                        # instead of the single-move keys above
      - {axis: trolley, distance: 2.0}
      - {axis: hoist, distance: -0.5}
    coordinate: line              # optional: start and arrive together on a straight line

    steps:                        # instead of both: one after the other, as one job
      - {axis: trolley, distance: 12.0}
      - {dwell: 2.0}              # s at rest (every axis of the job held at zero)
      - moves: [{axis: trolley, target: 0.0}, {axis: hoist, target: 0.0}]

A step is exactly one of a move (the single-move keys), a ``moves`` group and a ``dwell``; a
step holds no steps (one level only). The axes carry their position and sway from one step to
the next: a target is reached from where the step before left the axis.

A ``name`` given is used as it is, and refused unless it matches :data:`NAME_PATTERN`. Without
one the file's stem is made into such a name (:func:`default_name`): each run of other
characters becomes ``-``, leading characters up to the first letter or digit are dropped and
the rest is cut to 64 characters, so ``my job!.yaml`` is ``my-job-`` and ``.hidden.yaml`` is
``hidden``; ``job`` when nothing is left (or the text came from no file).

Validation is complete at load time (unknown keys, key paths as ``moves[1].distance``; the
config reaches the checks as the validation's context: its axes, and its period for the
modes); limits are not checked here but by the watchdog against the sampled setpoints
(plan-time refusal).
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Annotated, Any

from pydantic import (
    AfterValidator,
    Discriminator,
    Field,
    PrivateAttr,
    Tag,
    ValidationInfo,
    field_validator,
    model_validator,
)

from cfstream.bounds import ACCEL, DWELL, FUEL, LENGTH, PAYLOAD, POSITION, SPEED, SWAY
from cfstream.errors import ConfigError
from cfstream.profiles.planner import POLICIES, PROFILES, MoveRequest
from cfstream.profiles.uncertainty import Uncertainty
from cfstream.schema import (
    CHECK,
    NOT_NULL,
    OneOf,
    Section,
    Text,
    context,
    problem,
    setting,
    shown,
    validate,
)
from cfstream.streamer.config import (
    MODES_HELP,
    AxisConfig,
    Config,
    Modes,
    above_nyquist,
    check_modes,
    mode_values,
)
from cfstream.streamer.uncertainty import UncertaintySection, build_uncertainty
from cfstream.textfile import read_text
from cfstream.yamlfile import join, parse_yaml

DEFAULT_PROFILE = "auto"
#: A job name is shown in logs and used by the daemon in file names: keep it plain.
NAME_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,63}")
#: Runs of characters that may not appear in a name (or in a spool file name).
NOT_IN_NAME = re.compile(r"[^A-Za-z0-9._-]+")

@dataclass(frozen=True)
class Move:
    """One axis's part of a job, defaults resolved from the axis config.

    Exactly one of ``distance`` (relative, m) and ``target`` (absolute, m) is set; at most one
    of ``fuel`` (s) and ``velocity_limit`` (m/s).
    """

    axis: str
    profile: str
    accel: float
    modes: tuple[float, ...]
    distance: float | None = None
    target: float | None = None
    fuel: float | None = None
    velocity_limit: float | None = None
    policy: str | None = None
    robust_modes: tuple[float, ...] = ()
    key: str = ""
    #: Damping ratio per design mode (empty: undamped), the axis's.
    damping: tuple[float, ...] = ()
    #: The hoist for this move (m, kg); None: the configured crane's.
    cable_length: float | None = None
    payload_mass: float | None = None
    #: what the crane may really be and the worst residual allowed over it (the job's or
    #: the axis's ``uncertainty`` and ``residual_tolerance``)
    uncertainty: Uncertainty | None = None
    #: the ``uncertainty:`` key it was built from: a move re-hung on the command line
    #: (plan --cable-length) rebuilds it around its crane
    uncertainty_section: UncertaintySection | None = None

    def distance_from(self, start: float) -> float:
        """The signed distance to travel from ``start`` (m)."""
        if self.distance is not None:
            return self.distance
        return self._target() - start

    def target_from(self, start: float) -> float:
        """Where the axis is to end from ``start`` (m): the target as given (not the start
        plus a planned distance, whose rounding would report a target of 0 as -2e-16)."""
        if self.target is not None or self.distance is None:
            return self._target()
        return start + self.distance

    def _target(self) -> float:
        if self.target is None:
            raise ValueError(f"the move of {self.axis!r} has neither a distance nor a target")
        return float(self.target)

    def request(self, start: float = 0.0) -> MoveRequest:
        """The planner's request for this move, the axis starting at ``start`` (m)."""
        return MoveRequest(distance=self.distance_from(start), alpha=self.accel,
                           modes=self.modes, fuel=self.fuel,
                           velocity_limit=self.velocity_limit, policy=self.policy,
                           robust_modes=self.robust_modes, damping=self.damping,
                           uncertainty=self.uncertainty)


@dataclass(frozen=True)
class Step:
    """One step of a job of steps: ``moves`` streamed together (distinct axes), or a
    ``dwell`` of that many seconds at rest (``moves`` empty). ``key`` is its key path."""

    moves: tuple[Move, ...] = ()
    dwell: float | None = None
    key: str = ""
    coordinate: str | None = None  #: ``line``: the moves start and arrive together on a line


@dataclass(frozen=True)
class Job:
    """A validated job: a name and one move per axis (distinct axes), or, for a job of
    steps, ``steps`` (then ``moves`` is empty: each step has its own)."""

    name: str
    moves: tuple[Move, ...]
    source: str = "<job>"
    steps: tuple[Step, ...] = ()
    coordinate: str | None = None  #: ``line``: the moves start and arrive together on a line
    key: str = ""  #: the key path of its moves in the file ("" or a step's, ``steps[2]``)

    def move_for(self, axis: str) -> Move:
        """The move of ``axis`` (KeyError when the job does not move it)."""
        for move in self.moves:
            if move.axis == axis:
                return move
        raise KeyError(axis)

    @property
    def axes(self) -> tuple[str, ...]:
        """Every axis the job moves, in the order they first appear."""
        moves = self.moves or [m for step in self.steps for m in step.moves]
        return tuple(dict.fromkeys(m.axis for m in moves))

    def step_job(self, step: Step) -> Job:
        """A move step of this job as a plain job of its own (same name and source)."""
        return Job(name=self.name, moves=step.moves, source=self.source,
                   coordinate=step.coordinate, key=step.key)


def load_job(path: str | Path, config: Config) -> Job:
    """Read and validate a job file against ``config`` (size-limited, safe YAML)."""
    return parse_job_text(read_text(path, "job"), config, str(path))


def parse_job_text(text: str, config: Config, source: str) -> Job:
    """Validate job text (e.g. received by the daemon); ``source`` is quoted in errors."""
    return parse_job(parse_yaml(text, source), config, source)


def parse_job(mapping: Any, config: Config, source: str) -> Job:
    """Validate an already parsed job tree."""
    file: SingleMoveJob | MovesJob | StepsJob = validate(JobFile, mapping, source=source,
                                                         context={"config": config})
    name = file.name or default_name(source)
    if isinstance(file, StepsJob):
        steps = tuple(step.step(config, join("steps", i)) for i, step in enumerate(file.steps))
        return Job(name=name, moves=(), source=source, steps=steps)
    if isinstance(file, MovesJob):
        return Job(name=name, moves=file.group(config, ""), source=source,
                   coordinate=file.coordinate)
    return Job(name=name, moves=(file.move(config, ""),), source=source)


def default_name(source: str) -> str:
    """The name of a job without ``name:``: its file's stem made into a valid name."""
    stem = Path(source).stem if source and not source.startswith("<") else ""
    return NOT_IN_NAME.sub("-", stem).lstrip("._-")[:64] or "job"


# -- the schema ---------------------------------------------------------------------------------

def _nonzero(distance: float) -> float:
    if distance == 0.0:
        raise problem(f"must not be zero, got {shown(distance)}")
    return distance


def _plain(name: str) -> str:
    if not NAME_PATTERN.fullmatch(name):
        raise problem("must be 1-64 letters, digits, '.', '_' or '-', starting with a letter "
                      "or digit")
    return name


class MoveSection(Section):
    """One axis's move: exactly one of distance and target, at most one of fuel and
    velocity_limit; what is left out comes from the axis's config."""

    _uncertainty: Uncertainty | None = PrivateAttr(default=None)
    _uncertainty_section: UncertaintySection | None = PrivateAttr(default=None)

    axis: Text = setting("the axis to move: a name under the config's axes")
    distance: Annotated[float | None, NOT_NULL, AfterValidator(_nonzero)] = setting(
        "how far to move, relative, either sign (or give target)", None, unit="m",
        **POSITION.field())
    target: Annotated[float | None, NOT_NULL] = setting(
        "where to move, absolute (or give distance)", None, unit="m", **POSITION.field())
    profile: Annotated[str, OneOf(PROFILES)] = setting("the command's shape", DEFAULT_PROFILE)
    fuel: Annotated[float | None, NOT_NULL] = setting(
        "the command's on-time (or give velocity_limit)", None, unit="s", **FUEL.field())
    velocity_limit: Annotated[float | None, NOT_NULL] = setting(
        "the command's velocity cap (or give fuel)", None, unit="m/s", **SPEED.field(),
        derived="the axis's v_max, unless fuel is given")
    fuel_policy: Annotated[str | None, NOT_NULL, OneOf(POLICIES)] = setting(
        "how the fuel is spent: exactly, or within a budget", None, derived="the planner's")
    accel: Annotated[float | None, NOT_NULL] = setting(
        "the command's acceleration", None, unit="m/s^2", **ACCEL.field(),
        derived="the axis's a_max")
    modes: Annotated[Modes | None, NOT_NULL] = setting(
        f"design modes: {MODES_HELP}", None, unit="rad/s", derived="the axis's modes")
    robust: Annotated[Modes | None, NOT_NULL] = setting(
        "design modes to make robust: the robust design over the uncertainty (same forms as "
        "modes)", None, unit="rad/s")
    cable_length: Annotated[float | None, NOT_NULL] = setting(
        "the hoist's cable (trolley to hook) for this move: the axis's crane modes and its "
        "simulated plant follow (the axis's modes must be {crane: ...}); within its hoist range",
        None, unit="m", **LENGTH.field(), derived="the configured crane's")
    payload_mass: Annotated[float | None, NOT_NULL] = setting(
        "the load for this move (0: the empty hook, one mode); as cable_length", None,
        unit="kg", **PAYLOAD.field(), derived="the configured crane's")
    uncertainty: Annotated[UncertaintySection | None, NOT_NULL] = setting(
        "what the crane may really be for this move (the axis's keys)", None,
        derived="the axis's uncertainty")
    residual_tolerance: Annotated[float | None, NOT_NULL] = setting(
        "the worst residual sway this move may end with over the uncertainty (planning: "
        "profile auto and robust); the same meaning as the axis's key, for this move", None,
        unit="m", **SWAY.field(), derived="the axis's residual_tolerance")

    @field_validator("axis")
    @classmethod
    def _configured(cls, axis: str, info: ValidationInfo) -> str:
        axes = context(info, "config").axes
        if axis not in axes:
            raise problem(f"unknown axis {axis!r}; configured: {', '.join(axes)}")
        return axis

    @model_validator(mode="after")
    def _consistent(self, info: ValidationInfo) -> MoveSection:
        ends = [name for name in ("distance", "target") if name in self.model_fields_set]
        if len(ends) != 1:
            raise problem("give exactly one of distance, target", ends[1] if ends else "distance")
        if self.fuel is not None and self.velocity_limit is not None:
            raise problem("give at most one of fuel, velocity_limit", "velocity_limit")
        period = context(info, "config").period
        for name in ("modes", "robust"):
            if (modes := getattr(self, name)) is not None:
                check_modes(modes, period, name)
        axis = context(info, "config").axes[self.axis]
        self._check_hoist(axis, period)
        self._uncertainty, self._uncertainty_section = self._move_uncertainty(axis, period)
        return self

    def _check_hoist(self, axis: AxisConfig, period: float) -> None:
        """A cable length or payload needs the axis's crane, lies in its hoist range, and
        gives modes below the Nyquist frequency."""
        given = [k for k in ("cable_length", "payload_mass") if getattr(self, k) is not None]
        if not given:
            return
        if axis.crane is None:
            raise problem(f"moves the modes of a crane, but axis {self.axis!r} gives its "
                          "modes as frequencies: give them as {crane: ...} in the config",
                          given[0])
        if self.modes is not None:
            raise problem("give modes, or the hoist (cable_length, payload_mass), not both",
                          given[0])
        if (reason := hoist_problem(axis, self.cable_length, self.payload_mass)) is not None:
            raise problem(*reason)
        try:
            modes = axis.crane_modes(self.cable_length, self.payload_mass)
        except ConfigError as exc:
            raise problem(exc.reason, given[0]) from None
        for w in modes:
            if (above := above_nyquist(w, period)) is not None:
                raise problem(above, given[0])

    def _hoisted(self) -> bool:
        return self.cable_length is not None or self.payload_mass is not None

    def _design_modes(self, axis: AxisConfig) -> tuple[float, ...]:
        """The modes the move is designed for: its own, its hoist's, or the axis's."""
        if self.modes is not None:
            return mode_values(self.modes)
        if self._hoisted():
            return axis.crane_modes(self.cable_length, self.payload_mass)
        return axis.modes

    def _move_uncertainty(self, axis: AxisConfig, period: float
                          ) -> tuple[Uncertainty | None, UncertaintySection | None]:
        """The move's uncertainty with its tolerance, and the key it came from: its own
        ``uncertainty`` around its crane (re-hung at its hoist), else the axis's, rebuilt
        around the re-hung crane when the move gives a hoist (the axis's plants are around
        the configured one)."""
        tolerance = axis.residual_tolerance if self.residual_tolerance is None else (
            self.residual_tolerance)
        section, at = self.uncertainty, "uncertainty"
        if section is None and self._hoisted() and axis.uncertainty_section is not None:
            section, at = axis.uncertainty_section, (
                "cable_length" if self.cable_length is not None else "payload_mass")
        if section is not None:
            crane = (axis.crane_params(self.cable_length, self.payload_mass)
                     if self.modes is None else None)
            return build_uncertainty(section, crane, self._design_modes(axis), tolerance,
                                     period, at), section
        if axis.uncertainty is not None:
            return replace(axis.uncertainty, tolerance=tolerance), axis.uncertainty_section
        return None, None

    def move(self, config: Config, key: str) -> Move:
        """The move, the axis's defaults filled in; ``key`` is its key path in the job."""
        axis = config.axes[self.axis]
        velocity_limit = self.velocity_limit
        if self.fuel is None and velocity_limit is None:
            velocity_limit = axis.v_max
        modes = self._design_modes(axis)
        return Move(
            axis=self.axis, profile=self.profile,
            accel=axis.a_max if self.accel is None else self.accel,
            modes=modes, distance=self.distance, target=self.target, fuel=self.fuel,
            velocity_limit=velocity_limit, policy=self.fuel_policy,
            robust_modes=() if self.robust is None else mode_values(self.robust), key=key,
            damping=damping_for(axis.damping, modes), cable_length=self.cable_length,
            payload_mass=self.payload_mass, uncertainty=self._uncertainty,
            uncertainty_section=self._uncertainty_section)


def damping_for(damping: tuple[float, ...], modes: tuple[float, ...]) -> tuple[float, ...]:
    """The damping ratios (the axis's) for a move's ``modes``: per mode where the count
    matches, their one value where they are all alike, else none (a job's own modes, in
    another count)."""
    if not damping or len(damping) == len(modes):
        return damping
    if len(set(damping)) == 1:
        return (damping[0],) * len(modes)
    return ()


def hoist_problem(axis: AxisConfig, cable_length: float | None,
                  payload_mass: float | None) -> tuple[str, str] | None:
    """(reason, key) when a cable length or payload lies outside the axis's hoist range."""
    hoist = axis.hoist
    if cable_length is not None:
        if hoist.min_length is not None and cable_length < hoist.min_length:
            return (f"{cable_length:g} m is shorter than the hoist's min_length "
                    f"({hoist.min_length:g} m, axes.{axis.name}.hoist)", "cable_length")
        if hoist.max_length is not None and cable_length > hoist.max_length:
            return (f"{cable_length:g} m is longer than the hoist's max_length "
                    f"({hoist.max_length:g} m, axes.{axis.name}.hoist)", "cable_length")
    if (payload_mass is not None and hoist.max_payload is not None
            and payload_mass > hoist.max_payload):
        return (f"{payload_mass:g} kg is more than the hoist's max_payload "
                f"({hoist.max_payload:g} kg, axes.{axis.name}.hoist)", "payload_mass")
    return None


#: The values of a moves group's ``coordinate`` key.
COORDINATES = ("line",)

#: The job's own ``name`` key, in both forms.
Name = Annotated[str | None, NOT_NULL, AfterValidator(_plain)]
NAME_HELP = "shown in logs and used in the daemon's file names"


class SingleMoveJob(MoveSection):
    """A job that moves one axis: the move's keys at the top level."""

    name: Name = setting(NAME_HELP, None, min_length=1, derived="the file's stem")


class MovesGroup(Section):
    """Several axes moved at once, on the same tick: one move per axis."""

    moves: Annotated[list[MoveSection], Field(min_length=1)] = setting(
        "the moves, each with the keys of a single move; distinct axes")
    coordinate: Annotated[str | None, NOT_NULL, OneOf(COORDINATES)] = setting(
        "`line`: every axis starts and arrives together, the load on the straight line from "
        "start to end, zero residual on each axis (the longest move sets the timing; the "
        "moves give one profile; docs/input-files.md); default: each axis as fast as it can",
        None)

    @model_validator(mode="after")
    def _distinct_axes(self) -> MovesGroup:
        seen: set[str] = set()
        for i, move in enumerate(self.moves):
            if move.axis in seen:
                raise problem(f"axis {move.axis!r} is moved twice", "moves", i, "axis")
            seen.add(move.axis)
        return self

    def group(self, config: Config, key: str) -> tuple[Move, ...]:
        """The moves, defaults filled in; ``key`` is the group's key path in the job."""
        return tuple(move.move(config, join(join(key, "moves"), i))
                     for i, move in enumerate(self.moves))


class NamedJob(Section):
    """The job's own ``name`` key (first in the tables of the forms that derive from it)."""

    name: Name = setting(NAME_HELP, None, min_length=1, derived="the file's stem")


class MovesJob(MovesGroup, NamedJob):
    """A job that moves several axes at once, on the same tick: one move per axis."""


class MoveStep(MoveSection):
    """A step that moves one axis: the keys of a single move."""

    def step(self, config: Config, key: str) -> Step:
        return Step(moves=(self.move(config, key),), key=key)


class MovesStep(MovesGroup):
    """A step that moves several axes at once: a ``moves`` group."""

    def step(self, config: Config, key: str) -> Step:
        return Step(moves=self.group(config, key), key=key, coordinate=self.coordinate)


class DwellStep(Section):
    """A step at rest: every axis of the job is held at zero velocity for ``dwell``."""

    dwell: float = setting("how long to wait at rest", unit="s", **DWELL.field())

    def step(self, config: Config, key: str) -> Step:
        return Step(dwell=self.dwell, key=key)


#: What tells the forms of a step apart: exactly one of these keys.
STEP_FORMS = {"axis": "move", "moves": "moves", "dwell": "dwell"}


def _step_form(value: Any) -> str | None:
    """The form of a step (by :data:`STEP_FORMS`; None: pydantic refuses it as no form)."""
    if not isinstance(value, Mapping):
        return None
    return next((form for key, form in STEP_FORMS.items() if key in value), None)


#: One step of a job of steps: a single move, a ``moves`` group or a ``dwell``.
StepSection = Annotated[
    Annotated[MoveStep, Tag("move")] | Annotated[MovesStep, Tag("moves")]
    | Annotated[DwellStep, Tag("dwell")],
    Discriminator(_step_form, custom_error_type=CHECK,
                  custom_error_message="give a move (axis: ...), a moves group (moves: "
                                       "[...]) or a dwell (dwell: S)"),
]


class StepsJob(NamedJob):
    """A job of steps: moves, groups and dwells one after the other, as one job (the axes
    carry their position and sway from step to step)."""

    steps: Annotated[list[StepSection], Field(min_length=1)] = setting(
        "the steps in order, each exactly one of: a single move's keys, a `moves` group, "
        "`dwell: S`")

    @model_validator(mode="before")
    @classmethod
    def _one_form_per_step(cls, value: Any) -> Any:
        """Refuse, in words and at its key, a step that holds steps or mixes the forms
        (pydantic would call the stray key unknown)."""
        steps = value.get("steps") if isinstance(value, Mapping) else None
        for i, step in enumerate(steps if isinstance(steps, list) else ()):
            if not isinstance(step, Mapping):
                continue
            if "steps" in step:
                raise problem("a step cannot hold steps (one level of steps only)",
                              "steps", i, "steps")
            forms = [key for key in STEP_FORMS if key in step]
            if len(forms) > 1:
                raise problem("a step is exactly one of a move (axis), a moves group or a "
                              f"dwell; this one mixes {' and '.join(forms)}", "steps", i,
                              forms[1])
        return value


def _job_form(value: Any) -> str:
    if isinstance(value, Mapping) and "steps" in value:
        return "steps"
    return "moves" if isinstance(value, Mapping) and "moves" in value else "move"


#: A job file: one move at the top level, a ``moves`` list, or a list of ``steps``.
JobFile = Annotated[Annotated[SingleMoveJob, Tag("move")] | Annotated[MovesJob, Tag("moves")]
                    | Annotated[StepsJob, Tag("steps")], Discriminator(_job_form)]
