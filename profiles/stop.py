"""A shaped stop: the fastest sampled deceleration to rest that leaves no sway at the modes.

The load's modes are seen through the setpoints the way the sampler's commands are: setpoint
v_k, sent at t_k = k Ts, is a velocity step of v_k - v_{k-1} at t_k, i.e. an acceleration
impulse, and each mode (unit input gain, as in cfstream.sim.modal)

    eta'' + 2 zeta w eta' + w^2 eta = a(t)

takes it as a jump of eta' by the step. Between ticks a mode oscillates freely, so its state
is one complex phasor c with eta(tau) = Re(c exp(lambda tau)), lambda = -zeta w + j w_d
(sim.modal.free_phasor); a step dv adds -j dv / w_d to c and a tick multiplies c by
R = exp(lambda Ts). This model is exact for the setpoints, and a drive that follows them
linearly (first-order hold, a velocity-loop lag, a dead time) only filters the same motion
through a fixed LTI filter: a sequence that leaves every phasor at zero leaves the real load
at rest too, once the filter has settled. (A drive that reaches a small step sooner than Ts,
as a rate-limited loop does, departs from it slightly; sim.stepper measures by how much.)

:class:`SwayState` carries the phasors tick by tick (the streamer feeds it every setpoint it
sends); :func:`shaped_stop` plans from one. The stop's setpoints u_0 .. u_{N-1}, then u_N = 0
(rest from then on), are v_0 (the last setpoint sent) plus the steps d_0 .. d_N, and the
phasor after the last step is R^N (c + g sum_i d_i R^-i), g = -j / w_d. So "at rest with no
sway" is linear: sum_i d_i = -v_0, and sum_i d_i R^-i = -c / g per mode (real and imaginary
part), with |d_i| <= a_max Ts as bounds and |u_i| <= v_max as rows (added only when a
plan needs them: from the plateau a stop may want to speed up first). Whether N ticks
suffice is that linear program's feasibility (HiGHS, through highspy: one model for every
N, each N a change of bounds, each solve warm-started from the last basis, a few
milliseconds in all). A plan of N ticks
followed by a zero is one of N + 1, so feasibility is monotone in N, and the fewest ticks
are found by galloping from a guess (the ramp's ceil(|v_0| / (a_max Ts)) ticks and half a
period of the slowest mode), then bisection.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from cfstream.errors import PlanError
from cfstream.profiles.validate import positive

#: The LP plans inside the limits shrunk by this (relative), so that HiGHS's feasibility
#: tolerance (FEASIBILITY, absolute) cannot put a setpoint above a limit the watchdog checks
#: to 1e-9 (relative): 1e-7 of a_max Ts = 0.0237 m/s is 2.4e-9 m/s, above 1e-10.
MARGIN = 1e-7
#: HiGHS's primal feasibility tolerance (m/s): the error allowed in the equalities, i.e. a
#: residual velocity of this order in a mode, 1e-10 m/s / 1.45 rad/s = 0.07 nm of sway.
FEASIBILITY = 1e-10
#: Modal amplitude (m) a stop may leave per mode, by default: what the sampled command of a
#: move run to its end leaves in this model anyway (the paper's 4 m move: 1.5e-6 and 3.5e-6;
#: hook sway gains 0.73 and 0.27, so at most 0.001 cm of hook sway). Asking for exactly zero
#: (tolerance=0) near the end of a move makes the fastest stop chatter for a few ticks to
#: cancel that rounding, and the chatter's small steps are followed less exactly by a
#: rate-limited drive than the rounding it cancels (0.05 cm measured, against 0.0006 cm).
TOLERANCE = 1e-5
#: Most ticks a stop may take (about 35 s at 35 ms): bounds the LP's size and time.
MAX_TICKS = 1000
#: Periods of the slowest mode a stop may take beyond the ramp's time, by default: a sway
#: that needs more is not stopped by shaping (the caller ramps instead, and says so).
HORIZON_PERIODS = 3.0


@dataclass(frozen=True)
class StopModes:
    """The modes the stop shapes, sampled at the tick period.

    Parameters
    ----------
    frequencies : tuple of float
        Undamped natural frequencies w_j (rad/s), each below pi / period.
    damping_ratio : float
        Modal damping ratio zeta of every mode, 0 <= zeta < 1.
    period : float
        The tick period Ts (s).
    """

    frequencies: tuple[float, ...]
    damping_ratio: float
    period: float
    poles: np.ndarray = field(init=False, repr=False, compare=False)
    rotation: np.ndarray = field(init=False, repr=False, compare=False)
    step_gain: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        positive("period", self.period)
        if not self.frequencies:
            raise ValueError("at least one mode is needed")
        for w in self.frequencies:
            if not (math.isfinite(w) and 0.0 < w < math.pi / self.period):
                raise ValueError(f"mode {w!r} rad/s must be positive and below pi/period")
        if not 0.0 <= self.damping_ratio < 1.0:
            raise ValueError(f"damping_ratio must be in [0, 1), got {self.damping_ratio!r}")
        undamped = np.asarray(self.frequencies, dtype=float)
        wd = undamped * math.sqrt(1.0 - self.damping_ratio**2)
        poles = -self.damping_ratio * undamped + 1j * wd
        object.__setattr__(self, "poles", poles)
        object.__setattr__(self, "rotation", np.exp(poles * self.period))
        object.__setattr__(self, "step_gain", -1j / wd)

    @classmethod
    def of_design(cls, design: tuple[float, ...], configured: tuple[float, ...],
                  damping_ratio: float, period: float) -> StopModes:
        """The modes a stop of a move designed for ``design`` shapes: damped by the axis's
        configured ``damping_ratio`` only where they are the axis's ``configured`` modes (a
        job's own modes, or those of another hoist, carry no measured damping)."""
        same = tuple(design) == tuple(configured)
        return cls(tuple(design), damping_ratio if same else 0.0, period)


