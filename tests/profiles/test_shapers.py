"""The classical shapers: their known insensitivity, damping, limits, and the shaped trapezoid
checked by simulation on the crane (linear and nonlinear)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cfstream.profiles.planner import MoveRequest, plan
from cfstream.profiles.robust import (
    SI_UNIT_BAND_04,
    specified_insensitivity,
    unit_specified_insensitivity,
)
from cfstream.profiles.sampler import setpoints
from cfstream.profiles.shapers import CLASSICAL, convolve, ei, ei2, insensitivity, zv, zvd
from cfstream.sim.crane import CraneParams, crane_linear_model, crane_modes
from cfstream.sim.drive_model import DriveModel
from cfstream.sim.metrics import residual_vibration
from cfstream.sim.simulate import command_input
from cfstream.sim.stepper import CraneStepper

SHAPED = ("zv", "zvd", "ei", "ei2", "si")


def test_standard_insensitivity_of_zv_and_zvd_is_the_closed_form():
    # ZV: V = |cos(pi r / 2)|; ZVD: its square: the band edges in closed form.
    assert insensitivity(zv(2.0), 2.0) == pytest.approx(4 / math.pi * math.asin(0.05), abs=3e-5)
    assert insensitivity(zvd(2.0), 2.0) == pytest.approx(4 / math.pi * math.asin(math.sqrt(0.05)),
                                                         abs=3e-5)


def test_standard_insensitivity_of_ei_and_two_hump_ei_are_the_published_figures():
    # Singer & Seering: EI 0.40 at 5 %; Singhose: two-hump EI about 0.73.
    assert insensitivity(ei(3.0), 3.0) == pytest.approx(0.40, abs=0.005)
    assert insensitivity(ei2(3.0), 3.0) == pytest.approx(0.725, abs=0.005)


def test_ei_humps_are_the_tolerance():
    w = 1.7
    assert float(ei(w).residual(w)) == pytest.approx(0.05, rel=1e-9)
    ratios = np.linspace(0.7, 1.3, 20001) * w
    assert float(np.max(ei2(w).residual(ratios))) == pytest.approx(0.05, rel=1e-3)


@pytest.mark.parametrize("zeta", [0.05, 0.2])
def test_damped_zv_is_the_textbook_one(zeta):
    k = math.exp(-zeta * math.pi / math.sqrt(1 - zeta * zeta))
    s = zv(2.0, zeta)
    assert s.amplitudes == pytest.approx((1 / (1 + k), k / (1 + k)))
    assert s.times[1] == pytest.approx(math.pi / (2.0 * math.sqrt(1 - zeta * zeta)))


@pytest.mark.parametrize("name", ["zv", "zvd", "ei", "ei2"])
def test_damped_shapers_leave_no_vibration_by_simulation(name):
    """On a damped crane, ZV/ZVD cancel the design modes exactly (EI leaves its 5 % at most)."""
    params = CraneParams(damping_ratio=0.1)
    request = MoveRequest(4.0, 0.678, crane_modes(params), velocity_limit=0.339,
                          damping=(0.1, 0.1))
    command = plan(name, request).command
    model = crane_linear_model(params)
    left = float(residual_vibration(model, command_input(command))[0])
    unshaped = float(residual_vibration(model, command_input(plan("bang-coast-bang",
                                                                  request).command))[0])
    assert left < (1e-9 if name in ("zv", "zvd") else 0.05 * unshaped)


def test_convolution_multiplies_the_residuals():
    both = convolve([zvd(1.3), zv(2.9)], "x")
    w = np.linspace(0.5, 4.0, 50)
    assert both.residual(w) == pytest.approx(zvd(1.3).residual(w) * zv(2.9).residual(w))
    assert math.fsum(both.amplitudes) == pytest.approx(1.0)


@pytest.mark.parametrize("name", SHAPED)
@pytest.mark.parametrize("distance", [4.0, -0.05, 12.0])
def test_sampled_setpoints_never_exceed_the_limits(name, distance):
    v_max, a_max, period = 0.339, 0.678, 0.035
    p = plan(name, MoveRequest(distance, a_max, (1.4515, 2.6065), velocity_limit=v_max))
    v = setpoints(p.command, period)
    assert np.max(np.abs(v)) <= v_max * (1 + 1e-12)
    assert np.max(np.abs(np.diff(np.concatenate(([0.0], v))))) <= a_max * period * (1 + 1e-12)
    assert p.command.distance == pytest.approx(distance, rel=1e-12)
    assert float(np.sum(v)) * period == pytest.approx(distance, rel=1e-9)


@pytest.mark.parametrize("name", ["zv", "zvd", "ei2"])
def test_shaped_move_on_the_linear_and_nonlinear_crane(name):
    """Streamed at 35 ms through the drive model: the zero-vibration shapers leave the hook
    still on the linear crane (to sampling) and within a millimetre on the nonlinear one."""
    params = CraneParams()
    p = plan(name, MoveRequest(4.0, 0.678, crane_modes(params), velocity_limit=0.339))
    sways = []
    for nonlinear in (False, True):
        crane = CraneStepper(params, DriveModel(accel_limit=0.678), nonlinear=nonlinear)
        for v in setpoints(p.command, 0.035):
            crane.advance(float(v), 0.035)
        sways.append(crane.residual_sway())
    assert sways[0] < 5e-4  # bang-coast-bang leaves 41 cm here
    assert sways[1] < 1e-3


def test_a_shaper_plan_reports_both_insensitivity_scales():
    p = plan("zvd", MoveRequest(4.0, 0.678, (1.4515,), velocity_limit=0.339))
    summary = p.summary()
    assert summary["insensitivity_standard"][0] == pytest.approx(0.2871, abs=1e-3)
    assert summary["insensitivity"][0] != pytest.approx(summary["insensitivity_standard"][0])
    assert summary["shaper"]["name"] == "zvd"


def test_shapers_refuse_robust_modes_and_no_modes():
    with pytest.raises(Exception, match="robust"):
        plan("zv", MoveRequest(4.0, 0.678, (1.4515,), velocity_limit=0.339,
                               robust_modes=(1.4515,)))
    with pytest.raises(Exception, match="at least one mode"):
        plan("zvd", MoveRequest(4.0, 0.678, (), velocity_limit=0.339))


def test_every_classical_shaper_is_registered():
    for name in CLASSICAL:
        assert plan(name, MoveRequest(1.0, 1.0, (2.0,), velocity_limit=0.5)).profile == name


def test_the_stored_si_shaper_is_the_design():
    designed = unit_specified_insensitivity(0.4, 0.05)
    assert designed.times == pytest.approx(SI_UNIT_BAND_04.times, abs=1e-9)
    assert designed.amplitudes == pytest.approx(SI_UNIT_BAND_04.amplitudes, abs=1e-6)


@pytest.mark.parametrize("w", [0.7, 2.6065])
def test_si_keeps_its_specified_insensitivity(w):
    s = specified_insensitivity(w, 0.4)
    band = np.linspace(0.8, 1.2, 4001) * w
    assert float(np.max(s.residual(band))) <= 0.05
    assert min(s.amplitudes) > 0.0
    assert math.fsum(s.amplitudes) == pytest.approx(1.0)
    assert insensitivity(s, w) >= 0.4
