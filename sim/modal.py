"""Linear flexible plants in modal form, propagated exactly over piecewise inputs.

Every plant here is a rigid coordinate x (the trolley; the three-mass chain's centre of mass)
driven by an acceleration a(t), plus decoupled modes scaled to unit input gain,

    eta_j'' + 2 zeta w_j eta_j' + w_j^2 eta_j = a(t),

so a unit acceleration step leaves mode j oscillating with amplitude 1 / w_j^2: the
normalization of cfstream.profiles.residual's V(w). Outputs are linear in the modal coordinates.

Over a segment where a(tau) = a_c + a_e exp(-r tau) (a constant acceleration, or the exponential
approach of a first-order velocity loop, r = 1/lag) the solution is closed form: the particular
solution a_c / w^2 + a_e exp(-r tau) / P(-r), P(s) = s^2 + 2 zeta w s + w^2, plus the free
response Re(c exp(lambda tau)), lambda = -zeta w + j w_d. This is the exact discretization of
the mode (its matrix exponential, written out), valid for any segment length, so a switch that
falls inside a sample period is handled by splitting the step there at no extra cost.
The functions work elementwise on Python floats (``exp=cmath.exp``) or numpy arrays.
"""

from __future__ import annotations

import cmath
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, overload

import numpy as np

from cfstream.errors import ModelError


@dataclass(frozen=True)
class ModalModel:
    """A rigid coordinate plus unit-gain modes and two linear outputs.

    Parameters
    ----------
    frequencies : tuple of float
        Undamped natural frequencies w_j (rad/s), ascending.
    damping_ratio : float
        Modal damping ratio zeta, the same for every mode, 0 <= zeta < 1.
    deflection_gains : tuple of float
        deflection = sum_j deflection_gains[j] * eta_j (m): the crane's hook offset from the
        trolley, or x3 - x1 of the three-mass chain.
    observed_gains : tuple of float
        Position of the observed body relative to the rigid coordinate
        (hook - trolley; x3 - centre of mass) = sum_j observed_gains[j] * eta_j.
    """

    frequencies: tuple[float, ...]
    damping_ratio: float
    deflection_gains: tuple[float, ...]
    observed_gains: tuple[float, ...]

    def __post_init__(self) -> None:
        if not 0.0 <= self.damping_ratio < 1.0:
            raise ModelError("damping_ratio",
                             f"must be in [0, 1) (underdamped modes), got {self.damping_ratio!r}")

    @property
    def damped_frequencies(self) -> tuple[float, ...]:
        """w_d = w sqrt(1 - zeta^2) per mode (rad/s)."""
        return tuple(w * math.sqrt(1.0 - self.damping_ratio**2) for w in self.frequencies)

    @property
    def poles(self) -> tuple[complex, ...]:
        """lambda_j = -zeta w_j + j w_d,j: the free response of mode j is Re(c exp(lambda t))."""
        z = self.damping_ratio
        return tuple(complex(-z * w, wd)
                     for w, wd in zip(self.frequencies, self.damped_frequencies, strict=True))


#: A modal quantity: one Python number, or a numpy array of them (the batch functions).
Real = float | np.ndarray
Complex = complex | np.ndarray


@overload
def free_phasor(eta: float, deta: float, w: float, zeta: float, wd: float) -> complex: ...
@overload
def free_phasor(eta: np.ndarray, deta: Real, w: Real, zeta: float, wd: Real) -> np.ndarray: ...
@overload
def free_phasor(eta: Real, deta: Real, w: Real, zeta: float, wd: Real) -> Complex: ...
def free_phasor(eta: Real, deta: Real, w: Real, zeta: float, wd: Real) -> Complex:
    """The complex amplitude c of the free response eta(tau) = Re(c exp(lambda tau)) that
    starts from (eta, deta); |c| is the mode's oscillation amplitude (its envelope at tau=0)."""
    return eta - 1j * (deta + zeta * w * eta) / wd


@overload
def advance_mode(eta: float, deta: float, h: float, accel: float, decay_accel: float,
                 decay_rate: float, w: float, zeta: float, pole: complex,
                 exp: Callable[[complex], complex] = ..., rotation: complex | None = ...
                 ) -> tuple[float, float]: ...
