"""The crane: a trolley whose acceleration drives a double pendulum (hook, then payload).

Coordinates: trolley position x, cable angle theta1 (hook mass m1 on length l1), rigging angle
theta2 (payload m2 on length l2), both from the vertical. With M = m1 + m2 and the trolley
acceleration a as the input, Lagrange's equations are (derived in the module's tests' terms:
T = kinetic energy of both masses, V = -M g l1 cos(theta1) - m2 g l2 cos(theta2))

    M l1^2 th1'' + m2 l1 l2 cos(th1-th2) th2'' + m2 l1 l2 sin(th1-th2) th2'^2
        + M g l1 sin(th1) = -M l1 cos(th1) a
    m2 l2^2 th2'' + m2 l1 l2 cos(th1-th2) th1'' - m2 l1 l2 sin(th1-th2) th1'^2
        + m2 g l2 sin(th2) = -m2 l2 cos(th2) a

Linearized, Ms q'' + K q = f a with Ms = [[M l1^2, m2 l1 l2], [m2 l1 l2, m2 l2^2]],
K = diag(M g l1, m2 g l2), f = -(M l1, m2 l2). det(K - w^2 Ms) = 0 reduces to

    m1 l1 l2 w^4 - M g (l1 + l2) w^2 + M g^2 = 0,

whose roots are the closed-form modes. The deflection is the hook's horizontal offset from the
trolley, l1 sin(theta1): what the paper's overhead camera measured.

An empty hook (``payload_mass`` 0) or a load hung at the hook itself (``rigging_length`` 0) is
a single pendulum: one coordinate theta1, M l1^2 th1'' + M g l1 sin(th1) = -M l1 cos(th1) a,
one mode w = sqrt(g / l1) (the 2x2 system above degenerates: its second row vanishes or
duplicates the first).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, replace

import numpy as np

from cfstream.bounds import GRAVITY, LENGTH, MASS, PAYLOAD, RIGGING
from cfstream.errors import ModelError
from cfstream.sim.modal import ModalModel, generalized_eigh, generalized_eigh_stack

#: The sane range of each of the crane's quantities (cfstream.bounds): the eigensolver and the
#: closed-form modes stay finite inside them (payload 1e100 kg broke the former); rigging and
#: payload may be 0 (a single pendulum).
CRANE_BOUNDS = {"cable_length": LENGTH, "rigging_length": RIGGING, "hook_mass": MASS,
                "payload_mass": PAYLOAD, "gravity": GRAVITY}


@dataclass(frozen=True)
class CraneParams:
    """Geometry and masses of the double pendulum under the trolley (SI units)."""

    cable_length: float = 3.8  # l1, trolley pivot to hook (m)
    rigging_length: float = 2.3  # l2, hook to payload (m)
    hook_mass: float = 50.0  # m1 (kg)
    payload_mass: float = 15.0  # m2 (kg)
    gravity: float = 9.81
    damping_ratio: float = 0.0  # optional modal damping (both modes)

    def __post_init__(self) -> None:
        for name, bounds in CRANE_BOUNDS.items():  # rigging, payload 0: a single pendulum
            value = getattr(self, name)
            if (reason := bounds.reason(value)) is not None:
                raise ModelError(name, reason)
        if not (math.isfinite(self.damping_ratio) and 0.0 <= self.damping_ratio < 1.0):
            raise ModelError("damping_ratio", f"must be in [0, 1), got {self.damping_ratio!r}")

    @property
    def single(self) -> bool:
        """An empty hook or a load at the hook: a single pendulum, one mode."""
        return self.payload_mass == 0.0 or self.rigging_length == 0.0


def hung(params: CraneParams, cable_length: float | None = None,
         payload_mass: float | None = None) -> CraneParams:
    """``params`` with the hoist at ``cable_length`` (m) and ``payload_mass`` (kg), each None
    for as it is."""
    changes = {k: v for k, v in (("cable_length", cable_length),
                                 ("payload_mass", payload_mass)) if v is not None}
    return replace(params, **changes) if changes else params


def crane_modes(params: CraneParams) -> tuple[float, ...]:
    """The pendulum frequencies (rad/s, ascending), closed form from the geometry: two, or
    sqrt(g / l1) alone for a single pendulum.

    Roots of m1 l1 l2 w^4 - M g (l1 + l2) w^2 + M g^2 = 0 (module docstring).

    >>> [round(w, 4) for w in crane_modes(CraneParams())]
    [1.4515, 2.6065]
    >>> [round(w, 4) for w in crane_modes(CraneParams(payload_mass=0.0))]
    [1.6067]
    """
    l1, l2, g = params.cable_length, params.rigging_length, params.gravity
    if params.single:
        return (math.sqrt(g / l1),)
    m1, total = params.hook_mass, params.hook_mass + params.payload_mass
    b = total * g * (l1 + l2)
    disc = math.sqrt(b * b - 4.0 * m1 * l1 * l2 * total * g * g)
    # The smaller root as c / q avoids cancellation (q = (b + disc) / 2).
    q = 0.5 * (b + disc)
    low, high = total * g * g / q, q / (m1 * l1 * l2)
    return math.sqrt(low), math.sqrt(high)


def crane_matrices(params: CraneParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(Ms, K, f) of the linearized pendulum Ms q'' + K q = f a, q = (theta1, theta2); 1 x 1,
    q = (theta1,), for a single pendulum."""
    l1, l2, g = params.cable_length, params.rigging_length, params.gravity
    m2, total = params.payload_mass, params.hook_mass + params.payload_mass
    if params.single:
        return (np.array([[total * l1 * l1]]), np.array([[total * g * l1]]),
                -np.array([total * l1]))
    return _double_matrices(np.asarray(l1), np.asarray(l2), np.asarray(params.hook_mass),
                            np.asarray(m2), np.asarray(g))


