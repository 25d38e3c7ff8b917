"""Uncertainty boxes of a plant's physical parameters, as the plants a plan must suit.

A box gives ranges ``{name: (lo, hi)}`` of fields of a parameter dataclass (CraneParams'
``cable_length``, ``payload_mass``, ...). Every grid point is passed through the plant's model
function (``crane_linear_model`` for the crane; any function from the parameters to a
ModalModel), so the modes and the sway gains are the model's own, not a copy of its formulas:
a model added later (a single pendulum, say) works unchanged.
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import math
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from cfstream.errors import ModelError
from cfstream.profiles.uncertainty import Plants, Uncertainty
from cfstream.sim.modal import ModalModel


def check_box(params: Any, box: Mapping[str, tuple[float, float]]) -> None:
    """Refuse (ModelError naming the key) a range that is empty, reversed, not finite or not
    a field of ``params``; non-physical values are refused by the parameters' own checks."""
    if not box:
        raise ModelError("uncertainty", "give at least one range")
    fields = {f.name for f in dataclasses.fields(params)}
    for name, (lo, hi) in box.items():
        if name not in fields:
            raise ModelError(f"uncertainty.{name}", f"not a parameter of the model; known: "
                                                    f"{', '.join(sorted(fields))}")
        if not (math.isfinite(lo) and math.isfinite(hi)):
            raise ModelError(f"uncertainty.{name}", f"must be finite, got [{lo!r}, {hi!r}]")
        if not lo < hi:
            raise ModelError(f"uncertainty.{name}", f"must be [lo, hi] with lo < hi, got "
                                                    f"[{lo!r}, {hi!r}]")
        for value in (lo, hi):
            try:
                dataclasses.replace(params, **{name: value})
            except ModelError as exc:
                raise ModelError(f"uncertainty.{name}", str(exc)) from None


def _plants(models: list[ModalModel]) -> Plants:
    w = np.array([m.frequencies for m in models], dtype=float)
    g = np.array([m.deflection_gains for m in models], dtype=float)
    return w, g


#: The plants of a grid: ``params`` with each field of the mapping set to its array's values.
Batch = Callable[[Any, Mapping[str, np.ndarray]], "Plants | None"]


def box_uncertainty(params: Any, box: Mapping[str, tuple[float, float]],
                    model: Callable[[Any], ModalModel], tolerance: float | None,
                    batch: Batch | None = None) -> Uncertainty:
    """The plants of ``box`` around ``params`` (nominal) through ``model``; a grid through
    ``batch`` where given (the same model's modes and gains for a whole grid at once, as
    ``crane_linear_plants`` is ``crane_linear_model``'s; it may decline with None)."""
    check_box(params, box)
    names = tuple(box)

    @functools.lru_cache(maxsize=4)  # a design and its check ask for the same grids again
    def grid(points: int) -> Plants:
        axes = [np.linspace(*box[n], points) for n in names]
        if batch is not None:
            mesh = np.meshgrid(*axes, indexing="ij")  # the order of itertools.product
            plants = batch(params, {n: m.ravel() for n, m in zip(names, mesh, strict=True)})
            if plants is not None:
                return plants
        return _plants([model(dataclasses.replace(params, **dict(zip(names, map(float, p),
                                                                     strict=True))))
                        for p in itertools.product(*axes)])

    label = " x ".join(f"{n} {box[n][0]:g}-{box[n][1]:g}" for n in names)
    return Uncertainty(grid, _plants([model(params)]), tolerance, label)
