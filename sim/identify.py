"""Identifying a crane's sway modes from a record of its trolley motion and its sway: a
grey-box modal fit (``cfstream identify``).

The model is the one every plant of cfstream.sim has (cfstream.sim.modal): the sway is a sum of
unit-gain modes driven by the trolley's acceleration a(t),

    y(t) = sum_j g_j eta_j(t) + sum_j e^(-zeta_j w_j t) (c_j cos w_dj t + s_j sin w_dj t) + y0,
    eta_j'' + 2 zeta_j w_j eta_j' + w_j^2 eta_j = a(t),

the second sum being whatever swing the record starts with and y0 the sensor's offset. The
trolley motion is known (it is recorded): its velocity at the samples is the central difference
of its position, the acceleration between two samples is constant (the velocity linear in
between, as a rate-limited drive makes it), and each mode's response is exact for that input
at the samples (its zero-order-hold pulse response, convolved by FFT: one evaluation of the
whole record costs tens of microseconds). The frequencies w_j and damping ratios zeta_j are
fitted by variable projection (the linear parameters g_j, c_j, s_j, y0 solved for at each
step; scipy.optimize.least_squares with the projection's exact Jacobian), started from the
peaks of the sway's spectrum (a Hann-windowed, zero-padded FFT of the free swing) for the
strongest mode; then, one at a time, from the frequency at which one more mode explains most
of what the fit leaves (a grid 2 % apart, each point a linear solve; a weak, damped mode hides
under a strong one's leakage and fades long before the spectrum's window closes), kept when
the fit with it finds it excited. Two physical constraints are kept where the record bears
them out (a likelihood-ratio test, :func:`_fit`): no swing of its own at the start, and gains
summing to -1 (the hook's offset from the trolley). Each parameter's uncertainty (one standard
deviation) comes from the Jacobian at the optimum, cov = s^2 (J^T J)^-1 with s^2 the residual
variance (the Cramér-Rao bound for white sensor noise), the frequencies' with the swing's own
amplitude dependence added. A mode known worse than planning needs is named in ``notes``, with
the test move that would carry it.

The whole record is fitted, the move's forced response and the free swing after it: a mode the
move barely leaves swinging is still read from its forced response. What no method recovers
is what the record does not hold: a bang-coast-bang whose acceleration lasts nearly a whole
period of a mode leaves that mode nearly still (the residual of each pulse is 2 |sin(w T / 2)|
of a step's), and its frequency's uncertainty is then the bound's, whatever the fit.

Refused (InputError, exit 2) rather than fitted: a record too short to separate the modes found
(their spacing under two spectral resolutions 2 pi / T), a requested mode whose peak the
spectrum does not show, or a fitted mode whose gain is not four standard deviations above zero
(not excited).
"""

from __future__ import annotations

import contextlib
import itertools
import math
from dataclasses import dataclass, field, replace

import numpy as np

from cfstream.errors import InputError

#: A spectral peak counts as a mode when it stands this many times above the spectrum's median
#: (the noise floor of the free swing).
PEAK_FLOOR = 8.0
#: Relative spacing of the frequencies tried for a further mode.
GRID_STEP = 0.02
#: Largest damping ratio fitted.
MAX_DAMPING = 0.3
#: Most modes searched for when the count is not given.
MAX_MODES = 3
#: A mode is excited when its fitted gain is at least this many standard deviations from 0.
EXCITED_SIGMAS = 4.0
#: ... and when it swings the sway at least this fraction of the largest sway recorded (a fit of
#: a noise-free record finds the model's own small mismatch significant, not a mode).
MIN_SHARE = 1e-3
#: A mode searched for (no count given) is kept only if its damping ratio is below this: a
#: crane's sway modes are lightly damped, and a heavily damped one that the search fits is
#: the model's mismatch to the plant (its nonlinearity) in a record without such a mode.
FOUND_DAMPING = 0.1
#: Standard gravity (m/s^2): the swing angle of the amplitude term (:meth:`_Solution.result`).
GRAVITY = 9.81
#: Modes closer than this many spectral resolutions (2 pi / record length) are not separated.
SEPARATION = 2.0
#: At least this many samples make a record.
MIN_SAMPLES = 32
#: Starting damping ratio of every mode (a crane's sway is lightly damped).
START_DAMPING = 0.01
#: A fit is good enough for planning when two standard deviations of each frequency are
#: within this fraction of it, and of each damping ratio within DAMPING_NEED of it or
#: DAMPING_FLOOR; else identify says which mode needs a livelier test move.
FREQUENCY_NEED = 0.005
DAMPING_NEED = 0.25
DAMPING_FLOOR = 0.002
#: The physical constraints tried, in this order (:func:`_constrained`).
CONSTRAINTS = ("rest", "gain_sum")
#: A constraint is kept unless the fit with it is worse than noise makes it with this
#: probability (a likelihood-ratio test).
SIGNIFICANCE = 0.01


