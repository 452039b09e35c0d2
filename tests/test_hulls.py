"""Collision hulls: thickening open surfaces, CoACD decomposition with its cache, protrusion."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from cpp_rl.errors import MeshError
from cpp_rl.geometry.procedural import build_procedural
from cpp_rl.sim.hulls import Hulls, decompose, protrusion, solidify


def grid(size: float = 0.1, n: int = 12, hole: tuple[int, int] | None = None):
    """A flat size x size square on z = 0, n x n cells of 2 triangles wound towards +z.

    ``hole=(i0, i1)`` drops the cells i0 <= i, j < i1 (a square hole in the middle).
    """
    xs = np.linspace(-size / 2, size / 2, n + 1)
    X, Y = np.meshgrid(xs, xs, indexing="ij")
    V = np.stack([X.ravel(), Y.ravel(), np.zeros(X.size)], axis=1)
    faces = []
    for i in range(n):
        for j in range(n):
            if hole and hole[0] <= i < hole[1] and hole[0] <= j < hole[1]:
                continue
            a, b = i * (n + 1) + j, (i + 1) * (n + 1) + j
            faces += [(a, b, b + 1), (a, b + 1, a + 1)]
    F = np.array(faces, dtype=np.int64)
    used, inv = np.unique(F, return_inverse=True)
    return V[used], inv.reshape(F.shape).astype(np.int64)


def check_solid(V, F) -> trimesh.Trimesh:
    m = trimesh.Trimesh(V, F, process=False)
    assert m.is_watertight and m.is_winding_consistent and m.volume > 0
    return m


def test_solidify_flat_square():
    V, F = grid()
    assert len(F) == 288
    Vs, Fs = solidify(V, F, 0.005)
    m = check_solid(Vs, Fs)
    assert m.volume == pytest.approx(0.1 * 0.1 * 0.005, rel=1e-6, abs=1e-9)
    np.testing.assert_array_equal(Fs[: len(F)], F)  # the top keeps its winding
    np.testing.assert_allclose(Vs[len(V):, 2], -0.005)  # the bottom is below the wiped side


def test_solidify_square_with_hole_builds_inner_wall():
    V, F = grid(hole=(4, 8))  # 12 cells of 0.1/12 m: a hole of 4 x 4 cells
    hole_side = 0.1 * 4 / 12
    Vs, Fs = solidify(V, F, 0.005)
    m = check_solid(Vs, Fs)
    assert m.volume == pytest.approx((0.1 ** 2 - hole_side ** 2) * 0.005, rel=1e-6, abs=1e-9)
    assert m.euler_number == 0  # a solid torus: the window hole goes through


def test_solidify_closed_mesh_unchanged_and_bad_thickness():
    ico = trimesh.creation.icosphere(subdivisions=2, radius=0.05)
    V, F = np.asarray(ico.vertices), np.asarray(ico.faces, dtype=np.int64)
    Vs, Fs = solidify(V, F, 0.005)
    np.testing.assert_array_equal(Vs, V)
    np.testing.assert_array_equal(Fs, F)
    for bad in (0.0, -0.001):
        with pytest.raises(MeshError, match="thickness"):
            solidify(*grid(), bad)


@pytest.fixture(scope="module")
def bowl_solid():
    V, F = build_procedural("bowl", {"radius": 0.06, "depth": 0.03, "resolution": 0.006})
    return V, F, solidify(V, F, 0.003)


def test_decompose_bowl_cached(bowl_solid, tmp_path):
    _, _, (V, F) = bowl_solid
    first = decompose(V, F, threshold=0.05, cache_dir=tmp_path)
    assert isinstance(first, Hulls) and not first.cached
    assert len(first.parts) > 2  # a bowl is concave
    for v, f in first.parts:
        assert v.dtype == np.float64 and f.dtype == np.int64 and v.shape[1] == f.shape[1] == 3
        assert len(v) >= 4 and len(f) >= 4 and np.isfinite(v).all()
        assert f.min() >= 0 and f.max() < len(v)
    assert first.path is not None and first.path.parent == tmp_path / "hulls"

    again = decompose(V, F, threshold=0.05, cache_dir=tmp_path)
    assert again.cached and again.path == first.path
    assert again.seconds < 0.1 * first.seconds
    assert len(again.parts) == len(first.parts)
    for (v0, f0), (v1, f1) in zip(first.parts, again.parts):
        np.testing.assert_array_equal(v0, v1)
        np.testing.assert_array_equal(f0, f1)

    other = decompose(V, F, threshold=0.1, cache_dir=tmp_path)
    assert not other.cached and other.path != first.path
    assert len(list((tmp_path / "hulls").glob("hulls-*.npz"))) == 2


def test_protrusion_flat_box():
    box = trimesh.creation.box(extents=[0.04, 0.04, 0.01])
    box.apply_translation([0.0, 0.0, 0.003 - 0.005])  # top face at z = 0.003
    parts = [(np.asarray(box.vertices), np.asarray(box.faces, dtype=np.int64))]
    points = np.array([[0.0, 0.0, 0.0], [0.01, -0.015, 0.0], [0.05, 0.0, 0.0], [0.0, -0.1, 0.0]])
    normals = np.tile([0.0, 0.0, 1.0], (len(points), 1))
    p = protrusion(parts, points, normals)
    assert p.shape == (4,)
    np.testing.assert_allclose(p[:2], 0.003, atol=1e-9)
    np.testing.assert_array_equal(p[2:], 0.0)  # outside the box's footprint: no hit
    below = protrusion(parts, points + [0.0, 0.0, 0.005], normals)  # surface 2 mm above the box
    np.testing.assert_allclose(below[:2], -0.002, atol=1e-9)
