"""The flex backend (``contact=flex_solve``): the task's handle targets and pixel rule batched,
the compiled reduced solve equal to the torch one, a still press on the plate, the coverage env
on top."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from cpp_rl import kernels
from cpp_rl.contact.flex.backend import (
    FlexContact,
    block_planes,
    block_spheres,
    handle_targets,
    load_basis,
    patch_blocks,
    patch_pixels,
    task_patch,
)
from cpp_rl.contact.flex.kernel import ReducedKernel
from cpp_rl.contact.flex.model import HullSurface
from cpp_rl.contact.flex.solve import BatchedSponge, HullGrid
from cpp_rl.errors import ConfigError, CppRLError
from tests.conftest import compose_cfg
from tests.test_flex_model import cube

POSES = np.array([[0.0, 0.0, 0.0], [0.3, -0.2, 0.7], [-0.5, 0.4, 2.5], [0.6, 0.6, -1.2]])


@pytest.fixture(scope="module")
def plate():
    from cpp_rl.geometry.objects import build_geometry

    cfg = compose_cfg("object=plate", "contact=flex_solve")
    geometry = build_geometry(cfg.object, cfg.uv, cfg.data_dir, cfg.cache_dir, cfg.use_cache)
    return cfg, geometry, FlexContact([cfg], [geometry], [0] * len(POSES),
                                        basis=load_basis("shipped"))


def test_handle_targets_are_the_tasks(plate):
    cfg, geometry, sc = plate
    task = sc.tasks[0]
    origin, rot = handle_targets(task, POSES)
    for p, o, r in zip(POSES, origin, rot):
        pos, quat = task.mocap_target(p)
        np.testing.assert_allclose(o, pos, atol=1e-12)
        np.testing.assert_allclose(r, Rotation.from_quat([*quat[1:], quat[0]]).as_matrix(),
                                   atol=1e-12)
    # the backend's own: frames sampled on the raster (within a fraction of a millimetre on
    # the flat plate)
    fast, frot, S = sc.targets(np.zeros(len(POSES), np.int64), POSES)
    np.testing.assert_allclose(fast, origin, atol=5e-4)
    np.testing.assert_allclose(frot, rot, atol=1e-2)
    np.testing.assert_allclose(S, task.uvmap.point(POSES[:, :2]), atol=5e-4)


def test_press_limit_is_the_tasks():
    """The batched press-limit back-off equals the task's where it acts (the procedural
    bowl's walls rise under the sponge) and where it does not."""
    from cpp_rl.geometry.frames import tool_frames
    from cpp_rl.geometry.objects import build_geometry
    from cpp_rl.geometry.raster import uv_to_pixel

    cfg = compose_cfg("object=bowl_procedural", "contact=flex_solve")
    geometry = build_geometry(cfg.object, cfg.uv, cfg.data_dir, cfg.cache_dir, cfg.use_cache)
    sc = FlexContact([cfg], [geometry], [0], basis=load_basis("shipped"))
    task = sc.tasks[0]
    rng = np.random.default_rng(0)
    poses = np.c_[rng.uniform(-0.9, 0.9, (40, 2)), rng.uniform(-np.pi, np.pi, 40)]
    S = task.uvmap.point(poses[:, :2])
    T = tool_frames(task.uvmap, poses[:, :2], poses[:, 2], cfg.contact.normal_radius)
    ij = uv_to_pixel(poses[:, :2], geometry.raster.resolution)
    lift = task.hull_lift[ij[:, 0], ij[:, 1]]
    want = np.array([task.press_retreat(c, r, a) for c, r, a in zip(S, T, lift)])
    got = sc.retreat(np.zeros(len(poses), np.int64), S, T, lift)
    assert (want > 0).sum() >= 3  # the limit acts (on the plate it never does)
    np.testing.assert_allclose(got, want, atol=1e-12)


