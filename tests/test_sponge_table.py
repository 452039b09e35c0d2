"""Press tables of the sponge backend (``contact.sponge_table``): the lattice and the
interpolation by hand, the entries equal to still presses, the exact skip of far vertices, the
disk cache, the coverage env on a table, bad configs."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch

from cpp_rl.contact import sponge_table as st
from cpp_rl.contact.sponge import SpongeContact, load_basis, make_sponge_contact
from cpp_rl.contact.sponge_kernel import _table_q
from cpp_rl.errors import ConfigError, CppRLError
from tests.conftest import compose_cfg, env_rollout

SMALL = ("object=bowl_procedural", "contact=sponge", "uv.resolution=32",
         "contact.sponge_table_stride=4", "contact.sponge_table_headings=8")


@pytest.fixture(scope="module")
def bowl(tmp_path_factory):
    """A 32 x 32 procedural bowl and its table (8 x 8 points, 8 headings), in a fresh cache."""
    from cpp_rl.geometry.objects import build_geometry

    cfg = compose_cfg(*SMALL, f"cache_dir={tmp_path_factory.mktemp('cache')}")
    geometry = build_geometry(cfg.object, cfg.uv, cfg.data_dir, cfg.cache_dir, cfg.use_cache)
    solve = SpongeContact([cfg], [geometry], [0] * 8, basis=load_basis("shipped"))
    table = SpongeContact([cfg], [geometry], [0] * 8, basis=load_basis("shipped"),
                          table=(4, 8))
    return cfg, geometry, solve, table


def lattice_poses(geometry, seed: int, count: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """``count`` random poses (count, 3) on valid points of the fixture's lattice (stride 4,
    8 headings) and their entries (count, 3): (a, b, heading bin)."""
    uv, n = st.lattice(32, 4)
    valid = geometry.raster.valid[np.ix_(4 * np.arange(n), 4 * np.arange(n))].T
    a, b = np.nonzero(valid)
    rng = np.random.default_rng(seed)
    pick = rng.choice(len(a), count, replace=False)
    h = rng.integers(0, 8, count)
    return (np.c_[uv[a[pick]], uv[b[pick]], st.headings_of(8)[h]],
            np.c_[a[pick], b[pick], h])


def test_lattice_and_headings_by_hand():
    uv, n = st.lattice(8, 2)  # pixel centres 0, 2, 4, 6 of 8: (2 a + 0.5) / 8 * 2 - 1
    assert n == 4
    np.testing.assert_allclose(uv, [-0.875, -0.375, 0.125, 0.625])
    np.testing.assert_allclose(st.lattice(9, 4)[0], [-8 / 9, 0.0, 8 / 9])  # 0, 4, 8 of 9
    np.testing.assert_allclose(st.headings_of(4), [-np.pi, -np.pi / 2, 0.0, np.pi / 2])
    for bad in (0, 1.5):
        with pytest.raises(ConfigError, match="sponge_table_stride"):
            st.lattice(8, bad)
    with pytest.raises(ConfigError, match="fewer than 2"):
        st.lattice(8, 8)
    with pytest.raises(ConfigError, match="sponge_table_headings"):
        st.headings_of(2)


def test_table_interpolation_by_hand():
    """q linear in the lattice indices is read back exactly: trilinear in (u, v), linear
    between two headings, periodic across heading pi, clamped at the lattice's edges."""
    L, H, R, stride = 4, 8, 8, 2
    a, b, h = np.meshgrid(np.arange(L), np.arange(L), np.arange(H), indexing="ij")
    table = np.stack([a, b, np.cos(2 * np.pi * h / H)], -1).astype(np.float32)
    q = np.empty(3)
    # u on lattice point 1 (pixel 2, uv -0.375) and half-way to 2; v a quarter past point 0
    pose = np.array([-0.375 + 0.25, -0.875 + 0.0625, 0.0])
    _table_q(table, stride, R, pose, q)
    np.testing.assert_allclose(q[:2], [1.5, 0.125], atol=1e-12)
    assert q[2] == pytest.approx(np.cos(np.pi))  # heading 0 is bin H / 2
    # half-way between bins H - 1 (heading pi - 2 pi / H) and 0 (heading -pi): across the wrap
    _table_q(table, stride, R, np.array([0.0, 0.0, np.pi - np.pi / H]), q)
    assert q[2] == pytest.approx(0.5 * (np.cos(2 * np.pi * (H - 1) / H) + 1.0))
    _table_q(table, stride, R, np.array([0.0, 0.0, -np.pi - np.pi / H]), q)  # the same, -2 pi
    assert q[2] == pytest.approx(0.5 * (np.cos(2 * np.pi * (H - 1) / H) + 1.0))
    _table_q(table, stride, R, np.array([0.999, -0.999, 0.0]), q)  # past the lattice: clamped
    np.testing.assert_allclose(q[:2], [L - 1, 0.0], atol=1e-12)


