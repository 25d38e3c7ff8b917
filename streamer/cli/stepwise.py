"""``plan`` and ``simulate`` of a job of steps: one axis at a time, step after step, as
``run`` would stream it (every step planned from where the step before is planned to leave
the axes, a target move's start at 0 m as for a single move)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cfstream.profiles.planner import Plan
from cfstream.streamer.config import Config
from cfstream.streamer.jobs import Job, Step
from cfstream.streamer.loop.sequence import prepare_sequence
from cfstream.streamer.simulation import StepSetpoints


@dataclass(frozen=True)
class AxisStep:
    """One step as one axis sees it: its plan (None: the axis rests, or is at its target),
    where it starts and is to end (m), and its setpoints (zeros while it rests)."""

    index: int
    step: Step
    plan: Plan | None
    start: float
    target: float
    setpoints: np.ndarray

    @property
    def kind(self) -> str:
        """``move``, ``moves`` (a group) or ``dwell``."""
        if self.step.dwell is not None:
            return "dwell"
        return "move" if len(self.step.moves) == 1 else "moves"

    def setpoints_for(self, axis: str) -> StepSetpoints:
        """The step as the stepped simulation of ``axis`` takes it: a move of the axis
        carries its hoist and its design modes, a step it rests in (a dwell, another axis's
        move) neither."""
        mine = next((m for m in self.step.moves if m.axis == axis), None)
        if mine is None:
            return StepSetpoints(self.step.key, self.kind, self.setpoints, self.target)
        return StepSetpoints(self.step.key, self.kind, self.setpoints, self.target,
                             (mine.cable_length, mine.payload_mass), mine.modes)


def axis_steps(job: Job, config: Config, axis: str) -> list[AxisStep]:
    """Every step of ``job`` for ``axis``, planned and checked as ``run`` plans them."""
    sequence = prepare_sequence(job, config)
    found, position = [], 0.0
    for i, (step, prepared) in enumerate(zip(sequence.steps, sequence.prepared, strict=True)):
        mine = next((a for a in prepared.axes if a.name == axis), None)
        if mine is None:  # another axis's step: this one rests as long as it lasts
            found.append(AxisStep(i, step, None, position, position, np.zeros(prepared.ticks)))
            continue
        found.append(AxisStep(i, step, mine.plan, mine.start, mine.target, mine.setpoints))
        position = mine.target
    return found


def describe(step: AxisStep, axis: str) -> str:
    """``step 1 (steps[0]): move trolley 0 m -> 12 m`` and the like."""
    head = f"step {step.index + 1} ({step.step.key})"
    if step.kind == "dwell":
        return f"{head}: dwell {step.step.dwell:g} s at {step.start:g} m"
    if step.plan is None and step.start == step.target and not step.setpoints.any():
        return f"{head}: {axis} rests at {step.start:g} m"
    return f"{head}: {step.kind} {axis} {step.start:g} m -> {step.target:g} m"
