"""The ``uncertainty:`` key of an axis or a job: what the crane may really be.

Either ranges of the crane's parameters (``cable_length: [lo, hi]``, ``payload_mass: [lo,
hi]``, any key of the crane section), for an axis whose modes come from ``{crane: ...}``, or
``modes_percent: P``: every design mode off by up to P % (independently). The plants are made
by the crane's model function (cfstream.sim.uncertainty), never by a copy of its formulas.

The worst residual sway allowed over the uncertainty is the axis's ``residual_tolerance`` (a
job may give its own): the sway a move may end with, now on every plant of the uncertainty and
not only the nominal one. ``profile: auto`` and ``robust`` plan to it; every profile reports
its worst case (``plan --json``: ``worst_residual``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Annotated

import numpy as np
from pydantic import Field, model_validator

from cfstream.bounds import LENGTH, MASS
from cfstream.errors import ModelError
from cfstream.profiles.uncertainty import DESIGN_POINTS, Plants, Uncertainty, percent_grid
from cfstream.schema import NOT_NULL, Section, problem, setting
from cfstream.sim.crane import CraneParams, crane_linear_model, crane_linear_plants
from cfstream.sim.uncertainty import box_uncertainty

#: A range [lo, hi] of a crane parameter, each end within the parameter's sane range
#: (cfstream.bounds; not 0: a box must not straddle the single pendulum).
LengthRange = Annotated[list[Annotated[float, Field(**LENGTH.field())]],
                        Field(min_length=2, max_length=2)]
MassRange = Annotated[list[Annotated[float, Field(**MASS.field())]],
                      Field(min_length=2, max_length=2)]


class UncertaintySection(Section):
    """What the crane may really be: ranges of its parameters, or a percentage of the modes."""

    cable_length: Annotated[LengthRange | None, NOT_NULL] = setting(
        "range [lo, hi] of the trolley-to-hook cable", None, unit="m")
    rigging_length: Annotated[LengthRange | None, NOT_NULL] = setting(
        "range [lo, hi] of the hook-to-payload rigging", None, unit="m")
    hook_mass: Annotated[MassRange | None, NOT_NULL] = setting(
        "range [lo, hi] of the hook mass", None, unit="kg")
    payload_mass: Annotated[MassRange | None, NOT_NULL] = setting(
        "range [lo, hi] of the payload mass", None, unit="kg")
    modes_percent: Annotated[float | None, NOT_NULL] = setting(
        "every design mode off by up to this much (instead of ranges)", None, unit="%",
        gt=0, lt=100)

    @model_validator(mode="after")
    def _one_form(self) -> UncertaintySection:
        ranges = self.ranges()
        if self.modes_percent is not None and ranges:
            raise problem("give ranges of the crane or modes_percent, not both", "modes_percent")
        if self.modes_percent is None and not ranges:
            raise problem("give at least one range of the crane, or modes_percent")
        for name, (lo, hi) in ranges.items():
            if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 < lo < hi):
                raise problem(f"must be [lo, hi] with 0 < lo < hi, got [{lo:g}, {hi:g}]", name)
        return self

    def ranges(self) -> dict[str, tuple[float, float]]:
        """The ranges given, by parameter name."""
        return {name: (float(r[0]), float(r[1])) for name in
                ("cable_length", "rigging_length", "hook_mass", "payload_mass")
                if (r := getattr(self, name)) is not None}


def build_uncertainty(section: UncertaintySection, crane: CraneParams | None,
                      modes: Sequence[float], tolerance: float, period: float,
                      *at: str | int) -> Uncertainty:
    """The plants of ``section`` around ``crane`` (the axis's, None when its modes are given
    as numbers) with ``tolerance`` (m). Refused at the key path ``at``: crane ranges without
    a crane, a non-physical range, a plant with a mode at or above Nyquist (pi / ``period``)."""
    if section.modes_percent is not None:
        # The crane's sway gains when its modes are the design modes; else each mode's own
        # amplitude (gain 1 m per unit: the residual of a unit-gain mode).
        gains = crane_linear_model(crane).deflection_gains if crane is not None else ()
        if len(gains) != len(modes):
            gains = (1.0,) * len(modes)
        result = Uncertainty(percent_grid(tuple(modes), tuple(gains), section.modes_percent),
                             _nominal(modes, gains), tolerance,
                             f"modes +-{section.modes_percent:g} %")
    else:
        if crane is None:
            raise problem("ranges of the crane need the axis's modes given as {crane: ...}",
                          *at)
        try:
            result = box_uncertainty(crane, section.ranges(), crane_linear_model, tolerance,
                                     crane_linear_plants)
        except ModelError as exc:
            raise problem(str(exc), *at) from None
    top = float(result.grid(DESIGN_POINTS)[0].max())
    if top >= math.pi / period:
        raise problem(f"includes a mode of {top:.6g} rad/s, not below the Nyquist frequency "
                      f"pi/period = {math.pi / period:.6g} rad/s", *at)
    return result


def _nominal(modes: Sequence[float], gains: Sequence[float]) -> Plants:
    return np.asarray([modes], dtype=float), np.asarray([gains], dtype=float)