@overload
def advance_mode(eta: np.ndarray, deta: np.ndarray, h: Real, accel: Real, decay_accel: Real,
                 decay_rate: float, w: Real, zeta: float, pole: Complex,
                 exp: Callable[[Complex], Complex] = ..., rotation: Complex | None = ...
                 ) -> tuple[np.ndarray, np.ndarray]: ...
def advance_mode(eta: Real, deta: Real, h: Real, accel: Real, decay_accel: Real,
                 decay_rate: float, w: Real, zeta: float, pole: Complex,
                 exp: Callable[[Any], Complex] = cmath.exp, rotation: Complex | None = None
                 ) -> tuple[Real, Real]:
    """(eta, eta') of one mode after ``h`` seconds of a(tau) = accel + decay_accel e^(-r tau).

    ``rotation`` may pass a precomputed exp(pole * h) (a cached step); ``decay_rate`` r is only
    used when ``decay_accel`` is non-zero (first-order drive lag).
    """
    w2 = w * w
    rest = accel / w2
    decay_amp: Real = 0.0  # no decaying part (read only when decay_rate is non-zero)
    if decay_rate:
        decay_amp = decay_accel / (decay_rate * decay_rate - 2.0 * zeta * w * decay_rate + w2)
        e0, de0 = eta - rest - decay_amp, deta + decay_rate * decay_amp
    else:
        e0, de0 = eta - rest, deta
    z = free_phasor(e0, de0, w, zeta, pole.imag) * (exp(pole * h) if rotation is None
                                                    else rotation)
    new_eta, new_deta = z.real + rest, (pole * z).real
    if decay_rate:
        fade = decay_amp * exp(-decay_rate * h).real
        new_eta, new_deta = new_eta + fade, new_deta - decay_rate * fade
    return new_eta, new_deta


def oscillation_amplitude(model: ModalModel, eta: Real, deta: Real,
                          gains: tuple[float, ...]) -> np.ndarray:
    """Amplitude of the free oscillation of the output sum_j gains[j] eta_j from this modal
    state with no further input: sum_j |gains[j]| |c_j|.

    Two modes at incommensurate frequencies come arbitrarily close to adding in phase, so this
    is the largest swing the output will reach (undamped), and never exceeds. Works on floats or
    arrays whose last axis is the mode.
    """
    eta, deta = np.asarray(eta, dtype=float), np.asarray(deta, dtype=float)
    total = np.zeros(eta.shape[:-1])
    for j, (w, wd, g) in enumerate(zip(model.frequencies, model.damped_frequencies, gains,
                                       strict=True)):
        total = total + abs(g) * np.abs(free_phasor(eta[..., j], deta[..., j], w,
                                                    model.damping_ratio, wd))
    return total


def generalized_eigh(stiffness: np.ndarray, mass: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The modes of K q = lambda M q: scipy.linalg.eigh(K, M), eigenvalues ascending and
    vectors mass-normalized (phi^T M phi = I). scipy is imported when this is called: it
    takes a fifth of a second to import, which every cfstream command would pay at start
    (the plant driver imports the crane model)."""
    from scipy.linalg import eigh

    return eigh(stiffness, mass)


def generalized_eigh_stack(stiffness: np.ndarray, mass: np.ndarray
                           ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`generalized_eigh` of a stack of problems (..., n, n) at once, with numpy: M = L
    L^T (Cholesky), the standard symmetric problem L^-1 K L^-T y = lambda y, phi = L^-T y,
    which is how LAPACK's sygv (behind scipy's eigh(K, M)) solves one. Eigenvalues ascending,
    phi^T M phi = I; a vector's sign may differ from scipy's."""
    lower_inverse = np.linalg.inv(np.linalg.cholesky(mass))
    upper_inverse = np.swapaxes(lower_inverse, -1, -2)
    lam, y = np.linalg.eigh(lower_inverse @ stiffness @ upper_inverse)
    return lam, upper_inverse @ y