def test_entries_are_the_still_presses(bowl):
    """At the lattice's poses the table gives the solve's own still press (float32 storage
    aside); between them it stays close."""
    cfg, geometry, solve, table = bowl
    poses = torch.as_tensor(lattice_poses(geometry, 0)[0])
    obj = torch.zeros(8, dtype=torch.long)
    area = torch.as_tensor(geometry.raster.area)

    def iou(x, y):
        return ((area * (x & y)).sum((1, 2)) / (area * (x | y)).sum((1, 2)).clamp(min=1e-12))

    want, got = solve.press(obj, poses), table.press(obj, poses)
    assert want.sum() > 0
    assert float(iou(got, want).min()) > 0.99
    # off the lattice: u, v and heading between its points
    off = poses + torch.tensor([0.05, -0.04, 0.2], dtype=torch.float64)
    inside = torch.as_tensor(geometry.raster.valid)[
        ((off[:, 1] + 1) * 16).long().clamp(0, 31), ((off[:, 0] + 1) * 16).long().clamp(0, 31)]
    fresh = solve.press(obj, off)
    read = float(iou(table.press(obj, off), fresh)[inside].mean())
    assert read > 0.85
    # Newton steps at the pose from the state read bring it to the still press's equilibrium
    stepped = SpongeContact([cfg], [geometry], [0] * 8, basis=load_basis("shipped"),
                            table=(4, 8, 3))
    assert stepped.table_iterations == 3
    assert float(iou(stepped.press(obj, off), fresh)[inside].mean()) > max(read, 0.95)


def test_far_vertices_are_skipped_exactly(bowl):
    """Marking the vertices surely beyond the contact margin without looking them up keeps
    every contact (the same points) and skips some."""
    cfg, geometry, _, table = bowl
    poses = np.array([[0.0, 0.0, 0.3], [0.4, -0.3, 2.0], [-0.5, 0.2, -1.0]])
    obj = np.zeros(3, np.int64)
    origin, rot, _ = table.targets(obj, poses)
    near = table.spec.radius + table.margin
    args = (table.tables, table.table_stride, table.resolution, poses, obj, origin, rot)
    _, v0, sd0, nh0 = table.kernel.from_table(*args)
    _, v1, sd1, nh1 = table.kernel.from_table(*args, near=near)
    np.testing.assert_array_equal(v0, v1)
    on0, on1 = sd0 < near, sd1 < near
    np.testing.assert_array_equal(on0, on1)
    np.testing.assert_array_equal(sd0[on0], sd1[on1])
    np.testing.assert_array_equal(nh0[on0], nh1[on1])
    skipped = sd1 == near + 1.0
    assert skipped.any() and (sd0[skipped] > near).all()


def test_corners_by_hand():
    """The 8 entries a read weighs: the cell's corners, clamped as the read clamps them and
    periodic in the heading (lattice of 8 pixels, stride 2: points at pixels 0, 2, 4, 6)."""
    # u between lattice points 1 and 2, v past the last point (clamped to cell 2..3),
    # heading just below pi: bins 3 and 0 of 4
    c = st.corners(8, 2, 4, np.array([[-0.125, 0.95, np.pi - 0.1]]))
    assert c.shape == (1, 8, 3)
    assert {tuple(x) for x in c[0]} == {(a, b, h) for a in (1, 2) for b in (2, 3)
                                        for h in (3, 0)}


def test_partial_tables_hold_the_whole_tables_entries(bowl):
    """A table built for a few poses only holds exactly the whole table's entries there, so
    those poses press the same; other poses are refused."""
    cfg, geometry, _, table = bowl
    rng = np.random.default_rng(1)
    poses = np.c_[rng.uniform(-0.8, 0.8, (6, 2)), rng.uniform(-np.pi, np.pi, 6)]
    part = SpongeContact([cfg], [geometry], [0] * 6, basis=load_basis("shipped"))
    part.set_table([cfg], 4, 8, poses=[poses])
    built = np.isfinite(part.tables[0, ..., 0])
    assert 0 < built.sum() <= 6 * 8 < built.size
    np.testing.assert_array_equal(part.tables[0][built], table.tables[0][built])
    obj = torch.zeros(6, dtype=torch.long)
    assert torch.equal(part.press(obj, torch.as_tensor(poses)),
                       table.press(obj, torch.as_tensor(poses)))
    grid = np.stack(np.meshgrid(np.linspace(-0.9, 0.9, 7), np.linspace(-0.9, 0.9, 7),
                                [0.0, 2.0]), -1).reshape(-1, 3)
    c = st.corners(32, 4, 8, grid)
    missing = ~np.isfinite(part.tables[0][c[..., 0], c[..., 1], c[..., 2], 0]).all(1)
    with pytest.raises(CppRLError, match="were not built"):
        part.press(obj[:1], torch.as_tensor(grid[missing][:1]))


