"""The batched geometric footprint contact model (cpp_rl.contact.footprint)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from cpp_rl import kernels
from cpp_rl.contact import ContactBackend
from cpp_rl.contact.footprint import FootprintContact, FootprintParams, footprint_mask
from cpp_rl.errors import CppRLError
from cpp_rl.geometry.frames import tool_frames
from tests.conftest import compose_cfg, geometry

SIZE = (0.105, 0.065, 0.02)
BIG_PLATE = ("plate", "square", "object.params.size=0.6")  # small safe window


def backend(*names, **kw) -> FootprintContact:
    gs = [geometry(*n) if isinstance(n, tuple) else geometry(n) for n in names]
    return FootprintContact([g.raster for g in gs], [g.uvmap for g in gs], SIZE, **kw)


def random_poses(n: int, seed: int = 0, lim: float = 0.9) -> torch.Tensor:
    rng = np.random.default_rng(seed)
    return torch.as_tensor(np.c_[rng.uniform(-lim, lim, (n, 2)), rng.uniform(-np.pi, np.pi, n)],
                           dtype=torch.float32)


@pytest.mark.parametrize("params", [FootprintParams(),
                                    FootprintParams(curl=0.0, sag=0.0, free_curl=0.0)])
def test_still_sponge_on_the_plate_covers_the_rectangle(params):
    fc = backend("plate", params=params)
    assert isinstance(fc, ContactBackend) and fc.resolution == 128
    r, p = geometry("plate").raster, params
    x, y = r.position[..., 0], r.position[..., 1]
    k = torch.zeros(2, dtype=torch.long)
    got = fc.touched(k, torch.tensor([[0.0, 0.0, 0.0], [0.0, 0.0, np.pi / 2]])).numpy()
    # heading 0 moves along +x: tool y = +x, the long edge (tool x) lies along world y; on the
    # flat plate the bottom's curl lifts the ends off beyond sqrt((press + band_below) / curl),
    # the curl of a press that does not back off being curl + free_curl
    long_, short = SIZE[0] / 2 + p.margin_x, SIZE[1] / 2 + p.margin_y
    curl = p.curl + p.free_curl
    if curl > 0:
        long_ = min(long_, np.sqrt((p.press_depth + p.band_below) / curl))
    np.testing.assert_array_equal(got[0], (np.abs(y) <= long_) & (np.abs(x) <= short))
    np.testing.assert_array_equal(got[1], (np.abs(x) <= long_) & (np.abs(y) <= short))
    np.testing.assert_array_equal(got[1], got[0].T)  # rotated by 90 degrees
    area = r.area[got[0]].sum()
    assert area == pytest.approx(4 * long_ * short, rel=0.05)


def test_model_frames_match_export_tool_frames():
    g = geometry("bowl_procedural")
    fc = backend("bowl_procedural")
    poses = random_poses(16, seed=3, lim=0.8)
    s, T = fc.tool_frames(torch.zeros(16, dtype=torch.long), poses)
    uv, h = poses[:, :2].double().numpy(), poses[:, 2].double().numpy()
    np.testing.assert_allclose(s.numpy(), g.uvmap.point(uv), atol=2e-4)  # bilinear vs exact S
    # the Jacobian is per face: the nearest pixel's face may turn the heading by a degree or two
    np.testing.assert_allclose(T.numpy(), tool_frames(g.uvmap, uv, h), atol=5e-2)


def test_batched_equals_one_by_one():
    fc = backend("bowl_procedural")
    poses = random_poses(12, seed=1)
    k = torch.zeros(12, dtype=torch.long)
    batch = fc.touched(k, poses)
    assert batch.shape == (12, 128, 128) and batch.dtype == torch.bool
    for i in range(12):
        torch.testing.assert_close(batch[i], fc.touched(k[i:i + 1], poses[i:i + 1])[0])


def test_two_objects_in_one_backend_equal_separate_backends():
    both = backend("plate", "bowl_procedural")
    alone = [backend("plate"), backend("bowl_procedural")]
    k = torch.tensor([0, 1, 1, 0, 1, 0, 0, 1])
    poses = random_poses(8, seed=2)
    got = both.touched(k, poses)
    for i in range(8):
        torch.testing.assert_close(got[i], alone[int(k[i])].touched(k[i:i + 1] * 0,
                                                                    poses[i:i + 1])[0])
    assert got.any(dim=(1, 2)).all()


@pytest.mark.parametrize("names", [(BIG_PLATE,), ("plate", ("bowl_procedural", "disk"))])
def test_windowed_equals_full_raster(names):
    win, dense = backend(*names, mode="window"), backend(*names, mode="dense")
    if names == (BIG_PLATE,):
        assert int(win.windows[0]) < 64  # the window really crops
    n = 40
    k = torch.arange(n) % len(names)
    poses = random_poses(n, seed=4, lim=1.0)
    a, b = win.touched(k, poses), dense.touched(k, poses)
    torch.testing.assert_close(a, b)
    # the plain float64 reference: the same up to pixels on the boundary (float32 rounding)
    ref = win.touched_reference(k, poses)
    q, valid, down_x = win.tool_coordinates(k, poses)
    diff = a != ref
    assert diff.sum() <= 3, int(diff.sum())
    if diff.any():
        p, e = win.params, 1e-6
        grow = {"margin_x": p.margin_x + e, "margin_y": p.margin_y + e,
                "band_above": p.band_above + e, "band_below": p.band_below + e,
                "min_cos": p.min_cos - e}
        outer = replace(p, **grow)
        inner = replace(p, **{k: 2 * getattr(p, k) - v for k, v in grow.items()})
        near = [footprint_mask(q, valid, (SIZE[0] / 2 + o.margin_x, SIZE[1] / 2 + o.margin_y),
                               o, down_x) for o in (inner, outer)]
        assert not (diff & (near[0] | ~near[1])).any()  # only pixels within 1 um of the edge
    assert not (a & ~valid).any()


def test_centre_press_on_the_bowl_touches_the_sponge_area():
    g = geometry("bowl_procedural")
    fc = backend("bowl_procedural")
    mask = fc.touched(torch.zeros(1, dtype=torch.long), torch.zeros(1, 3))[0].numpy()
    area = g.raster.area[mask].sum()
    assert 0.7 * SIZE[0] * SIZE[1] < area < 1.3 * SIZE[0] * SIZE[1], area


def test_bad_input_is_a_one_line_error():
    fc = backend("plate", "bowl_procedural")
    ok = torch.zeros(2, 3)
    with pytest.raises(CppRLError, match="NaN") as err:
        fc.touched(torch.tensor([0, 1]), torch.tensor([[0.0, 0.0, 0.0], [float("nan"), 0, 0]]))
    assert "\n" not in str(err.value)
    for bad in (torch.tensor([0, 2]), torch.tensor([-1, 0])):
        with pytest.raises(CppRLError, match="out of range"):
            fc.touched(bad, ok)
    with pytest.raises(CppRLError, match="shape"):
        fc.touched(torch.tensor([0, 1]), torch.zeros(3, 3))
    with pytest.raises(CppRLError, match="dtype"):
        fc.touched(torch.tensor([0.0, 1.0]), ok)
    with pytest.raises(CppRLError):
        FootprintParams(band_above=-0.01, band_below=0.0)
    with pytest.raises(CppRLError, match="resolution"):
        g, h = geometry("plate"), geometry("plate", "square", "uv.resolution=64")
        FootprintContact([g.raster, h.raster], [g.uvmap, h.uvmap])


@pytest.mark.slow
def test_mujoco_still_press_on_the_plate_matches():
    """The model presses a flat plate as MuJoCo does (IoU >= 0.8 at five poses)."""
    from cpp_rl.sim.build import make_environment

    cfg = compose_cfg("object=plate")
    g = geometry("plate")
    fc = backend("plate")
    poses = np.array([[0.0, 0.0, 0.0], [0.3, -0.2, 0.7], [-0.4, 0.35, 2.0], [0.2, 0.4, -1.2],
                      [-0.25, -0.3, -2.8]])
    env = make_environment(cfg, g, start=poses[0])
    got = fc.touched(torch.zeros(len(poses), dtype=torch.long),
                     torch.as_tensor(poses, dtype=torch.float32)).numpy()
    for pose, mask in zip(poses, got):
        env.task.start = pose
        env.reset()
        env.step(pose.astype(np.float32))
        assert env.task.failure is None, env.task.failure_detail
        ref = env.task.touched & g.raster.valid
        iou = (mask & ref).sum() / (mask | ref).sum()
        assert iou >= 0.8, (pose, iou)


@pytest.mark.parametrize("names", [("bowl_procedural",), (BIG_PLATE,),
                                   ("plate", ("bowl_procedural", "disk")), ("car_door",)])
def test_block_evaluation_equals_dense(names):
    blk, dense = backend(*names, mode="block"), backend(*names, mode="dense")
    n = 96
    k = torch.arange(n) % len(names)
    poses = random_poses(n, seed=7, lim=1.0)
    want = dense.touched(k, poses)
    torch.testing.assert_close(blk.touched(k, poses), want)
    env, block, hit = blk.touched_blocks(k, poses)
    nb = blk.blocks_per_side
    # the blocks, put back on the raster, are the touched mask; no touched block is missing
    full = torch.zeros(n, nb, nb, 8, 8, dtype=torch.bool)
    full[env, block // nb, block % nb] = hit.view(-1, 8, 8)
    torch.testing.assert_close(full.permute(0, 1, 3, 2, 4).reshape(n, 128, 128), want)
    assert torch.equal(env, env.sort().values)
    # the culling is tight: most evaluated blocks hold a touched pixel (the bottom's curl on
    # flat objects narrows the patch inside the rectangle that the culling bounds)
    assert hit.any(dim=1).float().mean() > 0.5
    # skipped blocks are left out, the others are unchanged
    skip = torch.zeros(n, nb * nb, dtype=torch.bool)
    skip[env[::2], block[::2]] = True
    env2, block2, hit2 = blk.touched_blocks(k, poses, skip=skip)
    assert not skip[env2, block2].any()
    torch.testing.assert_close(hit2, hit[1::2])


def test_press_limit_backs_off_like_the_reference():
    """The press limit (contact.max_compression): no effect on a flat plate; on the concave
    bowl the bottom backs off by rise + press_depth - limit (hand-checkable from the tool-frame
    heights), the patch shrinks, and the fast paths equal the float64 reference."""
    limited = FootprintParams(max_compression=0.006)
    n, k = 24, torch.zeros(24, dtype=torch.long)
    poses = random_poses(n, seed=7, lim=0.8)
    flat_a = backend("plate", params=limited).touched(k, poses)
    flat_b = backend("plate").touched(k, poses)
    torch.testing.assert_close(flat_a, flat_b)
    g = geometry("bowl_procedural")
    fc, free = backend("bowl_procedural", params=limited), backend("bowl_procedural")
    q, valid, _ = fc.tool_coordinates(k, poses)
    # the task's rule: pixels inside the rectangle and within its half diagonal (3D) of S
    ball = float(np.hypot(SIZE[0] / 2, SIZE[1] / 2)) + 1e-3
    inside = ((q[..., 0].abs() <= SIZE[0] / 2) & (q[..., 1].abs() <= SIZE[1] / 2) & valid
              & (q[..., :3].norm(dim=-1) <= ball))
    rise = torch.where(inside, -q[..., 2], 0.0).reshape(n, -1).amax(1).clamp_min(0)
    expect = torch.minimum((rise + limited.press_depth - 0.006).clamp_min(0), rise)
    got = fc._retreat(*fc._check(k, poses), *fc._frames(*fc._check(k, poses)))
    torch.testing.assert_close(got, expect, atol=1e-7, rtol=0)  # float32 pixel coordinates
    fc.has_blocks = False  # the float64 window path (rasters that are not a multiple of 8)
    got64 = fc._retreat(*fc._check(k, poses), *fc._frames(*fc._check(k, poses)))
    fc.has_blocks = True
    torch.testing.assert_close(got64, expect, atol=1e-12, rtol=0)
    assert float(expect.max()) > 0.003  # the bowl really makes it back off
    for mode in ("dense", "window", "block"):
        a = backend("bowl_procedural", params=limited, mode=mode).touched(k, poses)
        assert int((a != fc.touched_reference(k, poses)).sum()) <= 3
    area = torch.as_tensor(g.raster.area, dtype=torch.float64)
    lim_area = (fc.touched(k, poses) * area).sum(dim=(1, 2))
    free_area = (free.touched(k, poses) * area).sum(dim=(1, 2))
    backed = expect > 1e-4
    assert bool((lim_area[backed] < free_area[backed]).all())


def test_seated_tool_frames_match_the_simulation():
    """With normal_radius the model's tool frames are the simulation's seated frames
    (export.tool_frames(..., normal_radius)) at pixel centres, where its interpolation is exact;
    on a flat plate seating changes nothing."""
    from cpp_rl.geometry.frames import tool_frames

    g = geometry("bowl_procedural")
    R = g.raster.resolution
    rng = np.random.default_rng(3)
    ij = rng.integers(R // 4, 3 * R // 4, size=(16, 2))
    uv = -1.0 + (ij + 0.5) * 2.0 / R  # pixel centres (u = column, v = row)
    heading = rng.uniform(-np.pi, np.pi, 16)
    poses = torch.as_tensor(np.c_[uv, heading])
    k = torch.zeros(16, dtype=torch.long)
    seated = backend("bowl_procedural", normal_radius=0.04)
    _, T = seated.tool_frames(k, poses)
    np.testing.assert_allclose(T.numpy(), tool_frames(g.uvmap, uv, heading, 0.04), atol=1e-9)
    _, T0 = backend("bowl_procedural").tool_frames(k, poses)
    assert float((T - T0).abs().max()) > 1e-3  # seating really tilts the tool on the bowl
    flat = random_poses(8, seed=2)
    kk = torch.zeros(8, dtype=torch.long)
    torch.testing.assert_close(backend("plate", normal_radius=0.04).touched(kk, flat),
                               backend("plate").touched(kk, flat))


def test_free_curl_fades_with_the_back_off():
    """curl_at: curl + free_curl without back-off, linear down to curl at free_curl_span."""
    p = FootprintParams(curl=-1.0, free_curl=6.0, free_curl_span=0.005)
    assert p.curl_at(0.0) == pytest.approx(5.0)
    assert p.curl_at(0.0025) == pytest.approx(2.0)
    assert p.curl_at(0.02) == pytest.approx(-1.0)
    torch.testing.assert_close(p.curl_at(torch.tensor([0.0, 0.001, 0.01], dtype=torch.float64)),
                               torch.tensor([5.0, 3.8, -1.0], dtype=torch.float64))
    with pytest.raises(CppRLError, match="free_curl_span"):
        FootprintParams(free_curl_span=0.0)


def test_negative_normal_radius_is_a_config_error():
    from cpp_rl.errors import ConfigError

    with pytest.raises(ConfigError, match="contact.normal_radius"):
        compose_cfg("contact.normal_radius=-0.01")


@pytest.mark.skipif(not kernels.ENABLED, reason="numba kernels disabled")
def test_numba_kernels_equal_the_torch_paths():
    """The fused kernels (cpp_rl.kernels) give the torch block path's frames, back-off,
    operators and touched blocks, on two objects, with the press limit and the seated tool."""
    params = FootprintParams(max_compression=0.006)
    fc = backend("bowl_procedural", "plate", params=params, mode="block", normal_radius=0.04)
    n = 64
    k, p = fc._check(torch.arange(n) % 2, random_poses(n, seed=11, lim=1.05))
    skip = torch.zeros(n, fc.blocks_per_side ** 2, dtype=torch.bool)
    skip[::3, ::5] = True
    got, want = {}, {}
    for kernel, out in ((True, got), (False, want)):
        fc.kernel = kernel
        s, T = fc._frames(k, p)
        retreat = fc._retreat(k, p, s, T)
        A, b = fc._operators(s, T, retreat)
        env, block, hit = fc.touched_blocks(k, p, skip=skip)
        full = fc._scatter_blocks(n, env, block, hit)
        out.update(s=s, T=T, retreat=retreat, A=A, b=b, full=full, env=env)
    # the fused route of touched_blocks (rise, then back-off, curl and operators in one kernel)
    fc.kernel = True
    A, b, ck = fc._pose_operators(k, p)
    assert torch.equal(A, got["A"]) and torch.equal(b, got["b"])
    assert torch.equal(ck, fc._curl_coeffs(got["retreat"], n))
    q = fc.params
    retreat = kernels.press_operators(got["s"], got["T"], fc._rise_kernel(k, got["s"], got["T"]),
                                      q.press_depth, q.max_compression, q.curl, q.free_curl,
                                      q.free_curl_span, fc._curl_scale, *fc._operator_terms())[0]
    assert torch.equal(retreat, got["retreat"])
    torch.testing.assert_close(got["s"], want["s"], rtol=0, atol=1e-12)
    torch.testing.assert_close(got["T"], want["T"], rtol=0, atol=1e-12)
    torch.testing.assert_close(got["retreat"], want["retreat"], rtol=0, atol=1e-7)
    assert float(want["retreat"].max()) > 0.002  # the bowl backs off
    torch.testing.assert_close(got["A"], want["A"], rtol=0, atol=1e-6)
    torch.testing.assert_close(got["b"], want["b"], rtol=0, atol=1e-6)
    assert torch.equal(got["full"], want["full"]) and bool(want["full"].any())
    assert torch.equal(got["env"], got["env"].sort().values)


@pytest.mark.skipif(not kernels.ENABLED, reason="numba kernels disabled")
def test_press_rise_plane_bounds_and_floor_keep_it_exact():
    """The press-limit search's tighter block bounds (best planes) and its floor prune blocks
    only: the same rise as with the radii alone, and max(rise, floor) with a floor."""
    from cpp_rl.contact.footprint import _retreat_ball

    fc = backend("bowl_procedural", "plate", mode="block", normal_radius=0.04)
    n = 128
    k, p = fc._check(torch.arange(n) % 2, random_poses(n, seed=5, lim=1.05))
    s, T = fc._frames(k, p)
    hx, hy = 0.5 * fc.sponge_size[0], 0.5 * fc.sponge_size[1]
    args = (s, T, k, fc._bcentre, fc._bradius, fc._bvalid, fc._featB, hx, hy,
            _retreat_ball(fc.sponge_size))
    exact = kernels.press_rise(*args)
    assert float(exact.max()) > 0.01 and bool((exact == 0).any())  # walls and flat parts
    assert torch.equal(kernels.press_rise(*args, fc._bplane), exact)
    for floor in (0.002, 0.009):
        got = kernels.press_rise(*args, fc._bplane, floor)
        assert torch.equal(got, exact.clamp_min(floor))


def test_touched_blocks_rejects_a_bad_skip_mask():
    fc = backend("plate", mode="block")
    k, poses = torch.zeros(3, dtype=torch.long), random_poses(3)
    nb2 = fc.blocks_per_side ** 2
    for bad in (torch.zeros(2, nb2, dtype=torch.bool), torch.zeros(3, nb2 - 1, dtype=torch.bool),
                torch.zeros(3, nb2)):
        with pytest.raises(CppRLError, match="skip has shape"):
            fc.touched_blocks(k, poses, skip=bad)


def test_from_config_follows_the_simulation_press():
    """The force press takes the parameters fitted for it as they are (its depth and back-off
    are the force balance's); the position press its own depth and limit on the defaults."""
    from cpp_rl.contact.footprint import FORCE_PRESS_PARAMS
    from tests.conftest import compose_cfg, geometry

    g = [geometry("plate", "square", "uv.resolution=64")]
    force = FootprintContact.from_config(compose_cfg("contact.press=force"), g)
    assert force.params == FORCE_PRESS_PARAMS
    position = FootprintContact.from_config(
        compose_cfg("contact.press=position", "contact.press_depth=0.004",
                    "contact.max_compression=0.01"), g)
    assert position.params == replace(FootprintParams(), press_depth=0.004, max_compression=0.01)
