"""``coordinate: line``: a moves group whose axes start and arrive together on a straight line.

The construction is exact, not a tolerance: every axis is planned for the union of the group's
modes, with their damping (so each axis's command cancels its own modes whatever the others'
are), the plan that takes longest leads, and every other axis gets the leader's switch times and
levels with its acceleration scaled by the ratio of the distances. Each axis's position is then
the leader's times a constant, x_i(t) = (d_i / d_lead) x_lead(t), so the load stays on the line
from start to end at every instant (sampling keeps it: the setpoints are linear in the
acceleration), every axis arrives at the leader's end time, and each residual is the leader's
relative residual at that axis's modes: zero. Equal modes make the union the axis's own modes:
the same switch times with scaled accelerations. Different modes cost the time of cancelling
more modes. Any profile can lead, the shapers and ``auto`` too (a shaped command is as linear
in its acceleration as an on-off one); what cannot be coordinated is refused naming
``coordinate``: moves that ask for different profiles (one command leads them all), one mode
given two damping ratios, a union the profile cannot cancel (closed-form plans two modes), and
a follower whose worst residual over its own uncertainty, under the leader's command, exceeds
the tolerance that its own plan met (the leader was designed for its own box).

The scaled axes are checked against their own limits by the watchdog's plan-time check like
any other setpoints (an axis too slow for the leader's timing is refused, nothing moves).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import replace

import numpy as np

from cfstream.errors import PlanError
from cfstream.profiles.planner import Plan
from cfstream.profiles.uncertainty import Plants, Uncertainty, worst_residual
from cfstream.streamer.jobs import Move
from cfstream.yamlfile import join

#: Two modes closer than this (relative) are one mode of the union.
SAME_MODE = 1e-9
#: The profiles that plan to the residual tolerance: a leader of theirs that leaves a follower
#: beyond its tolerance is designed again for every axis's uncertainty.
DESIGNS_TO_TOLERANCE = frozenset({"auto", "robust"})


def union_modes(moves: Sequence[Move]) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """Every axis's modes, ascending, each mode once (within :data:`SAME_MODE`), and their
    damping ratios (empty when none is damped). PlanError naming ``coordinate`` when two
    moves give one mode different damping ratios."""
    pairs = sorted((w, m.damping[i] if m.damping else 0.0, m.axis)
                   for m in moves for i, w in enumerate(m.modes))
    union: list[tuple[float, float, str]] = []
    for w, z, axis in pairs:
        if not union or not math.isclose(w, union[-1][0], rel_tol=SAME_MODE):
            union.append((w, z, axis))
        elif z != union[-1][1]:
            raise PlanError("coordinate", f"line: the mode {w:.6g} rad/s is damped "
                                          f"{union[-1][1]:g} on {union[-1][2]} and {z:g} on "
                                          f"{axis}; give it one damping ratio")
    damping = tuple(z for _, z, _ in union)
    return tuple(w for w, _, _ in union), damping if any(damping) else ()


def _union_robust(moves: Sequence[Move]) -> tuple[float, ...]:
    """Every robust mode any move asks for, each once."""
    robust: list[float] = []
    for w in sorted(w for m in moves for w in m.robust_modes):
        if not robust or not math.isclose(w, robust[-1], rel_tol=SAME_MODE):
            robust.append(w)
    return tuple(robust)


def line_plans(moves: Sequence[tuple[Move, float]], group_key: str,
               plan_one: Callable[[Move, float], Plan]) -> list[Plan]:
    """One plan per ``(move, start)``, all on one straight line (see the module docstring).

    ``plan_one`` plans a move from its start as ``run`` does (it names the move's keys in its
    refusals); ``group_key`` is the group's key path, named when the group cannot be
    coordinated.
    """
    key = join(group_key, "coordinate")
    group = [move for move, _ in moves]
    profiles = {move.profile for move in group}
    if len(profiles) > 1:
        raise PlanError(key, "line: one command leads every axis, but the moves ask for "
                             + ", ".join(f"{m.axis} {m.profile}" for m in group)
                             + "; give them one profile")
    try:
        modes, damping = union_modes(group)
    except PlanError as exc:
        raise PlanError(key, exc.reason) from None
    robust = _union_robust(group)
    plans = []
    for move, start in moves:
        try:
            plans.append(plan_one(replace(move, modes=modes, damping=damping,
                                          robust_modes=robust), start))
        except PlanError as exc:
            raise PlanError(key, f"line: {move.axis} cannot be planned for every axis's modes "
                                 f"({', '.join(f'{w:.6g}' for w in modes)} rad/s): "
                                 f"{exc.key}: {exc.reason}") from None
    lead = max(plans, key=lambda p: p.command.duration)
    lined = _lined(lead, plans, moves)
    if lead.profile in DESIGNS_TO_TOLERANCE and any(
            _beyond(own, p, move) for own, p, move in zip(plans, lined, group, strict=True)):
        i = plans.index(lead)
        every_box = _every_box(moves, i)
        if every_box is not None:  # the lead designed for every axis's box, then scaled
            move, start = moves[i]
            redesigned = plan_one(replace(move, modes=modes, damping=damping,
                                          robust_modes=robust, uncertainty=every_box), start)
            lead = replace(redesigned, uncertainty=move.uncertainty, notes=(
                *redesigned.notes, "designed for every coordinated axis's uncertainty"))
            lined = _lined(lead, [lead if j == i else p for j, p in enumerate(plans)], moves)
    for own, p, move in zip(plans, lined, group, strict=True):
        if _beyond(own, p, move):
            assert move.uncertainty is not None and move.uncertainty.tolerance is not None
            raise PlanError(key, f"line: under the longest move's command {move.axis} leaves "
                                 f"a worst residual of "
                                 f"{worst_residual(p.command, move.uncertainty) * 100:.3g} cm "
                                 f"over its uncertainty ({move.uncertainty.label}), beyond its "
                                 f"residual_tolerance {move.uncertainty.tolerance * 100:.3g} cm")
    return lined


def _lined(lead: Plan, plans: Sequence[Plan], moves: Sequence[tuple[Move, float]]
           ) -> list[Plan]:
    """``lead`` for its own move, scaled for every other."""
    return [p if p is lead else scaled(lead, move.distance_from(start), move)
            for p, (move, start) in zip(plans, moves, strict=True)]


def scaled(lead: Plan, distance: float, move: Move) -> Plan:
    """``lead``'s plan moved ``distance`` (m, signed) for ``move``: its switch times and
    levels, the acceleration scaled by ``distance / lead distance`` (levels flipped for the
    other way), judged over the move's own uncertainty (auto's candidates were the lead's)."""
    ratio = distance / lead.command.distance
    c = lead.command
    sign = 1 if ratio > 0 else -1
    command = replace(c, levels=tuple(sign * lv for lv in c.levels), alpha=c.alpha * abs(ratio))
    note = (f"coordinated on a line: the switch times of the longest move, acceleration "
            f"scaled by {ratio:.6g}")
    return replace(lead, command=command, notes=(*lead.notes, note), candidates=(),
                   uncertainty=move.uncertainty,
                   without_robust=None if lead.without_robust is None
                   else scaled(lead.without_robust, distance, move))