def test_outline_read_by_hand():
    """Outline tables read by hand (K = 4 support points): between two entries with contacts
    the points and the depth range (the first point's depth and the others') are
    interpolated; entries without contacts carry no
    weight, and a pose whose weight lies mostly on them has no contacts."""
    from cpp_rl.contact.sponge_kernel import _outline_all

    K, L, H, R, stride = 4, 4, 8, 8, 2
    corners = np.array([[0.02, 0.0], [0.0, 0.01], [-0.02, 0.0], [0.0, -0.01]])
    table = np.zeros((1, L, L, H, 2 * K + 3), np.float32)
    for a in range(L):  # each lattice point along u shifts the points by 4 mm in x
        table[0, a, :, :, :K] = corners[:, 0] + 0.004 * a
        table[0, a, :, :, K:2 * K] = corners[:, 1]
        table[0, a, :, :, 2 * K:] = (-0.004 + 0.001 * a, 0.002, 1.0)  # z range, has
    table[0, 3] = 0.0  # no contacts at u lattice point 3
    poses = np.array([[-0.375, -0.375, 0.0],  # on lattice point (1, 1)
                      [-0.125, -0.375, 0.0],  # half-way between u points 1 and 2
                      [0.5, -0.375, 0.0],  # 3/4 of the way from u point 2 to 3: weight 1/4
                      [0.25, -0.375, 0.3]])  # 1/4 of the way: weight 3/4, all on point 2
    pts, on = np.empty((4, K, 3)), np.empty((4, K), bool)
    _outline_all(table, stride, R, poses, np.zeros(4, np.int64), K, pts, on)
    assert on[0].all() and on[1].all() and not on[2].any() and on[3].all()
    for e, shift, zlo in ((0, 0.004, -0.003), (1, 0.006, -0.0025), (3, 0.008, -0.002)):
        np.testing.assert_allclose(pts[e, :, :2], corners + [shift, 0.0], atol=1e-7)
        # the depth range, as the pixel rule reads it: the least and greatest depth
        np.testing.assert_allclose(pts[e, 0, 2], zlo, atol=1e-7)
        np.testing.assert_allclose(pts[e, 1:, 2], 0.002, atol=1e-7)
    with pytest.raises(ConfigError, match="sponge_table_outline"):
        st.directions(4)


def test_outline_tables_hold_the_still_presses_outlines(bowl):
    """An outline table's entry is its still press's contacts summed up, relative to S: the
    contact farthest along each direction and their depth range; at the lattice poses the
    outline backend presses close to the solve."""
    cfg, geometry, solve, _ = bowl
    outline = SpongeContact([cfg], [geometry], [0] * 8, basis=load_basis("shipped"),
                            table=(4, 8, 0, 16))
    assert outline.tables.shape[-1] == 2 * 16 + 3 and outline.table_outline == 16
    dirs = st.directions(16)
    poses, entries = lattice_poses(geometry, 2)
    obj = np.zeros(8, np.int64)
    origin, rot, S = solve.targets(obj, poses)
    pts, on = solve._solve(obj, origin, rot, None, False)
    rel = pts - np.einsum("bi,bij->bj", S - origin, rot)[:, None]
    rows = outline.tables[0][tuple(entries.T)]
    assert on.any(1).all() and (rows[:, -1] == 1).all()
    for e in range(8):
        r = rel[e, on[e]]
        best = np.c_[rows[e, :16], rows[e, 16:32]]  # the support points: contacts, farthest
        np.testing.assert_allclose((best * dirs).sum(1),  # along each direction
                                   (r[:, :2] @ dirs.T).max(0), atol=1e-6)
        assert np.abs(best[:, None] - r[None, :, :2]).max(2).min(1).max() < 1e-6
        np.testing.assert_allclose(rows[e, 32:34], [r[:, 2].min(), r[:, 2].max()], atol=1e-6)
    area = torch.as_tensor(geometry.raster.area)
    want = solve.press(torch.as_tensor(obj), torch.as_tensor(poses))
    got = outline.press(torch.as_tensor(obj), torch.as_tensor(poses))
    iou = (area * (got & want)).sum((1, 2)) / (area * (got | want)).sum((1, 2))
    assert float(iou.mean()) > 0.9


