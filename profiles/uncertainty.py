"""What a plan is robust to: a set of possible plants and the residual sway allowed over them.

A plant here is its modes w_k (rad/s, unit input gain: eta_k'' + w_k^2 eta_k = a) and the sway
each contributes per unit modal amplitude, g_k (m; the hook's offset for a crane). A command
whose acceleration steps leave the normalized residual V(w) (cfstream.profiles.residual) leaves
mode k oscillating with amplitude alpha V(w_k) / w_k^2, so the sway's amplitude is at most

    R = sum_k |g_k| alpha V(w_k) / w_k^2   (m)

and, the modes being incommensurate, comes arbitrarily close to it: cfstream.sim.metrics'
``residual_vibration`` (undamped). ``worst_residual`` is R's largest value over the plants.

The plants come from a ``grid`` function of the number of points per uncertain parameter, so a
design can use a coarse grid and its check a finer one (the box's corners are always on it).
Where the plants come from (a crane's geometry, a percentage of the modes) is decided above
this layer (cfstream.sim.uncertainty), keyed on the plant model function.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from cfstream.profiles.onoff import OnOffCommand
from cfstream.profiles.residual import residual_many

#: Grid points per uncertain parameter a design is made on, the (finer) check's of every
#: plan (``worst_residual``), and the finer still a design is checked and exchanged on (so
#: that the plan's check and a finer one find it within the tolerance, not only its own
#: grid: the worst residual rises a little between grid points, about 1 % from 25 to 161
#: points on the issue's box). Each grid holds the coarser ones' points.
DESIGN_POINTS = 9
CHECK_POINTS = 25
EXCHANGE_POINTS = 49

#: (w, g): arrays (plants x modes) of mode frequencies (rad/s) and sway gains (m).
Plants = tuple[np.ndarray, np.ndarray]


@dataclass(frozen=True)
class Uncertainty:
    """The plants a move must suit and the worst residual sway ``tolerance`` (m) allowed.

    ``grid(points)`` gives the plants on a grid of ``points`` per parameter; ``nominal`` is
    the plant the modes describe (one row); ``label`` says what varies, for messages.
    """

    grid: Callable[[int], Plants] = field(compare=False)
    nominal: Plants = field(compare=False)
    tolerance: float | None
    label: str


def sway_residuals(command: OnOffCommand, plants: Plants,
                   spread: np.ndarray | None = None) -> np.ndarray:
    """R (m) of ``command`` on each plant (module docstring); with ``spread`` (rad/s, per
    plant and mode: :func:`grid_spread`), the largest over the plants around each, the
    move's coast factor taken at its worst within the spread (residual.residual_many)."""
    w, g = plants
    v = residual_many(command, w.ravel(),
                      None if spread is None else spread.ravel()).reshape(w.shape)
    sway: np.ndarray = np.sum(np.abs(g) * command.alpha * v / (w * w), axis=-1)
    return sway


def grid_spread(w: np.ndarray, points: int) -> np.ndarray:
    """Half the largest difference of each plant's modes (plants x modes, a grid of
    ``points`` per parameter in itertools.product order, as every ``grid`` gives) from its
    neighbours' on the grid: the frequencies a grid point stands for, up to half way to the
    next point on every side."""
    plants, modes = w.shape
    dimensions = (round(math.log(plants) / math.log(points)) if points > 1 and plants > 1
                  else 0)
    if points ** dimensions != plants or dimensions == 0:
        return np.zeros_like(w)
    mesh = w.reshape((points,) * dimensions + (modes,))
    spread = np.zeros_like(mesh)
    for axis in range(dimensions):
        step = np.abs(np.diff(mesh, axis=axis))
        before = [(0, 0)] * mesh.ndim
        after = [(0, 0)] * mesh.ndim
        before[axis], after[axis] = (1, 0), (0, 1)
        spread = np.maximum(spread, np.maximum(np.pad(step, before), np.pad(step, after)))
    half: np.ndarray = 0.5 * spread.reshape(w.shape)
    return half


def worst_residual(command: OnOffCommand, uncertainty: Uncertainty,
                   points: int = CHECK_POINTS) -> float:
    """The largest R (m) over ``uncertainty``'s plants, on a grid of ``points``, each grid
    point standing for the plants around it (:func:`grid_spread`): a long move's residual
    swings between the points, its largest is taken."""
    plants = uncertainty.grid(points)
    return float(np.max(sway_residuals(command, plants, grid_spread(plants[0], points))))


def nominal_residual(command: OnOffCommand, uncertainty: Uncertainty) -> float:
    """R (m) on the nominal plant."""
    return float(sway_residuals(command, uncertainty.nominal)[0])


def percent_grid(modes: tuple[float, ...], gains: tuple[float, ...],
                 percent: float) -> Callable[[int], Plants]:
    """Plants whose modes are each off by up to ``percent`` % (independently; the gains as
    given): the ``modes_percent`` uncertainty."""
    base_w, base_g = np.asarray(modes, dtype=float), np.asarray(gains, dtype=float)

    def grid(points: int) -> Plants:
        errors = np.linspace(-percent / 100.0, percent / 100.0, points)
        mesh = np.stack(np.meshgrid(*[errors] * len(modes), indexing="ij"), axis=-1)
        factors = mesh.reshape(-1, len(modes)) + 1.0
        return base_w * factors, np.broadcast_to(base_g, factors.shape).copy()

    return grid
