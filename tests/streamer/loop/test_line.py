"""``coordinate: line``: the axes of a moves group start and arrive together on the straight
line, each with zero residual, within its own limits (streamer/loop/line.py)."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from cfstream.errors import PlanError
from cfstream.profiles.uncertainty import worst_residual
from cfstream.streamer.cli.main import main
from cfstream.streamer.config import load_config, parse_config
from cfstream.streamer.jobs import parse_job
from cfstream.streamer.loop.runner import prepare
from cfstream.streamer.loop.sequence import prepare_sequence
from cfstream.yamlfile import parse_yaml

ROOT = Path(__file__).resolve().parents[3]
TWO_AXIS = load_config(ROOT / "examples/config-two-axis.yaml")  # same crane on both axes
PAPER = {"cable_length": 3.8, "rigging_length": 2.3, "hook_mass": 50.0, "payload_mass": 15.0}
LONG = {**PAPER, "cable_length": 6.0}  # a longer cable: other modes (1.21, 2.49 rad/s)


def config(bridge: dict, *, a_max: float = 0.5, v_max: float = 0.25):
    """Two axes: the paper's trolley and a bridge whose crane and limits the test picks."""
    axes = {"trolley": {"limits": {"v_max": 0.339, "a_max": 0.678, "following_error": 0.05},
                        "modes": {"crane": PAPER},
                        "drive": {"kind": "plant", "crane": PAPER, "accel_limit": 0.678}},
            "bridge": {"limits": {"v_max": v_max, "a_max": a_max, "following_error": 0.05},
                       "modes": {"crane": bridge},
                       "drive": {"kind": "plant", "crane": bridge, "accel_limit": a_max}}}
    return parse_config({"period": 0.035, "axes": axes}, "<test>")


def job(text: str, cfg):
    return parse_job(parse_yaml(text, "<job>"), cfg, "<job>")


def line_job(trolley: float, bridge: float, profile: str = "closed-form") -> str:
    return (f"moves:\n  - {{axis: trolley, distance: {trolley}, profile: {profile}}}\n"
            f"  - {{axis: bridge, distance: {bridge}, profile: {profile}}}\ncoordinate: line\n")


def positions(prepared, period: float) -> dict[str, np.ndarray]:
    """Each axis's commanded position at every tick (m from its start)."""
    return {a.name: np.concatenate(([0.0], np.cumsum(a.setpoints) * period))
            for a in prepared.axes}


def line_deviation(prepared, period: float) -> float:
    """The largest distance (m) of the sampled path from the straight start-end line."""
    x = positions(prepared, period)
    ends = np.array([x[a.name][-1] for a in prepared.axes])
    path = np.stack([x[a.name] for a in prepared.axes], axis=1)
    unit = ends / np.linalg.norm(ends)
    across = path - np.outer(path @ unit, unit)
    return float(np.max(np.linalg.norm(across, axis=1)))


def continuous_deviation(prepared, samples: int = 4001) -> float:
    """The same, of the continuous commands, on a fine time grid (between the ticks too)."""
    commands = [a.plan.command for a in prepared.axes]
    t = np.linspace(0.0, max(c.duration for c in commands), samples)
    path = np.stack([c.position(t) for c in commands], axis=1)
    ends = np.array([c.distance for c in commands])
    unit = ends / np.linalg.norm(ends)
    return float(np.max(np.linalg.norm(path - np.outer(path @ unit, unit), axis=1)))


@pytest.mark.parametrize(("trolley", "bridge"), [(4.0, -1.5), (1.0, 2.5), (-3.0, -3.0)])
def test_equal_modes_share_the_switch_times_with_accelerations_scaled(trolley, bridge):
    cfg = TWO_AXIS
    free = prepare(job(line_job(trolley, bridge).replace("coordinate: line\n", ""), cfg), cfg)
    lined = prepare(job(line_job(trolley, bridge), cfg), cfg)
    lead = max(free.axes, key=lambda a: a.plan.command.duration)
    for axis in lined.axes:
        c = axis.plan.command
        assert c.switch_times == lead.plan.command.switch_times  # together, on every switch
        assert c.alpha == pytest.approx(lead.plan.command.alpha
                                        * abs(c.distance / lead.plan.command.distance))
        assert c.distance == pytest.approx(trolley if axis.name == "trolley" else bridge)
        assert max(axis.plan.residuals) < 1e-9  # zero residual on the axis's own modes
    assert len({a.setpoints.size for a in lined.axes}) == 1
    assert line_deviation(lined, cfg.period) < 1e-12
    assert continuous_deviation(lined) < 1e-12
    assert line_deviation(free, cfg.period) > 0.05  # without it the path leaves the line