class SwayState:
    """The modal phasors the setpoints sent so far have put into the load, tick by tick.

    Starts at rest (or from given phasors). :meth:`send` takes each setpoint as it leaves:
    its step from the previous one, then one tick of free motion. ``phasors`` are then the
    modes' state at the next tick, before that tick's setpoint.
    """

    def __init__(self, modes: StopModes, phasors: np.ndarray | None = None,
                 velocity: float = 0.0) -> None:
        self.modes = modes
        self.velocity = float(velocity)  #: the last setpoint sent (m/s)
        # plain Python complex numbers: one setpoint per tick costs less than numpy's calls
        self._rotation = [complex(r) for r in modes.rotation]
        self._gain = [complex(g) for g in modes.step_gain]
        self._state = ([0j] * len(self._rotation) if phasors is None
                       else [complex(c) for c in phasors])

    def send(self, setpoint: float, ticks: int = 1) -> None:
        """Setpoint ``setpoint`` leaves now and is held ``ticks`` ticks."""
        step = setpoint - self.velocity
        self.velocity = setpoint
        state = self._state
        for j, (r, g) in enumerate(zip(self._rotation, self._gain, strict=True)):
            state[j] = (state[j] + g * step) * (r if ticks == 1 else r**ticks)

    def phasors_now(self) -> list[complex]:
        """The phasors themselves, not a copy: an observer (profiles/observer.py) corrects
        them in place, at the cost of a few Python operations per tick."""
        return self._state

    def current(self) -> np.ndarray:
        """The phasors now (a copy)."""
        phasors: np.ndarray = np.array(self._state, dtype=complex)
        return phasors

    def amplitudes(self) -> np.ndarray:
        """|c_j| per mode: each mode's oscillation amplitude if the velocity were held."""
        amplitudes: np.ndarray = np.abs(self.current())
        return amplitudes


@dataclass(frozen=True)
class ShapedStop:
    """A planned stop: setpoints u_0 .. u_{N-1} and the closing 0.0, and what they do."""

    setpoints: np.ndarray  #: read-only; the last is exactly 0.0
    displacement: float  #: m, sum of the setpoints times Ts (the position change)
    residual: tuple[float, ...]  #: |phasor| per mode left at rest (numerical precision)

    @property
    def ticks(self) -> int:
        """Ticks until the setpoint is 0 (the length without the closing 0.0)."""
        return len(self.setpoints) - 1


@dataclass(frozen=True)
class NoShapedStop:
    """Why no shaped stop was found; the caller ramps instead."""

    reason: str


