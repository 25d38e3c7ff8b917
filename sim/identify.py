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
whole record costs tens of microseconds). The frequencies w_j, damping ratios zeta_j and gains
g_j (with c_j, s_j, y0) are fitted by scipy.optimize.least_squares, started from the peaks of
the sway's spectrum (a Hann-windowed, zero-padded FFT of the free swing) for the strongest
mode; then, one at a time, from the frequency at which one more mode explains most of what the
fit leaves (a grid 2 % apart, each point a linear solve; a weak, damped mode hides under a
strong one's leakage and fades long before the spectrum's window closes), kept when the fit
with it finds it excited. Each parameter's
uncertainty (one standard deviation) comes from the Jacobian at the optimum,
cov = s^2 (J^T J)^-1 with s^2 the residual variance: valid for white sensor noise.

Refused (InputError, exit 2) rather than fitted: a record too short to separate the modes found
(their spacing under two spectral resolutions 2 pi / T), a requested mode whose peak the
spectrum does not show, or a fitted mode whose gain is not four standard deviations above zero
(not excited).
"""

from __future__ import annotations

import contextlib
import itertools
import math
from dataclasses import dataclass, field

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
#: Modes closer than this many spectral resolutions (2 pi / record length) are not separated.
SEPARATION = 2.0
#: At least this many samples make a record.
MIN_SAMPLES = 32
#: Starting damping ratio of every mode (a crane's sway is lightly damped).
START_DAMPING = 0.01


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
    while len(peaks) < wanted:
        # A weak, damped mode hides under a strong one's leakage and fades before the
        # spectrum's window ends: search instead for the frequency at which one more mode
        # explains most of what the fit leaves, and keep it if the fit finds it excited.
        candidate = _best_added_mode(tau, accel, dt, sway, fit)
        found: ModalFit | None = None
        if candidate is not None:
            with contextlib.suppress(InputError):  # the candidate is not excited
                found = _fit(tau, accel, dt, sway, sorted([*peaks, candidate]))
        if found is None or candidate is None:
            if mode_count is None:
                break
            raise InputError("record", f"{len(peaks)} mode(s) found, {mode_count} wanted: a "
                                       "mode is not excited (a longer or livelier excitation, "
                                       "or fewer modes)")
        fit, peaks = found, sorted([*peaks, candidate])
    _check_separated(fit.modes, length)
    return fit


def _best_added_mode(tau: np.ndarray, accel: np.ndarray, dt: float, sway: np.ndarray,
                     fit: ModalFit) -> float | None:
    """The frequency (rad/s), on a grid GRID_STEP apart up to half the Nyquist frequency and
    SEPARATION resolutions from the modes of ``fit``, at which a further mode (START_DAMPING;
    the fitted ones as fitted) leaves the least residual with the linear parameters solved;
    None if there is no room."""
    known = list(fit.modes)
    resolution = math.tau / (tau[-1] + dt)
    top = 0.5 * math.pi / dt
    grid = [float(w) for w in np.exp(np.arange(math.log(2.0 * resolution), math.log(top),
                                               math.log1p(GRID_STEP)))
            if all(abs(w - k) >= SEPARATION * resolution for k in known)]
    if not grid:
        return None
    model = _Model(tau, accel, dt, len(known))
    q, _ = np.linalg.qr(model.columns(np.array(known), np.array(fit.damping_ratios)))
    left = sway - q @ (q.T @ sway)  # what the fit's modes, as fitted, cannot explain
    # Every candidate at once (its three columns, made orthogonal to the fitted ones): the
    # cost drop of each is left^T N (N^T N)^-1 N^T left, a 3 x 3 solve per candidate.
    columns = model.batch_basis(np.array(grid), START_DAMPING)  # (candidates, samples, 3)
    columns = columns - q @ (q.T @ columns)
    transposed = np.swapaxes(columns, 1, 2)
    gram = transposed @ columns
    projection = transposed @ left
    drop = np.sum(projection * np.linalg.solve(
        gram + 1e-12 * np.trace(gram, axis1=1, axis2=2)[:, None, None] * np.eye(3),
        projection[..., None])[..., 0], axis=1)
    return grid[int(np.argmax(drop))]


def _fit(tau: np.ndarray, accel: np.ndarray, dt: float, sway: np.ndarray,
         peaks: list[float]) -> ModalFit:
    """The least-squares fit of the modal model started at ``peaks``; InputError when a
    mode comes out not excited.

    First by variable projection over the frequencies and damping ratios alone (the linear
    parameters solved for at each step, within 20 % of each peak and a damping ratio of at most
    MAX_DAMPING), then all parameters together from there, whose Jacobian gives the
    uncertainties."""
    from scipy.optimize import least_squares  # 0.2 s to import: only when fitting

    model = _Model(tau, accel, dt, len(peaks))
    start = np.array([*peaks, *([START_DAMPING] * len(peaks))])
    low = np.array([*(0.8 * w for w in peaks), *([0.0] * len(peaks))])
    high = np.array([*(1.2 * w for w in peaks), *([MAX_DAMPING] * len(peaks))])

    def projected(q: np.ndarray) -> np.ndarray:
        return model.projected(q, sway)

    def residual_of(p: np.ndarray) -> np.ndarray:
        r: np.ndarray = model.response(p) - sway
        return r

    q = least_squares(projected, start, bounds=(low, high), method="trf", x_scale="jac").x
    start = np.concatenate([q, model.linear(q, sway)])
    free = np.full(start.size - low.size, np.inf)
    full = least_squares(residual_of, start, x_scale="jac", method="trf",
                         bounds=(np.concatenate([low, -free]), np.concatenate([high, free])))
    p, residual = np.asarray(full.x), np.asarray(full.fun)
    jac = np.asarray(full.jac)  # dense: the problem is small
    variance = float(residual @ residual) / max(1, sway.size - p.size)
    sigma = np.sqrt(np.abs(np.diag(np.linalg.pinv(jac.T @ jac))) * variance)
    return model.result(p, sigma, sway, residual, peaks, spectrum(tau, sway, _free_start(accel)))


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
    """The modal model's response for a parameter vector p = (w, zeta, g, c, s, y0)."""

    def __init__(self, tau: np.ndarray, accel: np.ndarray, dt: float, modes: int) -> None:
        self.tau, self.accel, self.dt, self.n = tau, accel, dt, modes
        self._size = 1 << math.ceil(math.log2(2 * tau.size))  # no circular wrap
        self._accel_spectrum = np.fft.rfft(accel, self._size)

    def split(self, p: np.ndarray) -> tuple[np.ndarray, ...]:
        n = self.n
        return p[:n], p[n:2 * n], p[2 * n:3 * n], p[3 * n:4 * n], p[4 * n:5 * n], p[5 * n:]

    def basis(self, w: float, zeta: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(forced unit-gain eta, free cosine, free sine) of one mode over the record."""
        forced, cos, sin = np.moveaxis(self.batch_basis(np.array([w]), zeta)[0], 1, 0)
        return forced, cos, sin

    def batch_basis(self, w: np.ndarray, zeta: float) -> np.ndarray:
        """The three columns of :meth:`basis` for each frequency of ``w``: an array (len(w),
        samples, 3). The forced response is the acceleration convolved with the mode's
        zero-order-hold pulse response h(kT) - h((k-1)T) (h its step response), by FFT:
        scipy.signal's filters would do it by recursion, but scipy.signal takes seconds to
        import."""
        zeta = min(max(zeta, 0.0), 0.99)
        w = np.maximum(w, 1e-9)[:, None]
        wd = w * math.sqrt(1.0 - zeta * zeta)
        decay = np.exp(-zeta * w * self.tau)
        cos, sin = decay * np.cos(wd * self.tau), decay * np.sin(wd * self.tau)
        step = (1.0 - cos - zeta * w / wd * sin) / (w * w)  # at the samples k T
        pulse = np.diff(step, axis=1, prepend=0.0)  # h(kT) - h((k-1)T): 0 at k = 0
        size = self._size
        forced = np.fft.irfft(np.fft.rfft(pulse, size, axis=1) * self._accel_spectrum, size,
                              axis=1)[:, :self.tau.size]
        return np.stack([forced, cos, sin], axis=-1)

    def columns(self, w: np.ndarray, zeta: np.ndarray) -> np.ndarray:
        """The design matrix of the linear parameters (g, c, s, y0) at these w, zeta."""
        parts = [self.basis(float(wj), float(zj)) for wj, zj in zip(w, zeta, strict=True)]
        cols = [p[0] for p in parts] + [p[1] for p in parts] + [p[2] for p in parts]
        return np.column_stack([*cols, np.ones_like(self.tau)])

    def response(self, p: np.ndarray) -> np.ndarray:
        w, zeta, g, c, s, y0 = self.split(p)
        response: np.ndarray = self.columns(w, zeta) @ np.concatenate([g, c, s, y0])
        return response

    def linear(self, q: np.ndarray, sway: np.ndarray) -> np.ndarray:
        """The linear parameters (g, c, s, y0) that fit best at q = (w, zeta)."""
        solution: np.ndarray = np.linalg.lstsq(self.columns(q[:self.n], q[self.n:]), sway,
                                               rcond=None)[0]
        return solution

    def projected(self, q: np.ndarray, sway: np.ndarray) -> np.ndarray:
        """The residual at q = (w, zeta) with the best linear parameters (variable
        projection)."""
        columns = self.columns(q[:self.n], q[self.n:])
        fitted = columns @ np.linalg.lstsq(columns, sway, rcond=None)[0]
        return np.asarray(fitted - sway)

    def result(self, p: np.ndarray, sigma: np.ndarray, sway: np.ndarray,
               residual: np.ndarray, peaks: list[float],
               spectrum: tuple[np.ndarray, np.ndarray]) -> ModalFit:
        w, zeta, g, c, s, _ = self.split(p)
        sw, sz, sg, *_ = self.split(sigma)
        order = np.argsort(w)
        largest = float(np.max(np.abs(sway - np.median(sway))))
        for j in order:
            forced, cos, sin = self.basis(float(w[j]), float(zeta[j]))
            share = float(np.max(np.abs(g[j] * forced + c[j] * cos + s[j] * sin)))
            if not (abs(g[j]) >= EXCITED_SIGMAS * sg[j] and share >= MIN_SHARE * largest):
                raise InputError("record", f"the mode near {w[j]:.4g} rad/s is not excited: "
                                           f"its gain {g[j]:.3g} (± {sg[j]:.2g}) swings it "
                                           f"{share * 1e3:.3g} mm at most (at least "
                                           f"{EXCITED_SIGMAS:g} standard deviations and "
                                           f"{MIN_SHARE:.1%} of the largest sway needed)")
        rms = float(np.sqrt(np.mean(residual ** 2)))
        spread = float(np.linalg.norm(sway - sway.mean()))
        return ModalFit(
            modes=tuple(float(w[j]) for j in order),
            damping_ratios=tuple(float(zeta[j]) for j in order),
            gains=tuple(float(g[j]) for j in order),
            uncertainty={"modes": tuple(float(sw[j]) for j in order),
                         "damping_ratios": tuple(float(sz[j]) for j in order),
                         "gains": tuple(float(sg[j]) for j in order)},
            fit_rms=rms,
            fit_percent=100.0 * (1.0 - float(np.linalg.norm(residual)) / spread) if spread
            else 0.0,
            peaks=tuple(peaks), samples=int(sway.size), duration=float(self.tau[-1]),
            t=self.tau, sway=sway, fitted=sway + residual, spectrum=spectrum)