def arrival_tick(setpoints: np.ndarray) -> int:
    return int(np.flatnonzero(setpoints)[-1])


def test_different_modes_plan_every_axis_for_their_union():
    cfg = config(LONG, a_max=0.6, v_max=0.3)
    lined = prepare(job(line_job(4.0, 3.0, "multi-mode"), cfg), cfg)
    union = sorted({*cfg.axes["trolley"].modes, *cfg.axes["bridge"].modes})
    assert len(union) == 4
    for axis in lined.axes:
        assert axis.plan.modes == pytest.approx(union)
        own = cfg.axes[axis.name].modes
        assert max(axis.plan.residuals) < 1e-9 and all(
            any(w == pytest.approx(m) for m in axis.plan.modes) for w in own)
        assert np.max(np.abs(axis.setpoints)) <= cfg.axes[axis.name].v_max * (1 + 1e-9)
    ticks = {arrival_tick(a.setpoints) for a in lined.axes}
    assert len(ticks) == 1  # the last setpoint of both on the same tick
    assert line_deviation(lined, cfg.period) < 1e-12


def test_a_profile_that_cannot_cancel_the_union_is_refused_naming_coordinate():
    cfg = config(LONG)
    with pytest.raises(PlanError) as refused:
        prepare(job(line_job(4.0, 3.0), cfg), cfg)
    assert refused.value.key == "coordinate"
    assert "multi-mode" in refused.value.reason


def test_an_axis_too_slow_for_the_leaders_timing_is_refused_naming_its_limit():
    # the bridge alone would be quicker (v_max 5 m/s), so the trolley leads; scaled to 3.9 m
    # its steps need 0.661 m/s^2, beyond the bridge's 0.3
    cfg = config(PAPER, a_max=0.3, v_max=5.0)
    with pytest.raises(PlanError) as refused:
        prepare(job(line_job(4.0, 3.9), cfg), cfg)
    assert refused.value.key == "axes.bridge.limits.a_max"


def test_a_step_of_a_job_of_steps_is_coordinated_and_run_arrives_together(tmp_path, capsys):
    text = ("steps:\n  - moves: [{axis: trolley, distance: 3.0}, {axis: bridge, distance: 2.0}]"
            "\n    coordinate: line\n  - {dwell: 1.0}\n")
    sequence = prepare_sequence(job(text, TWO_AXIS), TWO_AXIS)
    first = sequence.prepared[0]
    assert len({arrival_tick(a.setpoints) for a in first.axes}) == 1
    assert line_deviation(first, TWO_AXIS.period) < 1e-12
    path = tmp_path / "line.yaml"
    path.write_text(line_job(3.0, 2.0))
    assert main(["run", str(path), "--config", str(ROOT / "examples/config-two-axis.yaml"),
                 "--speed", "fast", "--json"]) == 0
    out = capsys.readouterr().out
    assert '"status": "done"' in out and '"sway_exceeded": false' in out


@pytest.mark.parametrize("profile", ["zv", "zvd", "ei", "si", "multi-mode"])
def test_the_shapers_and_multi_mode_lead_a_line_too(profile):
    """A shaped command is linear in its acceleration as an on-off one is: the same line,
    the same arrival tick, the follower's residual its leader's (zero for the zero-vibration
    shapers, EI's 5 % design level and SI's for theirs)."""
    alone = prepare(job(line_job(4.0, -1.5, profile).replace("coordinate: line\n", ""),
                        TWO_AXIS), TWO_AXIS)
    lined = prepare(job(line_job(4.0, -1.5, profile), TWO_AXIS), TWO_AXIS)
    trolley, bridge = (a.plan for a in lined.axes)
    assert trolley.profile == bridge.profile == profile
    assert bridge.command.switch_times == trolley.command.switch_times
    assert list(bridge.residuals) == pytest.approx(list(trolley.residuals), abs=1e-15)
    assert list(trolley.residuals) == pytest.approx(list(alone.axes[0].plan.residuals))
    assert len({arrival_tick(a.setpoints) for a in lined.axes}) == 1
    assert line_deviation(lined, TWO_AXIS.period) < 1e-12
    assert line_deviation(alone, TWO_AXIS.period) > 0.05


