"""Outline tables of the flex backend (``contact=flex``): the lattice and the interpolation by
hand, the entries equal to the still presses' outlines, partial tables, the disk cache, the
coverage env on the tables, the fused press, bad configs and the config names."""

from __future__ import annotations

import copy
import logging

import numpy as np
import pytest
import torch

from cpp_rl.contact import make_backend
from cpp_rl.contact.flex import tables as ft
from cpp_rl.contact.flex.backend import FlexContact, load_basis
from cpp_rl.contact.flex.kernel import _table_q
from cpp_rl.errors import ConfigError, CppRLError
from tests.conftest import compose_cfg, env_rollout

SMALL = ("object=bowl_procedural", "contact=flex", "uv.resolution=32",
         "contact.flex.table_stride=4", "contact.flex.table_headings=8")


@pytest.fixture(scope="module")
def bowl(tmp_path_factory):
    """A 32 x 32 procedural bowl, its solve and its outline tables (8 x 8 points, 8 headings,
    16 support points), in a fresh cache."""
    from cpp_rl.geometry.objects import build_geometry

    cfg = compose_cfg(*SMALL, f"cache_dir={tmp_path_factory.mktemp('cache')}")
    geometry = build_geometry(cfg.object, cfg.uv, cfg.data_dir, cfg.cache_dir, cfg.use_cache)
    solve = FlexContact([cfg], [geometry], [0] * 8, basis=load_basis("shipped"))
    outline = FlexContact([cfg], [geometry], [0] * 8, basis=load_basis("shipped"))
    outline.use_tables(ft.outline_tables(cfg, outline, 4, 8, 16))
    return cfg, geometry, solve, outline


