"""The sway tracker: what a run left in an axis's design modes, against the crane plant's own
state; kept across a reload for unchanged modes; turning on the wall clock only for a real
axis."""

from __future__ import annotations

import threading

import numpy as np
import pytest
import yaml

from cfstream.sim.crane import CraneParams, crane_linear_model
from cfstream.sim.modal import free_phasor
from cfstream.streamer.config import parse_config
from cfstream.streamer.jobs import parse_job_text
from cfstream.streamer.loop.axes import open_drives
from cfstream.streamer.loop.sequence import run_job
from cfstream.streamer.loop.sway import SwayTracker


def _stopped(config, sway, drives):
    """The 4 m move cancelled at 40 % (``config``: the operator's stop a ramp): the ramp stop
    leaves the load swinging."""
    stop = threading.Event()

    def progress(p):
        if p.fraction >= 0.4:
            stop.set()
    job = parse_job_text("axis: trolley\ndistance: 4.0\n", config, "4m.yaml")
    return run_job(job, config, drives, speed="fast", cancel=stop, progress=progress, sway=sway)


def test_the_estimate_follows_the_plant_and_bounds_its_hook(ramp_stop_config):
    sway = SwayTracker(ramp_stop_config)
    with open_drives(ramp_stop_config) as drives:
        _stopped(ramp_stop_config, sway, drives)
        state = sway.state("trolley", drives["trolley"])
        eta, deta = drives["trolley"].stepper.modal_state()
    phasors = sway._axes["trolley"].state.current()
    w = np.array(crane_linear_model(CraneParams()).frequencies)
    plant = eta - 1j * deta / w  # the plant's own unit-gain phasors
    # the drive reaches each setpoint at a_max within the tick, the model at once: 2 %
    np.testing.assert_allclose(phasors, plant, rtol=0.03, atol=0.03 * np.abs(plant).max())
    assert state.measured is not None and state.measured > 0.1
    assert state.measured <= state.estimate <= 2 * state.measured  # bounds the hook's swing
    assert state.exceeded and "trolley sways" in state.describe()


def test_a_reload_keeps_the_sway_of_unchanged_modes_only(ramp_stop_config, repo_root):
    sway = SwayTracker(ramp_stop_config)
    with open_drives(ramp_stop_config) as drives:
        _stopped(ramp_stop_config, sway, drives)
        before = sway.state("trolley", drives["trolley"]).estimate
        kept = sway.reconfigured(ramp_stop_config)
        assert kept.state("trolley", drives["trolley"]).estimate == before
        tree = yaml.safe_load((repo_root / "config.yaml").read_text())
        tree["axes"]["trolley"]["modes"] = [1.2, 2.2]
        other = sway.reconfigured(parse_config(tree, "other"))
        assert other.state("trolley", drives["trolley"]).estimate == 0.0


class _RealDrive:
    """Stands in for a drive that is no simulation (no SupportsHold, no SupportsResidual)."""


@pytest.mark.parametrize("virtual", [True, False])
def test_only_a_real_axis_swings_on_between_runs(ramp_stop_config, virtual):
    sway = SwayTracker(ramp_stop_config)
    with open_drives(ramp_stop_config) as drives:
        result = _stopped(ramp_stop_config, sway, drives)
    fresh = SwayTracker(ramp_stop_config)
    assert result.status == "cancelled"
    fresh.carry("trolley", sway.current("trolley"), _RealDrive(), virtual)
    first = fresh._axes["trolley"].state.current()
    second = fresh._axes["trolley"].state.current()
    fresh.state("trolley", _RealDrive())  # reading it turns a real axis's phasors
    turned = fresh._axes["trolley"].state.current()
    np.testing.assert_array_equal(first, second)
    np.testing.assert_allclose(np.abs(turned), np.abs(first))  # undamped: the same amplitude
    assert np.array_equal(turned, first) == virtual


def _damped(repo_root, tolerance, stops=None):
    """config.yaml with 2 % modal damping (modes and plant alike) and ``tolerance``."""
    tree = yaml.safe_load((repo_root / "config.yaml").read_text())
    tree["axes"]["trolley"]["modes"]["crane"]["damping_ratio"] = 0.02  # the plant's too
    tree["axes"]["trolley"]["residual_tolerance"] = tolerance
    if stops is not None:
        tree["stops"] = stops
    return parse_config(tree, "damped")


