"""The flex model: the Lagrange interpolation, the hull distances, the flex's node layout and
MuJoCo's elastic force, by hand."""

from __future__ import annotations

import numpy as np
import pytest

from cpp_rl.config import SpongeConfig
from cpp_rl.contact.flex.model import FlexModel, HullSurface, lagrange


def cube(lo, hi) -> tuple[np.ndarray, np.ndarray]:
    """The 8 corners of an axis-aligned box (faces are not needed: the hulls are rebuilt)."""
    g = np.array(np.meshgrid(*zip(lo, hi), indexing="ij")).reshape(3, -1).T
    return g.astype(np.float64), np.zeros((0, 3), np.int64)


@pytest.fixture(scope="module")
def sponge() -> FlexModel:
    return FlexModel(SpongeConfig())


def test_lagrange_basis_by_hand():
    np.testing.assert_allclose(lagrange([0.0, 0.5, 1.0], 2), np.eye(3), atol=1e-12)
    # quadratic at s = 1/4: 2(-1/4)(-3/4) = 3/8, -4(1/4)(-3/4) = 3/4, 2(1/4)(-1/4) = -1/8
    np.testing.assert_allclose(lagrange([0.25], 2), [[0.375, 0.75, -0.125]])
    np.testing.assert_allclose(lagrange([0.25], 1), [[0.75, 0.25]])
    assert np.allclose(lagrange(np.linspace(0, 1, 7), 2).sum(1), 1.0)  # partition of unity
    with pytest.raises(ValueError, match="order 3"):
        lagrange([0.5], 3)


def test_hull_distance_by_hand():
    surf = HullSurface.from_hulls([cube([-1, -1, -1], [1, 1, 1]), cube([2, -1, -1], [4, 1, 1])])
    pts = np.array([[0, 0, 3.0], [0, 0, 0.5], [3, 0, 0.2], [1.5, 0, 0]])
    sd, n = surf.distance(pts, reach=10.0)
    # above the first cube by 2; inside it 0.5 below its top; inside the second 0.8 below its
    # top; between the two, 0.5 from either side face
    np.testing.assert_allclose(sd, [2.0, -0.5, -0.8, 0.5], atol=1e-12)
    np.testing.assert_allclose(n[:3], [[0, 0, 1], [0, 0, 1], [0, 0, 1]], atol=1e-12)
    assert abs(n[3, 0]) == pytest.approx(1.0)
    # moved into a frame 1 up and shifted: distances follow
    moved = surf.transformed(np.array([0, 0, 1.0]), np.eye(3)).shifted(0.25)
    assert moved.distance(np.array([[0, 0, 1.0]]), reach=10.0)[0][0] == pytest.approx(0.75)
    # far from every hull: the reach
    assert surf.distance(np.array([[0, 0, 50.0]]), reach=0.01)[0][0] == pytest.approx(0.01)


def test_vertices_follow_mujocos_interpolation(sponge):
    """W (the tensor Lagrange basis) gives MuJoCo's own vertex positions for a deformed flex."""
    import mujoco

    rng = np.random.default_rng(0)
    d = sponge.physics.data
    nodes = sponge.rest.copy()
    nodes[sponge.free] += rng.normal(scale=2e-3, size=(len(sponge.free), 3))
    d.qpos[:] = (nodes[sponge.free] - sponge.rest[sponge.free]).ravel()
    mujoco.mj_forward(sponge.physics.model.ptr, d.ptr)
    np.testing.assert_allclose(sponge.W @ nodes, np.asarray(d.flexvert_xpos), atol=1e-12)
    assert len(sponge.pinned) == 3  # the middle column of the top layer: a hinge
    assert sponge.mass.sum() == pytest.approx(SpongeConfig().mass, rel=0.05)


def test_elastic_force_vanishes_at_rest_and_for_a_seesaw(sponge):
    assert np.abs(sponge.elastic(sponge.rest)).max() < 1e-9
    a = np.deg2rad(10.0)  # a rigid turn about the held line (the y axis through the top)
    rot = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    assert np.abs(sponge.elastic(sponge.rest @ rot.T)).max() < 1e-9
    squeezed = sponge.rest * [1, 1, 0.9]  # 10 % shorter: the bottom pulled up
    f = sponge.elastic(squeezed)
    bottom = np.isclose(sponge.rest[:, 2], sponge.rest[:, 2].max())
    assert (f[bottom, 2] > 0).all()  # pushed back down


def test_bad_inputs_name_the_problem():
    with pytest.raises(ValueError, match="dof"):
        FlexModel(SpongeConfig(dof="full"))
    with pytest.raises(ValueError, match="at least one hull"):
        HullSurface.from_hulls([])
