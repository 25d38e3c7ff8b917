"""How a running move stops: the sway each axis carries, and the stop each cause gets.

:class:`Stops` follows every setpoint the loop sends into a :class:`~cfstream.profiles.stop.
SwayState` per axis (a few complex multiplications per tick), so that when a stop is asked
for, the oscillation the load carries is known from the command history and the axis's
modes. It starts from the state the axis carries (the :class:`~cfstream.streamer.loop.sway.
SwayTracker`'s: what earlier steps and jobs left) and hands its end state back
(:meth:`Stops.carried`): the sway is tracked in one place. Where the drive reads the hook's
deflection, each reading corrects the state (:meth:`Stops.observe`, a steady-state Kalman
observer: profiles/observer.py). :meth:`Stops.begin` then gives the stop the config's
``stops`` section names for the cause: ``shaped`` plans, within that tick, the fastest
deceleration that leaves no sway (profiles/stop.py) for every axis; ``ramp`` steps to zero
at a_max (the watchdog's :meth:`~cfstream.streamer.loop.watchdog.Watchdog.stop_setpoint`).
Where any axis has no shaped stop, every axis ramps and :class:`StopReport` says why. A
shaped stop can be cut short to the ramp (:meth:`Stops.escalate`: a trip during it, a second
stop request).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from cfstream.profiles.observer import SwayObserver
from cfstream.profiles.stop import NoShapedStop, StopModes, SwayState, shaped_stop
from cfstream.streamer.config import STOP_CAUSES, StopPolicy
from cfstream.streamer.loop.watchdog import AxisLimits, Watchdog


@dataclass(frozen=True)
class StopReport:
    """How a move was stopped (s from the move's start).

    ``kind`` is the stop carried out (``shaped`` or ``ramp``); ``asked`` the one the policy
    named for ``cause``; ``reason`` why they differ (no shaped stop, or it was cut short),
    else None. ``at_rest_at`` is when every axis's setpoint reached zero for good (the drive
    follows within a tick, plus its velocity-loop lag); ``plan_ms`` what planning took in
    the loop, on the wall clock and ``plan_cpu_ms`` on the thread's CPU clock (None for a
    ramp asked for; on a loaded machine the wall clock's is the larger)."""

    kind: str
    asked: str
    cause: str
    requested_at: float
    at_rest_at: float | None
    reason: str | None
    plan_ms: float | None
    plan_cpu_ms: float | None

    def shifted(self, offset: float) -> StopReport:
        """The same stop with its times ``offset`` s later (a step's stop in its job)."""
        return replace(self, requested_at=self.requested_at + offset,
                       at_rest_at=None if self.at_rest_at is None else self.at_rest_at + offset)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready (``run --json``'s ``stop``)."""
        return {"kind": self.kind, "asked": self.asked, "cause": self.cause,
                "requested_at": self.requested_at, "at_rest_at": self.at_rest_at,
                "reason": self.reason, "plan_ms": self.plan_ms, "plan_cpu_ms": self.plan_cpu_ms}


class Stops:
    """The sway trackers of a move's axes and the stop in progress, if any."""

    def __init__(self, modes: Sequence[StopModes], limits: Sequence[AxisLimits],
                 watchdog: Watchdog, policy: StopPolicy,
                 start: Sequence[SwayState] | None = None,
                 observers: Sequence[SwayObserver | None] | None = None) -> None:
        """``modes``: the modes each axis's stop shapes; ``start``: each axis's carried modal
        state before the move (at rest), where known; ``observers``: each axis's observer of
        the carried state's modes, None where its drive reads no deflection. An axis whose
        move shapes other modes than the carried state's stops calm in those, and its
        carried state is followed beside them."""
        self.limits = tuple(limits)
        self.watchdog = watchdog
        self.policy = policy
        known = start if start is not None else [None] * len(modes)
        self._carried = [None if s is None else SwayState(s.modes, s.current(), 0.0)
                         for s in known]
        self.sways = [s if s is not None and s.modes == m else SwayState(m)
                      for m, s in zip(modes, self._carried, strict=True)]
        # the carried states the stop does not plan from, fed the same setpoints
        self._beside = [(i, s) for i, s in enumerate(self._carried)
                        if s is not None and s is not self.sways[i]]
        chosen = observers if observers is not None else [None] * len(modes)
        self._observed = [(i, o, s) for i, (o, s) in enumerate(zip(chosen, self._carried,
                                                                    strict=True))
                          if o is not None and s is not None and o.modes == s.modes]
        self.kind: str | None = None  # the stop in progress
        self._plans: list[list[float]] = []
        self._step = 0
        self._report: dict[str, Any] = {}
        if "shaped" in (policy.kind(c) for c in STOP_CAUSES):
            self._warm_up(modes)

    @staticmethod
    def _warm_up(modes: Sequence[StopModes]) -> None:
        """Plan one stop before the move: HiGHS is imported and its first solve paid for now,
        not in the tick a stop is asked for (about 0.1 s and 10 ms)."""
        for m in modes[:1]:
            shaped_stop(m, np.zeros(len(m.frequencies), dtype=complex), 0.01, 1.0, 1.0)

    # -- every tick ---------------------------------------------------------------------------

    def observe(self, deflections: Sequence[float | None]) -> None:
        """The hook deflections (m) read this tick, one per axis (None: not read)."""
        for i, observer, state in self._observed:
            if (y := deflections[i]) is not None:
                observer.correct(state, y)

    def sent(self, values: Sequence[float]) -> None:
        """The setpoints ``values`` (one per axis) left this tick."""
        for sway, v in zip(self.sways, values, strict=True):
            sway.send(v)
        for i, sway in self._beside:
            sway.send(values[i])

    def held(self, ticks: int) -> None:
        """``ticks`` ticks were skipped: every axis held its last setpoint through them."""
        for sway in (*self.sways, *(s for _, s in self._beside)):
            sway.send(sway.velocity, ticks)

    def carried(self) -> list[SwayState | None]:
        """Each axis's carried modal state now (None where none was given at the start)."""
        return list(self._carried)

    # -- the stop -----------------------------------------------------------------------------

    @property
    def shaped(self) -> bool:
        """Whether a shaped stop is in progress."""
        return self.kind == "shaped"

    def begin(self, cause: str, last: Sequence[float], t: float) -> None:
        """Start the stop ``cause`` gets, from the setpoints ``last`` sent, at time ``t``."""
        asked = self.policy.kind(cause)
        self.kind, self._step = "ramp", 0
        self._report = {"asked": asked, "cause": cause, "requested_at": t,
                        "at_rest_at": None, "reason": None, "plan_ms": None,
                        "plan_cpu_ms": None}
        if asked != "shaped":
            return
        self._report["plan_ms"] = self._report["plan_cpu_ms"] = 0.0
        plans = self._plan(last)
        if isinstance(plans, str):
            self._report["reason"] = plans
            return
        self.kind, self._plans = "shaped", plans

    def replan(self, last: Sequence[float], room: int) -> None:
        """Ticks were skipped during the shaped stop (the drives held their setpoints, the
        loads swung on): plan it again from there, or ramp if it then has no plan, or one
        longer than ``room`` ticks."""
        plans = self._plan(last)
        if isinstance(plans, str):
            self.escalate(f"ticks skipped during the shaped stop, then {plans}")
        elif max(len(p) for p in plans) > room:
            self.escalate("ticks skipped during the shaped stop, and no room to plan it again")
        else:
            self._plans, self._step = plans, 0

    def _plan(self, last: Sequence[float]) -> list[list[float]] | str:
        """Every axis's shaped stop from the setpoints ``last`` sent, or why there is none;
        the time it took adds to the report's ``plan_ms``."""
        started, cpu = time.perf_counter(), time.thread_time()
        plans, refusals = [], []
        for sway, limits, v in zip(self.sways, self.limits, last, strict=True):
            found = shaped_stop(sway.modes, sway.current(), v, limits.v_max, limits.a_max)
            if isinstance(found, NoShapedStop):
                refusals.append(f"axis {limits.name}: {found.reason}")
            else:
                plans.append(found.setpoints.tolist())
        self._report["plan_ms"] += (time.perf_counter() - started) * 1e3
        self._report["plan_cpu_ms"] += (time.thread_time() - cpu) * 1e3
        return "no shaped stop: " + "; ".join(refusals) if refusals else plans

    def escalate(self, reason: str) -> None:
        """Cut a shaped stop short: ramp from the setpoints sent, and say why."""
        if self.shaped:
            self.kind = "ramp"
            self._report["reason"] = reason

    def setpoints(self, last: Sequence[float], t: float) -> list[float]:
        """This tick's setpoints of the stop in progress (``last``: the previous ones)."""
        if self.shaped:
            step, self._step = self._step, self._step + 1
            values = [plan[step] if step < len(plan) else 0.0 for plan in self._plans]
        else:
            values = [self.watchdog.stop_setpoint(i, v) for i, v in enumerate(last)]
        if self.done(values) and self._report["at_rest_at"] is None:
            self._report["at_rest_at"] = t
        return values

    def done(self, values: Sequence[float]) -> bool:
        """Whether the stop has reached rest with ``values`` (a shaped stop's setpoint may
        pass through zero on its way: it is done once all its setpoints are sent)."""
        if any(values):
            return False
        return not self.shaped or all(self._step >= len(plan) for plan in self._plans)

    def report(self) -> StopReport | None:
        """The stop carried out, or None if the move was not stopped."""
        if self.kind is None:
            return None
        return StopReport(kind=self.kind, **self._report)
