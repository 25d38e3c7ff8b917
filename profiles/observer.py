"""A steady-state observer of the sway: the modal state corrected by the drive's deflection.

:class:`~cfstream.profiles.stop.SwayState` knows the load's oscillation from the setpoints
alone, exactly as far as the modes are right. A drive that measures the hook's deflection
(y = sum_j h_j eta_j, h_j the modes' deflection gains) tells what the model cannot: a cable
longer than configured, a swing the setpoints did not cause. One reading holds one number, and
two modes have four unknowns (each phasor's real and imaginary part), so the reading corrects
the model's prediction instead of replacing it: a Luenberger observer whose gain is the
steady-state Kalman gain of

    x_{k+1} = A x_k + B dv_k + w_k,    y_k = C x_k + e_k,

x = (Re c_1, Im c_1, Re c_2, ...), A the tick's rotation of every phasor, w the model's error
per tick (variance PROCESS^2 per component), e the reading's (NOISE^2). C reads the modes
``delay`` s ago, eta_j = Re(c_j exp(-lambda_j delay)): the drive follows a setpoint's step
over its tick, not at once (a rate-limited loop reaching a_max Ts within Ts: half a tick late,
to 3e-4 of the step's effect). The state stays the model's, whose plans the drive follows
through the same delay (profiles/stop.py); the reading of the delayed load corrects it.
The gain comes from the discrete algebraic Riccati equation (scipy.linalg.
solve_discrete_are), solved once per axis when the observer is made; each tick then costs
one innovation and one complex multiply-add per mode (plain Python numbers, as SwayState's
tick is).

The prediction is SwayState's own (:meth:`SwayState.send`); :meth:`SwayObserver.correct`
applies the reading taken at the tick the state stands at (eta_j = Re c_j there).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.linalg import solve_discrete_are

from cfstream.profiles.stop import StopModes, SwayState

#: The model's error per tick (m of modal amplitude, per phasor component): about what a
#: 5 % error in a mode's frequency adds to a 5 cm swing in one 35 ms tick (0.05 * 2.6 rad/s
#: * 0.035 s * 0.05 m = 0.2 mm). Against NOISE it sets how fast readings pull the state:
#: an unseen 0.3 cm swing is learnt within a few seconds (bench/stop_shaped.py).
PROCESS = 2e-4
#: The reading's error (m): a sway sensor's resolution and noise, a few tenths of a mm.
NOISE = 3e-4


class SwayObserver:
    """The steady-state Kalman correction of one axis's modal state (module docstring).

    Parameters
    ----------
    modes : StopModes
        The axis's modes, as its SwayState carries them.
    gains : sequence of float
        The deflection gain h_j of each mode (m of hook offset per m of modal coordinate).
    process, noise : float
        Standard deviations of the model's error per tick and of a reading (m).
    delay : float, optional
        How late the load follows the setpoints (s); half a tick by default.
    """

    def __init__(self, modes: StopModes, gains: Sequence[float], process: float = PROCESS,
                 noise: float = NOISE, delay: float | None = None) -> None:
        if len(gains) != len(modes.frequencies):
            raise ValueError(f"{len(gains)} deflection gains for {len(modes.frequencies)} "
                             "modes")
        self.modes = modes
        n = len(gains)
        a = np.zeros((2 * n, 2 * n))
        c = np.zeros((1, 2 * n))
        late = np.exp(-modes.poles * (modes.period / 2 if delay is None else delay))
        for j, (r, h, d) in enumerate(zip(modes.rotation, gains, late, strict=True)):
            a[2 * j:2 * j + 2, 2 * j:2 * j + 2] = [[r.real, -r.imag], [r.imag, r.real]]
            c[0, 2 * j:2 * j + 2] = [h * d.real, -h * d.imag]
        q = np.eye(2 * n) * process**2
        rr = np.array([[noise**2]])
        p = solve_discrete_are(a.T, c.T, q, rr)  # the prediction's steady-state covariance
        k = p @ c.T / float((c @ p @ c.T + rr)[0, 0])  # the filter's gain on the innovation
        self.gain = k[:, 0].copy()
        self._gains = [complex(h * d) for h, d in zip(gains, late, strict=True)]
        self._complex_gain = [complex(k[2 * j, 0], k[2 * j + 1, 0]) for j in range(n)]

    def correct(self, state: SwayState, deflection: float) -> None:
        """Correct ``state`` by the deflection (m) read at the tick it stands at."""
        phasors = state.phasors_now()
        innovation = deflection - sum((h * c).real
                                      for h, c in zip(self._gains, phasors, strict=True))
        for j, k in enumerate(self._complex_gain):
            phasors[j] += k * innovation
