"""Residual and insensitivity details that mutation testing found unpinned: the bound
V <= w U is used below w = level / U only (not level * U: for U > 1 s that would skip a band
edge), and a one-point sensitivity curve."""

from __future__ import annotations

import numpy as np
import pytest
from cfstream.profiles.closed_form import closed_form_single_mode, closed_form_two_mode
from cfstream.profiles.onoff import OnOffCommand
from cfstream.profiles.residual import TOLERANCE, insensitivity, residual, sensitivity_curve


def dense_band(c: OnOffCommand, w0: float) -> tuple[float, float]:
    """Edges (/ w0) of the band around w0 where V <= 5 %, by a scan of 0..11 w0 in 1e-5 w0."""
    ratios = np.linspace(0.0, 11.0, 1_100_001)
    ok = residual(c, ratios * w0) <= TOLERANCE
    centre = 100_000
    assert ratios[centre] == 1.0 and ok[centre]
    low = 0 if ok[:centre + 1].all() else centre - int(np.argmin(ok[centre::-1])) + 1
    high = len(ok) - 1 if ok[centre:].all() else centre + int(np.argmin(ok[centre:])) - 1
    return ratios[low], ratios[high]


@pytest.mark.parametrize(("make", "w0"), [
    (lambda: closed_form_single_mode(0.1, 4.0, 0.5, 40.0).command, 0.1),
    (lambda: closed_form_two_mode(0.1, 0.35, 5.0, 0.5, 200.0).command, 0.1),
])
def test_a_low_band_edge_between_level_over_u_and_level_times_u_is_found(make, w0):
    """U = 4 and 5 s, w0 = 0.1 rad/s: the band's low edge (about 0.091 rad/s) lies above
    0.05 / U, where V <= w U <= 0.05 stops being guaranteed, and below 0.05 U."""
    c = make()
    low, high = dense_band(c, w0)
    assert TOLERANCE / c.fuel < low * w0 < TOLERANCE * c.fuel
    assert insensitivity(c, w0) == pytest.approx(high - low, abs=2e-5)


def test_a_one_point_sensitivity_curve_is_the_residual_at_the_span_start():
    c = closed_form_two_mode(1.0, 4.4, 3.0, 0.5, 20.0).command
    ratios, v = sensitivity_curve(c, 2.0, (0.75, 1.5), 1)
    assert ratios.tolist() == [0.75]
    assert v == pytest.approx([float(residual(c, 1.5))], abs=1e-12)


def test_a_band_edge_many_scan_chunks_away_is_found_upward():
    """A doublet (+1 for h, -1 for h): V = 4 sin^2(w h / 2), above 5 % from w h = 0.2241
    on. With w0 = 0.022 / h the scan starts at 0.05 / U = 0.025 / h (below it V <= w U)
    and steps 0.01 w0: the edge is about 900 steps on, past the first chunk of 512."""
    h = 2.0
    c = OnOffCommand((0.0, h, 2 * h), (1, -1, 0), 1.0)
    assert c.steps()[0].tolist() == [1.0, -2.0, 1.0]  # odd: no acceleration envelope
    w0 = 0.022 / h
    edge = 2.0 * np.arcsin(np.sqrt(TOLERANCE) / 2.0) / h
    assert (edge - TOLERANCE / c.fuel) / (0.01 * w0) > 512
    assert insensitivity(c, w0) == pytest.approx(edge / w0, rel=1e-9)
    assert insensitivity(c, w0) == pytest.approx(dense_band(c, w0)[1], abs=2e-5)


def test_a_band_reaching_zero_under_the_envelope_has_no_low_edge():
    """w = (1, 4.4) rad/s, U = 0.1 s: V <= w U <= 5 % below 0.5 rad/s, and from there to
    w0 = 1 the acceleration envelope 2 |S| stays under 3.6 %: no low edge (the envelope scan
    finds none and the low side ends there), the band is [0, high]."""
    c = closed_form_two_mode(1.0, 4.4, 0.1, 0.5, 20.0).command
    low, high = dense_band(c, 1.0)
    assert low == 0.0 and 1.2 < high < 1.4
    assert insensitivity(c, 1.0) == pytest.approx(high, abs=2e-5)
