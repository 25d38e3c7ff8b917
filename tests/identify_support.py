"""Records for the identification tests: a bang-coast-bang test move of a crane and its free
swing, stepped as the plant drive steps it (tests/sim/test_identify.py, the CLI's tests)."""

from __future__ import annotations

import numpy as np

from cfstream.profiles.planner import MoveRequest, plan
from cfstream.profiles.sampler import setpoints
from cfstream.sim.crane import CraneParams
from cfstream.sim.drive_model import DriveModel
from cfstream.sim.stepper import CraneStepper

PERIOD = 0.035


def record(params: CraneParams, seconds: float = 40.0, distance: float = 0.5,
           nonlinear: bool = False, velocity_limit: float = 0.5,
           swinging: float = 0.0) -> tuple[np.ndarray, ...]:
    """(t, position, velocity, sway) of a bang-coast-bang test move and the free swing, the
    hook ``swinging`` m out at the start."""
    held = setpoints(plan("bang-coast-bang", MoveRequest(
        distance, 0.4, (), velocity_limit=velocity_limit)).command, PERIOD)
    count = round(seconds / PERIOD)
    held = np.concatenate([held, np.zeros(max(0, count - held.size))])[:count]
    stepper = CraneStepper(params, DriveModel(accel_limit=0.4), nonlinear=nonlinear)
    if swinging:
        stepper.displace(swinging)
    rows = []
    for v in held:
        rows.append(stepper.state())
        stepper.advance(float(v), PERIOD)
    x, v, y = (np.array(c) for c in zip(*rows, strict=True))
    return np.arange(count) * PERIOD, x, v, y


#: The README's own crane with 2 % damping.
OWN = CraneParams(6.0, 1.5, 200.0, 500.0, damping_ratio=0.02)
