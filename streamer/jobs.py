"""Move jobs: what to move, how far, with which command, validated against the config.

A job moves one axis (its keys at the top level) or several at once (a ``moves`` list, all
streamed on the same tick)::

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

Validation is complete at load time (unknown keys, key paths as ``moves[1].distance``); limits
are not checked here but by the watchdog against the sampled setpoints (plan-time refusal).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cfstream.profiles.planner import POLICIES, PROFILES, MoveRequest
from cfstream.streamer.config import Config, parse_modes

from cfstream.schema import Section
from cfstream.textfile import read_text
from cfstream.yamlfile import join, parse_yaml

DEFAULT_PROFILE = "closed-form"
#: A job name is shown in logs and used by the daemon in file names: keep it plain.
NAME_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,63}")
#: Runs of characters that may not appear in a name (or in a spool file name).
NOT_IN_NAME = re.compile(r"[^A-Za-z0-9._-]+")
#: The keys of one move (at the top level of a single-axis job, or in each ``moves`` item).
MOVE_KEYS = ("axis", "distance", "target", "profile", "fuel", "velocity_limit", "fuel_policy",
             "accel", "modes", "robust")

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
        return self.distance if self.distance is not None else float(self.target) - start

    def target_from(self, start: float) -> float:
        """Where the axis is to end from ``start`` (m): the target as given (not the start
        plus a planned distance, whose rounding would report a target of 0 as -2e-16)."""
        return float(self.target) if self.target is not None else start + self.distance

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
    top = Section(mapping, "", source)
    top.only("name", *(("moves",) if top.has("moves") else MOVE_KEYS))
    name = top.text("name", default_name(source))
    if not NAME_PATTERN.fullmatch(name):
        raise top.error("name", "must be 1-64 letters, digits, '.', '_' or '-', "
                                "starting with a letter or digit")
    if top.has("moves"):
        raw_moves = top.items_list("moves")
        moves = [_move(Section(raw, join("moves", i), source), config)
                 for i, raw in enumerate(raw_moves)]
    else:
        moves = [_move(top, config)]
    seen: set[str] = set()
    for move in moves:
        if move.axis in seen:
            raise top.error(join(move.key, "axis") if move.key else "axis",
                            f"axis {move.axis!r} is moved twice")
        seen.add(move.axis)
    top.done()
    return Job(name=name, moves=tuple(moves), source=source)


def default_name(source: str) -> str:
    """The name of a job without ``name:``: its file's stem made into a valid name."""
    stem = Path(source).stem if source and not source.startswith("<") else ""
    return NOT_IN_NAME.sub("-", stem).lstrip("._-")[:64] or "job"


def _move(section: Section, config: Config) -> Move:
    if section.path:
        section.only(*MOVE_KEYS)
    axis_name = section.text("axis")
    if axis_name not in config.axes:
        raise section.error("axis", f"unknown axis {axis_name!r}; configured: "
                                    f"{', '.join(config.axes)}")
    axis = config.axes[axis_name]
    exactly_one(section, "distance", "target")
    at_most_one(section, "fuel", "velocity_limit")
    fuel = section.number("fuel", None, above=0.0)
    velocity_limit = section.number("velocity_limit", None, above=0.0)
    if fuel is None and velocity_limit is None:
        velocity_limit = axis.v_max
    modes = axis.modes
    if section.has("modes"):
        modes = parse_modes(section.raw("modes"), join(section.path, "modes"), section.source,
                            config.period)
    robust = ()
    if section.has("robust"):
        robust = parse_modes(section.raw("robust"), join(section.path, "robust"),
                             section.source, config.period)
    move = Move(
        axis=axis_name,
        profile=section.text("profile", DEFAULT_PROFILE, choices=tuple(PROFILES)),
        accel=section.number("accel", axis.a_max, above=0.0),
        modes=modes,
        distance=section.number("distance", None, nonzero=True),
        target=section.number("target", None),
        fuel=fuel,
        velocity_limit=velocity_limit,
        policy=section.text("fuel_policy", None, choices=POLICIES),
        robust_modes=robust,
        key=section.path,
    )
    if section.path:  # a list item; the top-level form is checked with the job's own keys
        section.done()
    return move


def exactly_one(section: Section, *names: str) -> None:
    """Require exactly one of ``names`` in ``section``."""
    given = [name for name in names if section.has(name)]
    if len(given) != 1:
        raise section.error(given[1] if given else names[0],
                            f"give exactly one of {', '.join(names)}")


def at_most_one(section: Section, *names: str) -> None:
    """Allow at most one of ``names`` in ``section``."""
    given = [name for name in names if section.has(name)]
    if len(given) > 1:
        raise section.error(given[1], f"give at most one of {', '.join(names)}")
