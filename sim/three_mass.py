"""The paper's benchmark (Fig. 4): three masses in a chain, springs k1 (masses 1-2) and k2
(masses 2-3), an on-off force F on mass 1, undamped unless a modal damping ratio is given.

alpha is the force-to-mass ratio F / (m1 + m2 + m3), so the centre of mass follows the on-off
command exactly and the rigid coordinate of the modal model is the centre of mass. The
deflection is x3 - x1 (the paper's Fig. 11); the observed body is mass 3 (Figs. 6, 7).

Springs from modes. The flexible eigenvalues lambda = w^2 of M^-1 K satisfy

    lambda^2 - (a k1 + b k2) lambda + c k1 k2 = 0,
    a = 1/m1 + 1/m2,  b = 1/m2 + 1/m3,  c = (m1 + m2 + m3) / (m1 m2 m3),

so a k1 + b k2 = S = w1^2 (1 + r^2) and k1 k2 = P / c with P = w1^4 r^2. Eliminating k2,
a k1^2 - S k1 + b P / c = 0 has real roots iff S^2 >= 4 a b P / c, i.e. with q = 4 a b / c,
(1 + r^2)^2 >= q r^2, i.e. r >= r_min = (sqrt(q) + sqrt(q - 4)) / 2 (q > 4 always).
Equal masses give q = 16/3 and r_min = sqrt(3): below it no real springs exist.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cfstream.errors import ModelError
from cfstream.sim.modal import ModalModel, generalized_eigh


@dataclass(frozen=True)
class ThreeMassParams:
    """Masses (kg or normalized units) and springs (N/m) of the chain."""

    masses: tuple[float, float, float] = (1.0, 1.0, 1.0)
    springs: tuple[float, float] = (1.0, 1.0)
    damping_ratio: float = 0.0

    def __post_init__(self) -> None:
        for name in ("masses", "springs"):
            for i, value in enumerate(getattr(self, name)):
                if not (math.isfinite(value) and value > 0.0):
                    raise ModelError(f"{name}[{i}]", f"must be a positive finite number, "
                                                     f"got {value!r}")
        if len(self.masses) != 3 or len(self.springs) != 2:
            raise ModelError("masses", "the chain has three masses and two springs")

    @classmethod
    def from_modes(cls, w1: float, r: float, masses: tuple[float, float, float] = (1.0, 1.0, 1.0),
                   damping_ratio: float = 0.0) -> ThreeMassParams:
        """The chain with these masses whose modes are w1 and r * w1 (three_mass_springs)."""
        return cls((*masses,), three_mass_springs(masses, w1, r), damping_ratio)


def minimum_mode_ratio(masses: tuple[float, float, float]) -> float:
    """r_min: the smallest w2 / w1 that real springs can give these masses (module doc)."""
    m1, m2, m3 = masses
    a, b, c = 1 / m1 + 1 / m2, 1 / m2 + 1 / m3, (m1 + m2 + m3) / (m1 * m2 * m3)
    q = 4.0 * a * b / c
    return 0.5 * (math.sqrt(q) + math.sqrt(q - 4.0))


def three_mass_springs(masses: tuple[float, float, float], w1: float,
                       r: float) -> tuple[float, float]:
    """Springs (k1, k2) giving modes w1 and r * w1 (rad/s) for the given masses.

    Of the two solutions this returns the one with the stiffer first spring (the other is the
    larger root's partner: k1 and k2 exchange roles). Raises ModelError when r < r_min
    (sqrt(3) for equal masses), where no real springs exist.

    >>> [round(k, 4) for k in three_mass_springs((1.0, 1.0, 1.0), math.sqrt(2), 4.4)]
    [19.0015, 1.3585]
    """
    if not (math.isfinite(w1) and w1 > 0.0):
        raise ModelError("w1", f"must be a positive finite number, got {w1!r}")
    if not (math.isfinite(r) and r > 1.0):
        raise ModelError("r", f"the mode ratio w2/w1 must be > 1, got {r!r}")
    m1, m2, m3 = masses
    a, b, c = 1 / m1 + 1 / m2, 1 / m2 + 1 / m3, (m1 + m2 + m3) / (m1 * m2 * m3)
    total, product = w1 * w1 * (1 + r * r), w1**4 * r * r
    disc = total * total - 4.0 * a * b * product / c
    if disc < 0.0 and r >= minimum_mode_ratio(masses) * (1.0 - 1e-12):
        disc = 0.0  # r = r_min up to rounding: the double root
    if disc < 0.0:
        r_min = minimum_mode_ratio(masses)
        raise ModelError("r", f"no real springs give w2/w1 = {r:g} with masses "
                              f"{', '.join(f'{m:g}' for m in masses)}: these masses need "
                              f"r >= {r_min:.6g} (sqrt(3) when equal); raise r or change "
                              f"the masses")
    k1 = (total + math.sqrt(disc)) / (2.0 * a)
    return k1, product / (c * k1)


def three_mass_matrices(params: ThreeMassParams) -> tuple[np.ndarray, np.ndarray]:
    """(M, K) of M x'' + K x = (F, 0, 0)."""
    k1, k2 = params.springs
    stiffness = np.array([[k1, -k1, 0.0], [-k1, k1 + k2, -k2], [0.0, -k2, k2]])
    return np.diag(params.masses), stiffness


def three_mass_modes(params: ThreeMassParams) -> tuple[float, float]:
    """The two flexible mode frequencies (rad/s, ascending), from the quadratic in the
    module doc."""
    (m1, m2, m3), (k1, k2) = params.masses, params.springs
    a, b, c = 1 / m1 + 1 / m2, 1 / m2 + 1 / m3, (m1 + m2 + m3) / (m1 * m2 * m3)
    total, product = a * k1 + b * k2, c * k1 * k2
    disc = math.sqrt(total * total - 4.0 * product)
    high = 0.5 * (total + disc)
    return math.sqrt(product / high), math.sqrt(high)


def three_mass_linear_model(params: ThreeMassParams) -> ModalModel:
    """Modal form: rigid coordinate = centre of mass (driven by alpha = F / M); deflection
    x3 - x1; observed output x3 - centre of mass."""
    mass, stiffness = three_mass_matrices(params)
    lam, phi = generalized_eigh(stiffness, mass)
    flexible = phi[:, 1:]  # lam[0] is the rigid-body mode (0 up to rounding)
    force = np.array([sum(params.masses), 0.0, 0.0])  # F per unit alpha
    shapes = flexible * (flexible.T @ force)
    deflection = tuple(float(g) for g in shapes[2] - shapes[0])
    observed = tuple(float(g) for g in shapes[2])
    return ModalModel(tuple(float(w) for w in np.sqrt(lam[1:])), params.damping_ratio,
                      deflection, observed)