@dataclass(frozen=True)
class ModalFit:
    """What the fit found: ``modes`` (rad/s, ascending), their ``damping_ratios`` and
    ``gains`` (m of sway per unit modal coordinate), the one-sigma ``uncertainty`` of each
    (same keys), ``fit_rms`` (m, the residual's rms), ``fit_percent`` (100 (1 - |r| / |y -
    mean y|), 100 a perfect fit), the spectral ``peaks`` it started from (rad/s), and the
    record, the fitted sway and the spectrum for a figure."""

    modes: tuple[float, ...]
    damping_ratios: tuple[float, ...]
    gains: tuple[float, ...]
    uncertainty: dict[str, tuple[float, ...]]
    fit_rms: float
    fit_percent: float
    peaks: tuple[float, ...]
    samples: int
    duration: float
    t: np.ndarray = field(repr=False)
    sway: np.ndarray = field(repr=False)
    fitted: np.ndarray = field(repr=False)
    spectrum: tuple[np.ndarray, np.ndarray] = field(repr=False)
    #: the physical constraints the record bore out and the fit kept (:func:`_constrained`)
    assumed: tuple[str, ...] = ()
    #: what the user should know: a mode the record carries too little of (:func:`_notes`)
    notes: tuple[str, ...] = ()

    def summary(self) -> dict[str, object]:
        """The JSON-ready result (``cfstream identify --json``)."""
        return {
            "modes": list(self.modes),
            "modes_hz": [w / math.tau for w in self.modes],
            "damping_ratios": list(self.damping_ratios),
            "gains": list(self.gains),
            "uncertainty": {k: list(v) for k, v in self.uncertainty.items()},
            "fit_rms": self.fit_rms,
            "fit_percent": self.fit_percent,
            "spectral_peaks": list(self.peaks),
            "assumed": list(self.assumed),
            "notes": list(self.notes),
            "samples": self.samples,
            "duration": self.duration,
        }


