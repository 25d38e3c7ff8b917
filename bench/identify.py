"""identify benchmark: how well and how fast ``cfstream identify`` measures a crane's modes.

1. The README's own crane (6 m cable, 1.5 m rigging, 200 kg hook block, 500 kg load, 0.4 m/s^2,
   0.5 m/s) with 2 % modal damping on the nonlinear plant, a 0.5 m bang-coast-bang test move and
   60 s of record at 35 ms, 1 mm rms of white sensor noise added to the sway: the error of each
   frequency (target: within 0.5 %) and damping ratio (target: within 25 %), median and worst
   over ``--seeds`` noise draws; peer: the peaks of the sway's spectrum alone (what a resonance
   test without a model reads).
2. The same crane through ``--excite`` on the CAN drive emulator (python-can's virtual bus,
   virtual time), the record's sway given the same noise.
3. The paper's crane (3.8 m, 2.3 m, 50 kg, 15 kg) and the empty hook (6 m, one mode), as in 1.
4. Time to identify one 60 s record (median of ``--repeats``; target < 1 s).
5. Planning the 12 m move with the identified modes and damping, then running it on the plant:
   the residual sway against planning with the true ones (target: within 2x).

    .venv/bin/python bench/identify.py [--seeds 10] [--repeats 5]
"""

from __future__ import annotations

import argparse
import statistics
import time

import cfstream.streamer  # noqa: F401  # before numpy: one BLAS thread, as cfstream runs

# isort: split

import numpy as np

from cfstream.profiles.planner import MoveRequest, plan
from cfstream.profiles.sampler import setpoints
from cfstream.sim.crane import CraneParams, crane_modes
from cfstream.sim.drive_model import DriveModel
from cfstream.sim.identify import ModalFit, identify_modes, spectrum
from cfstream.sim.stepper import CraneStepper, step_setpoints
from cfstream.streamer.config import parse_config
from cfstream.streamer.loop.excite import excite

PERIOD, ACCEL, VMAX, RECORD, NOISE, DAMPING = 0.035, 0.4, 0.5, 60.0, 1e-3, 0.02
OWN = CraneParams(6.0, 1.5, 200.0, 500.0, damping_ratio=DAMPING)
PAPER = CraneParams(damping_ratio=DAMPING)
EMPTY = CraneParams(6.0, 1.5, 200.0, 0.0, damping_ratio=DAMPING)


def test_move(params: CraneParams, distance: float = 0.5) -> tuple[np.ndarray, ...]:
    """(t, position, velocity, sway) of the bang-coast-bang test move on the nonlinear plant,
    stepped as the plant drive steps it, RECORD s long."""
    p = plan("bang-coast-bang", MoveRequest(distance, ACCEL, (), velocity_limit=VMAX))
    held = setpoints(p.command, PERIOD)
    count = round(RECORD / PERIOD)
    held = np.concatenate([held, np.zeros(count - held.size)])
    stepper = CraneStepper(params, DriveModel(accel_limit=ACCEL), nonlinear=True)
    rows = []
    for v in held:
        rows.append(stepper.state())
        stepper.advance(float(v), PERIOD)
    position, velocity, sway = (np.array(c) for c in zip(*rows, strict=True))
    return np.arange(count) * PERIOD, position, velocity, sway


def errors(fit: ModalFit, params: CraneParams) -> tuple[list[float], list[float]]:
    """Relative errors (%) of the frequencies and of the damping ratios."""
    true = crane_modes(params)
    if len(fit.modes) != len(true):
        return [float("inf")] * len(true), [float("inf")] * len(true)
    return ([100 * (w / t - 1) for w, t in zip(fit.modes, true, strict=True)],
            [100 * (z / params.damping_ratio - 1) for z in fit.damping_ratios])


def peaks_only(t: np.ndarray, sway: np.ndarray, params: CraneParams) -> list[float]:
    """The peer: the spectrum's highest peak near each true mode (no model), errors in %."""
    w, amplitude = spectrum(t, sway, int(5.0 / PERIOD))
    out = []
    for true in crane_modes(params):
        near = (w > 0.9 * true) & (w < 1.1 * true)
        out.append(100 * (float(w[near][np.argmax(amplitude[near])]) / true - 1))
    return out