def lattice_poses(geometry, seed: int, count: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """``count`` random poses (count, 3) on valid points of the fixture's lattice (stride 4,
    8 headings) and their entries (count, 3): (a, b, heading bin)."""
    uv, n = ft.lattice(32, 4)
    valid = geometry.raster.valid[np.ix_(4 * np.arange(n), 4 * np.arange(n))].T
    a, b = np.nonzero(valid)
    rng = np.random.default_rng(seed)
    pick = rng.choice(len(a), count, replace=False)
    h = rng.integers(0, 8, count)
    return (np.c_[uv[a[pick]], uv[b[pick]], ft.headings_of(8)[h]],
            np.c_[a[pick], b[pick], h])


def test_lattice_and_headings_by_hand():
    uv, n = ft.lattice(8, 2)  # pixel centres 0, 2, 4, 6 of 8: (2 a + 0.5) / 8 * 2 - 1
    assert n == 4
    np.testing.assert_allclose(uv, [-0.875, -0.375, 0.125, 0.625])
    np.testing.assert_allclose(ft.lattice(9, 4)[0], [-8 / 9, 0.0, 8 / 9])  # 0, 4, 8 of 9
    np.testing.assert_allclose(ft.headings_of(4), [-np.pi, -np.pi / 2, 0.0, np.pi / 2])
    for bad in (0, 1.5):
        with pytest.raises(ConfigError, match="contact.flex.table_stride"):
            ft.lattice(8, bad)
    with pytest.raises(ConfigError, match="fewer than 2"):
        ft.lattice(8, 8)
    with pytest.raises(ConfigError, match="contact.flex.table_headings"):
        ft.headings_of(2)


def test_table_interpolation_by_hand():
    """A row linear in the lattice indices is read back exactly: trilinear in (u, v), linear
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


def test_corners_by_hand():
    """The 8 entries a read weighs: the cell's corners, clamped as the read clamps them and
    periodic in the heading (lattice of 8 pixels, stride 2: points at pixels 0, 2, 4, 6)."""
    # u between lattice points 1 and 2, v past the last point (clamped to cell 2..3),
    # heading just below pi: bins 3 and 0 of 4
    c = ft.corners(8, 2, 4, np.array([[-0.125, 0.95, np.pi - 0.1]]))
    assert c.shape == (1, 8, 3)
    assert {tuple(x) for x in c[0]} == {(a, b, h) for a in (1, 2) for b in (2, 3)
                                        for h in (3, 0)}


def test_partial_tables_hold_the_whole_tables_entries(bowl):
    """Tables built for a few poses only hold exactly the whole tables' entries there, so
    those poses press the same; other poses are refused."""
    cfg, geometry, _, outline = bowl
    rng = np.random.default_rng(1)
    poses = np.c_[rng.uniform(-0.8, 0.8, (6, 2)), rng.uniform(-np.pi, np.pi, 6)]
    part = FlexContact([cfg], [geometry], [0] * 6, basis=load_basis("shipped"))
    part.use_tables(ft.outline_tables(cfg, part, 4, 8, 16, poses=[poses]))
    assert part.tables.partial and not outline.tables.partial
    built = np.isfinite(part.tables.values[0, ..., 0])
    assert 0 < built.sum() <= 6 * 8 < built.size
    np.testing.assert_array_equal(part.tables.values[0][built], outline.tables.values[0][built])
    obj = torch.zeros(6, dtype=torch.long)
    assert torch.equal(part.press(obj, torch.as_tensor(poses)),
                       outline.press(obj, torch.as_tensor(poses)))
    grid = np.stack(np.meshgrid(np.linspace(-0.9, 0.9, 7), np.linspace(-0.9, 0.9, 7),
                                [0.0, 2.0]), -1).reshape(-1, 3)
    c = ft.corners(32, 4, 8, grid)
    missing = ~np.isfinite(part.tables.values[0][c[..., 0], c[..., 1], c[..., 2], 0]).all(1)
    with pytest.raises(CppRLError, match="were not built"):
        part.press(obj[:1], torch.as_tensor(grid[missing][:1]))


def test_outline_read_by_hand():
    """Outline tables read by hand (K = 4 support points): between two entries with contacts
    the points and the depth range (the first point's depth and the others') are
    interpolated; entries without contacts carry no
    weight, and a pose whose weight lies mostly on them has no contacts."""
    from cpp_rl.contact.flex.kernel import outline_all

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
    outline_all(table, stride, R, poses, np.zeros(4, np.int64), K, pts, on)
    assert on[0].all() and on[1].all() and not on[2].any() and on[3].all()
    for e, shift, zlo in ((0, 0.004, -0.003), (1, 0.006, -0.0025), (3, 0.008, -0.002)):
        np.testing.assert_allclose(pts[e, :, :2], corners + [shift, 0.0], atol=1e-7)
        # the depth range, as the pixel rule reads it: the least and greatest depth
        np.testing.assert_allclose(pts[e, 0, 2], zlo, atol=1e-7)
        np.testing.assert_allclose(pts[e, 1:, 2], 0.002, atol=1e-7)
    with pytest.raises(ConfigError, match="contact.flex.table_outline"):
        ft.directions(4)


def test_outline_tables_hold_the_still_presses_outlines(bowl):
    """An outline table's entry is its still press's contacts summed up, relative to S: the
    contact farthest along each direction and their depth range; at the lattice poses the
    outline backend presses close to the solve."""
    cfg, geometry, solve, outline = bowl
    assert outline.tables.values.shape[-1] == 2 * 16 + 3 and outline.tables.outline == 16
    dirs = ft.directions(16)
    poses, entries = lattice_poses(geometry, 2)
    obj = np.zeros(8, np.int64)
    origin, rot, S = solve.targets(obj, poses)
    pts, on = solve.still_contacts(obj, origin, rot)
    rel = pts - np.einsum("bi,bij->bj", S - origin, rot)[:, None]
    rows = outline.tables.values[0][tuple(entries.T)]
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
    cfg, geometry, solve, outline = bowl
    folder = __import__("pathlib").Path(cfg.cache_dir) / "flex_table"
    key = ft.table_key(solve, 0, 4, 8, 16)
    assert (folder / f"table-{key}.npz").is_file()
    again = ft.outline_tables(cfg, solve, 4, 8, 16)  # loaded
    np.testing.assert_array_equal(again.values, outline.tables.values)
    assert key != ft.table_key(solve, 0, 4, 16, 16) != ft.table_key(solve, 0, 4, 8, 24)
    assert again.values.shape == (1, 8, 8, 8, 35) and again.values.dtype == np.float32


def test_coverage_env_on_the_tables(bowl):
    """The env on contact=flex (make_backend with the fixture's lattice): TorchRL's spec check,
    a rollout that covers, the same seed giving the same trajectory."""
    from torchrl.envs.utils import check_env_specs

    from cpp_rl.envs.coverage import CoverageEnv

    cfg, geometry, _, _ = bowl
    cfg = copy.deepcopy(cfg)
    cfg.env.num_envs = 4

    def rollout():
        backend = make_backend(cfg, [geometry], [0] * 4)
        assert backend.tables is not None and backend.tables.outline == 16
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
    """On outline tables the backend presses the env's state itself (FlexContact.press_into,
    one kernel): the same steps, bit for bit, as its blocks (touched_blocks) cut into the state
    by the env, through resets."""
    from cpp_rl.contact.flex import backend as flex_backend
    from cpp_rl.envs.coverage import CoverageEnv
    from tests.test_coverage_env import _BlocksBackend

    cfg, geometry, _, _ = bowl
    cfg = copy.deepcopy(cfg)
    cfg.env.num_envs, cfg.env.max_steps = 4, 10
    backend = make_backend(cfg, [geometry], [0] * 4)

    def rollout(be):
        env = CoverageEnv([geometry.raster], be, cfg.env, cfg.reward, seed=4)
        env._blocked = True  # the block updates at this small size too
        return env_rollout(env, 25, 6), env

    cut, _ = rollout(_BlocksBackend(backend))  # any backend with touched_blocks
    fused, env = rollout(backend)
    if flex_backend._press_kernel is not None:
        assert backend.press_into(env.object_index, torch.zeros(4, 3),
                                  env.block_state()) is not None
    assert bool(cut["truncated"].any()) and float(cut["coverage_ratio"].max()) > 0.05
    for key in cut.keys(True, True):
        assert torch.equal(fused[key], cut[key]), key


def test_bad_table_configs_name_the_problem():
    with pytest.raises(ConfigError, match="contact.flex.basis"):
        compose_cfg(*SMALL, "contact.flex.basis=null")
    with pytest.raises(ConfigError, match="contact.flex.table_stride"):
        compose_cfg(*SMALL, "contact.flex.table_stride=0")
    with pytest.raises(ConfigError, match="contact.flex.table_headings"):
        compose_cfg(*SMALL, "contact.flex.table_headings=3")
    with pytest.raises(ConfigError, match="contact.flex.table_outline"):
        compose_cfg(*SMALL, "contact.flex.table_outline=4")


def test_the_flex_presets():
    c = compose_cfg("contact=flex").contact
    assert c.backend == "flex" and c.deprecated_name is None
    assert (c.flex.basis, c.flex.table_stride, c.flex.table_headings, c.flex.table_outline) == (
        "shipped", 2, 64, 16)
    s = compose_cfg("contact=flex_solve").contact
    assert s.backend == "flex_solve" and (s.flex.basis, s.flex.iterations) == ("shipped", 3)


@pytest.mark.parametrize("old, new", [("sponge_outline", "flex"), ("sponge", "flex_solve")])
def test_the_old_names_compose_the_new_backends_and_warn(old, new, caplog):
    """contact=sponge_outline and contact=sponge are the flex backends under their old names
    for one release: the same config, and make_backend warns once."""
    import cpp_rl.contact as contact

    cfg = compose_cfg(f"contact={old}")
    want = compose_cfg(f"contact={new}")
    assert cfg.contact.deprecated_name == old
    cfg.contact.deprecated_name = None
    assert cfg.contact == want.contact
    cfg.contact.deprecated_name = old
    calls = []
    saved = dict(contact._BACKENDS)
    contact.register_backend(new, lambda *a: calls.append(a) or "made")  # nothing built here
    try:
        contact._WARNED.discard(old)
        with caplog.at_level(logging.WARNING, logger="cpp_rl.contact"):
            assert contact.make_backend(cfg, ["g"]) == "made"
            contact.make_backend(cfg, ["g"])
    finally:
        contact._BACKENDS.clear()
        contact._BACKENDS.update(saved)
    hits = [r.getMessage() for r in caplog.records if "deprecated" in r.getMessage()]
    assert hits == [f"contact={old} is deprecated; use contact={new}"]
    assert calls[0] == (cfg, ["g"], [0], "cpu")
