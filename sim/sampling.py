"""Turning a continuous on-off command into velocity setpoints held for one period Ts, three
ways, to measure what sampling costs (sim.metrics.sampling_effect).

Rules for the setpoint v_k held over [t_k, t_k+1), t_k = k Ts, k = 0..K with t_K >= duration:

- ``start``: v(t_k), the command's velocity at the start of the hold (a zero-order hold);
- ``end``:   v(t_k+1), the velocity at its end: an ideal rate-limited drive at alpha then
  ramps to it within the period, reproducing the command exactly when switches fall on t_k;
- ``mean``:  (x(t_k+1) - x(t_k)) / Ts, the interval mean: the held setpoints travel exactly
  the command's distance by every t_k, whatever the drive does in between.
"""

from __future__ import annotations

import math

import numpy as np

from profiles.errors import PlanError
from profiles.onoff import OnOffCommand

RULES = ("start", "end", "mean")


def sample_times(command: OnOffCommand, period: float) -> np.ndarray:
    """t_k = k Ts for k = 0..K, K the first index with t_K >= the command's duration."""
    count = math.ceil(command.duration / period - 1e-9) + 1
    return np.arange(count) * period


def sampled_setpoints(command: OnOffCommand, period: float, rule: str = "start") -> np.ndarray:
    """Setpoints v_k (m/s), k = 0..K, by ``rule`` (module doc); the last is 0 (at rest)."""
    if not (math.isfinite(period) and period > 0.0):
        raise PlanError("period", f"must be a positive finite number, got {period!r}")
    t = sample_times(command, period)
    if rule == "start":
        return command.velocity(t)
    if rule == "end":
        return command.velocity(t + period)
    if rule == "mean":
        return (command.position(t + period) - command.position(t)) / period
    raise PlanError("rule", f"must be one of {', '.join(RULES)}, got {rule!r}")