def test_a_stop_cancels_the_sway_its_move_started_with(repo_root):
    """One tracker, in the loop and between runs: a move that starts with sub-tolerance sway
    (a 0.3 m move ramp-stopped at 0.5 s leaves 1.1 cm; tolerance 2 cm) and is stopped shaped
    leaves far less than a stop planned as if it had started calm (what a damped axis's
    stop did while the loop tracked apart from the tracker, in undamped modes)."""
    ramp = _damped(repo_root, 0.02, {"operator": "ramp"})
    shaped = _damped(repo_root, 0.02)
    first = parse_job_text("axis: trolley\ndistance: 0.3\n", ramp, "first")
    second = parse_job_text("axis: trolley\ndistance: 4.0\n", shaped, "second")
    residual = {}
    for carried in (True, False):
        with open_drives(shaped) as drives:
            sway = SwayTracker(ramp, observe=False)  # the model alone: no drive readings
            run_job(first, ramp, drives, speed="fast", stop_at=0.5, sway=sway)
            started = sway.state("trolley", drives["trolley"])
            assert 0.005 < started.measured < started.tolerance
            result = run_job(second, shaped, drives, speed="fast", stop_at=5.0,
                             sway=sway if carried else SwayTracker(shaped, observe=False))
        assert result.stop.kind == "shaped" and result.sway_cancel is None
        residual[carried] = result.residual_vibration
    assert residual[True] < residual[False] / 10
    assert residual[True] < 0.001


def test_a_cancel_after_a_stop_starts_from_the_state_the_stop_left(repo_root):
    """The move starts swaying (1.1 cm, below a 2 cm tolerance), is ramp-stopped at 40 %:
    the tracker's state then is the plant's (what the loop carried through both runs), and
    the next move's cancelling motion, planned from it, calms the load."""
    ramp = _damped(repo_root, 0.02, {"operator": "ramp"})
    calm = _damped(repo_root, 0.005)
    first = parse_job_text("axis: trolley\ndistance: 0.3\n", ramp, "first")
    w = np.array(crane_linear_model(CraneParams(damping_ratio=0.02)).frequencies)
    with open_drives(ramp) as drives:
        sway = SwayTracker(ramp, observe=False)
        run_job(first, ramp, drives, speed="fast", stop_at=0.5, sway=sway)
        _stopped(ramp, sway, drives)
        eta, deta = drives["trolley"].stepper.modal_state()
        plant = free_phasor(eta, deta, w, 0.02, w * np.sqrt(1 - 0.02**2))
        np.testing.assert_allclose(sway.current("trolley").current(), plant, rtol=0.03,
                                   atol=0.03 * np.abs(plant).max())
        sway = sway.reconfigured(calm)
        result = run_job(first, calm, drives, speed="fast", sway=sway)
    cancel = result.sway_cancel["axes"]["trolley"]
    assert cancel["amplitude_before"] > 0.05
    assert cancel["amplitude_after"] < calm.axes["trolley"].residual_tolerance / 10


@pytest.mark.parametrize("stop_at", [6.0, 9.0, 13.0])
def test_a_stop_planned_from_the_observer_cancels_a_swing_the_model_never_saw(repo_root,
                                                                              stop_at):
    """The nonlinear plant starts with its hook 3 mm out (a swing no setpoint caused): the
    model alone stops as if the load were calm and leaves it (about 0.3 cm); corrected by the
    plant's deflection readings the stop cancels most of it (0.02-0.05 cm measured)."""
    tree = yaml.safe_load((repo_root / "config.yaml").read_text())
    tree["axes"]["trolley"]["drive"]["nonlinear"] = True
    config = parse_config(tree, "nonlinear")
    job = parse_job_text("axis: trolley\ndistance: 4.0\n", config, "4m.yaml")
    residual = {}
    for observe in (True, False):
        with open_drives(config) as drives:
            drives["trolley"].stepper.displace(0.003)
            result = run_job(job, config, drives, speed="fast", stop_at=stop_at,
                             sway=SwayTracker(config, observe))
        assert result.stop.kind == "shaped"
        residual[observe] = result.residual_vibration
    assert residual[False] > 0.002
    assert residual[True] < residual[False] / 3
