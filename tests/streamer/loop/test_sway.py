"""The sway tracker: what a run left in an axis's design modes, against the crane plant's own
state; kept across a reload for unchanged modes; turning on the wall clock only for a real
axis."""

from __future__ import annotations

import threading

import numpy as np
import pytest
import yaml

from cfstream.sim.crane import CraneParams, crane_linear_model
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
