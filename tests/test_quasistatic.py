"""The flex sponge's single-press reference (benchmarks/research/quasistatic.py): a flat press,
MuJoCo's contact law by hand, bad inputs, and (slow) its patch against MuJoCo's on the plate."""

from __future__ import annotations

import numpy as np
import pytest

from benchmarks.research.quasistatic import QuasiStaticSponge
from cpp_rl.config import SpongeConfig
from cpp_rl.contact.flex.model import HullSurface
from tests.conftest import compose_cfg
from tests.test_flex_model import cube


@pytest.fixture(scope="module")
def sponge() -> QuasiStaticSponge:
    return QuasiStaticSponge(SpongeConfig())  # the calibrated stiffness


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



@pytest.mark.slow
def test_quasi_static_patch_matches_mujoco_on_the_plate(sponge):
    """Meaning test: the quasi-static press's patch (the task's own pixel rule, the constants
    calibrated on the bowls) against the MuJoCo still press at the same pose on the flat plate,
    which the calibration never saw (0.89 when written). The quasi-static sponge models the
    position press (Eq. 5), so the reference presses by position too."""
    from scipy.spatial.transform import Rotation

    from cpp_rl.contact.flex.backend import task_patch
    from cpp_rl.sim.build import make_environment, object_hulls, still_press

    cfg = compose_cfg("object=plate", "contact.press=position")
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
