"""identify benchmark: how well and how fast ``cfstream identify`` measures a crane's modes.

1. The README's own crane (6 m cable, 1.5 m rigging, 200 kg hook block, 500 kg load, 0.4 m/s^2,
   0.5 m/s) with 2 % modal damping on the nonlinear plant, a 0.5 m bang-coast-bang test move and
   60 s of record at 35 ms, 1 mm rms of white sensor noise added to the sway: the error of each
   frequency (target: within 0.5 %) and damping ratio (target: within 25 %), median and worst
   over ``--seeds`` noise draws, the one-sigma uncertainty identify reports (median: the
   Cramér-Rao bound at the fit, what no unbiased method beats with this record) and the worst
   |error| / sigma (does the uncertainty cover the error?); peer: the peaks of the sway's
   spectrum alone (what a resonance test without a model reads). 1b: the same move capped at
   a_max pi / w_2 (its acceleration half mode 2's period), what identify advises.
2. The same crane through ``--excite`` on the CAN drive emulator (python-can's virtual bus,
   virtual time), the record's sway given the same noise.
3. The paper's crane (3.8 m, 2.3 m, 50 kg, 15 kg) and the empty hook (6 m, one mode), as in 1.
4. Time to identify one 60 s record (modes found, and two modes given; median of
   ``--repeats``, wall and CPU; target < 1 s); peer, in turns with it in the same run: the
   textbook output-error fit of the same model, scipy.optimize.least_squares over every
   parameter with finite-difference Jacobians and each mode's response by scipy.signal.lfilter
   of its zero-order-hold discretisation: one unconstrained fit, where identify with the modes
   given makes three (free, at rest, gains summed) and checks each mode's excitation. Neither
   counts its imports (scipy.signal's, which identify avoids, costs about as much again as
   scipy.optimize's).
5. Planning the 12 m move with the worst-identified modes and damping of 1, then running it on
   the plant: the residual sway against planning with the true ones (target: within 2x).

    .venv/bin/python bench/identify.py [--seeds 10] [--repeats 5]
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

import cfstream.streamer  # noqa: F401  # before numpy: one BLAS thread, as cfstream runs

# isort: split

import numpy as np
from scipy.optimize import least_squares
from scipy.signal import cont2discrete, lfilter, ss2tf

from cfstream.profiles.planner import MoveRequest, plan
from cfstream.profiles.sampler import setpoints
from cfstream.sim.crane import CraneParams, crane_modes
from cfstream.sim.drive_model import DriveModel
from cfstream.sim.identify import ModalFit, identify_modes, spectrum
from cfstream.sim.stepper import CraneStepper, step_setpoints
from cfstream.streamer.config import parse_config
from cfstream.streamer.loop.excite import excite

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from identify_support import record  # the tests' test move, found through the path just set

PERIOD, ACCEL, VMAX, RECORD, NOISE, DAMPING = 0.035, 0.4, 0.5, 60.0, 1e-3, 0.02
OWN = CraneParams(6.0, 1.5, 200.0, 500.0, damping_ratio=DAMPING)
PAPER = CraneParams(damping_ratio=DAMPING)
EMPTY = CraneParams(6.0, 1.5, 200.0, 0.0, damping_ratio=DAMPING)


def errors(fit: ModalFit, params: CraneParams) -> tuple[list[float], ...]:
    """Relative errors (%) of the frequencies and damping ratios, and |error| / sigma of each
    (frequencies, then damping ratios)."""
    true = crane_modes(params)
    if len(fit.modes) != len(true):
        inf = [float("inf")] * len(true)
        return inf, inf, inf + inf
    sigma = fit.uncertainty
    return ([100 * (w / t - 1) for w, t in zip(fit.modes, true, strict=True)],
            [100 * (z / params.damping_ratio - 1) for z in fit.damping_ratios],
            [abs(w - t) / s for w, t, s in zip(fit.modes, true, sigma["modes"], strict=True)]
            + [abs(z - params.damping_ratio) / s
               for z, s in zip(fit.damping_ratios, sigma["damping_ratios"], strict=True)])


def peaks_only(t: np.ndarray, sway: np.ndarray, params: CraneParams) -> list[float]:
    """The peer: the spectrum's highest peak near each true mode (no model), errors in %."""
    w, amplitude = spectrum(t, sway, int(5.0 / PERIOD))
    out = []
    for true in crane_modes(params):
        near = (w > 0.9 * true) & (w < 1.1 * true)
        out.append(100 * (float(w[near][np.argmax(amplitude[near])]) / true - 1))
    return out