def test_the_table_is_cached(bowl):
    cfg, geometry, solve, table = bowl
    folder = __import__("pathlib").Path(cfg.cache_dir) / "sponge_table"
    assert (folder / f"table-{st.table_key(solve, 0, 4, 8)}.npz").is_file()
    again = st.press_table(cfg, solve, 0, 4, 8)  # loaded
    np.testing.assert_array_equal(again, table.tables[0])
    assert st.table_key(solve, 0, 4, 8) != st.table_key(solve, 0, 4, 16)
    assert st.table_key(solve, 0, 4, 8) != st.table_key(solve, 0, 4, 8, outline=16)
    assert again.shape == (8, 8, 8, solve.kernel.m) and again.dtype == np.float32


@pytest.mark.parametrize("outline", [0, 16])
def test_coverage_env_on_a_table(bowl, outline):
    """The env on a table backend (press or outline tables): TorchRL's spec check, a rollout
    that covers, the same seed giving the same trajectory."""
    from torchrl.envs.utils import check_env_specs

    from cpp_rl.envs.coverage import CoverageEnv

    cfg, geometry, _, _ = bowl
    cfg = copy.deepcopy(cfg)
    cfg.env.num_envs, cfg.contact.sponge_table = 4, True
    cfg.contact.sponge_table_outline = outline

    def rollout():
        backend = make_sponge_contact(cfg, [geometry], [0] * 4)
        assert backend.tables is not None
        env = CoverageEnv([geometry.raster], backend, cfg.env, cfg.reward, seed=3)
        torch.manual_seed(0)
        return env, env.rollout(12, break_when_any_done=False)

    env, a = rollout()
    check_env_specs(env)
    assert float(a["next", "coverage_ratio"][:, -1].min()) > 0.02
    _, b = rollout()
    assert torch.equal(a["next", "coverage"], b["next", "coverage"])
    assert torch.equal(a["next", "reward"], b["next", "reward"])


def test_fused_outline_press_equals_the_block_path(bowl):
    """On outline tables the backend presses the env's state itself (SpongeContact.press_into,
    one kernel): the same steps, bit for bit, as its blocks (touched_blocks) cut into the state
    by the env, through resets."""
    from cpp_rl.contact import sponge
    from cpp_rl.envs.coverage import CoverageEnv
    from tests.test_coverage_env import _BlocksBackend

    cfg, geometry, _, _ = bowl
    cfg = copy.deepcopy(cfg)
    cfg.env.num_envs, cfg.env.max_steps, cfg.contact.sponge_table = 4, 10, True
    cfg.contact.sponge_table_outline = 16
    backend = make_sponge_contact(cfg, [geometry], [0] * 4)

    def rollout(be):
        env = CoverageEnv([geometry.raster], be, cfg.env, cfg.reward, seed=4)
        env._blocked = True  # the block updates at this small size too
        return env_rollout(env, 25, 6), env

    cut, _ = rollout(_BlocksBackend(backend))  # any backend with touched_blocks
    fused, env = rollout(backend)
    if sponge._press_kernel is not None:
        assert backend.press_into(env.object_index, torch.zeros(4, 3),
                                  env._block_state()) is not None
    assert bool(cut["truncated"].any()) and float(cut["coverage_ratio"].max()) > 0.05
    for key in cut.keys(True, True):
        assert torch.equal(fused[key], cut[key]), key


def test_bad_table_configs_name_the_problem():
    with pytest.raises(ConfigError, match="sponge_table needs the reduced solve"):
        compose_cfg(*SMALL, "contact.sponge_table=true", "contact.sponge_basis=null")
    with pytest.raises(ConfigError, match="sponge_table_stride"):
        compose_cfg(*SMALL, "contact.sponge_table_stride=0")
    with pytest.raises(ConfigError, match="sponge_table_headings"):
        compose_cfg(*SMALL, "contact.sponge_table_headings=3")
    with pytest.raises(ConfigError, match="sponge_table_iterations"):
        compose_cfg(*SMALL, "contact.sponge_table_iterations=-1")
    with pytest.raises(ConfigError, match="sponge_table_outline"):
        compose_cfg(*SMALL, "contact.sponge_table_outline=4")
    with pytest.raises(ConfigError, match="no Newton steps"):
        compose_cfg(*SMALL, "contact.sponge_table_outline=16", "contact.sponge_table_iterations=1")


def test_the_sponge_table_preset():
    cfg = compose_cfg("contact=sponge_table")
    assert cfg.contact.backend == "sponge" and cfg.contact.sponge_table
    assert (cfg.contact.sponge_table_stride, cfg.contact.sponge_table_headings) == (4, 32)


def test_the_sponge_outline_preset():
    cfg = compose_cfg("contact=sponge_outline")
    c = cfg.contact
    assert c.backend == "sponge" and c.sponge_table and c.sponge_table_outline == 16
    assert (c.sponge_table_stride, c.sponge_table_headings, c.sponge_table_iterations) == (2, 64, 0)
