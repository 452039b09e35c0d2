"""The paper's metrics on hand-computed paths (cpp_rl.metrics)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cpp_rl.errors import CppRLError
from cpp_rl.geometry.raster import UVRaster
from cpp_rl.metrics import (
    coverage_efficiency,
    coverage_ratio,
    cumulative_length,
    length_to,
    path_length,
    path_metrics,
    s_dgamma,
    yaw,
)
from tests.conftest import geometry

SQUARE = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 0]], float)


def test_path_length_of_a_unit_square_is_4():
    assert path_length(SQUARE) == pytest.approx(4.0, abs=1e-12)
    assert cumulative_length(SQUARE).tolist() == [0.0, 1.0, 2.0, 3.0, 4.0]
    assert path_length(SQUARE[:1]) == 0.0
    # A 3-4-5 step counts its Euclidean length.
    assert path_length(np.array([[0, 0, 0], [3, 4, 0], [3, 4, 12]], float)) == 17.0


def test_s_dgamma_wraps_each_difference():
    # 0.1 -> 3.0: +2.9; 3.0 -> -3.0: -6.0 wraps to 2 pi - 6 = 0.2832; then 0.
    g = np.array([0.1, 3.0, -3.0, -3.0])
    assert s_dgamma(g) == pytest.approx(2.9 + (2 * math.pi - 6.0), abs=1e-12)
    # Four quarter turns the same way: 2 pi, however the angles are written.
    assert s_dgamma(np.array([0, 1, 2, 3, 4]) * math.pi / 2) == pytest.approx(2 * math.pi)
    assert s_dgamma(np.array([0.0, math.pi / 2, math.pi, -math.pi / 2, 0.0])) == pytest.approx(
        2 * math.pi)


def test_length_to_coverage_targets():
    ratio = np.array([0.2, 0.5, 0.91, 0.93, 0.96])
    assert length_to(SQUARE, ratio, 0.9) == 2.0
    assert length_to(SQUARE, ratio, 0.95) == 4.0
    assert length_to(SQUARE, ratio, 0.99) is None
    assert length_to(SQUARE, ratio, 0.2) == 0.0
    with pytest.raises(CppRLError, match="one coverage ratio per path point"):
        length_to(SQUARE, ratio[:3], 0.9)


def test_path_metrics_by_hand():
    m = path_metrics(SQUARE, np.array([0, 0.5, 1.0, 1.5, 2.0]),
                     np.array([0.1, 0.3, 0.6, 0.92, 0.95]), roi_area=2.0, swept_width=0.25)
    assert m["path_length_m"] == 4.0
    assert m["coverage"] == 0.95 and m["coverage_pct"] == pytest.approx(95.0)
    assert m["s_dgamma_rad"] == pytest.approx(2.0)
    assert m["n_steps"] == 4
    assert m["covered_area_m2"] == pytest.approx(1.9)
    assert m["coverage_efficiency"] == pytest.approx(1.9 / (4.0 * 0.25))
    assert m["length_to_90_m"] == 3.0 and m["length_to_95_m"] == 4.0
    assert coverage_efficiency(1.0, 0.0, 0.1) is None


def _toy_raster() -> UVRaster:
    """4 x 4 pixels: the top row is a hole (weight 0), the rest weigh 1, 2 or 3 m^2 by row."""
    R = 4
    area = np.repeat(np.array([1.0, 2.0, 3.0, 0.0])[:, None], R, axis=1)
    hole = np.zeros((R, R), bool)
    hole[3] = True
    return UVRaster(face=np.zeros((R, R), int), bary=np.zeros((R, R, 3)),
                    position=np.zeros((R, R, 3)), normal=np.zeros((R, R, 3)),
                    frame=np.zeros((R, R, 3, 3)), area=area, valid=np.ones((R, R), bool),
                    hole=hole, roi_area=float(area.sum()))


def test_coverage_is_area_weighted_and_holes_count_nothing():
    r = _toy_raster()
    assert coverage_ratio(r.hole, r) == 0.0
    assert coverage_ratio(np.ones((4, 4), bool), r) == 1.0
    row0 = np.zeros((4, 4), bool)
    row0[0] = True  # 4 pixels of 1 m^2 out of 24 m^2
    assert coverage_ratio(row0, r) == pytest.approx(4 / 24)
    one = np.zeros((4, 4), bool)
    one[2, 1] = True  # one 3 m^2 pixel
    assert coverage_ratio(one | r.hole, r) == pytest.approx(3 / 24)
    with pytest.raises(CppRLError, match="resolution"):
        coverage_ratio(np.ones((3, 3), bool), r)


def test_full_coverage_is_exactly_one():
    g = geometry("disk_plate", "disk")  # its raster's pixel areas sum to 0.99997 x the ROI's
    assert coverage_ratio(np.ones_like(g.raster.valid), g.raster) == pytest.approx(1.0,
                                                                                  abs=1e-12)


def test_coverage_of_half_the_flat_plate():
    g = geometry("plate")
    r = g.raster
    half = np.zeros_like(r.valid)
    half[: r.resolution // 2] = True  # rows are v: the lower half in v
    assert coverage_ratio(half, r) == pytest.approx(0.5, abs=1e-9)


def test_yaw_on_the_flat_plate_follows_the_heading():
    """Flat plate seen from above: gamma = -pi/2 - h (mod 2 pi) (cpp_rl.export); a square loop
    in UV with three 90-degree corners turns the tool by 3 pi / 2."""
    g = geometry("plate")
    h = np.array([0.0, 0.0, np.pi / 2, np.pi / 2, np.pi, np.pi, -np.pi / 2])
    uv = np.array([[-.5, -.5], [.5, -.5], [.5, -.5], [.5, .5], [.5, .5], [-.5, .5], [-.5, .5]])
    gamma = yaw(g.uvmap, np.column_stack([uv, h]))
    expect = -np.pi / 2 - h
    assert np.allclose(np.angle(np.exp(1j * (gamma - expect))), 0, atol=1e-9) or np.allclose(
        np.angle(np.exp(1j * (gamma + expect))), 0, atol=1e-9)  # mirrored plate map
    assert s_dgamma(gamma) == pytest.approx(3 * np.pi / 2, abs=1e-9)
