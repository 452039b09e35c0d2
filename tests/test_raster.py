"""UV raster: pixel convention, areas, holes pre-covered, coverage of masks."""

from __future__ import annotations

import numpy as np
import pytest

from cpp_rl.geometry.procedural import car_door_window
from cpp_rl.geometry.raster import pixel_centers, rasterize_faces, uv_to_pixel
from tests.conftest import geometry, needs_sponge


def test_pixel_convention():
    c = pixel_centers(4)
    np.testing.assert_allclose(c[0, 0], [-0.75, -0.75])
    np.testing.assert_allclose(c[0, 3], [0.75, -0.75])  # column follows u
    np.testing.assert_allclose(c[3, 0], [-0.75, 0.75])  # row follows v
    np.testing.assert_array_equal(uv_to_pixel(np.array([[0.8, -0.8], [-1, 1]]), 4), [[0, 3], [3, 0]])


def test_rasterize_two_triangles():
    uv = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], float)
    face, bary = rasterize_faces(uv, np.array([[0, 1, 2], [0, 2, 3]]), 4)
    # below the diagonal v < u: face 0; above: face 1; on it: the deeper one (tie: either)
    assert face[0, 3] == 0 and face[3, 0] == 1
    assert (face >= 0).all()
    np.testing.assert_allclose(bary.sum(axis=-1), 1.0)


def test_flat_plate_pixels_are_equal_and_exact():
    r = geometry("plate", "square").raster
    # 0.2 m plate over 128 x 128 pixels, affine map: every pixel holds (0.2 / 128)^2
    np.testing.assert_allclose(r.area, (0.2 / 128) ** 2, rtol=1e-6)
    np.testing.assert_allclose(r.position[5, 7, :2], [-0.1 + 0.2 * 7.5 / 128, -0.1 + 0.2 * 5.5 / 128])
    np.testing.assert_allclose(r.frame[5, 7], np.eye(3), atol=1e-9)
    half = np.zeros_like(r.valid)
    half[:, :64] = True
    assert r.coverage(half) == pytest.approx(0.5, abs=1e-6)


def test_car_door_hole_is_precovered_and_weighs_nothing():
    g = geometry("car_door", "square")
    r = g.raster
    assert g.info["n_holes"] == 1 and g.info["n_boundary_loops"] == 2
    assert r.hole.sum() > 500
    assert r.coverage(r.hole) < 0.01  # only slivers of real surface in hole pixels
    np.testing.assert_array_equal(r.initial_coverage(), r.hole)
    # hole pixels lie (in 3D) inside the window opening of the (centred) door
    from matplotlib.path import Path

    assert Path(car_door_window()).contains_points(r.position[r.hole][:, :2]).all()
    # and the real area sums to the ROI area, holes excluded
    assert r.area.sum() == pytest.approx(g.uvmap.roi_area, rel=0.005)
    window_area = g.uvmap.area_3d[g.uvmap.virtual].sum()
    assert window_area == pytest.approx(0.5 * (0.8 + 0.619) * 0.351, rel=0.02)
    assert g.info["roi_area_m2"] == pytest.approx(g.mesh.face_areas.sum(), rel=1e-9)


@needs_sponge
def test_sponge_plate_holes():
    g = geometry("bowl2", "disk")
    assert g.info["n_holes"] == 2
    assert g.raster.hole.any()