def line(name: str, values: list[list[float]], unit: str = " %") -> str:
    """Median and worst |value| per mode over the seeds."""
    cols = list(zip(*values, strict=True))
    return name + "; ".join(f"mode {j + 1} median {statistics.median(abs(v) for v in c):.3f} "
                            f"worst {max(abs(v) for v in c):.3f}{unit}"
                            for j, c in enumerate(cols))


def report(fits: list[ModalFit], params: CraneParams) -> None:
    """The lines of one case: errors, the uncertainty reported, its coverage."""
    found = [errors(fit, params) for fit in fits]
    n = len(crane_modes(params))
    print(line("  frequency error  ", [f for f, _, _ in found]))
    print(line("  damping error    ", [d for _, d, _ in found]))
    print(line("  1 sigma, freq.   ", [[100 * s / w for s, w in zip(
        fit.uncertainty["modes"], fit.modes, strict=True)] for fit in fits]))
    print(line("  1 sigma, damping ", [[100 * s / params.damping_ratio
                                        for s in fit.uncertainty["damping_ratios"]]
                                       for fit in fits]))
    print(line("  |error| / sigma, freq.   ", [c[:n] for _, _, c in found], " sigma"))
    print(line("  |error| / sigma, damping ", [c[n:] for _, _, c in found], " sigma"))
    print(f"  assumed: {sorted({a for fit in fits for a in fit.assumed}) or 'nothing'}; "
          f"notes on {sum(bool(fit.notes) for fit in fits)} of {len(fits)} fits")


def case(title: str, params: CraneParams, seeds: int,
         velocity_limit: float = VMAX) -> list[ModalFit]:
    t, x, v, y = record(params, RECORD, nonlinear=True, velocity_limit=velocity_limit)
    fits, peer = [], []
    for seed in range(seeds):
        noisy = y + np.random.default_rng(seed).normal(0.0, NOISE, y.size)
        fits.append(identify_modes(t, x, noisy, len(crane_modes(params)), velocity=v))
        peer.append(peaks_only(t, noisy, params))
    print(title)
    report(fits, params)
    print(line("  peer, peaks only ", peer))
    return fits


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
    fits = [identify_modes(record.t, record.position, record.sway + np.random.default_rng(
        seed).normal(0.0, NOISE, record.sway.size), 2, velocity=record.velocity)
        for seed in range(seeds)]
    print("2. the own crane via --excite, CAN emulator (nonlinear plant, 2 % damping, 1 mm noise)")
    report(fits, OWN)


def textbook_fit(t: np.ndarray, x: np.ndarray, v: np.ndarray, sway: np.ndarray,
                 peaks: tuple[float, ...]) -> np.ndarray:
    """The timing peer: the modal model of sim.identify (forced response, free swing,
    offset) fitted over all its parameters by scipy.optimize.least_squares with
    finite-difference Jacobians, each mode's forced response by scipy.signal.lfilter of the
    mode's zero-order-hold discretisation (scipy.signal.cont2discrete), from the same
    spectral peaks; the fitted frequencies."""
    accel = np.append(np.diff(v) / PERIOD, 0.0)
    n = len(peaks)

    def response(p: np.ndarray) -> np.ndarray:
        w, zeta, gains = p[:n], p[n:2 * n], p[2 * n:3 * n]
        c, s, y0 = p[3 * n:4 * n], p[4 * n:5 * n], p[-1]
        out = np.full_like(t, y0)
        for j in range(n):
            a = np.array([[0.0, 1.0], [-w[j] ** 2, -2.0 * zeta[j] * w[j]]])
            ad, bd, cd, dd, _ = cont2discrete((a, np.array([[0.0], [1.0]]),
                                               np.array([[1.0, 0.0]]), np.zeros((1, 1))),
                                              PERIOD, method="zoh")
            num, den = ss2tf(ad, bd, cd, dd)
            wd = w[j] * np.sqrt(1.0 - zeta[j] ** 2)
            decay = np.exp(-zeta[j] * w[j] * t)
            out += gains[j] * lfilter(num[0], den, accel) + decay * (
                c[j] * np.cos(wd * t) + s[j] * np.sin(wd * t))
        return out

    start = np.array([*peaks, *[0.01] * n, *[-0.5] * n, *[0.0] * (2 * n + 1)])
    low = np.concatenate([0.8 * np.array(peaks), np.zeros(n), np.full(3 * n + 1, -np.inf)])
    high = np.concatenate([1.2 * np.array(peaks), np.full(n, 0.3), np.full(3 * n + 1, np.inf)])
    fitted = least_squares(lambda p: response(p) - sway, start, bounds=(low, high),
                           x_scale="jac").x
    return np.sort(fitted[:n])