def _beyond(own: Plan, p: Plan, move: Move) -> bool:
    """Whether the leader's command ``p`` leaves ``move``'s axis beyond its residual
    tolerance over its own uncertainty where its ``own`` plan met it (a profile that does not
    plan to the tolerance, closed-form say, is judged as it would be alone)."""
    unc = move.uncertainty
    if unc is None or unc.tolerance is None or p is own:
        return False
    return worst_residual(p.command, unc) > unc.tolerance >= worst_residual(own.command, unc)


def _every_box(moves: Sequence[tuple[Move, float]], lead: int) -> Uncertainty | None:
    """The lead's uncertainty joined with every follower's, within the lead's tolerance: a
    follower scaled by r = d_i / d_lead leaves |r| times the lead's residual, so its plants
    enter with their sway gains times |r| tol_lead / tol_i (and its modes padded with
    zero-gain ones to the widest axis's count). None when an axis has no tolerance."""
    lead_move = moves[lead][0]
    boxes = [(m.uncertainty, m.distance_from(s) / lead_move.distance_from(moves[lead][1]))
             for m, s in moves]
    if any(unc is None or unc.tolerance is None for unc, _ in boxes):
        return None
    tolerance = boxes[lead][0].tolerance  # type: ignore[union-attr]
    assert tolerance is not None

    def joined(plants: Callable[[Uncertainty], Plants]) -> Plants:
        parts = []
        for unc, ratio in boxes:
            assert unc is not None and unc.tolerance is not None
            w, g = plants(unc)
            parts.append((w, g * abs(ratio) * tolerance / unc.tolerance))
        width = max(w.shape[1] for w, _ in parts)
        pad = [(np.pad(w, ((0, 0), (0, width - w.shape[1])), constant_values=1.0),
                np.pad(g, ((0, 0), (0, width - g.shape[1])))) for w, g in parts]
        return np.concatenate([w for w, _ in pad]), np.concatenate([g for _, g in pad])

    return Uncertainty(grid=lambda points: joined(lambda unc: unc.grid(points)),
                       nominal=boxes[lead][0].nominal,  # type: ignore[union-attr]
                       tolerance=tolerance,
                       label=" and ".join(unc.label for unc, _ in boxes  # type: ignore[union-attr]
                                          ))