def _double_matrices(l1: np.ndarray, l2: np.ndarray, m1: np.ndarray, m2: np.ndarray,
                     g: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(Ms, K, f) of the double pendulum for arrays of the parameters (one crane per
    element, broadcast): shapes (..., 2, 2), (..., 2, 2), (..., 2)."""
    total = m1 + m2
    coupling = m2 * l1 * l2
    mass = np.stack((np.stack((total * l1 * l1, coupling), -1),
                     np.stack((coupling, m2 * l2 * l2), -1)), -2)
    zero = np.zeros_like(coupling)
    stiffness = np.stack((np.stack((total * g * l1, zero), -1),
                          np.stack((zero, m2 * g * l2), -1)), -2)
    return mass, stiffness, -np.stack((total * l1, m2 * l2), -1)


def _unit_gain_shapes(lam: np.ndarray, phi: np.ndarray,
                      force: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(w, S) from mass-normalized modes (one problem or a stack): each column of phi scaled
    by its input gain phi_j^T f, so that mode j has input gain 1 (S is sign-free)."""
    gains = np.einsum("...ij,...i->...j", phi, force)
    return np.sqrt(lam), phi * gains[..., None, :]


def crane_mode_shapes(params: CraneParams) -> tuple[np.ndarray, np.ndarray]:
    """(w, S): frequencies and the matrix S with q = S eta, eta in unit-input-gain modes."""
    mass, stiffness, force = crane_matrices(params)
    lam, phi = generalized_eigh(stiffness, mass)  # phi^T Ms phi = I
    return _unit_gain_shapes(lam, phi, force)


def crane_linear_model(params: CraneParams) -> ModalModel:
    """The linearized crane in modal form; deflection and observed output = l1 theta1."""
    w, shapes = crane_mode_shapes(params)
    hook = tuple(float(g) for g in params.cable_length * shapes[0])
    return ModalModel(tuple(float(x) for x in w), params.damping_ratio, hook, hook)


def crane_linear_plants(params: CraneParams, changes: Mapping[str, np.ndarray]
                        ) -> tuple[np.ndarray, np.ndarray] | None:
    """The modes and hook gains of :func:`crane_linear_model` (arrays plants x modes) for
    ``params`` with each field named in ``changes`` set to its array's values, one plant per
    element: one stacked eigensolve for a whole uncertainty grid, where scipy's takes one
    problem per call (a 25 x 25 box: 35-100 ms one by one, about 1 ms stacked). The values
    must be valid for the parameters (a box's are: its corners are checked). None when a
    plant is a single pendulum (a payload or rigging of 0): then build them one by one."""
    fields = {name: np.asarray(changes.get(name, getattr(params, name)), dtype=float)
              for name in ("cable_length", "rigging_length", "hook_mass", "payload_mass",
                           "gravity")}
    arrays = np.broadcast_arrays(*fields.values())
    l1, l2, m1, m2, g = (a.ravel() for a in arrays)
    if np.any(m2 == 0.0) or np.any(l2 == 0.0):
        return None
    mass, stiffness, force = _double_matrices(l1, l2, m1, m2, g)
    lam, phi = generalized_eigh_stack(stiffness, mass)
    w, shapes = _unit_gain_shapes(lam, phi, force)
    return w, l1[:, None] * shapes[:, 0, :]


def crane_damping_matrix(params: CraneParams) -> np.ndarray:
    """C with Ms q'' + C q' + K q = f a giving modal damping ratio zeta in every mode:
    C = Ms phi diag(2 zeta w) phi^T Ms (phi mass-normalized)."""
    mass, stiffness, _ = crane_matrices(params)
    lam, phi = generalized_eigh(stiffness, mass)
    left = mass @ phi
    damping: np.ndarray = left @ np.diag(2.0 * params.damping_ratio * np.sqrt(lam)) @ left.T
    return damping