def timing(repeats: int) -> None:
    t, x, v, y = record(PAPER, RECORD, nonlinear=True)
    noisy = y + np.random.default_rng(0).normal(0.0, NOISE, y.size)
    peaks = identify_modes(t, x, noisy, velocity=v).peaks
    assert len(peaks) == len(crane_modes(PAPER)), peaks
    runs: dict[str, Callable[[], object]] = {
        "identify, modes found": lambda: identify_modes(t, x, noisy, velocity=v),
        "identify, 2 modes given": lambda: identify_modes(t, x, noisy, 2, velocity=v),
        "peer, textbook fit, 2 modes": lambda: textbook_fit(t, x, v, noisy, peaks)}
    wall: dict[str, list[float]] = {name: [] for name in runs}
    cpu: dict[str, list[float]] = {name: [] for name in runs}
    for _ in range(repeats):  # in turns: a change in the machine's load hits all alike
        for name, call in runs.items():
            start, start_cpu = time.perf_counter(), time.process_time()
            call()
            wall[name].append(time.perf_counter() - start)
            cpu[name].append(time.process_time() - start_cpu)
    modes = textbook_fit(t, x, v, noisy, peaks)
    error = max(abs(100 * (w / true - 1)) for w, true in zip(modes, crane_modes(PAPER),
                                                             strict=True))
    print(f"4. time to identify a {RECORD:g} s record at {PERIOD * 1e3:g} ms ({t.size} samples, "
          f"the paper's crane; target < 1000 ms), median of {repeats} in turns, wall (CPU):")
    for name in runs:
        print(f"  {name:<28} {statistics.median(wall[name]) * 1e3:6.0f} ms "
              f"({statistics.median(cpu[name]) * 1e3:4.0f} ms CPU)")
    given, peer = (statistics.median(wall[k]) for k in list(runs)[1:])
    print(f"  peer / identify with the modes given: {peer / given:.1f}x; the peer's worst "
          f"frequency error {error:.3f} %")


def residual_with(modes: tuple[float, ...], damping: tuple[float, ...]) -> float:
    """Residual sway (m) of the 12 m move planned for ``modes`` and ``damping``, run on the
    nonlinear plant of the own crane."""
    p = plan("closed-form", MoveRequest(12.0, ACCEL, modes, velocity_limit=VMAX,
                                        damping=damping))
    stepper = CraneStepper(OWN, DriveModel(accel_limit=ACCEL), nonlinear=True)
    return step_setpoints(stepper, setpoints(p.command, PERIOD), PERIOD).residual_sway


def planned(fits: list[ModalFit]) -> None:
    true_modes = crane_modes(OWN)
    fit = max(fits, key=lambda f: max(abs(w / t - 1) for w, t in zip(f.modes, true_modes,
                                                                      strict=True)))
    true = residual_with(true_modes, (DAMPING, DAMPING))
    measured = residual_with(fit.modes, fit.damping_ratios)
    undamped = residual_with(true_modes, ())
    print(f"5. the 12 m move on the plant (2 % damping): planned with the worst-identified modes "
          f"and damping of 1 ({', '.join(f'{w:.5g}' for w in fit.modes)} rad/s, "
          f"{', '.join(f'{z:.3g}' for z in fit.damping_ratios)}) {measured * 1e3:.3f} mm, with "
          f"the true ones {true * 1e3:.3f} mm (ratio {measured / true:.2f}, target <= 2); true "
          f"modes without damping {undamped * 1e3:.3f} mm")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    fits = case("1. the own crane, 0.5 m bang-coast-bang (nonlinear plant, 2 % damping, 1 mm "
                "noise)", OWN, args.seeds)
    cap = ACCEL * math.pi / crane_modes(OWN)[1]
    case(f"1b. the same, capped at a_max pi / w_2 = {cap:.3f} m/s", OWN, args.seeds, cap)
    excited(args.seeds)
    case("3a. the paper's crane", PAPER, args.seeds)
    case("3b. the empty hook (one mode)", EMPTY, args.seeds)
    timing(args.repeats)
    planned(fits)


if __name__ == "__main__":
    main()