def shaped_stop(modes: StopModes, phasors: np.ndarray, v0: float, v_max: float,
                a_max: float, *, horizon: float | None = None,
                tolerance: float = TOLERANCE) -> ShapedStop | NoShapedStop:
    """The fastest setpoints from ``v0`` (the last one sent) to rest that leave every mode's
    phasor within ``tolerance`` (m, TOLERANCE by default; 0: zero to numerical precision),
    within |v| <= v_max and |dv| <= a_max Ts per tick.

    ``phasors`` is the modes' state now (:class:`SwayState`), before this tick's setpoint;
    v0 = 0 with non-zero phasors cancels a sway from rest. ``horizon`` (s) bounds the stop's
    duration (default: the ramp's time plus HORIZON_PERIODS periods of the slowest mode,
    at most MAX_TICKS ticks); a stop that needs longer is a :class:`NoShapedStop`.

    >>> m = StopModes((1.4515, 2.6065), 0.0, 0.035)
    >>> stop = shaped_stop(m, np.zeros(2, dtype=complex), 0.339, 0.339, 0.678)
    >>> stop.ticks > 0.339 / (0.678 * 0.035), max(stop.residual) <= TOLERANCE
    (True, True)
    """
    v_max, a_max = positive("v_max", v_max), positive("a_max", a_max)
    if not (math.isfinite(v0) and abs(v0) <= v_max * (1.0 + 1e-9)):
        return NoShapedStop(f"velocity {v0!r} m/s is beyond v_max {v_max:g} m/s")
    phasors = np.asarray(phasors, dtype=complex)
    if phasors.shape != (len(modes.frequencies),) or not np.all(np.isfinite(phasors)):
        return NoShapedStop("the sway state is not one finite phasor per mode")
    period = modes.period
    ramp = _ramp_ticks(v0, a_max, period)
    limit = _tick_limit(modes, ramp, horizon)
    program = _StopProgram(modes, phasors, v0, v_max * (1.0 - MARGIN),
                           a_max * period * (1.0 - MARGIN), limit, tolerance)
    at_once = program.result(np.zeros(0))  # one step to rest, if that leaves little enough
    if ramp <= 1 and max(at_once.residual) <= tolerance:
        return at_once
    # N + 1 steps of at most a_max Ts reach rest from v0: N >= ramp - 1. The guess: the ramp
    # and half a period of the slowest mode, about what the fastest stop from full speed
    # with no sway takes (the paper's crane: 77 ticks for 79).
    guess = ramp + round(math.pi / (min(modes.frequencies) * period))
    ticks = program.fewest(guess, ramp - 2)
    while ticks is not None and (over := program.over_v_max(ticks)).size:
        # Cancelling the sway this fast would need a speed beyond v_max (from the plateau,
        # say): bound the velocity where the plan broke it, and search again from there.
        program.bound_velocity(over)
        ticks = program.fewest(ticks, ticks - 1)
    if ticks is None:
        return NoShapedStop(f"no stop within {limit * period:.3g} s cancels the sway (modes "
                            f"{', '.join(f'{w:.4g}' for w in modes.frequencies)} rad/s, "
                            f"|phasors| {', '.join(f'{abs(c):.3g}' for c in phasors)}, "
                            f"from {v0:.4g} m/s)")
    return program.result(program.velocities(ticks))


def longest_stop(modes: StopModes, v_max: float, a_max: float) -> int:
    """The most ticks a :func:`shaped_stop` with the default horizon takes, from any velocity
    within v_max (the streamer sizes its records by it)."""
    return _tick_limit(modes, _ramp_ticks(v_max, a_max, modes.period), None) + 1


def _ramp_ticks(v0: float, a_max: float, period: float) -> int:
    """Steps of the a_max ramp from v0 to rest: its setpoints, the closing 0.0 included."""
    return math.ceil(abs(v0) / (a_max * period) - 1e-9)


def _tick_limit(modes: StopModes, ramp: int, horizon: float | None) -> int:
    """The most ticks a stop may take: ``horizon`` s, by default the ramp's ``ramp`` ticks
    plus HORIZON_PERIODS periods of the slowest mode; at most MAX_TICKS, at least the ramp."""
    if horizon is None:
        horizon = ramp * modes.period + HORIZON_PERIODS * math.tau / min(modes.frequencies)
    return min(MAX_TICKS, max(ramp, math.floor(horizon / modes.period + 1e-9)))


