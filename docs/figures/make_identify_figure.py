"""Draw docs/commissioning.md's figure: an identification on the nonlinear plant.

The README's own crane (6 m cable, 1.5 m rigging, 200 kg hook block, 500 kg load) with 2 %
damping, simulated by the nonlinear plant drive, excited by `cfstream identify --excite`'s
test move (0.5 m at 0.4 m/s^2) on virtual time and recorded for 60 s, with 1 mm rms of white
noise added to the sway as a sensor would; then fitted and drawn as `identify --plot` draws it:
the record with the fit, the residual, the spectrum with the modes marked.

    .venv/bin/python docs/figures/make_identify_figure.py   # writes identify-nonlinear.png

Needs the [plot] extra (matplotlib).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cfstream.sim.identify import identify_modes
from cfstream.sim.plotting import plot_identification
from cfstream.streamer.config import parse_config
from cfstream.streamer.loop.excite import excite

OUT = Path(__file__).resolve().parent / "identify-nonlinear.png"
CONFIG = {
    "period": 0.035,
    "axes": {"trolley": {
        "limits": {"v_max": 0.5, "a_max": 0.4},
        "modes": {"crane": {"cable_length": 6.0, "rigging_length": 1.5, "hook_mass": 200.0,
                            "payload_mass": 500.0, "damping_ratio": 0.02}},
        "drive": {"kind": "plant", "accel_limit": 0.4, "nonlinear": True}}},
}


def main() -> None:
    record = excite(parse_config(CONFIG, "figure"), "trolley", 0.5, 60.0, speed="fast")
    noisy = record.sway + np.random.default_rng(0).normal(0.0, 1e-3, record.sway.size)
    fit = identify_modes(record.t, record.position, noisy, 2, velocity=record.velocity)
    plot_identification(str(OUT), fit, "identify --excite: the own crane on the nonlinear "
                                       "plant, 2 % damping, 1 mm noise")
    print(f"wrote {OUT}: " + ", ".join(f"{w:.5g} rad/s (damping {z:.4f})" for w, z in
                                       zip(fit.modes, fit.damping_ratios, strict=True)))


if __name__ == "__main__":
    main()
