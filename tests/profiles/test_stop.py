"""The shaped stop's planner: zero residual from any state, the limits kept, the fewest ticks
(checked against an independent LP one tick shorter), and no plan where none exists."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog

from cfstream.errors import PlanError
from cfstream.profiles.stop import (
    TOLERANCE,
    NoShapedStop,
    ShapedStop,
    StopModes,
    SwayState,
    check_stop_at,
    ramp_to_rest,
    shaped_stop,
    stop_sequence,
)
from cfstream.sim.crane import CraneParams, crane_linear_model, crane_modes
from cfstream.sim.drive_model import DriveModel
from cfstream.sim.stepper import CraneStepper
from cfstream.streamer.loop.watchdog import LIMIT_TOLERANCE

PERIOD, V_MAX, A_MAX = 0.035, 0.339, 0.678
PAPER = StopModes(crane_modes(CraneParams()), 0.0, PERIOD)

states = st.tuples(
    st.floats(-V_MAX, V_MAX),  # v0
    st.lists(st.floats(0.0, 0.08), min_size=2, max_size=2),  # |phasor| per mode
    st.lists(st.floats(0.0, math.tau), min_size=2, max_size=2),  # phase per mode
    st.sampled_from([0.0, 0.02]),  # damping ratio
)


def keeps_limits(stop: ShapedStop, v0: float, v_max: float, a_max: float,
                 period: float) -> None:
    v = stop.setpoints
    assert v[-1] == 0.0
    assert np.all(np.abs(v) <= v_max * (1 + LIMIT_TOLERANCE))
    steps = np.abs(np.diff(v, prepend=v0))
    assert np.all(steps <= a_max * period * (1 + LIMIT_TOLERANCE))


def feasible_independently(modes: StopModes, phasors: np.ndarray, v0: float, ticks: int,
                           v_max: float, a_max: float) -> bool:
    """Whether some stop of ``ticks`` ticks cancels the phasors: a plain linprog over the
    setpoints themselves (not the planner's velocity steps in a warm-started HiGHS model),
    its equalities built by superposition from SwayState stepping unit setpoints."""
    if ticks == 0:
        return v0 == 0.0 and not np.any(phasors)
    n = ticks
    rows, target = [], []
    for j, w in enumerate(modes.frequencies):
        # final phasor is linear in u: evaluate it on the unit vectors (superposition)
        one = StopModes((w,), modes.damping_ratio, modes.period)

        def final(u: np.ndarray, c0: complex, start: float, one: StopModes = one) -> complex:
            sway = SwayState(one, np.array([c0]), start)
            for value in u:
                sway.send(float(value))
            sway.send(0.0, 0)
            return complex(sway.current()[0])
        base = final(np.zeros(n), complex(phasors[j]), v0)
        columns = [final(np.eye(n)[i], 0j, 0.0) for i in range(n)]
        rows += [[c.real for c in columns], [c.imag for c in columns]]
        target += [-base.real, -base.imag]
    step = a_max * modes.period
    d = np.eye(n + 1, n) - np.eye(n + 1, n, -1)
    offset = np.zeros(n + 1)
    offset[0] = v0
    out = linprog(np.zeros(n), A_ub=np.vstack([d, -d]),
                  b_ub=np.concatenate([step + offset, step - offset]), A_eq=np.array(rows),
                  b_eq=np.array(target), bounds=(-v_max, v_max), method="highs")
    return bool(out.status == 0)


@settings(max_examples=40)
@given(states)
def test_any_state_is_stopped_with_no_residual_within_the_limits(state):
    v0, magnitudes, phases, zeta = state
    modes = StopModes(PAPER.frequencies, zeta, PERIOD)
    phasors = np.array(magnitudes) * np.exp(1j * np.array(phases))
    stop = shaped_stop(modes, phasors, v0, V_MAX, A_MAX)
    assert isinstance(stop, ShapedStop), stop
    keeps_limits(stop, v0, V_MAX, A_MAX, PERIOD)
    assert max(stop.residual) <= TOLERANCE
    exact = shaped_stop(modes, phasors, v0, V_MAX, A_MAX, tolerance=0.0)
    assert isinstance(exact, ShapedStop), exact
    keeps_limits(exact, v0, V_MAX, A_MAX, PERIOD)
    assert max(exact.residual) < 1e-9
    assert exact.ticks >= stop.ticks
    assert stop.displacement == pytest.approx(float(np.sum(stop.setpoints)) * PERIOD)
    # N + 1 steps of at most a_max Ts (the last to 0.0) bring v0 to rest
    assert stop.ticks + 1 >= math.ceil(abs(v0) / (A_MAX * PERIOD) - 1e-9)


@pytest.mark.parametrize("v0, magnitudes", [(V_MAX, (0.0, 0.0)), (-0.2, (0.03, 0.01)),
                                            (0.0, (0.05, 0.0)), (0.1, (0.0, 0.04))])
def test_the_stop_is_the_fastest(v0, magnitudes):
    phasors = np.array(magnitudes) * np.exp(1j * np.array([0.4, 2.0]))
    stop = shaped_stop(PAPER, phasors, v0, V_MAX, A_MAX, tolerance=0.0)
    assert isinstance(stop, ShapedStop)
    assert feasible_independently(PAPER, phasors, v0, stop.ticks, V_MAX, A_MAX)
    assert not feasible_independently(PAPER, phasors, v0, stop.ticks - 1, V_MAX, A_MAX)


def test_at_rest_with_no_sway_nothing_moves():
    stop = shaped_stop(PAPER, np.zeros(2, dtype=complex), 0.0, V_MAX, A_MAX)
    assert isinstance(stop, ShapedStop)
    assert stop.setpoints.tolist() == [0.0] and stop.displacement == 0.0


def test_a_stop_needing_more_than_the_horizon_is_refused_with_the_reason():
    phasors = np.array([0.05, 0.0], dtype=complex)
    fits = shaped_stop(PAPER, phasors, 0.0, V_MAX, A_MAX)
    assert isinstance(fits, ShapedStop)
    refused = shaped_stop(PAPER, phasors, 0.0, V_MAX, A_MAX,
                          horizon=(fits.ticks - 1) * PERIOD)
    assert isinstance(refused, NoShapedStop)
    assert "no stop within" in refused.reason and "1.452" in refused.reason
    assert isinstance(shaped_stop(PAPER, phasors, 0.5, V_MAX, A_MAX), NoShapedStop)
    assert isinstance(shaped_stop(PAPER, np.array([math.nan, 0.0]), 0.0, V_MAX, A_MAX),
                      NoShapedStop)


def test_a_sway_beyond_what_v_max_can_cancel_in_time_is_refused():
    # 1 m of modal amplitude at 1.45 rad/s needs more velocity than a crawl allows in 5 s
    refused = shaped_stop(PAPER, np.array([1.0, 0.0], dtype=complex), 0.0, 0.01, A_MAX,
                          horizon=5.0)
    assert isinstance(refused, NoShapedStop)


@pytest.mark.parametrize("nonlinear", [False, True])
@pytest.mark.parametrize("drive", [DriveModel(A_MAX), DriveModel(1.0, lag=0.05)])
def test_on_the_crane_plant_the_stop_leaves_no_sway(nonlinear, drive):
    """A 4 m-like move at full speed, stopped after 4 s: the plant (not the planner's
    model) ends with well under a millimetre of hook sway, where the a_max ramp leaves
    centimetres."""
    params = CraneParams()
    model = crane_linear_model(params)
    modes = StopModes(model.frequencies, 0.0, PERIOD)
    ramp_up = [min(V_MAX, (k + 1) * A_MAX * PERIOD) for k in range(int(4.0 / PERIOD))]

    def stopped(stop_setpoints: list[float]) -> float:
        plant = CraneStepper(params, drive, nonlinear=nonlinear)
        for v in [*ramp_up, *stop_setpoints, *[0.0] * 100]:
            plant.advance(v, PERIOD)
        return plant.residual_sway()

    sway = SwayState(modes)
    for v in ramp_up:
        sway.send(v)
    stop = shaped_stop(modes, sway.current(), sway.velocity, V_MAX, A_MAX)
    assert isinstance(stop, ShapedStop)
    ramp = [max(0.0, V_MAX - (k + 1) * A_MAX * PERIOD) for k in range(16)]
    assert stopped(stop.setpoints.tolist()) < 0.5e-3
    assert stopped(ramp) > 0.02


def test_the_ramp_steps_a_max_ts_toward_zero():
    ramp = ramp_to_rest(-0.05, A_MAX, PERIOD)
    np.testing.assert_allclose(ramp, [-0.05 + A_MAX * PERIOD, -0.05 + 2 * A_MAX * PERIOD, 0.0])
    assert ramp_to_rest(0.0, A_MAX, PERIOD).tolist() == [0.0]


def test_a_stopped_sequence_keeps_what_was_sent_then_stops():
    planned = np.array([min(V_MAX, (k + 1) * A_MAX * PERIOD) for k in range(100)] + [0.0])
    shaped = stop_sequence(planned, 40, PAPER, V_MAX, A_MAX)
    ramped = stop_sequence(planned, 40, PAPER, V_MAX, A_MAX, shaped=False)
    for stopped in (shaped, ramped):
        np.testing.assert_array_equal(stopped.setpoints[:40], planned[:40])
        assert stopped.setpoints[-1] == 0.0 and stopped.tick == 40
    assert (shaped.kind, ramped.kind) == ("shaped", "ramp")
    assert ramped.at_rest == 40 + math.ceil(V_MAX / (A_MAX * PERIOD)) - 1  # 0.0 the last step
    assert shaped.at_rest > ramped.at_rest and shaped.reason is None
    # stopped from beyond the v_max the stop keeps to: no shaped stop, the ramp instead
    fallback = stop_sequence(planned, 40, PAPER, 0.1, A_MAX)
    assert fallback.kind == "ramp" and "no shaped stop: velocity" in fallback.reason
    assert fallback.at_rest == ramped.at_rest


@pytest.mark.parametrize("bad", [-0.1, math.nan, math.inf, 15.3])
def test_a_stop_time_outside_the_move_is_refused_naming_the_flag(bad):
    with pytest.raises(PlanError) as refused:
        check_stop_at(bad, 15.294, "--stop-at")
    assert refused.value.key == "--stop-at"
    check_stop_at(15.294, 15.294, "--stop-at")
    check_stop_at(0.0, 15.294, "--stop-at")
