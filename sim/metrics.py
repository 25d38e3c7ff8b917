"""Evaluation of a move, one function per measure; each works on a batch (arrays of shape
(B,)) from cfstream.sim.simulate's inputs and models.

- move_duration:         when the rigid coordinate comes to rest
- max_deflection:        largest |deflection| while moving (the transient)
- residual_vibration:    amplitude of the free oscillation left after the move, from the
                         modal state (cfstream.sim.modal.oscillation_amplitude), not from a window
- final_position_error:  rest position minus the target
- insensitivity_per_mode: 5 % insensitivity of each mode, from profiles' analytic V(w)
- normalized_residual:   V(w) measured by simulation (the cross-check of the analytic one)
- sampling_effect:       residual of sampled setpoints through the drive model vs the
                         continuous command
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from cfstream.errors import ModelError
from cfstream.profiles.onoff import OnOffCommand
from cfstream.profiles.residual import TOLERANCE, insensitivity
from cfstream.sim.drive_model import DriveModel
from cfstream.sim.modal import ModalModel
from cfstream.sim.simulate import (
    ModeArrays,
    PiecewiseInput,
    command_input,
    final_free_phasors,
    modal_states,
    model_rows,
    response_at,
    setpoint_input,
    stack_models,
)

#: A lagging drive never stops exactly; it has arrived when its remaining travel is below this.
SETTLE_DISTANCE = 1e-4  # m
#: Grid points per period of the fastest mode for max_deflection: the sampled maximum of a
#: sinusoid is within (pi / 200)^2 / 2 = 1.2e-4 (relative) of the true one.
POINTS_PER_PERIOD = 200
#: Batch rows evaluated at once by max_deflection (bounds memory; similar durations share a
#: grid, since the rows are taken in order of duration).
CHUNK_ROWS = 16
#: Sample times evaluated at once by max_deflection (bounds memory for long moves).
CHUNK_SAMPLES = 8192
#: At most this many sample times per move (a 40 km crane move has 1e7, about 5 s); beyond it
#: max_deflection refuses (a very fast mode, or a very long move) rather than run for hours.
MAX_SAMPLES = 20_000_000


def _modes(model: ModalModel | Sequence[ModalModel] | ModeArrays) -> ModeArrays:
    return model if isinstance(model, ModeArrays) else stack_models(model)


def move_duration(inputs: PiecewiseInput) -> np.ndarray:
    """Time (s) at which the rigid coordinate comes to rest: the start of the final rest
    segment; behind a lagging drive, when the exponential tail's remaining travel falls below
    SETTLE_DISTANCE."""
    end = inputs.end.copy()
    if inputs.lag > 0.0:
        travel = np.abs(inputs.velocity[:, -1]) * inputs.lag  # remaining travel at the tail start
        end = end + inputs.lag * np.log(np.maximum(travel / SETTLE_DISTANCE, 1.0))
    return end


def max_deflection(model: ModalModel | Sequence[ModalModel] | ModeArrays,
                   inputs: PiecewiseInput) -> np.ndarray:
    """Largest |deflection| (m) during the move, t in [0, move_duration], sampled at
    POINTS_PER_PERIOD points per period of the fastest mode and at every segment start (the
    maximum may sit at the end of the move). ModelError beyond MAX_SAMPLES samples."""
    modes = _modes(model)
    duration = move_duration(inputs)
    step = 2.0 * math.pi / float(modes.frequencies.max()) / POINTS_PER_PERIOD
    # Rows in order of duration, in chunks, each chunk sampled only up to its longest move,
    # CHUNK_SAMPLES times at a time (a long move has millions).
    order = np.argsort(duration, kind="stable")
    peaks = np.empty(len(duration))
    for first in range(0, len(order), CHUNK_ROWS):
        rows = order[first:first + CHUNK_ROWS]
        part_modes, part = model_rows(modes, rows), inputs.rows(rows)
        states = modal_states(part_modes, part)
        samples = math.ceil((float(duration[rows].max()) + step) / step)  # as np.arange
        if samples > MAX_SAMPLES:
            raise ModelError("modes", f"max deflection needs {POINTS_PER_PERIOD} samples per "
                                      f"period of the fastest mode "
                                      f"({float(modes.frequencies.max()):g} rad/s): "
                                      f"{samples:.3g} over {float(duration[rows].max()):.4g} s, "
                                      f"more than {MAX_SAMPLES:g}")
        # The switches too: the largest offset may be at the end, still rising.
        peak = np.max(np.abs(response_at(part_modes, part, states, part.starts).deflection),
                      axis=1)
        for k in range(0, samples, CHUNK_SAMPLES):
            t = step * np.arange(k, min(k + CHUNK_SAMPLES, samples))
            deflection = response_at(part_modes, part, states, t).deflection
            inside = t[None, :] <= duration[rows, None]
            peak = np.maximum(peak, np.max(np.where(inside, np.abs(deflection), 0.0), axis=1))
        peaks[rows] = peak
    return peaks


def residual_vibration(model: ModalModel | Sequence[ModalModel] | ModeArrays,
                       inputs: PiecewiseInput) -> np.ndarray:
    """Amplitude (m) of the deflection's free oscillation once the input has ended: the sum
    over modes of |deflection gain| * |modal amplitude| at the start of the final segment.
    Undamped, the deflection comes arbitrarily close to it and never exceeds it."""
    modes = _modes(model)
    phasors = np.abs(final_free_phasors(modes, inputs))
    amplitudes: np.ndarray = np.sum(np.abs(modes.deflection_gains) * phasors, axis=-1)
    return amplitudes


def final_position_error(inputs: PiecewiseInput, target: float | np.ndarray) -> np.ndarray:
    """Rest position of the rigid coordinate minus ``target`` (m). Behind a lagging drive the
    rest position includes the tail's remaining travel v * lag."""
    rest: NDArray[np.float64] = inputs.position[:, -1] + inputs.velocity[:, -1] * inputs.lag
    return rest - np.asarray(target, dtype=np.float64)


