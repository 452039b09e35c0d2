"""The quasi-static sponge: interpolation, elasticity and hull distances by hand; a flat press."""

from __future__ import annotations

import numpy as np
import pytest

from cpp_rl.config import SpongeConfig
from cpp_rl.contact.quasistatic import HullSurface, QuasiStaticSponge, lagrange
from tests.conftest import compose_cfg


def cube(lo, hi) -> tuple[np.ndarray, np.ndarray]:
    """The 8 corners of an axis-aligned box (faces are not needed: the hulls are rebuilt)."""
    g = np.array(np.meshgrid(*zip(lo, hi), indexing="ij")).reshape(3, -1).T
    return g.astype(np.float64), np.zeros((0, 3), np.int64)


@pytest.fixture(scope="module")
def sponge() -> QuasiStaticSponge:
    return QuasiStaticSponge(SpongeConfig())  # the calibrated stiffness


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
    d = sponge._physics.data
    nodes = sponge.rest.copy()
    nodes[sponge.free] += rng.normal(scale=2e-3, size=(len(sponge.free), 3))
    d.qpos[:] = (nodes[sponge.free] - sponge.rest[sponge.free]).ravel()
    mujoco.mj_forward(sponge._physics.model.ptr, d.ptr)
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


def test_flat_press_seats_the_middle_and_lifts_the_free_ends(sponge):
    """The handle 3 mm lower than the rest bottom over a flat slab. Held only along the middle
    of its top (a hinge), the sponge sinks its middle into the slab and bends its free ends
    up, symmetrically: the ends of MuJoCo's patch on the flat plate stop short of the sponge's
    ends the same way (the footprint model's free-end curl)."""
    height, press = 0.02, 0.003
    top = height + sponge.spec.radius - press  # slab top, in the handle frame (z down)
    slab = HullSurface.from_hulls([cube([-0.2, -0.2, top], [0.2, 0.2, top + 0.05])])
    state = sponge.press(slab, np.array([0.0, 0.0, 9.81]), approach=0.02)
    assert state.residual < 1e-3
    nx, ny, nz = sponge.grid
    gap = state.gap.reshape(nx, ny, nz)[:, :, -1]  # the bottom layer
    np.testing.assert_allclose(gap, gap[::-1], atol=1e-6)
    np.testing.assert_allclose(gap, gap[:, ::-1], atol=1e-6)
    middle, ends = gap[nx // 2], gap[[0, -1]]
    # seated: pushed by the slab (within the contacts' engagement gap), sunk less than the press
    assert (middle < sponge.engage).all() and (middle > -press).all()
    assert (ends > sponge.engage).all()  # lifted off
    pts = sponge.contacts(state, slab, margin=0.002, rule="face")
    half = np.asarray(sponge.spec.size[:2]) / 2
    assert np.abs(pts[:, 1]).max() > 0.95 * half[1]  # the whole width touches
    assert (np.abs(pts[:, :2]).max(0) < half + 0.003).all()  # within the (pressed) sponge
    # the vertex rule: one point per vertex within the margin, half the gap towards the slab
    near = state.gap < 0.002
    at = sponge.contacts(state, slab, margin=0.002, rule="vertices")
    assert len(at) == near.sum() > 0
    np.testing.assert_allclose(at[:, 2], state.vertices[near, 2] + sponge.spec.radius
                               + state.gap[near] / 2, atol=1e-12)  # the slab's normal is -z
    with pytest.raises(ValueError, match="rule"):
        sponge.contacts(state, slab, rule="edges")
    with pytest.raises(ValueError, match="margin"):  # beyond what the distances search
        sponge.contacts(state, slab, margin=0.02)
    again = sponge.press(slab, np.array([0.0, 0.0, 9.81]), approach=0.02)
    np.testing.assert_array_equal(state.nodes, again.nodes)  # deterministic


def test_mujoco_contact_law_by_hand():
    """MuJoCo's soft contact at rest: f = k_ref m imp^2 / (1 - imp) * depth, k_ref = 1 /
    (d_max tau)^2 = 1 / (0.99 * 0.005)^2 for the default sponge; a corner vertex sits on the
    corner node and moves with it alone, so its mass is that node's (MuJoCo gives the corner
    nodes 1/192 of the 0.02 kg); at 1 mm and beyond imp = 0.99."""
    q = QuasiStaticSponge(law="mujoco")
    assert q._kref == pytest.approx(1 / (0.99 * 0.005) ** 2)
    corner = 0  # vertex (0, 0, 0): the corner node (0, 0, 0)
    assert q._meff[corner] == pytest.approx(SpongeConfig().mass / 192)
    sunk = np.zeros(len(q.W))
    sunk[corner] = 2e-3
    f, df = q.contact_force(sunk)
    assert f[corner] == pytest.approx(q._kref * q._meff[corner] * 0.99 ** 2 / 0.01 * 2e-3)
    assert (f[1:] == 0).all() and (df[1:] == 0).all()
    # the derivative where the impedance still rises (0.3 mm), against a difference
    sunk[corner] = 3e-4
    f0, d0 = q.contact_force(sunk)
    sunk[corner] += 1e-9
    f1, _ = q.contact_force(sunk)
    assert d0[corner] == pytest.approx((f1[corner] - f0[corner]) / 1e-9, rel=1e-4)
    # the middle of the bottom face is far heavier, so its contact is stiffer
    assert q._meff.max() > 10 * q._meff[corner]


def test_bad_inputs_name_the_problem():
    with pytest.raises(ValueError, match="dof"):
        QuasiStaticSponge(SpongeConfig(dof="full"))
    with pytest.raises(ValueError, match="contact_stiffness"):
        QuasiStaticSponge(contact_stiffness=0.0)
    with pytest.raises(ValueError, match="law"):
        QuasiStaticSponge(law="spring")
    with pytest.raises(ValueError, match="engage"):
        QuasiStaticSponge(engage=-0.001)
    with pytest.raises(ValueError, match="at least one hull"):
        HullSurface.from_hulls([])


@pytest.mark.slow
def test_quasi_static_patch_matches_mujoco_on_the_plate(sponge):
    """Meaning test: the quasi-static press's patch (the task's own pixel rule, the constants
    calibrated on the bowls) against the MuJoCo still press at the same pose on the flat plate,
    which the calibration never saw (0.89 when written)."""
    from scipy.spatial.transform import Rotation

    from cpp_rl.contact.quasistatic import task_patch
    from cpp_rl.sim.build import make_environment, object_hulls, still_press

    cfg = compose_cfg("object=plate")
    pose = np.array([0.1, -0.2, 0.7])
    env = make_environment(cfg, start=pose)
    ref, failure = still_press(env, pose)
    assert not failure
    task = env.task
    pos, quat = task.mocap_target(pose)
    rot = Rotation.from_quat([*quat[1:], quat[0]]).as_matrix()
    surface = HullSurface.from_hulls(object_hulls(cfg)[0].parts).near(pos, 0.2)
    local = surface.transformed(pos, rot)
    state = sponge.press(local, rot.T @ np.array([0, 0, -9.81]),
                         approach=cfg.contact.approach_height)
    mask = task_patch(task, pos + sponge.contacts(state, local) @ rot.T, pos, rot)
    area = task.raster.area
    iou = (area * (mask & ref)).sum() / (area * (mask | ref)).sum()
    assert iou > 0.8, iou