def identify_modes(t: np.ndarray, motion: np.ndarray, sway: np.ndarray,
                   mode_count: int | None = None, *,
                   velocity: np.ndarray | None = None) -> ModalFit:
    """Fit the modal model (module docstring) to ``sway`` (m) driven by the trolley
    ``motion`` (position, m), both sampled at the times ``t`` (s, evenly spaced, checked by
    the caller to be finite and increasing). The trolley's measured ``velocity`` at the
    samples, where given, replaces the central difference of its position (which smears an
    acceleration step over three samples). ``mode_count`` modes, else as many as the spectrum
    shows (at most MAX_MODES). InputError when the record cannot tell them."""
    t, motion, sway = (np.asarray(a, dtype=float) for a in (t, motion, sway))
    if t.size < MIN_SAMPLES:
        raise InputError("record", f"has {t.size} samples; at least {MIN_SAMPLES} are needed")
    dt = float(np.median(np.diff(t)))
    tau = t - t[0]
    accel = _acceleration(np.gradient(motion, dt) if velocity is None
                          else np.asarray(velocity, dtype=float), dt)
    free = _free_start(accel)
    length = tau[-1] + dt
    freqs, amplitude = spectrum(tau, sway, free)
    wanted = MAX_MODES if mode_count is None else mode_count
    peaks = _peaks(freqs, amplitude, PEAK_FLOOR, 1, [], length, dt)  # the strongest
    if not peaks:
        raise InputError("record", "the sway's spectrum shows no mode above the noise: the "
                                   "record holds no swing (a livelier excitation)")
    fit = _fit(tau, accel, dt, sway, peaks)
    candidates = _candidates(tau, accel, dt) if len(peaks) < wanted else None
    while candidates is not None and len(peaks) < wanted:
        # A weak, damped mode hides under a strong one's leakage and fades before the
        # spectrum's window ends: search instead for the frequency at which one more mode
        # explains most of what the fit leaves, and keep it if the fit finds it excited.
        candidate = _best_added_mode(sway, fit, candidates)
        found: _Solution | None = None
        if candidate is not None:
            with contextlib.suppress(InputError):  # the candidate is not excited
                found = _fit(tau, accel, dt, sway, sorted([*peaks, candidate]))
            if (mode_count is None and found is not None
                    and max(found.q[found.model.n:]) > FOUND_DAMPING):
                found = None  # what the linear model leaves of the plant, not a sway mode
        if found is None or candidate is None:
            if mode_count is None:
                break
            raise InputError("record", f"{len(peaks)} mode(s) found, {mode_count} wanted: a "
                                       "mode is not excited (a longer or livelier excitation, "
                                       "or fewer modes)")
        fit, peaks = found, sorted([*peaks, candidate])
    result = _constrained(fit, sway, peaks).result(sway, peaks, (freqs, amplitude))
    _check_separated(result.modes, length)
    return replace(result, notes=_notes(result, float(np.max(np.abs(accel)))))


def _notes(fit: ModalFit, accel: float) -> tuple[str, ...]:
    """A note for each mode whose frequency or damping ratio the record leaves uncertain
    beyond what planning needs (two standard deviations above FREQUENCY_NEED of the
    frequency, or DAMPING_NEED of the damping ratio and DAMPING_FLOOR), with the test move
    that would carry it: a bang-coast-bang at the record's acceleration whose acceleration
    lasts half the mode's period (velocity cap a pi / w) swings that mode most."""
    notes = []
    sigma = fit.uncertainty
    for j, (w, zeta) in enumerate(zip(fit.modes, fit.damping_ratios, strict=True)):
        sw, sz = sigma["modes"][j], sigma["damping_ratios"][j]
        if 2.0 * sw <= FREQUENCY_NEED * w and 2.0 * sz <= max(DAMPING_NEED * zeta,
                                                              DAMPING_FLOOR):
            continue
        notes.append(f"mode {j + 1} ({w:.4g} rad/s) is known to ± {100 * sw / w:.2g} % and its "
                     f"damping ratio to ± {sz:.2g} (one standard deviation): the record holds "
                     f"too little of its swing; a bang-coast-bang capped at "
                     f"{accel * math.pi / w:.2g} m/s (its acceleration then lasts half the "
                     f"mode's period) swings it most, and cfstream identify --excite chooses "
                     f"such a test move")
    return tuple(notes)


