"""Move jobs: what to move, how far, with which command, validated against the config.

A job moves one axis (its keys at the top level) or several at once (a ``moves`` list, all
streamed on the same tick); every key is listed in docs/reference/jobs.md, generated from the
schema below::

    name: trolley-4m              # optional; default: derived from the file's stem
    axis: trolley                 # an axis of the config
    distance: 4.0                 # m, relative; or `target: 4.0`, an absolute position
    profile: closed-form          # default; any name in cfstream.profiles.planner.PROFILES
    velocity_limit: 0.339         # m/s cap; or `fuel: 1.0` (s of on-time); default: v_max
    fuel_policy: budget           # optional: exact | budget (planner default otherwise)
    accel: 0.678                  # optional, m/s^2; default: the axis's a_max
    modes: [1.45, 2.61]           # optional override of the axis's modes (same forms)
    robust: [2.61]                # optional: design modes to make robust

    moves:                        # instead of the single-move keys above
      - {axis: trolley, distance: 2.0}
      - {axis: hoist, distance: -0.5}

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
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any

from pydantic import (
    AfterValidator,
    Discriminator,
    Field,
    Tag,
    ValidationInfo,
    field_validator,
    model_validator,
)

from cfstream.profiles.planner import POLICIES, PROFILES, MoveRequest
from cfstream.schema import (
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
from cfstream.streamer.config import MODES_HELP, Config, Modes, check_modes, mode_values
from cfstream.textfile import read_text
from cfstream.yamlfile import join, parse_yaml

DEFAULT_PROFILE = "closed-form"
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
                           robust_modes=self.robust_modes)


@dataclass(frozen=True)
class Job:
    """A validated job: a name and one move per axis (distinct axes)."""

    name: str
    moves: tuple[Move, ...]
    source: str = "<job>"

    def move_for(self, axis: str) -> Move:
        """The move of ``axis`` (KeyError when the job does not move it)."""
        for move in self.moves:
            if move.axis == axis:
                return move
        raise KeyError(axis)


def load_job(path: str | Path, config: Config) -> Job:
    """Read and validate a job file against ``config`` (size-limited, safe YAML)."""
    return parse_job_text(read_text(path, "job"), config, str(path))


def parse_job_text(text: str, config: Config, source: str) -> Job:
    """Validate job text (e.g. received by the daemon); ``source`` is quoted in errors."""
    return parse_job(parse_yaml(text, source), config, source)


def parse_job(mapping: Any, config: Config, source: str) -> Job:
    """Validate an already parsed job tree."""
    file: SingleMoveJob | MovesJob = validate(JobFile, mapping, source=source,
                                              context={"config": config})
    if isinstance(file, MovesJob):
        moves = tuple(move.move(config, join("moves", i)) for i, move in enumerate(file.moves))
    else:
        moves = (file.move(config, ""),)
    return Job(name=file.name or default_name(source), moves=moves, source=source)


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

    axis: Text = setting("the axis to move: a name under the config's axes")
    distance: Annotated[float | None, NOT_NULL, AfterValidator(_nonzero)] = setting(
        "how far to move, relative, either sign (or give target)", None, unit="m")
    target: Annotated[float | None, NOT_NULL] = setting(
        "where to move, absolute (or give distance)", None, unit="m")
    profile: Annotated[str, OneOf(PROFILES)] = setting("the command's shape", DEFAULT_PROFILE)
    fuel: Annotated[float | None, NOT_NULL] = setting(
        "the command's on-time (or give velocity_limit)", None, unit="s", gt=0)
    velocity_limit: Annotated[float | None, NOT_NULL] = setting(
        "the command's velocity cap (or give fuel)", None, unit="m/s", gt=0,
        derived="the axis's v_max, unless fuel is given")
    fuel_policy: Annotated[str | None, NOT_NULL, OneOf(POLICIES)] = setting(
        "how the fuel is spent: exactly, or within a budget", None, derived="the planner's")
    accel: Annotated[float | None, NOT_NULL] = setting(
        "the command's acceleration", None, unit="m/s^2", gt=0, derived="the axis's a_max")
    modes: Annotated[Modes | None, NOT_NULL] = setting(
        f"design modes: {MODES_HELP}", None, unit="rad/s", derived="the axis's modes")
    robust: Annotated[Modes | None, NOT_NULL] = setting(
        "design modes to make robust (same forms as modes)", None, unit="rad/s")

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
        return self

    def move(self, config: Config, key: str) -> Move:
        """The move, the axis's defaults filled in; ``key`` is its key path in the job."""
        axis = config.axes[self.axis]
        velocity_limit = self.velocity_limit
        if self.fuel is None and velocity_limit is None:
            velocity_limit = axis.v_max
        return Move(
            axis=self.axis, profile=self.profile,
            accel=axis.a_max if self.accel is None else self.accel,
            modes=axis.modes if self.modes is None else mode_values(self.modes),
            distance=self.distance, target=self.target, fuel=self.fuel,
            velocity_limit=velocity_limit, policy=self.fuel_policy,
            robust_modes=() if self.robust is None else mode_values(self.robust), key=key)


#: The job's own ``name`` key, in both forms.
Name = Annotated[str | None, NOT_NULL, AfterValidator(_plain)]
NAME_HELP = "shown in logs and used in the daemon's file names"


class SingleMoveJob(MoveSection):
    """A job that moves one axis: the move's keys at the top level."""

    name: Name = setting(NAME_HELP, None, min_length=1, derived="the file's stem")


class MovesJob(Section):
    """A job that moves several axes at once, on the same tick: one move per axis."""

    name: Name = setting(NAME_HELP, None, min_length=1, derived="the file's stem")
    moves: Annotated[list[MoveSection], Field(min_length=1)] = setting(
        "the moves, each with the keys of a single move; distinct axes")

    @model_validator(mode="after")
    def _distinct_axes(self) -> MovesJob:
        seen: set[str] = set()
        for i, move in enumerate(self.moves):
            if move.axis in seen:
                raise problem(f"axis {move.axis!r} is moved twice", "moves", i, "axis")
            seen.add(move.axis)
        return self


def _job_form(value: Any) -> str:
    return "moves" if isinstance(value, Mapping) and "moves" in value else "move"


#: A job file: one move at the top level, or a ``moves`` list.
JobFile = Annotated[Annotated[SingleMoveJob, Tag("move")] | Annotated[MovesJob, Tag("moves")],
                    Discriminator(_job_form)]