def line(name: str, values: list[list[float]]) -> str:
    """Median and worst |error| per mode over the seeds."""
    cols = list(zip(*values, strict=True))
    return name + "; ".join(f"mode {j + 1} median {statistics.median(abs(v) for v in c):.3f} "
                            f"worst {max(abs(v) for v in c):.3f} %" for j, c in enumerate(cols))


def case(title: str, params: CraneParams, seeds: int) -> ModalFit:
    t, x, v, y = test_move(params)
    freq, damp, peer = [], [], []
    fit = None
    for seed in range(seeds):
        noisy = y + np.random.default_rng(seed).normal(0.0, NOISE, y.size)
        fit = identify_modes(t, x, noisy, len(crane_modes(params)), velocity=v)
        f, d = errors(fit, params)
        freq.append(f)
        damp.append(d)
        peer.append(peaks_only(t, noisy, params))
    print(title)
    print(line("  frequency error  ", freq))
    print(line("  damping error    ", damp))
    print(line("  peer, peaks only ", peer))
    assert fit is not None
    return fit


CAN_CONFIG = {
    "period": PERIOD,
    "axes": {"trolley": {
        "limits": {"v_max": VMAX, "a_max": ACCEL},
        "modes": {"crane": {"cable_length": 6.0, "rigging_length": 1.5, "hook_mass": 200.0,
                            "payload_mass": 500.0, "damping_ratio": DAMPING}},
        "drive": {"kind": "can", "interface": "virtual", "channel": "bench-identify",
                  "node_id": 5, "scale": {"counts_per_metre": 1_000_000},
                  "sway_sensor": True,
                  "emulator": {"in_process": True,
                               "plant": {"accel_limit": ACCEL, "nonlinear": True}}}}},
}


def excited(seeds: int) -> None:
    config = parse_config(CAN_CONFIG, "bench")
    record = excite(config, "trolley", 0.5, RECORD, speed="fast")
    freq, damp = [], []
    for seed in range(seeds):
        noisy = record.sway + np.random.default_rng(seed).normal(0.0, NOISE, record.sway.size)
        fit = identify_modes(record.t, record.position, noisy, 2, velocity=record.velocity)
        f, d = errors(fit, OWN)
        freq.append(f)
        damp.append(d)
    print("2. the own crane via --excite, CAN emulator (nonlinear plant, 2 % damping, 1 mm noise)")
    print(line("  frequency error  ", freq))
    print(line("  damping error    ", damp))


def timing(repeats: int) -> None:
    t, x, v, y = test_move(PAPER)
    noisy = y + np.random.default_rng(0).normal(0.0, NOISE, y.size)
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        identify_modes(t, x, noisy, velocity=v)
        times.append(time.perf_counter() - start)
    print(f"4. time to identify a {RECORD:g} s record at {PERIOD * 1e3:g} ms ({t.size} samples, "
          f"modes found, not given): median {statistics.median(times) * 1e3:.0f} ms, "
          f"min {min(times) * 1e3:.0f} ms (target < 1000 ms)")


def residual_with(modes: tuple[float, ...], damping: tuple[float, ...]) -> float:
    """Residual sway (m) of the 12 m move planned for ``modes`` and ``damping``, run on the
    nonlinear plant of the own crane."""
    p = plan("closed-form", MoveRequest(12.0, ACCEL, modes, velocity_limit=VMAX,
                                        damping=damping))
    stepper = CraneStepper(OWN, DriveModel(accel_limit=ACCEL), nonlinear=True)
    return step_setpoints(stepper, setpoints(p.command, PERIOD), PERIOD).residual_sway


def planned(fit: ModalFit) -> None:
    true = residual_with(crane_modes(OWN), (DAMPING, DAMPING))
    measured = residual_with(fit.modes, fit.damping_ratios)
    undamped = residual_with(crane_modes(OWN), ())
    print(f"5. the 12 m move on the plant (2 % damping): planned with the identified modes and "
          f"damping {measured * 1e3:.3f} mm, with the true ones {true * 1e3:.3f} mm "
          f"(ratio {measured / true:.2f}, target <= 2); true modes without damping "
          f"{undamped * 1e3:.3f} mm")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    fit = case("1. the own crane, 0.5 m bang-coast-bang (nonlinear plant, 2 % damping, 1 mm "
               "noise)", OWN, args.seeds)
    excited(args.seeds)
    case("3a. the paper's crane", PAPER, args.seeds)
    case("3b. the empty hook (one mode)", EMPTY, args.seeds)
    timing(args.repeats)
    planned(fit)


if __name__ == "__main__":
    main()
