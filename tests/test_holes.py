"""Planning around holes: the forbidden raster, free lane stretches, routes, and the zigzag
and spiral on a door panel with a window."""

from __future__ import annotations

import numpy as np
import pytest

from cpp_rl.policies.holes import HoleMap

R = 16  # pixels of 1/8 UV: the hole below is UV [-0.25, 0.25]^2


def square_hole(margin_uv: float = 0.0) -> HoleMap:
    hole = np.zeros((R, R), bool)
    hole[6:10, 6:10] = True
    return HoleMap(hole, np.ones((R, R), bool), margin_uv)


def test_forbidden_is_the_hole_dilated_by_the_margin():
    assert square_hole().forbidden.sum() == 16
    # a margin of one pixel (1/8 UV) adds the 4 x 4 block's ring of edge neighbours
    assert square_hole(0.125).forbidden.sum() == 16 + 4 * 4
    assert square_hole(0.0).is_free(np.array([[0.0, 0.0], [0.3, 0.0], [-0.26, 0.26]])).tolist() \
        == [False, True, True]


def test_free_stretches_of_a_lane():
    hm = square_hole()
    left, right = hm.free_intervals(0.0, -0.9, 0.9)
    # sampled every quarter pixel (1/32 UV): each end within one sample of the hole's edge
    assert left[0] == -0.9 and -0.25 - 1 / 32 <= left[1] < -0.25
    assert right[1] == 0.9 and 0.25 <= right[0] <= 0.25 + 1 / 32
    assert hm.free_intervals(0.5, -0.9, 0.9) == [(-0.9, 0.9)]  # a lane above the hole


def test_route_is_straight_when_free_and_goes_round_the_hole_otherwise():
    hm = square_hole()
    a, b = np.array([-0.6, 0.5]), np.array([0.6, 0.5])
    assert np.array_equal(hm.route(a, b), np.stack([a, b]))
    a, b = np.array([-0.6, 0.0]), np.array([0.6, 0.0])
    path = hm.route(a, b)
    length = np.linalg.norm(np.diff(path, axis=0), axis=1).sum()
    # the shortest way round a 0.5 x 0.5 square from 0.35 either side: 2 hypot(0.35, 0.25) +
    # 0.5 = 1.36, here through pixel centres (half a pixel off the corners): 1.36 - 1.50
    assert 1.36 <= length <= 1.50
    dense = np.vstack([np.linspace(p, q, 50) for p, q in zip(path[:-1], path[1:])])
    assert hm.is_free(dense).all()


def test_avoid_cuts_the_forbidden_stretch_and_joins_the_pieces():
    hm = square_hole()
    line = np.column_stack([np.linspace(-0.9, 0.9, 73), np.zeros(73)])
    pieces = hm.avoid(line)
    assert len(pieces) == 3  # left run, route round the hole, right run
    joined = np.vstack(pieces)
    dense = np.vstack([np.linspace(p, q, 20) for p, q in zip(joined[:-1], joined[1:])])
    assert hm.is_free(dense).all()
    assert np.array_equal(pieces[0][0], line[0]) and np.array_equal(pieces[-1][-1], line[-1])
    assert hm.avoid(line[30:43]) == []  # entirely inside the hole


