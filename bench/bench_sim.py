"""sim benchmark: a 60 s crane move at 1 ms steps, and a 200-point distance sweep.

1. The paper's crane, a closed-form move of about 60 s (19.5 m at 0.339 m/s, 0.678 m/s^2),
   sampled every 1 ms (60 000 samples):
   - exact linear, batch: ``cfstream.sim.simulate.simulate`` at every sample (target < 50 ms); peer:
     ``scipy.signal.lsim`` on the same modal state space with a zero-order hold of a(t_k),
     exact except in the samples a switch falls inside; the largest difference is printed;
   - exact linear, stepper: ``CraneStepper.advance`` once per 1 ms setpoint (us per call);
   - nonlinear: ``CraneStepper(nonlinear=True)`` once per 1 ms setpoint, RK4 (target < 1 s);
     peer: ``scipy.integrate.solve_ivp`` (DOP853, rtol 1e-9) on the same equations between
     switches.
2. A 200-point distance sweep (1.5 .. 20 m) of duration, max deflection, residual and final
   error: one batched ``cfstream.sim.metrics.evaluate`` against 200 single calls; medians and ratio.

    .venv/bin/python bench/bench_sim.py [--repeats 5]
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable

import cfstream.streamer  # noqa: F401  # before numpy: one BLAS thread, as cfstream runs

# isort: split

import numpy as np
from scipy.integrate import solve_ivp
from scipy.signal import lsim

from cfstream.profiles.planner import MoveRequest, plan
from cfstream.sim.crane import CraneParams, crane_linear_model, crane_mode_shapes, crane_modes
from cfstream.sim.drive_model import DriveModel
from cfstream.sim.metrics import evaluate
from cfstream.sim.nonlinear import CraneDynamics
from cfstream.sim.simulate import command_input, simulate
from cfstream.sim.stepper import CraneStepper

PARAMS = CraneParams()
MODES = crane_modes(PARAMS)
STEP = 0.001


def median_time(run: Callable[[], object], repeats: int) -> tuple[float, object]:
    """Median wall time (s) of ``run`` over ``repeats`` and its last result."""
    times, result = [], None
    for _ in range(repeats):
        start = time.perf_counter()
        result = run()
        times.append(time.perf_counter() - start)
    return statistics.median(times), result


def crane_command(distance: float):
    return plan("closed-form", MoveRequest(distance, 0.678, MODES, velocity_limit=0.339)).command


def lsim_deflection(command, t: np.ndarray) -> np.ndarray:
    """The linearized crane as a state space in (theta, theta'), through scipy.signal.lsim."""
    w, shapes = crane_mode_shapes(PARAMS)
    # Modal form: eta'' = -w^2 eta + a; deflection = l1 * (shapes @ eta)[0].
    a_mat = np.block([[np.zeros((2, 2)), np.eye(2)], [-np.diag(w**2), np.zeros((2, 2))]])
    b_mat = np.array([[0.0], [0.0], [1.0], [1.0]])
    c_mat = np.concatenate([PARAMS.cable_length * shapes[0], [0.0, 0.0]])[None, :]
    _, y, _ = lsim((a_mat, b_mat, c_mat, np.zeros((1, 1))), command.acceleration(t), t,
                   interp=False)
    return y


def stepper_run(command, nonlinear: bool) -> float:
    stepper = CraneStepper(PARAMS, DriveModel(0.678), nonlinear=nonlinear)
    velocities = command.velocity(np.arange(0.0, command.duration + STEP, STEP))
    for v in velocities.tolist():
        stepper.advance(v, STEP)
    return stepper.deflection


def solve_ivp_run(command) -> float:
    dynamics = CraneDynamics(PARAMS)
    state = np.zeros(4)
    times = command.switch_times
    for i, accel in enumerate(command.alpha * np.asarray(command.levels[:-1], dtype=float)):
        sol = solve_ivp(lambda _t, y, a=accel: dynamics.derivative(tuple(y), a),
                        (times[i], times[i + 1]), state, method="DOP853", rtol=1e-9,
                        atol=1e-12)
        state = sol.y[:, -1]
    return PARAMS.cable_length * np.sin(state[0])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    model = crane_linear_model(PARAMS)

    command = crane_command(19.5)
    t = np.arange(0.0, command.duration + 0.5, STEP)
    print(f"crane move: {command.distance:g} m in {command.duration:.2f} s, {len(t)} samples "
          f"at {STEP * 1e3:g} ms")
    ours, response = median_time(lambda: simulate(model, command_input(command), t),
                                 args.repeats)
    peer, y = median_time(lambda: lsim_deflection(command, t), args.repeats)
    diff = np.max(np.abs(response.deflection[0] - y))
    print(f"  exact linear batch   {ours * 1e3:8.2f} ms   (target < 50 ms)")
    print(f"  scipy.signal.lsim    {peer * 1e3:8.2f} ms   ratio {peer / ours:.1f}x, "
          f"max |difference| {diff:.2e} m (lsim holds a(t_k) over each sample)")
    linear, _ = median_time(lambda: stepper_run(command, False), max(1, args.repeats // 2))
    print(f"  linear stepper       {linear * 1e3:8.2f} ms   "
          f"{linear / len(t) * 1e6:.2f} us per 1 ms advance (target well under 50 us)")
    nonlinear, end_rk4 = median_time(lambda: stepper_run(command, True), 1)
    print(f"  nonlinear stepper    {nonlinear * 1e3:8.2f} ms   (RK4; target < 1 s), "
          f"{nonlinear / len(t) * 1e6:.2f} us per advance")
    ivp, end_ivp = median_time(lambda: solve_ivp_run(command), 1)
    print(f"  solve_ivp DOP853     {ivp * 1e3:8.2f} ms   ratio {ivp / nonlinear:.2f}x, final "
          f"hook offsets differ by {abs(end_rk4 - end_ivp):.1e} m (RK4 follows the sampled "
          f"setpoints through the drive, DOP853 the continuous command)")

    distances = np.linspace(1.5, 20.0, 200)
    commands = [crane_command(d) for d in distances]
    batched, ev = median_time(lambda: evaluate(model, command_input(commands), distances),
                              args.repeats)
    single, evs = median_time(
        lambda: [evaluate(model, command_input(c), c.distance) for c in commands],
        max(1, args.repeats // 2))
    same = np.max(np.abs(ev.max_deflection - np.array([e.max_deflection[0] for e in evs])))
    print("200-point distance sweep (duration, max deflection, residual, final error):")
    print(f"  batched              {batched * 1e3:8.1f} ms")
    print(f"  one at a time        {single * 1e3:8.1f} ms   ratio {single / batched:.1f}x, "
          f"results differ by {same:.1e}")


if __name__ == "__main__":
    main()
