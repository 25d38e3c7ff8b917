"""Argument checks shared by the command builders: one place that words the errors."""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence

from profiles.errors import PlanError


def positive(name: str, value: float) -> float:
    """Return ``value`` as float if finite and > 0, else raise PlanError naming ``name``."""
    value = float(value)
    if not math.isfinite(value) or value <= 0.0:
        raise PlanError(name, f"must be a positive finite number, got {value!r}")
    return value


def nonzero(name: str, value: float) -> float:
    """Return ``value`` as float if finite and non-zero (a move distance, either sign)."""
    value = float(value)
    if not math.isfinite(value) or value == 0.0:
        raise PlanError(name, f"must be a finite non-zero number, got {value!r}")
    return value


def sorted_modes(modes: Sequence[float], name: str = "modes") -> tuple[float, ...]:
    """Positive, distinct mode frequencies (rad/s), sorted ascending."""
    if len(modes) == 0:
        raise PlanError(name, "at least one mode is needed")
    values = sorted(positive(name, w) for w in modes)
    for low, high in itertools.pairwise(values):
        if math.isclose(low, high, rel_tol=1e-9):
            raise PlanError(name, f"modes must be distinct, got {low:g} twice")
    return tuple(values)
