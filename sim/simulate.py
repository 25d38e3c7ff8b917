"""Exact simulation of a modal model under piecewise inputs, batched.

An input is a sequence of segments starting at ``starts``; segment i applies
a(tau) = accel[i] + decay_accel[i] * exp(-tau / lag) from starts[i] until the next start, and
the last segment runs forever (an on-off command's final level 0; a drive settled, or in its
exponential tail). The modal state is carried exactly from segment start to segment start
(sim.modal), then any query time is reached from the start of its own segment, so switches that
fall between samples are exact and nothing is integrated numerically.

Every array has a leading batch axis B: many commands (a distance sweep) or many parameter
sets (a model batch from ``stack_models``) in one vectorized pass.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from cfstream.errors import ModelError
from cfstream.profiles.onoff import OnOffCommand
from cfstream.sim.drive_model import DriveLoop, DriveModel, Segment, rigid_motion
from cfstream.sim.modal import ModalModel, advance_mode, free_phasor


@dataclass(frozen=True)
class PiecewiseInput:
    """Segments of rigid-coordinate acceleration, batch-first arrays of shape (B, n).

    ``position`` and ``velocity`` are the rigid coordinate's values at each start;
    ``lag`` is the drive's time constant of the exponential segments (0: none).
    """

    starts: np.ndarray
    accel: np.ndarray
    decay_accel: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    lag: float = 0.0

    @property
    def end(self) -> np.ndarray:
        """Start of the last (open-ended) segment, per batch row (s): the input's end."""
        return self.starts[:, -1]

    @property
    def decay_rate(self) -> float:
        return 1.0 / self.lag if self.lag > 0.0 else 0.0

    def rows(self, index: slice | np.ndarray) -> PiecewiseInput:
        """The batch rows ``index`` (to process a large batch in chunks)."""
        return PiecewiseInput(self.starts[index], self.accel[index], self.decay_accel[index],
                              self.position[index], self.velocity[index], self.lag)


@dataclass(frozen=True)
class ModeArrays:
    """A ModalModel, or a stack of them of one damping ratio, as arrays of shape (Bm, J)."""

    frequencies: np.ndarray
    poles: np.ndarray
    damping_ratio: float
    deflection_gains: np.ndarray
    observed_gains: np.ndarray


def stack_models(models: ModalModel | Sequence[ModalModel]) -> ModeArrays:
    """One model (Bm = 1) or several of the same size and damping (Bm = len)."""
    models = [models] if isinstance(models, ModalModel) else list(models)
    zetas = {m.damping_ratio for m in models}
    if len(zetas) != 1 or len({len(m.frequencies) for m in models}) != 1:
        raise ModelError("models", "a batch needs one damping ratio and one number of modes")
    return ModeArrays(np.array([m.frequencies for m in models], dtype=float),
                      np.array([m.poles for m in models], dtype=complex), zetas.pop(),
                      np.array([m.deflection_gains for m in models], dtype=float),
                      np.array([m.observed_gains for m in models], dtype=float))


def model_rows(modes: ModeArrays, index: slice | np.ndarray) -> ModeArrays:
    """The models of batch rows ``index`` (all of them when the batch shares one model)."""
    if modes.frequencies.shape[0] == 1:
        return modes
    return ModeArrays(modes.frequencies[index], modes.poles[index], modes.damping_ratio,
                      modes.deflection_gains[index], modes.observed_gains[index])


@dataclass(frozen=True)
class Response:
    """Sampled response, arrays of shape (B, T): rigid coordinate (trolley or centre of mass)
    position, velocity and acceleration, the deflection, and the observed body's position."""

    t: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    deflection: np.ndarray
    observed: np.ndarray


# -- inputs ------------------------------------------------------------------------------------


def command_input(commands: OnOffCommand | Sequence[OnOffCommand]) -> PiecewiseInput:
    """The acceleration of on-off commands, applied directly (a continuous-time actuator).

    Commands with fewer switches are padded with zero-length rest segments at their end.
    """
    commands = [commands] if isinstance(commands, OnOffCommand) else list(commands)
    n = max(len(c.switch_times) for c in commands)
    starts = np.empty((len(commands), n))
    accel = np.zeros((len(commands), n))
    for row, c in enumerate(commands):
        k = len(c.switch_times)
        starts[row, :k], starts[row, k:] = c.switch_times, c.switch_times[-1]
        accel[row, :k] = c.alpha * np.asarray(c.levels, dtype=float)
    position = np.array([c.position(s) for c, s in zip(commands, starts, strict=True)])
    velocity = np.array([c.velocity(s) for c, s in zip(commands, starts, strict=True)])
    return PiecewiseInput(starts, accel, np.zeros_like(accel), position, velocity)


def setpoint_input(setpoints: np.ndarray | Sequence[np.ndarray], period: float,
                   drive: DriveModel) -> PiecewiseInput:
    """Velocity setpoints v_k (k = 0..K), each held for ``period`` s from t_k = k period,
    through the drive model; after the last the drive keeps following it until it settles.

    ``setpoints`` is one sequence or a list of them (rows of a batch, lengths may differ).
    """
    rows = [np.asarray(setpoints, dtype=float)] if np.ndim(setpoints[0]) == 0 \
        else [np.asarray(s, dtype=float) for s in setpoints]
    tracks = [_drive_segments(row, period, drive) for row in rows]
    n = max(len(track) for track in tracks)
    # Pad by repeating the last (open-ended) segment: zero-length copies change nothing.
    arrays = np.array([track + [track[-1]] * (n - len(track)) for track in tracks])
    starts, accel, decay_accel, position, velocity = np.moveaxis(arrays, -1, 0)
    return PiecewiseInput(starts, accel, decay_accel, position, velocity, lag=drive.lag)