def insensitivity_per_mode(command: OnOffCommand, modes: Sequence[float],
                           level: float = TOLERANCE) -> tuple[float, ...]:
    """The ``level`` (5 %) insensitivity of each mode: the width, relative to w, of the band
    around w where V <= level (cfstream.profiles.residual.insensitivity)."""
    return tuple(insensitivity(command, float(w), level) for w in modes)


def normalized_residual(command: OnOffCommand, w: float | Sequence[float]) -> np.ndarray:
    """V(w) by simulation: the residual amplitude of a unit-gain mode at w, driven by the
    command, divided by a step's (alpha / w^2). Cross-checks cfstream.profiles.residual.residual."""
    ws = np.atleast_1d(np.asarray(w, dtype=np.float64))
    probe = ModalModel(tuple(ws), 0.0, tuple(np.ones_like(ws)), tuple(np.ones_like(ws)))
    phasors: NDArray[np.float64] = np.abs(final_free_phasors(stack_models(probe),
                                                             command_input(command)))[0]
    return phasors * ws * ws / command.alpha


@dataclass(frozen=True)
class Evaluation:
    """The four measures of DESIGN.md's simulate contract, per batch row."""

    duration: np.ndarray
    max_deflection: np.ndarray
    residual_vibration: np.ndarray
    final_position_error: np.ndarray


def evaluate(model: ModalModel | Sequence[ModalModel] | ModeArrays, inputs: PiecewiseInput,
             target: float | np.ndarray) -> Evaluation:
    """All four measures of a (batch of) move(s) towards ``target``."""
    modes = _modes(model)
    return Evaluation(move_duration(inputs), max_deflection(modes, inputs),
                      residual_vibration(modes, inputs), final_position_error(inputs, target))


#: A sampler: (command, period, rule) -> setpoints v_k held for ``period`` from t_k = k period
#: (the streamer's is profiles.sampler.setpoints; sim cannot import it, so it is passed in).
Sampler = Callable[[OnOffCommand, float, str], np.ndarray]


@dataclass(frozen=True)
class SamplingEffect:
    """Residual vibration (m) of the command applied continuously, and of its setpoints
    sampled by each rule through the drive model; with their final position errors (m)."""

    continuous: float
    sampled: dict[str, float]
    position_error: dict[str, float]


def sampling_effect(model: ModalModel, drive: DriveModel, command: OnOffCommand,
                    period: float, sampler: Sampler, rules: Sequence[str]) -> SamplingEffect:
    """What sampling at ``period`` costs: the residual of the continuous command against the
    residual of the setpoints held for ``period`` through ``drive``, per sampling rule.

    Measured for the paper's crane (modes 1.4515, 2.6065 rad/s), 4 m at 0.339 m/s and
    0.678 m/s^2 (U = 1 s), Ts = 35 ms, ideal drive at 0.678 m/s^2 (hook residual sway;
    final position error), with cfstream.profiles.sampler.setpoints:

        rule        closed-form               bang-coast-bang
        continuous  1.3e-13 mm,  0            275.17 mm,  0
        start       0.179 mm,   -0.041 mm     275.21 mm, -0.091 mm
        end         0.179 mm,   -0.041 mm     275.21 mm, -0.091 mm
        mean        0.0065 mm,  -0.0004 mm    275.06 mm, +0.006 mm

    ``end`` is ``start`` one period later (same residual). With a 0.2 s loop lag: CF 0.148 mm
    (start) vs 0.0019 mm (mean); with the drive's limit at 1.0 m/s^2: 0.169 vs 0.0046 mm.
    The interval mean wins by 25-80x for the closed form; for BCB sampling hardly matters.
    """
    continuous = float(residual_vibration(model, command_input(command))[0])
    inputs = setpoint_input([sampler(command, period, r) for r in rules], period, drive)
    residuals = residual_vibration(model, inputs)
    errors = final_position_error(inputs, command.distance)
    return SamplingEffect(continuous, dict(zip(rules, map(float, residuals), strict=True)),
                          dict(zip(rules, map(float, errors), strict=True)))