def _candidates(tau: np.ndarray, accel: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """The frequencies a further mode is searched at (rad/s, a grid GRID_STEP apart from two
    spectral resolutions up to half the Nyquist frequency) and the three columns of each at
    START_DAMPING, (candidates, samples, 3): made once for every search of a record."""
    resolution = math.tau / (tau[-1] + dt)
    grid = np.exp(np.arange(math.log(2.0 * resolution), math.log(0.5 * math.pi / dt),
                            math.log1p(GRID_STEP)))
    return grid, _Model(tau, accel, dt, 0).batch_basis(grid, START_DAMPING)


def _best_added_mode(sway: np.ndarray, fit: _Solution,
                     candidates: tuple[np.ndarray, np.ndarray]) -> float | None:
    """The frequency (rad/s) of the ``candidates`` (:func:`_candidates`), SEPARATION
    resolutions from the modes of ``fit``, at which a further mode (the fitted ones as
    fitted) leaves the least residual with the linear parameters solved; None if there is no
    room."""
    model = fit.model
    known = fit.q[:model.n]
    resolution = math.tau / (model.tau[-1] + model.dt)
    grid, columns = candidates
    room = np.all(np.abs(grid[:, None] - known[None, :]) >= SEPARATION * resolution, axis=1)
    if not room.any():
        return None
    q, _ = np.linalg.qr(_Model(model.tau, model.accel, model.dt, model.n).columns(
        known, fit.q[model.n:]))
    left = sway - q @ (q.T @ sway)  # what the fit's modes, as fitted, cannot explain
    # Every candidate at once (its three columns, made orthogonal to the fitted ones): the
    # cost drop of each is left^T N (N^T N)^-1 N^T left, a 3 x 3 solve per candidate.
    columns = columns[room]
    columns = columns - q @ (q.T @ columns)
    transposed = np.swapaxes(columns, 1, 2)
    gram = transposed @ columns
    projection = transposed @ left
    drop = np.sum(projection * np.linalg.solve(
        gram + 1e-12 * np.trace(gram, axis1=1, axis2=2)[:, None, None] * np.eye(3),
        projection[..., None])[..., 0], axis=1)
    return float(grid[room][int(np.argmax(drop))])


def _fit(tau: np.ndarray, accel: np.ndarray, dt: float, sway: np.ndarray,
         peaks: list[float]) -> _Solution:
    """The least-squares fit of the modal model started at ``peaks``, by variable projection
    (:class:`_Projection`): the frequencies and damping ratios, within 20 % of each peak and a
    damping ratio of at most MAX_DAMPING, with the linear parameters solved for at each step.
    InputError when a mode comes out not excited."""
    low = np.array([*(0.8 * w for w in peaks), *([0.0] * len(peaks))])
    high = np.array([*(1.2 * w for w in peaks), *([MAX_DAMPING] * len(peaks))])
    start = np.array([*peaks, *([START_DAMPING] * len(peaks))])
    solution = _Projection(_Model(tau, accel, dt, len(peaks)), sway, None).solve(start, low,
                                                                                 high)
    solution.check_excited(sway)
    return solution


def _constrained(free: _Solution, sway: np.ndarray, peaks: list[float]) -> _Solution:
    """``free`` refitted under the physical constraints the record bears out
    (:data:`CONSTRAINTS`), each kept where the fit with it is not significantly worse (a
    likelihood-ratio test at SIGNIFICANCE): a record that starts at rest has no swing of its
    own (c_j = s_j = 0), and the hook's offset from the trolley starts, under a step of
    trolley acceleration a, with acceleration -a (the hook does not yet follow), so its gains
    sum to -1 (+1 for a sensor of the other sign). Each ties a mode's free swing to the move
    that caused it: a weakly excited mode's frequency is then read from its forced response
    and from how much of it the move left, not only from a faint free swing."""
    from scipy.special import chdtri  # imported with scipy.optimize's import: no further cost

    n, model = len(peaks), free.model
    low = np.array([*(0.8 * w for w in peaks), *([0.0] * n)])
    high = np.array([*(1.2 * w for w in peaks), *([MAX_DAMPING] * n)])
    noise = free.cost / max(1, sway.size - free.parameters)  # the unconstrained fit's
    best = free
    for constraint in CONSTRAINTS:
        rest = best.model.rest or constraint == "rest"
        total = (float(np.copysign(1.0, np.sum(best.gains))) if constraint == "gain_sum"
                 else best.gain_sum)
        tried = _Projection(_Model(model.tau, model.accel, model.dt, n, rest=rest), sway,
                            total).solve(best.q, low, high)
        # Kept when the cost it adds is what noise alone would add with that many fewer
        # parameters (chi-square with their count as degrees of freedom).
        if (tried.cost - free.cost) / noise < chdtri(free.parameters - tried.parameters,
                                                     SIGNIFICANCE):
            best = tried
    return best


def _acceleration(velocity: np.ndarray, dt: float) -> np.ndarray:
    """The trolley's acceleration between samples k and k+1 (0 after the last): the change
    of its velocity over the period."""
    accel = np.diff(velocity) / dt
    return np.append(accel, 0.0)


def _free_start(accel: np.ndarray) -> int:
    """The first sample after which the trolley no longer accelerates (the free swing)."""
    moving = np.flatnonzero(np.abs(accel) > 1e-9 * (np.abs(accel).max() + 1e-300))
    return int(moving[-1]) + 1 if moving.size else 0


def spectrum(tau: np.ndarray, sway: np.ndarray, start: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(w in rad/s, amplitude in m) of the sway from sample ``start`` (the free swing when it
    is at least half the record, else all of it): Hann window, zero-padded 8x."""
    if tau.size - start < tau.size // 2:
        start = 0
    y = sway[start:] - np.mean(sway[start:])
    n = y.size
    window = np.hanning(n)
    size = 1 << math.ceil(math.log2(8 * n))
    amplitude = np.abs(np.fft.rfft(y * window, size)) * 2.0 / window.sum()
    dt = (tau[-1] - tau[0]) / (tau.size - 1)
    return np.fft.rfftfreq(size, dt) * math.tau, amplitude


def _peaks(freqs: np.ndarray, amplitude: np.ndarray, floor_factor: float, count: int,
           known: list[float], length: float, dt: float) -> list[float]:
    """The frequencies (rad/s) of the ``count`` most prominent spectral peaks standing
    ``floor_factor`` times above the noise floor (the median) and apart from the ``known``
    modes by SEPARATION resolutions."""
    resolution = math.tau / length
    band = (freqs >= 2.0 * resolution) & (freqs < 0.8 * math.pi / dt)
    below = (freqs > 0.0) & (freqs < 2.0 * resolution)
    if below.any() and (not band.any() or amplitude[below].max() > amplitude[band].max()):
        slowest = float(freqs[below][np.argmax(amplitude[below])])
        raise InputError("record", f"{length:.3g} s is too short: its strongest swing, near "
                                   f"{slowest:.3g} rad/s, is slower than it resolves (record "
                                   f"at least {2.0 * math.tau / max(slowest, 1e-9):.3g} s)")
    if not band.any():
        return []
    floor = float(np.median(amplitude[band]))
    # Local maxima by hand: scipy.signal (find_peaks) takes seconds to import.
    inner = amplitude[1:-1]
    index = 1 + np.flatnonzero((inner > amplitude[:-2]) & (inner >= amplitude[2:])
                               & band[1:-1] & (inner > floor_factor * floor))
    chosen: list[float] = []
    for i in index[np.argsort(amplitude[index])[::-1]]:
        w = float(freqs[i])
        if all(abs(w - k) >= SEPARATION * resolution for k in (*known, *chosen)):
            chosen.append(w)
        if len(chosen) == count:
            break
    return sorted(chosen)


def _check_separated(modes: tuple[float, ...], length: float) -> None:
    """Refuse fitted modes closer than the record resolves (SEPARATION resolutions)."""
    resolution = math.tau / length
    for low, high in itertools.pairwise(modes):
        if high - low < SEPARATION * resolution:
            need = SEPARATION * math.tau / (high - low)
            raise InputError("record", f"{length:.3g} s is too short to separate the modes "
                                       f"near {low:.4g} and {high:.4g} rad/s: record at least "
                                       f"{need:.3g} s")


class _Model:
    """The modal model's design matrix at the frequencies and damping ratios q = (w, zeta):
    per mode its forced response, and (unless the record starts at ``rest``) its free
    cosine and sine; then the sensor's offset. Columns: forced 1..n, cos 1..n, sin 1..n, 1."""

    def __init__(self, tau: np.ndarray, accel: np.ndarray, dt: float, modes: int, *,
                 rest: bool = False) -> None:
        self.tau, self.accel, self.dt, self.n, self.rest = tau, accel, dt, modes, rest
        self._size = 1 << math.ceil(math.log2(2 * tau.size))  # no circular wrap
        self._accel_spectrum = np.fft.rfft(accel, self._size)

    @property
    def width(self) -> int:
        """The number of linear parameters (columns)."""
        return self.n * (1 if self.rest else 3) + 1

    def basis(self, w: float, zeta: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(forced unit-gain eta, free cosine, free sine) of one mode over the record."""
        forced, cos, sin = np.moveaxis(self.batch_basis(np.array([w]), zeta)[0], 1, 0)
        return forced, cos, sin

    def batch_basis(self, w: np.ndarray, zeta: np.ndarray | float) -> np.ndarray:
        """The three columns of :meth:`basis` for each frequency of ``w`` (and damping ratio
        of ``zeta``, one for all or one each): an array (len(w), samples, 3). The forced
        response is the acceleration convolved with the mode's zero-order-hold pulse response
        h(kT) - h((k-1)T) (h its step response), by FFT: scipy.signal's filters would do it by
        recursion, but scipy.signal takes seconds to import."""
        z = np.clip(np.broadcast_to(np.asarray(zeta, dtype=float), np.shape(w)), -0.99,
                    0.99)[:, None]
        w = np.maximum(w, 1e-9)[:, None]
        wd = w * np.sqrt(1.0 - z * z)
        swing = np.exp((-z * w + 1j * wd) * self.tau)  # one complex exp: cos and sin decaying
        cos, sin = swing.real, swing.imag
        step = (1.0 - cos - z * w / wd * sin) / (w * w)  # at the samples k T
        pulse = np.diff(step, axis=1, prepend=0.0)  # h(kT) - h((k-1)T): 0 at k = 0
        size = self._size
        forced = np.fft.irfft(np.fft.rfft(pulse, size, axis=1) * self._accel_spectrum, size,
                              axis=1)[:, :self.tau.size]
        return np.stack([forced, cos, sin], axis=-1)

    def _assemble(self, parts: np.ndarray) -> np.ndarray:
        """The design matrix from the modes' :meth:`batch_basis` rows (n, samples, 3)."""
        used = parts[:, :, :1] if self.rest else parts
        return np.column_stack([*np.transpose(used, (2, 0, 1)).reshape(-1, self.tau.size),
                                np.ones_like(self.tau)])

    def columns(self, w: np.ndarray, zeta: np.ndarray) -> np.ndarray:
        """The design matrix of the linear parameters at these w, zeta."""
        return self._assemble(self.batch_basis(np.asarray(w, dtype=float), zeta))

    def design(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(A, D): the design matrix at q and its derivative by each q_k, D[k] (samples x
        columns). By central differences of the closed-form columns, all in one batched FFT
        (a relative step of 1e-6 leaves errors near 1e-12 of the column)."""
        n, samples = self.n, self.tau.size
        w, zeta = q[:n], q[n:]
        hw, hz = 1e-6 * w, 1e-6
        parts = self.batch_basis(np.concatenate([w, w + hw, w - hw, w, w]),
                                 np.concatenate([zeta, zeta, zeta, zeta + hz, zeta - hz])
                                 ).reshape(5, n, samples, 3)
        by_w = (parts[1] - parts[2]) / (2.0 * hw)[:, None, None]
        by_zeta = (parts[3] - parts[4]) / (2.0 * hz)
        derivative = np.zeros((2 * n, samples, self.width))
        for j in range(n):
            for k, by in ((j, by_w[j]), (n + j, by_zeta[j])):
                derivative[k][:, j] = by[:, 0]
                if not self.rest:
                    derivative[k][:, n + j], derivative[k][:, 2 * n + j] = by[:, 1], by[:, 2]
        return self._assemble(parts[0]), derivative


@dataclass(frozen=True)
class _Solution:
    """A variable-projection optimum: the model, q = (w, zeta), the linear parameters x,
    the residual, the one-sigma uncertainties of q and of the gains, and the gains' sum
    imposed (None: free)."""

    model: _Model
    q: np.ndarray
    x: np.ndarray
    residual: np.ndarray
    sigma_q: np.ndarray
    sigma_gains: np.ndarray
    gain_sum: float | None

    @property
    def cost(self) -> float:
        """The residual's sum of squares."""
        return float(self.residual @ self.residual)

    @property
    def parameters(self) -> int:
        """How many parameters were fitted (the constraints' taken off)."""
        return self.q.size + self.model.width - (self.gain_sum is not None)

    @property
    def gains(self) -> np.ndarray:
        """The modes' gains g_j."""
        return self.x[:self.model.n]

    def check_excited(self, sway: np.ndarray) -> None:
        """InputError for a mode not excited: its gain within EXCITED_SIGMAS of 0, or its
        swing under MIN_SHARE of the largest sway."""
        model, n = self.model, self.model.n
        w, zeta, g, sg = self.q[:n], self.q[n:], self.gains, self.sigma_gains
        free = (np.zeros((2, n)) if model.rest
                else np.stack([self.x[n:2 * n], self.x[2 * n:3 * n]]))
        largest = float(np.max(np.abs(sway - np.median(sway))))
        for j in np.argsort(w):
            forced, cos, sin = model.basis(float(w[j]), float(zeta[j]))
            share = float(np.max(np.abs(g[j] * forced + free[0, j] * cos + free[1, j] * sin)))
            if not (abs(g[j]) >= EXCITED_SIGMAS * sg[j] and share >= MIN_SHARE * largest):
                raise InputError("record", f"the mode near {w[j]:.4g} rad/s is not excited: "
                                           f"its gain {g[j]:.3g} (± {sg[j]:.2g}) swings it "
                                           f"{share * 1e3:.3g} mm at most (at least "
                                           f"{EXCITED_SIGMAS:g} standard deviations and "
                                           f"{MIN_SHARE:.1%} of the largest sway needed)")

    def result(self, sway: np.ndarray, peaks: list[float],
               spectrum: tuple[np.ndarray, np.ndarray]) -> ModalFit:
        """The fit as ModalFit."""
        model, n = self.model, self.model.n
        w, zeta, g = self.q[:n], self.q[n:], self.gains
        sg = self.sigma_gains
        order = np.argsort(w)
        largest = float(np.max(np.abs(sway - np.median(sway))))
        # The uncertainty adds the model's own error: a pendulum swinging by theta runs
        # theta^2 / 16 slower than its small-swing frequency (what the plant's modes are),
        # theta here the largest swing over the lowest mode's equivalent length g / w^2.
        theta = largest * float(np.min(w)) ** 2 / GRAVITY
        sigma_w = np.hypot(self.sigma_q[:n], w * theta * theta / 16.0)
        residual = self.residual
        rms = float(np.sqrt(np.mean(residual ** 2)))
        spread = float(np.linalg.norm(sway - sway.mean()))
        assumed = (("at rest at the start",) if model.rest else ()) + (
            ("gains sum to ±1 (the hook's offset from the trolley)",)
            if self.gain_sum is not None else ())
        return ModalFit(
            modes=tuple(float(w[j]) for j in order),
            damping_ratios=tuple(float(zeta[j]) for j in order),
            gains=tuple(float(g[j]) for j in order),
            uncertainty={"modes": tuple(float(sigma_w[j]) for j in order),
                         "damping_ratios": tuple(float(self.sigma_q[n + j]) for j in order),
                         "gains": tuple(float(sg[j]) for j in order)},
            fit_rms=rms,
            fit_percent=100.0 * (1.0 - float(np.linalg.norm(residual)) / spread) if spread
            else 0.0,
            peaks=tuple(peaks), samples=int(sway.size), duration=float(model.tau[-1]),
            t=model.tau, sway=sway, fitted=sway - residual, spectrum=spectrum,
            assumed=assumed)


class _Projection:
    """Variable projection (Golub and Pereyra) of the sway on a :class:`_Model`: the
    residual r(q) = y - A(q) x(q) with x(q) the linear least-squares solution, optionally
    under the constraint that the gains sum to ``gain_sum`` (x = T z + x0), and its exact
    Jacobian from A's derivatives. scipy.optimize.least_squares then works in the 2n
    nonlinear parameters alone, each step one batched evaluation."""

    def __init__(self, model: _Model, sway: np.ndarray, gain_sum: float | None) -> None:
        self.model, self.sway, self.gain_sum = model, sway, gain_sum
        width, n = model.width, model.n
        self.offset = np.zeros(width)
        self.map = np.eye(width)
        if gain_sum is not None:  # g_n = gain_sum - (g_1 + ... + g_n-1)
            self.offset[n - 1] = gain_sum
            self.map[n - 1, :n - 1] = -1.0
            self.map = np.delete(self.map, n - 1, axis=1)
        self._cached: tuple[bytes, tuple[np.ndarray, ...]] | None = None

    def _at(self, q: np.ndarray) -> tuple[np.ndarray, ...]:
        """(A, D, Q, R, x, r) at q, kept for the Jacobian of the same q."""
        key = q.tobytes()
        if self._cached is None or self._cached[0] != key:
            a, d = self.model.design(q)
            b = a @ self.map
            target = self.sway - a @ self.offset
            qb, rb = np.linalg.qr(b)
            z = np.linalg.lstsq(rb, qb.T @ target, rcond=None)[0]
            x = self.map @ z + self.offset
            self._cached = key, (a, d, qb, rb, x, self.sway - a @ x)
        return self._cached[1]

    def residual(self, q: np.ndarray) -> np.ndarray:
        return self._at(q)[-1]

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """dr/dq_k = -P (D_k x) - (B^+)^T (D_k T)^T r, B = A T, P the projection off B."""
        _, d, qb, rb, x, r = self._at(q)
        moved = d @ x  # (2n, samples)
        moved -= (moved @ qb) @ qb.T
        turned = np.einsum("ksc,s->kc", d, r) @ self.map  # (2n, linear)
        back = qb @ np.linalg.lstsq(rb.T, turned.T, rcond=None)[0]
        jac: np.ndarray = -(moved.T + back)
        return jac

    def solve(self, start: np.ndarray, low: np.ndarray, high: np.ndarray) -> _Solution:
        """The optimum from ``start`` within the bounds, with its uncertainties:
        cov = s^2 (J^T J)^-1 over all parameters (J of the model's output by q and z, s^2
        the residual's variance), valid for white sensor noise."""
        from scipy.optimize import least_squares  # 0.2 s to import: only when fitting

        start = np.clip(start, low, high)
        q = np.asarray(least_squares(self.residual, start, jac=self.jacobian, bounds=(low, high),
                                     method="trf", x_scale="jac").x)
        a, d, _, _, x, r = self._at(q)
        full = np.column_stack([(d @ x).T, a @ self.map])
        dof = max(1, r.size - full.shape[1])
        cov = np.linalg.pinv(full.T @ full) * float(r @ r) / dof
        sigma = np.sqrt(np.abs(np.diag(cov)))
        n = self.model.n
        linear = cov[q.size:, q.size:]
        gains = np.sqrt(np.abs(np.diag(self.map @ linear @ self.map.T)))[:n]
        return _Solution(self.model, q, x, r, sigma[:q.size], gains, self.gain_sum)