def test_moves_that_ask_for_different_profiles_are_refused_naming_coordinate():
    text = line_job(4.0, 2.0).replace("profile: closed-form}\n  - {axis: bridge",
                                      "profile: zvd}\n  - {axis: bridge")
    with pytest.raises(PlanError, match="trolley zvd, bridge closed-form") as refused:
        prepare(job(text, TWO_AXIS), TWO_AXIS)
    assert refused.value.key == "coordinate"


def test_one_mode_damped_two_ways_is_refused_naming_the_step_s_coordinate():
    cfg = load_config(ROOT / "examples/config-two-axis.yaml")
    damped = parse_config({"period": cfg.period, "axes": {
        name: {"limits": {"v_max": a.v_max, "a_max": a.a_max, "following_error": 0.05},
               "modes": {"crane": PAPER}, "damping": z,
               "drive": {"kind": "plant", "crane": PAPER, "accel_limit": a.a_max}}
        for (name, a), z in zip(cfg.axes.items(), (0.02, 0.05), strict=True)}}, "<test>")
    text = "steps:\n  - moves: [{axis: trolley, distance: 3.0}, {axis: bridge, distance: 2.0}]" \
           "\n    coordinate: line\n"
    with pytest.raises(PlanError, match=r"damped 0\.02 on trolley and 0\.05 on bridge") as refused:
        prepare_sequence(job(text, damped), damped)
    assert refused.value.key == "steps[0].coordinate"


UNCERTAIN = "uncertainty: {modes_percent: 10}"


def test_a_robust_leader_is_designed_for_every_axis_s_box():
    """The trolley (the paper's crane) leads the bridge (a 6 m cable: other modes, another
    +-10 % box). Designed for its own box alone, the trolley's command would leave the bridge
    beyond its 5 mm; designed for both boxes it leaves each axis within its tolerance, on the
    line, for a little more time than alone."""
    cfg = config(LONG, a_max=0.6, v_max=0.3)
    text = (f"moves:\n  - {{axis: trolley, distance: 4.0, profile: auto, {UNCERTAIN}}}\n"
            f"  - {{axis: bridge, distance: 2.0, profile: auto, {UNCERTAIN}}}\n")
    alone = prepare(job(text, cfg), cfg)
    lined = prepare(job(text + "coordinate: line\n", cfg), cfg)
    lead_alone, bridge_box = alone.axes[0].plan, alone.axes[1].plan.uncertainty
    halved = replace(lead_alone.command, alpha=lead_alone.command.alpha * 0.5)
    assert worst_residual(halved, bridge_box) > bridge_box.tolerance == 0.005
    for axis in lined.axes:
        tolerance = axis.plan.uncertainty.tolerance
        assert worst_residual(axis.plan.command, axis.plan.uncertainty) <= tolerance
        assert axis.plan.uncertainty.label == "modes +-10 %"
    assert lined.axes[0].plan.command.duration > lead_alone.command.duration
    assert len({arrival_tick(a.setpoints) for a in lined.axes}) == 1
    assert line_deviation(lined, cfg.period) < 1e-12


def test_plan_shows_the_coordinated_plan_of_the_axis_it_is_asked_for(tmp_path, capsys):
    path = tmp_path / "line.yaml"
    path.write_text(line_job(3.0, 1.5, "zvd"))
    two_axis = str(ROOT / "examples/config-two-axis.yaml")
    assert main(["plan", str(path), "--config", two_axis, "--axis", "bridge", "--json"]) == 0
    bridge = json.loads(capsys.readouterr().out)
    assert main(["plan", str(path), "--config", two_axis, "--axis", "trolley", "--json"]) == 0
    trolley = json.loads(capsys.readouterr().out)
    assert bridge["switch_times"] == trolley["switch_times"]
    assert bridge["accel"] == pytest.approx(trolley["accel"] / 2)
    assert bridge["distance"] == pytest.approx(1.5)