def test_patch_rule_is_the_tasks(plate):
    """The batched pixel rule marks exactly what the task marks for the same contacts: an
    outline, a thin line (collinear contacts: only the pixels next to them), a single point."""
    cfg, geometry, sc = plate
    task = sc.tasks[0]
    origin, rot = handle_targets(task, POSES[:1])
    S = task.uvmap.point(POSES[:1, :2])
    rng = np.random.default_rng(3)
    depth = float(((S[0] - origin[0]) @ rot[0])[2])  # the surface at S, in the handle frame
    cases = [np.c_[rng.uniform(-0.05, 0.05, (30, 1)), rng.uniform(-0.03, 0.03, (30, 1)),
                   depth + rng.uniform(-1e-3, 1e-3, (30, 1))],
             np.c_[np.linspace(-0.04, 0.04, 9), np.zeros(9), np.full(9, depth)],
             np.array([[0.01, -0.005, depth]])]
    for pts in cases:
        want = task_patch(task, origin[0] + pts @ rot[0].T, origin[0], rot[0])
        got = patch_pixels(pts[None], np.ones((1, len(pts)), bool), origin, rot, S, sc.reach,
                           sc.blocks, np.zeros(1, np.int64), sc.pos, sc.valid,
                           cfg.contact.contact_band, sc.pitch)[0][0]
        assert want.sum() > 0
        np.testing.assert_array_equal(got, want)
    # no contacts: nothing
    none = patch_pixels(cases[0][None], np.zeros((1, 30), bool), origin, rot, S, sc.reach,
                        sc.blocks, np.zeros(1, np.int64), sc.pos, sc.valid, 0.004, sc.pitch)
    assert not none[0].any() and not none[1].any()


def test_block_spheres_by_hand():
    pos = np.zeros((1, 16, 16, 3))
    pos[0, :, :, 0] = np.arange(16)[None]  # x = column
    valid = np.zeros((1, 16, 16), bool)
    valid[0, :8, :8] = True  # block (0, 0) whole
    valid[0, 0, 8] = True  # one valid pixel in block (0, 1)
    centre, radius = block_spheres(pos, valid)
    np.testing.assert_allclose(centre[0, 0, :, 0], [3.5, 8.0])
    np.testing.assert_allclose(radius[0, 0], [3.5, 0.0])
    assert (radius[0, 1] == -np.inf).all()  # no valid pixel: never reached
    pos[0, :, :, 1] = np.arange(16)[:, None]  # y = row: block (0, 0) fills z = 0
    pos[0, 0, 0, 2] = 0.5  # one pixel 0.5 off
    centre, radius = block_spheres(pos, valid)
    plane = block_planes(pos, valid, centre)
    # normal +-z (the least-squares plane of 64 points, one of them 0.5 up, stays level
    # within a few degrees); in-plane reach about the half diagonal; the raised pixel stands
    # off it by at most its 0.5 - 0.5 / 64 above the centre (less: the plane leans to it)
    assert abs(plane[0, 0, 0, 2]) > 0.99
    assert plane[0, 0, 0, 3] == pytest.approx(3.5 * np.sqrt(2), abs=0.05)
    assert 0.4 < plane[0, 0, 0, 4] <= 0.5 * 63 / 64 + 1e-12
    np.testing.assert_allclose(plane[0, 0, 1], [0.0, 0.0, 1.0, 0.0, 0.0])  # one pixel


def test_block_planes_bound_the_offsets_along_any_axis():
    """rho sin(angle) + off bounds every pixel's offset from its block's centre along z."""
    rng = np.random.default_rng(0)
    yy, xx = np.mgrid[0:16, 0:16] * 0.002
    pos = np.stack([xx, yy, 0.3 * xx + 0.1 * yy + rng.normal(0, 2e-4, xx.shape)], -1)[None]
    valid = rng.random((1, 16, 16)) < 0.8
    centre, radius = block_spheres(pos, valid)
    plane = block_planes(pos, valid, centre)
    for z in rng.normal(size=(50, 3)):
        z /= np.linalg.norm(z)
        for bi, bj in np.ndindex(2, 2):
            sl = (0, slice(8 * bi, 8 * bi + 8), slice(8 * bj, 8 * bj + 8))
            off = np.abs((pos[sl][valid[sl]] - centre[0, bi, bj]) @ z).max()
            c = plane[0, bi, bj, :3] @ z
            bound = plane[0, bi, bj, 3] * np.sqrt(1 - c * c) + plane[0, bi, bj, 4]
            assert off <= bound + 1e-12  # (the kernels take the lesser of it and the radius)