@pytest.mark.parametrize("policy, uv", [("zigzag", "square"), ("spiral", "disk")])
def test_planners_stay_out_of_the_window_of_a_door(policy, uv):
    """The procedural car door has a window hole (29 % of the UV square): the zigzag (a
    boustrophedon over the cells around it) and the spiral (started and run outside it) put no
    pose in it, and still sweep both sides of it."""
    from cpp_rl.config import compose
    from cpp_rl.geometry.objects import build_geometry
    from cpp_rl.policies import make_policy
    from cpp_rl.policies.base import PolicyContext

    cfg = compose(["object=car_door", f"policy={policy}", f"uv={uv}"], "plan")
    g = build_geometry(cfg.object, cfg.uv, cfg.data_dir, cfg.cache_dir, cfg.use_cache)
    r = g.raster
    assert r.hole.sum() > 1000
    poses = make_policy(cfg).plan(PolicyContext(g, cfg, seed=0))
    ij = np.floor((poses[:, 1::-1] + 1) * 0.5 * r.resolution).astype(int).clip(0, r.resolution - 1)
    assert not r.hole[ij[:, 0], ij[:, 1]].any()
    rows = np.nonzero(r.hole.any(axis=1))[0]
    v_hole = (rows.mean() + 0.5) / r.resolution * 2 - 1
    cols = np.nonzero(r.hole.any(axis=0))[0]
    u0, u1 = ((cols.min(), cols.max() + 1) / np.float64(r.resolution)) * 2 - 1
    beside = np.abs(poses[:, 1] - v_hole) < 0.2
    assert (poses[beside, 0] < u0).any() and (poses[beside, 0] > u1).any()


def test_sponge_moves_between_presses_go_round_a_hole():
    """Two presses either side of a hole: the SPONGE tour's move between them goes round it,
    turning in place at the route's corners; without the hole map it drives straight across."""
    from cpp_rl.policies.sponge.planner import tour_poses

    hm = square_hole()
    centres = np.array([[-0.6, 0.0], [0.6, 0.0]])
    straight = tour_poses(centres, np.zeros(2), 0.02, np.radians(45))
    assert not hm.is_free(straight[:, :2]).all()
    routed = tour_poses(centres, np.zeros(2), 0.02, np.radians(45), holes=hm)
    assert hm.is_free(routed[:, :2]).all()
    assert np.allclose(routed[0, :2], centres[0]) and np.allclose(routed[-1, :2], centres[1])
    steps = np.linalg.norm(np.diff(routed[:, :2], axis=0), axis=1)
    assert steps.max() <= 0.02 + 1e-9 and steps.sum() > 1.36  # round the 0.5 x 0.5 square


def _door():
    from cpp_rl.config import compose
    from cpp_rl.geometry.objects import build_geometry

    cfg = compose(["object=car_door"])
    return cfg, build_geometry(cfg.object, cfg.uv, cfg.data_dir, cfg.cache_dir, cfg.use_cache)


def test_hole_fraction_of_presses_on_the_door():
    """The sponge's footprint over the window: all of it at the hole's centre, none far below
    it, about half with the centre on the hole's lower edge."""
    from cpp_rl.policies.holes import hole_fraction

    cfg, g = _door()
    r = g.raster
    rows, cols = np.nonzero(r.hole)
    c = np.array([(round(cols.mean()) + 0.5) / r.resolution * 2 - 1,
                  (rows.mean() + 0.5) / r.resolution * 2 - 1])
    col = int(round(cols.mean()))
    edge_v = (np.nonzero(r.hole[:, col])[0].min()) / r.resolution * 2 - 1  # its lower edge there
    frac = hole_fraction(g, cfg.sponge.size, np.array([[c[0], c[1], 0.0], [c[0], -0.9, 0.0],
                                                       [c[0], edge_v, 0.0]]))
    assert frac[0] == 1.0 and frac[1] == 0.0 and 0.3 < frac[2] < 0.7


def test_a_press_that_touches_nothing_is_an_error_naming_the_hole():
    from cpp_rl.errors import CppRLError
    from cpp_rl.render import check_press

    cfg, g = _door()
    rows, cols = np.nonzero(g.raster.hole)
    pose = ((cols.mean() + 0.5) / g.raster.resolution * 2 - 1,
            (rows.mean() + 0.5) / g.raster.resolution * 2 - 1, 0.0)
    check_press({"contacts": 12}, g, cfg.sponge.size, pose)  # a press that touched
    with pytest.raises(CppRLError, match="touched nothing .* over a hole"):
        check_press({"contacts": 0}, g, cfg.sponge.size, pose)
    with pytest.raises(CppRLError, match="off the surface"):
        check_press({"contacts": 0}, g, cfg.sponge.size, (0.0, -0.9, 0.0))


