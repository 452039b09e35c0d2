"""Harmonic UV map: boundary formulas, exactness on flat regions, S(u,v), inverse, flips."""

from __future__ import annotations

import numpy as np
import pytest

from cpp_rl.config import known_objects
from cpp_rl.geometry.uv import (
    chordal_parameter,
    disk_boundary,
    snapped_square_boundary,
    square_boundary,
)
from tests.conftest import geometry, needs_sponge

SPONGE = [f"bowl{i}" for i in range(1, 11)]
PROCEDURAL = [o for o in known_objects() if o not in SPONGE and o != "mesh"]


def test_square_boundary_corners_and_midpoints():
    t = np.array([0.0, 0.125, 0.25, 0.375, 0.5, 0.625, 0.75, 0.875, 1.0])
    expected = [(-1, -1), (0, -1), (1, -1), (1, 0), (1, 1), (0, 1), (-1, 1), (-1, 0), (-1, -1)]
    np.testing.assert_allclose(square_boundary(t), expected, atol=1e-15)


def test_disk_boundary_angles():
    t = np.array([0.0, 0.25, 0.5, 0.75, 1 / 8])
    expected = [(1, 0), (0, 1), (-1, 0), (0, -1), (np.sqrt(0.5), np.sqrt(0.5))]
    np.testing.assert_allclose(disk_boundary(t), expected, atol=1e-15)


def test_chordal_parameter_by_hand():
    # A 2 x 1 rectangle with an extra vertex in the middle of the long bottom side:
    # perimeter 6, vertices at arc lengths 0, 1, 2, 3, 5.
    pts = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [2, 1, 0], [0, 1, 0]], float)
    np.testing.assert_allclose(chordal_parameter(pts), [0, 1 / 6, 2 / 6, 3 / 6, 5 / 6])


def test_snapped_square_puts_corners_on_corners():
    pts = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [2, 1, 0], [0, 1, 0]], float)
    uv = snapped_square_boundary(pts, np.array([0, 2, 3, 4]))
    np.testing.assert_allclose(uv, [(-1, -1), (0, -1), (1, -1), (1, 1), (-1, 1)])


@pytest.mark.parametrize("extra", [(), ("uv.snap_corners=true",)])
def test_flat_square_plate_maps_affinely(extra):
    g = geometry("plate", "square", *extra)
    m = g.uvmap
    # plate: 0.2 m square centred at the origin; t = 0 at the lower-left corner, CCW.
    np.testing.assert_allclose(m.uv, m.vertices[:, :2] / 0.1, atol=1e-6)
    assert m.weights == "cotangent" and m.n_flipped == 0
    uv = np.array([[0.3, -0.2], [-0.95, 0.9]])
    np.testing.assert_allclose(m.scale(uv), 0.1, rtol=1e-9)
    np.testing.assert_allclose(m.normal(uv), [[0, 0, 1], [0, 0, 1]], atol=1e-12)
    np.testing.assert_allclose(m.jacobian(uv)[0], [[0.1, 0], [0, 0.1], [0, 0]], atol=1e-9)


def test_flat_disk_maps_to_unit_disk():
    m = geometry("disk_plate", "disk").uvmap
    np.testing.assert_allclose(np.linalg.norm(m.uv[m.boundary], axis=1), 1.0, atol=1e-12)
    # A flat disk with equally spaced boundary vertices maps onto the unit disk by scaling.
    np.testing.assert_allclose(m.uv, m.vertices[:, :2] / 0.1, atol=1e-6)


@pytest.mark.parametrize("name", ["bowl_procedural", "torso_back",
                                  pytest.param("bowl7", marks=needs_sponge)])