class _StopProgram:
    """The LP of a stop (module docstring) over the velocity steps d_0 .. d_limit, one HiGHS
    model for every N: a stop of N ticks fixes d_i = 0 for i > N (a bound change), and each
    solve starts from the last basis (dual simplex, warm), so a search costs a few ms."""

    def __init__(self, modes: StopModes, phasors: np.ndarray, v0: float, v_max: float,
                 step: float, limit: int, tolerance: float) -> None:
        import highspy  # imported where used: it is not needed unless a move is stopped

        self._highspy = highspy
        self.modes, self.phasors, self.v0 = modes, phasors, v0
        self.v_max, self.step, self.limit = v_max, step, limit
        self.highs = highspy.Highs()  # type: ignore[no-untyped-call]  # highspy's untyped
        self.highs.setOptionValue("output_flag", False)
        self.highs.setOptionValue("primal_feasibility_tolerance", FEASIBILITY)
        # each solve starts from the last basis; presolving again costs more than it saves
        self.highs.setOptionValue("presolve", "off")
        count = limit + 1
        # sum_i d_i = -v0 (at rest after the last step); sum_i d_i R^-i = -c / g per mode
        powers = modes.rotation[:, None] ** -np.arange(count, dtype=float)[None, :]
        rows = np.vstack([np.ones(count), powers.real, powers.imag])
        target = -phasors / modes.step_gain
        rhs = np.concatenate([[-v0], target.real, target.imag])
        # |real|, |imaginary| <= tolerance / sqrt(2) in phasor units keeps |phasor| within
        # it; in the rows' units (phasor / g), less what HiGHS may exceed them by
        per_mode = np.maximum(0.0, tolerance / math.sqrt(2.0) / np.abs(modes.step_gain)
                              - 10 * FEASIBILITY)
        slack = np.concatenate([[0.0], per_mode, per_mode])
        lp = highspy.HighsLp()
        lp.num_col_, lp.num_row_ = count, len(rows)
        lp.col_cost_ = np.zeros(count)
        lp.col_lower_, lp.col_upper_ = np.full(count, -step), np.full(count, step)
        lp.row_lower_, lp.row_upper_ = rhs - slack, rhs + slack
        matrix = lp.a_matrix_
        matrix.format_ = highspy.MatrixFormat.kColwise
        matrix.start_ = np.arange(0, len(rows) * (count + 1), len(rows), dtype=np.int32)
        matrix.index_ = np.tile(np.arange(len(rows), dtype=np.int32), count)
        matrix.value_ = rows.T.ravel()
        self.highs.passModel(lp)
        self._columns = np.arange(count, dtype=np.int32)
        self._bounded = np.zeros(count, dtype=bool)  # velocities bounded by a row

    def fewest(self, guess: int, low: int) -> int | None:
        """The fewest ticks N > ``low`` (known infeasible) of a feasible stop, None if none
        within the limit: galloping from ``guess`` (steps 1, 2, 4, ... down while feasible,
        up while not), then bisection; a good guess costs three solves."""
        high = min(max(guess, low + 1), self.limit)
        step = 1
        if self._feasible(high):
            while high - step > low:
                if not self._feasible(high - step):
                    low = high - step
                    break
                high, step = high - step, 2 * step
        else:
            low = high
            while True:
                if low >= self.limit:
                    return None
                probe = min(self.limit, low + step)
                if self._feasible(probe):
                    high = probe
                    break
                low, step = probe, 2 * step
        while high - low > 1:
            middle = (low + high) // 2
            if self._feasible(middle):
                high = middle
            else:
                low = middle
        self._feasible(high)  # leave the solution of N = high in the model
        return high

    def _feasible(self, ticks: int) -> bool:
        upper = np.where(self._columns <= ticks, self.step, 0.0)
        self.highs.changeColsBounds(len(upper), self._columns, -upper, upper)
        self.highs.run()
        return bool(self.highs.getModelStatus() == self._highspy.HighsModelStatus.kOptimal)

    def velocities(self, ticks: int) -> np.ndarray:
        """u_0 .. u_{ticks-1} of the solution in the model (steps clipped to the limits their
        solve kept to within FEASIBILITY)."""
        steps = np.clip(np.asarray(self.highs.getSolution().col_value[:ticks], dtype=float),
                        -self.step, self.step)
        velocities: np.ndarray = np.clip(self.v0 + np.cumsum(steps), -self.v_max, self.v_max)
        return velocities

    def over_v_max(self, ticks: int) -> np.ndarray:
        """The ticks where the solution in the model goes beyond v_max by more than HiGHS's
        tolerance (each such tick then gets its row: cutting planes, few in practice)."""
        steps = np.asarray(self.highs.getSolution().col_value[:ticks], dtype=float)
        over = np.abs(self.v0 + np.cumsum(steps)) > self.v_max + 10 * FEASIBILITY
        return np.flatnonzero(over & ~self._bounded[:ticks])

    def bound_velocity(self, ticks: np.ndarray) -> None:
        """Add |v0 + d_0 + .. + d_i| <= v_max for each i of ``ticks`` (a row of cumulative
        sums each)."""
        starts = np.concatenate([[0], np.cumsum(ticks[:-1] + 1)]).astype(np.int32)
        index = np.concatenate([np.arange(k + 1, dtype=np.int32) for k in ticks])
        self.highs.addRows(len(ticks), np.full(len(ticks), -self.v_max - self.v0),
                           np.full(len(ticks), self.v_max - self.v0), len(index), starts,
                           index, np.ones(len(index)))
        self._bounded[ticks] = True

    def result(self, values: np.ndarray) -> ShapedStop:
        """The plan of the setpoints ``values``, with its displacement and residuals."""
        sway = SwayState(self.modes, self.phasors, self.v0)
        for v in values:
            sway.send(float(v))
        sway.send(0.0, 0)
        sequence = np.append(values, 0.0)
        sequence.flags.writeable = False
        return ShapedStop(sequence, float(np.sum(values)) * self.modes.period,
                          tuple(float(a) for a in sway.amplitudes()))