def test_the_evaluation_counts_presses_over_holes():
    """A zigzag that ignores the window (its plan on the hole-free square, driven over the
    door) is reported: presses_over_holes in its metrics; the hole-aware zigzag has none."""
    from dataclasses import replace

    from cpp_rl.evaluate import evaluate
    from cpp_rl.policies import make_policy
    from cpp_rl.policies.zigzag import ZigzagPolicy

    cfg, g = _door()
    cfg = replace(cfg, contact=replace(cfg.contact, backend="footprint"),
                  policy=replace(cfg.policy, name="zigzag"))
    ep = evaluate(make_policy(cfg), g, cfg)
    assert ep.info["presses_over_holes"] == 0

    class Blind(ZigzagPolicy):  # the zigzag's lanes as if there were no hole
        def plan(self, ctx):
            flat = replace(ctx.geometry, raster=replace(ctx.geometry.raster,
                                                        hole=np.zeros_like(ctx.geometry.raster.hole)))
            return super().plan(replace(ctx, geometry=flat))

    assert evaluate(Blind(cfg), g, cfg).info["presses_over_holes"] > 10


def test_the_agent_keeps_out_of_the_window():
    """The env and the agent's planner keep the tool's centre out of a hole dilated by half
    the sponge's short edge: no random start and no move ends there (a move towards the
    window turns away), and the sac policy tests moves on the same mask; on a hole-free object
    the mask is the valid domain."""
    import torch

    from cpp_rl.config import compose
    from cpp_rl.envs.coverage import make_coverage_env
    from cpp_rl.policies.holes import move_mask
    from cpp_rl.policies.holes import HoleMap

    cfg, g = _door()
    cfg = compose(["object=car_door", "contact=footprint", "env.num_envs=64"])
    mask = move_mask(cfg, g)
    forbidden = HoleMap.of(g, 0.5 * cfg.sponge.size[1]).forbidden
    assert np.array_equal(mask, ~forbidden) and (g.raster.hole & mask).sum() == 0
    assert (g.raster.valid & ~g.raster.hole & ~mask).sum() > 0  # the margin round the window
    env = make_coverage_env(cfg, [g])
    td = env.reset()
    R = g.raster.resolution

    def on_mask(uv):
        ij = np.floor((uv.numpy()[:, ::-1] + 1) * 0.5 * R).astype(int).clip(0, R - 1)
        return mask[ij[:, 0], ij[:, 1]]

    assert on_mask(td["uv"]).all()
    assert np.array_equal(td["valid"][0].numpy(), mask)  # the maps draw the margin as border
    rows, cols = np.nonzero(g.raster.hole)
    centre = np.array([(cols.mean() + 0.5) / R * 2 - 1, (rows.mean() + 0.5) / R * 2 - 1])
    for _ in range(60):  # every env steers straight at the window's centre
        d = torch.as_tensor(centre, dtype=torch.float32) - td["uv"]
        want = torch.atan2(d[:, 1], d[:, 0])
        turn = (want - td["heading"][:, 0] + np.pi) % (2 * np.pi) - np.pi
        td = env.step(td.set("action", turn.clamp(-0.78, 0.78).unsqueeze(-1)))["next"]
        assert on_mask(td["uv"]).all()
    from cpp_rl.policies import PolicyContext, make_policy

    agent = compose(["object=car_door", "policy=sac", "policy.agent=generalist"], "plan")
    policy = make_policy(agent)
    start = policy.reset(PolicyContext(g, agent, seed=1))
    assert np.array_equal(policy._valid.numpy(), mask) and on_mask(torch.tensor(start[None, :2]))
    plate = compose(["object=plate"])
    from cpp_rl.geometry.objects import build_geometry

    gp = build_geometry(plate.object, plate.uv, plate.data_dir, plate.cache_dir, plate.use_cache)
    assert np.array_equal(move_mask(plate, gp), gp.raster.valid)