@pytest.mark.parametrize("boundary", ["square", "disk"])
def test_surface_point_at_vertex_uv_is_the_vertex(name, boundary):
    m = geometry(name, boundary).uvmap
    idx = np.arange(0, len(m.uv), max(1, len(m.uv) // 500))
    np.testing.assert_allclose(m.point(m.uv[idx]), m.vertices[idx], atol=1e-9)
    # inverse: S(u, v) -> (u, v) at face centroids
    uv = m.uv[m.faces[::7]].mean(axis=1)
    back, _, dist = m.inverse(m.point(uv))
    np.testing.assert_allclose(back, uv, atol=1e-7)
    assert dist.max() < 1e-9


@pytest.mark.parametrize("boundary", ["square", "disk"])
@pytest.mark.parametrize("name", [pytest.param(o, marks=needs_sponge) for o in SPONGE]
                         + PROCEDURAL)
def test_no_flips_and_raster_area(name, boundary):
    g = geometry(name, boundary)
    assert g.uvmap.n_flipped == 0, g.info
    assert g.info["n_flipped"] == 0
    r = g.raster
    assert r.resolution == 128
    assert abs(r.area.sum() / g.uvmap.roi_area - 1) < 0.005
    assert r.valid[r.area > 0].all()
    # every valid pixel knows the surface point under it
    assert (r.face[r.valid] >= 0).all()
    np.testing.assert_allclose(np.linalg.norm(r.normal[r.valid], axis=-1), 1, atol=1e-9)
    frame = r.frame[r.valid]
    np.testing.assert_allclose(frame @ np.swapaxes(frame, 1, 2), np.broadcast_to(np.eye(3),
                               frame.shape), atol=1e-9)
    assert r.coverage(r.valid) == pytest.approx(1.0, abs=0.005)


def test_square_raster_is_full_and_disk_raster_is_round():
    sq, dk = geometry("bowl_procedural", "square").raster, geometry("bowl_procedural", "disk").raster
    assert sq.valid.all()
    # pixels overlapping the unit disk: pi/4 of the square plus a boundary ring
    assert abs(dk.valid.mean() - np.pi / 4) < 0.02
    assert not dk.valid[0, 0] and dk.valid[64, 64]


def test_uv_follows_the_view_plane_axes():
    m = geometry("bowl_procedural", "square").uvmap
    start = m.vertices[m.boundary[0]]
    assert start[0] < 0 and start[1] < 0  # t = 0 is the lower-left of the bowl seen from above
    corr_u = np.corrcoef(m.uv[:, 0], m.vertices[:, 0])[0, 1]
    corr_v = np.corrcoef(m.uv[:, 1], m.vertices[:, 1])[0, 1]
    assert corr_u > 0.95 and corr_v > 0.95


def test_rectangular_region_with_corner_snapping():
    plain = geometry("window", "square").uvmap
    snap = geometry("window", "square", "uv.snap_corners=true").uvmap
    # The window's four corners go to the UV corners only with snapping.
    corners = snap.vertices[:, :2]
    lo, hi = corners.min(axis=0), corners.max(axis=0)
    for m, expect in ((snap, True), (plain, False)):
        idx = [int(np.argmin(np.linalg.norm(m.vertices[:, :2] - c, axis=1)))
               for c in (lo, (hi[0], lo[1]), hi, (lo[0], hi[1]))]
        on_corners = np.allclose(np.abs(m.uv[idx]), 1.0, atol=1e-9)
        assert on_corners == expect
    assert snap.area_ratio().max() < plain.area_ratio().max()


def test_cached_builds_once_per_map_and_key():
    """``UVMap.cached``: the map's cache of derived data builds a value on first use only and
    keeps keys apart; the map's own derived data lives there too."""
    uvmap = geometry("plate").uvmap
    calls = []

    def build():
        calls.append(1)
        return np.arange(3)

    a = uvmap.cached(("test", 1), build)
    b = uvmap.cached(("test", 1), build)
    assert a is b and len(calls) == 1
    uvmap.cached(("test", 2), build)
    assert len(calls) == 2
    assert uvmap.cached("jac", lambda: None) is uvmap.face_jacobians  # the map's own entries