def _drive_segments(setpoints: np.ndarray, period: float,
                    drive: DriveModel) -> list[tuple[float, float, float, float, float]]:
    """(start, accel, decay_accel, position, velocity) of each drive segment; the last is
    open-ended (at rest, or in the loop's exponential tail)."""
    loop = DriveLoop(drive)
    rows: list[tuple[float, float, float, float, float]] = []

    def keep(segments: list[Segment]) -> None:
        # A rest segment right after another is its continuation: keep only the first, so
        # the last segment starts when the trolley stopped (and a long coast costs nothing).
        for s in segments:
            if s.accel != 0.0 or s.decay_accel != 0.0 or not rows or rows[-1][1:3] != (0.0, 0.0):
                rows.append((s.start, s.accel, s.decay_accel, s.position, s.velocity))

    for v_k in setpoints:
        keep(loop.advance(float(v_k), period))
    # Keep the last setpoint until the loop has settled (every delayed setpoint arrived, out
    # of saturation), then once more so that the last segment is the open-ended one.
    settled = False
    while not settled:
        settled = loop.settled
        keep(loop.advance(float(setpoints[-1]), period))
    return rows


# -- simulation --------------------------------------------------------------------------------


def modal_states(modes: ModeArrays,
                 inputs: PiecewiseInput) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(eta, eta') at every segment start, shape (B, n, J), starting from rest."""
    b, n = inputs.starts.shape
    j = modes.frequencies.shape[1]
    batch = max(b, modes.frequencies.shape[0])
    eta, deta = np.zeros((batch, n, j)), np.zeros((batch, n, j))
    rate = inputs.decay_rate
    for i in range(n - 1):
        h = (inputs.starts[:, i + 1] - inputs.starts[:, i])[:, None]
        eta[:, i + 1], deta[:, i + 1] = advance_mode(
            eta[:, i], deta[:, i], h, inputs.accel[:, i, None], inputs.decay_accel[:, i, None],
            rate, modes.frequencies, modes.damping_ratio, modes.poles, np.exp)
    return eta, deta


def simulate(model: ModalModel | ModeArrays, inputs: PiecewiseInput,
             t: np.ndarray) -> Response:
    """The exact response at times ``t`` (s; shape (T,) shared, or (B, T)); t < 0 is rest."""
    modes = model if isinstance(model, ModeArrays) else stack_models(model)
    return response_at(modes, inputs, modal_states(modes, inputs), t)


def response_at(modes: ModeArrays, inputs: PiecewiseInput,
                states: tuple[np.ndarray, np.ndarray], t: np.ndarray) -> Response:
    """:func:`simulate` from the modal ``states`` at the segment starts (:func:`modal_states`):
    to sample one input at many times in chunks without propagating it again."""
    eta_s, deta_s = states
    batch = eta_s.shape[0]
    t = np.broadcast_to(np.asarray(t, dtype=float), (batch, np.shape(t)[-1]))
    starts = np.broadcast_to(inputs.starts, (batch, inputs.starts.shape[1]))
    tc = np.maximum(t, 0.0)
    # The segment of each time: the last start at or before it (starts ascend in each row).
    idx = np.maximum(np.stack([np.searchsorted(row_starts, row_t, side="right")
                               for row_starts, row_t in zip(starts, tc, strict=True)]) - 1, 0)

    def pick(a: np.ndarray) -> np.ndarray:
        return np.take_along_axis(np.broadcast_to(a, starts.shape), idx, axis=1)

    tau = tc - pick(starts)
    accel, decay = pick(inputs.accel), pick(inputs.decay_accel)
    eta, _ = advance_mode(
        np.take_along_axis(eta_s, idx[..., None], axis=1),
        np.take_along_axis(deta_s, idx[..., None], axis=1),
        tau[..., None], accel[..., None], decay[..., None], inputs.decay_rate,
        modes.frequencies[:, None, :], modes.damping_ratio, modes.poles[:, None, :], np.exp)
    x, v = rigid_motion(pick(inputs.position), pick(inputs.velocity), tau, accel, decay,
                        inputs.lag, np.expm1)
    a = accel + (decay * np.exp(-tau / inputs.lag) if inputs.lag > 0.0 else 0.0)
    deflection = eta @ modes.deflection_gains.T if modes.deflection_gains.shape[0] == 1 \
        else np.einsum("btj,bj->bt", eta, modes.deflection_gains)
    observed = eta @ modes.observed_gains.T if modes.observed_gains.shape[0] == 1 \
        else np.einsum("btj,bj->bt", eta, modes.observed_gains)
    return Response(t, x, v, np.where(t < 0.0, 0.0, a), deflection.reshape(x.shape),
                    x + observed.reshape(x.shape))


def final_free_phasors(modes: ModeArrays, inputs: PiecewiseInput) -> np.ndarray:
    """Complex amplitudes c_j (B, J) of each mode's free oscillation in the last, open-ended
    segment, measured about that segment's particular solution (which is 0, or decays with
    the drive's exponential tail), at the segment's start."""
    eta_s, deta_s = modal_states(modes, inputs)
    eta, deta = eta_s[:, -1], deta_s[:, -1]
    accel, decay = inputs.accel[:, -1, None], inputs.decay_accel[:, -1, None]
    w, zeta, rate = modes.frequencies, modes.damping_ratio, inputs.decay_rate
    if np.any(accel != 0.0):
        raise ModelError("input", "the input does not end at rest (final acceleration != 0)")
    if rate:
        decay_amp = decay / (rate * rate - 2.0 * zeta * w * rate + w * w)
        eta, deta = eta - decay_amp, deta + rate * decay_amp
    return free_phasor(eta, deta, w, zeta, modes.poles.imag)