def ramp_to_rest(v0: float, a_max: float, period: float) -> np.ndarray:
    """The a_max ramp from ``v0`` to rest, one a_max Ts step toward zero per tick, ending
    with 0.0 (the watchdog's controlled stop, as a sequence)."""
    step = a_max * period
    ramp, v = [], float(v0)
    while v:
        v = 0.0 if abs(v) <= step else v - math.copysign(step, v)
        ramp.append(v)
    sequence = np.array(ramp or [0.0])
    sequence.flags.writeable = False
    return sequence


@dataclass(frozen=True)
class StoppedSequence:
    """A planned sequence stopped at tick ``tick``: what is sent, and which stop it got."""

    setpoints: np.ndarray  #: the planned setpoints before ``tick``, then the stop's
    tick: int  #: the first tick of the stop
    kind: str  #: ``shaped`` or ``ramp``
    reason: str | None  #: why a shaped stop asked for is a ramp; None otherwise

    @property
    def at_rest(self) -> int:
        """The tick whose setpoint is the stop's closing 0.0."""
        return len(self.setpoints) - 1


def stop_sequence(setpoints: np.ndarray, tick: int, modes: StopModes, v_max: float,
                  a_max: float, *, shaped: bool = True,
                  start: SwayState | None = None) -> StoppedSequence:
    """``setpoints`` stopped at ``tick`` (0 <= tick < len): those before it sent, then the
    shaped stop from the sway they left (the ramp where none exists, or with shaped=False):
    what the streamer sends when the operator stops a move then. ``start``: the sway the
    load carried before the first setpoint, at rest (a step of a job; of ``modes``)."""
    sent = np.asarray(setpoints, dtype=float)[:tick]
    sway = SwayState(modes) if start is None else SwayState(modes, start.current(), 0.0)
    for v in sent:
        sway.send(float(v))
    reason = None
    if shaped:
        found = shaped_stop(modes, sway.current(), sway.velocity, v_max, a_max)
        if isinstance(found, ShapedStop):
            return StoppedSequence(np.concatenate([sent, found.setpoints]), tick, "shaped",
                                   None)
        reason = f"no shaped stop: {found.reason}"
    ramp = ramp_to_rest(sway.velocity, a_max, modes.period)
    return StoppedSequence(np.concatenate([sent, ramp]), tick, "ramp", reason)


def check_stop_at(stop_at: float, duration: float, key: str) -> None:
    """Refuse (PlanError at ``key``) a stop time that is not a number of seconds within the
    move's planned ``duration``."""
    if not (math.isfinite(stop_at) and stop_at >= 0.0):
        raise PlanError(key, f"must be a finite number of seconds >= 0, got {stop_at!r}")
    if stop_at > duration:
        raise PlanError(key, f"{stop_at:g} s is beyond the move's planned duration "
                             f"{duration:.6g} s; nothing moved")