def test_compiled_reduced_solve_equals_torch():
    top = 0.019
    surface = HullSurface.from_hulls([cube([-0.2, -0.2, top], [0.2, 0.2, top + 0.05]),
                                      cube([0.03, -0.2, top - 0.01], [0.2, 0.2, top + 0.05])])
    grid = HullGrid.from_surface(surface, h=0.002)
    model = BatchedSponge()
    model.basis, model.rest_jacobian = load_basis("shipped"), True
    rng = np.random.default_rng(0)
    B = 5
    rot = Rotation.from_rotvec(rng.normal(scale=0.15, size=(B, 3))).as_matrix()
    origin = rng.normal(scale=0.01, size=(B, 3))
    grav = np.einsum("bji,j->bi", rot, [0.0, 0.0, 9.81])
    want, lam = model.solve(grid, torch.as_tensor(origin), torch.as_tensor(rot),
                            torch.as_tensor(grav), lift=0.004, iterations=6)
    k = ReducedKernel(model, [grid])
    q, lk = np.zeros((B, k.m)), np.full(B, 1e-6)
    res, X, V, SD, NH = k.solve(q, lk, origin, rot, grav, np.full(B, 0.004), 6,
                                np.zeros(B, np.int64))
    np.testing.assert_allclose(X, want.nodes.numpy(), atol=1e-12)
    np.testing.assert_allclose(SD - model.spec.radius, want.gap.numpy(), atol=1e-12)
    np.testing.assert_allclose(res, want.residual.numpy(), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(lk, lam.numpy())


def test_still_press_on_the_plate_covers_about_the_footprint(plate):
    """Meaning test: pressed flat, the sponge's patch is a rectangle about its size (its free
    ends lift a little), centred on S; the same presses again give the same pixels."""
    cfg, geometry, sc = plate
    obj = torch.zeros(1, dtype=torch.long)
    mask = sc.press(obj, torch.as_tensor(POSES[:1])).numpy()[0]
    area = float(geometry.raster.area[mask].sum())
    L, W = cfg.sponge.size[:2]
    assert 0.6 * L * W < area < 1.2 * L * W, area / (L * W)
    S = sc.tasks[0].uvmap.point(POSES[:1, :2])[0]
    centre = (geometry.raster.position[mask] * geometry.raster.area[mask, None]).sum(0) / area
    assert np.linalg.norm(centre - S) < 0.005
    again = sc.press(obj, torch.as_tensor(POSES[:1])).numpy()[0]
    np.testing.assert_array_equal(mask, again)


def test_reset_then_still_steps_keep_the_patch(plate):
    cfg, geometry, sc = plate
    n = len(POSES)
    obj = torch.zeros(n, dtype=torch.long)
    first = sc.reset(torch.arange(n), obj, torch.as_tensor(POSES))
    assert torch.equal(first, sc.press(obj, torch.as_tensor(POSES)))
    again = sc.touched(obj, torch.as_tensor(POSES))  # warm start at the same poses
    assert float((again == first).float().mean()) > 0.999
    with pytest.raises(Exception, match="finite"):
        sc.touched(obj, torch.full((n, 3), float("nan")))


def test_bad_backend_inputs_name_the_problem(plate):
    cfg, geometry, sc = plate
    full = compose_cfg("object=plate", "contact=flex_solve", "sponge.dof=full")
    with pytest.raises(ConfigError, match="sponge.dof"):
        FlexContact([full], [geometry], [0])
    with pytest.raises(ConfigError, match="does not fit this sponge"):
        FlexContact([cfg], [geometry], [0], basis=torch.zeros(10, 4, dtype=torch.float64))
    with pytest.raises(Exception, match="env slots"):
        sc.touched(torch.zeros(5, dtype=torch.long), torch.zeros(5, 3))


def test_bad_configs_name_the_problem(tmp_path):
    with pytest.raises(ConfigError, match="contact.flex.basis"):
        load_basis(str(tmp_path / "missing.npz"))
    with pytest.raises(ConfigError, match="contact.flex.iterations"):
        compose_cfg("contact=flex_solve", "contact.flex.iterations=0")
    with pytest.raises(ConfigError, match="contact.flex.basis"):
        compose_cfg("contact=flex", "contact.flex.basis=null")


def test_coverage_env_on_the_flex_solve_backend():
    """The env's contract with the flex_solve backend: the footprint env's specs, a rollout
    that covers, and the same trajectory from the same seed."""
    from torchrl.envs.utils import check_env_specs

    from cpp_rl.envs.coverage import make_coverage_env

    env = make_coverage_env(compose_cfg("object=plate", "contact=flex_solve", "env.num_envs=2"))
    assert type(env.backend).__name__ == "FlexContact" and env.backend.tables is None
    ref = make_coverage_env(compose_cfg("object=plate", "contact=footprint", "env.num_envs=2"))
    assert env.observation_spec == ref.observation_spec and env.action_spec == ref.action_spec
    check_env_specs(env)
    runs = []
    for _ in range(2):
        env.set_seed(7)
        torch.manual_seed(0)
        runs.append(env.rollout(4))
    assert torch.equal(runs[0]["next", "coverage"], runs[1]["next", "coverage"])
    ratio = runs[0]["next", "coverage_ratio"]
    assert bool((ratio[:, -1] > ratio[:, 0]).all())


@pytest.mark.skipif(not kernels.ENABLED, reason="numba kernels off")
def test_kernels_are_compiled():
    from cpp_rl.contact.flex import backend

    assert hasattr(backend._patch_kernel, "py_func") and hasattr(backend._retreat_kernel,
                                                                 "py_func")


@pytest.mark.slow
def test_flex_patch_matches_mujoco_on_the_plate(plate):
    """Meaning test against the simulation of record: the still press at two poses of the
    flat plate (never used to build the basis or choose the constants)."""
    from cpp_rl.sim.build import make_environment, still_press

    cfg, geometry, sc = plate
    env = make_environment(cfg, geometry, start=POSES[1])
    area = geometry.raster.area
    for pose in POSES[1:3]:
        ref, failure = still_press(env, pose)
        assert not failure
        mask = sc.press(torch.zeros(1, dtype=torch.long), torch.as_tensor(pose[None]))[0]
        mask = mask.numpy()
        iou = (area * (mask & ref)).sum() / (area * (mask | ref)).sum()
        assert iou > 0.8, iou


def test_blocks_equal_the_full_masks(plate):
    """touched_blocks gives the touched mask cut into 8 x 8 blocks (skipped blocks left out),
    so the env's incremental update sees what the full mask holds."""
    cfg, geometry, sc = plate
    n, nb = len(POSES), sc.resolution // 8
    obj = torch.zeros(n, dtype=torch.long)
    poses = torch.as_tensor(POSES)
    sc.reset(torch.arange(n), obj, poses)
    full = sc.touched(obj, poses)
    skip = torch.zeros(n, nb * nb, dtype=torch.bool)
    skip[:, ::3] = True
    env, block, hit = sc.touched_blocks(obj, poses, skip=skip)
    rebuilt = torch.zeros(n, nb, nb, 64, dtype=torch.bool)
    rebuilt[env, block // nb, block % nb] = hit
    rebuilt = rebuilt.view(n, nb, nb, 8, 8).permute(0, 1, 3, 2, 4).reshape(full.shape)
    keep = ~skip.view(n, nb, 1, nb, 1).expand(n, nb, 8, nb, 8).reshape(full.shape)
    assert torch.equal(rebuilt, full & keep) and bool(hit.any(1).all())


def test_the_full_torch_solve_agrees_with_the_reduced_one(plate):
    """``contact.flex.basis=null``: all 72 node coordinates, solved in torch (the reference
    of the compiled reduced solve), on the same still press and a warm step."""
    cfg, geometry, sc = plate
    full = FlexContact([cfg], [geometry], [0], basis=None)
    obj, pose = torch.zeros(1, dtype=torch.long), torch.as_tensor(POSES[1:2])
    a, b = full.press(obj, pose)[0], sc.press(obj, pose)[0]
    area = torch.as_tensor(geometry.raster.area)
    assert float((area * (a & b)).sum() / (area * (a | b)).sum()) > 0.95
    full.reset(torch.zeros(1, dtype=torch.long), obj, pose)
    assert float((full.touched(obj, pose) == a).float().mean()) > 0.999


def test_two_objects_in_one_batch_press_as_each_alone(plate):
    """Envs on different objects share one backend (the grids packed one after the other):
    each press equals the same press on a backend of its object alone."""
    from cpp_rl.geometry.objects import build_geometry

    cfg, geometry, sc = plate
    bcfg = compose_cfg("object=bowl_procedural", "contact=flex_solve")
    bowl = build_geometry(bcfg.object, bcfg.uv, bcfg.data_dir, bcfg.cache_dir, bcfg.use_cache)
    both = FlexContact([cfg, bcfg], [geometry, bowl], [0, 1, 1, 0], basis=load_basis("shipped"))
    alone = FlexContact([bcfg], [bowl], [0, 0], basis=load_basis("shipped"))
    obj = torch.tensor([0, 1, 1, 0])
    got = both.press(obj, torch.as_tensor(POSES))
    assert torch.equal(got[[0, 3]], sc.press(torch.zeros(2, dtype=torch.long),
                                             torch.as_tensor(POSES[[0, 3]])))
    assert torch.equal(got[[1, 2]], alone.press(torch.zeros(2, dtype=torch.long),
                                                torch.as_tensor(POSES[[1, 2]])))
    with pytest.raises(Exception, match="out of range"):
        both.press(torch.tensor([2]), torch.as_tensor(POSES[:1]))


def test_a_raster_side_that_is_not_a_multiple_of_8():
    """Partial pixel blocks at the raster's edge: the pixel rule still equals the task's, and
    the backend offers no block interface (the env then takes its full masks)."""
    from cpp_rl.geometry.objects import build_geometry

    cfg = compose_cfg("object=plate", "contact=flex_solve", "uv.resolution=100")
    geometry = build_geometry(cfg.object, cfg.uv, cfg.data_dir, cfg.cache_dir, cfg.use_cache)
    sc = FlexContact([cfg], [geometry], [0], basis=load_basis("shipped"))
    assert not sc.has_blocks
    pose = np.array([[0.85, -0.8, 0.4]])  # near a corner: the edge blocks are partial
    obj = np.zeros(1, np.int64)
    origin, rot, S = sc.targets(obj, pose)
    pts, on = sc.still_contacts(obj, origin, rot)
    got = sc._patches(obj, S, origin, rot, pts, on)[0][0].numpy()
    want = task_patch(sc.tasks[0], origin[0] + pts[0][on[0]] @ rot[0].T, origin[0], rot[0])
    assert want.sum() > 0
    np.testing.assert_array_equal(got, want)


def test_the_cached_hull_grid_is_the_built_one(plate):
    from cpp_rl.contact.flex.backend import hull_grid
    from cpp_rl.sim.build import object_hulls

    cfg, geometry, sc = plate
    parts = object_hulls(cfg)[0].parts
    cached = hull_grid(cfg, parts, 0.002)  # the fixture built and stored it
    built = HullGrid.from_surface(HullSurface.from_hulls(parts), 0.002)
    assert torch.equal(cached.values, built.values) and torch.equal(cached.origin, built.origin)
    assert cached.h == built.h and cached.reach == built.reach
    p = built.origin + torch.tensor([0.05, 0.05, 0.01], dtype=torch.float64)
    for a, b in zip(cached.lookup(p[None]), built.lookup(p[None])):
        assert torch.equal(a, b)


def test_patch_blocks_needs_whole_blocks():
    """patch_blocks returns whole 8 x 8 blocks: a raster side that is not a multiple
    of 8 is refused with the function to use instead."""
    z = np.zeros
    with pytest.raises(CppRLError, match="multiple of 8.*patch_pixels"):
        patch_blocks(z((1, 4, 3)), z((1, 4), bool), z((1, 3)), z((1, 3, 3)), z((1, 3)), 0.1,
                     (z((1, 2, 2, 3)), z((1, 2, 2)), z((1, 2, 2, 5))), z(1, np.int64),
                     z((1, 12, 12, 3)), z((1, 12, 12), bool), 0.001, z(1))


def test_flex_backends_refuse_the_force_press():
    """The flex solve models the position press only: asked for the force press it says so
    (before building anything) and names the fix."""
    from cpp_rl.contact.flex.backend import FlexContact

    cfg = compose_cfg("contact=flex_solve", "contact.press=force")
    with pytest.raises(ConfigError, match="contact.press=force.*contact.press=position"):
        FlexContact([cfg], [object()], [0])
