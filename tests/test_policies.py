"""The baselines: zigzag on the flat square plate and spiral on the flat disk cover it with the
analytically expected length; the planners' resampling and turning; the random walk."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cpp_rl.contact.footprint import FootprintContact, FootprintParams
from cpp_rl.errors import ConfigError
from cpp_rl.evaluate import evaluate
from cpp_rl.metrics import path_length, s_dgamma, yaw
from cpp_rl.policies import make_policy
from cpp_rl.policies.base import PolicyContext
from cpp_rl.policies.spiral import spiral_length_uv
from cpp_rl.policies.zigzag import assemble, resample, zigzag_length_uv
from tests.conftest import compose_cfg, geometry

PLATE_SCALE = 0.1  # the 20 cm plate maps to [-1, 1]^2: 0.1 m per UV unit (an exact similarity)


def test_zigzag_covers_the_plate_with_the_expected_length():
    cfg = compose_cfg("object=plate", "policy=zigzag", "contact=footprint")
    g = geometry("plate")
    policy = make_policy(cfg)
    ep = evaluate(policy, g, cfg)
    lay = policy.layout(PolicyContext(g, cfg))
    # By hand: spacing 0.105 x 0.9 = 0.0945 m = 0.945 UV -> ceil(2 / 0.945) = 3 lanes 2/3 apart;
    # lane ends 0.0325 x 0.9 = 0.02925 m = 0.2925 UV from the border.
    assert lay["n_lanes"] == 3
    assert lay["interval_uv"] == pytest.approx(2 / 3)
    assert lay["end_margin_uv"] == pytest.approx(0.2925, abs=1e-9)
    lane = 2 * (1 - 0.2925)
    expected = zigzag_length_uv(3, lane, 2 / 3, "sharp") * PLATE_SCALE  # 0.55783 m
    assert expected == pytest.approx(3 * 0.1415 + 2 * 0.2 / 3, abs=1e-9)
    assert ep.stop_reason == "policy_done" and ep.n_steps == policy.n_planned
    assert path_length(ep.points) == pytest.approx(expected, rel=1e-6)
    assert ep.coverage_ratio[-1] >= 0.99
    # Four sharp 90-degree corners, turned in place: 2 pi of yaw, no extra length.
    assert s_dgamma(yaw(g.uvmap, ep.poses)) == pytest.approx(2 * math.pi, abs=1e-6)
    # Every move is one pose spacing (<= env.speed) or an in-place turn of <= turn_step_deg.
    d = np.linalg.norm(np.diff(ep.poses[:, :2], axis=0), axis=1)
    assert d.max() <= cfg.env.speed + 1e-12
    dh = np.abs(np.angle(np.exp(1j * np.diff(ep.poses[:, 2]))))
    assert dh.max() <= math.radians(cfg.policy.turn_step_deg) + 1e-9


def test_zigzag_with_arc_turns():
    cfg = compose_cfg("object=plate", "policy=zigzag", "policy.turns=arc", "contact=footprint")
    g = geometry("plate")
    ep = evaluate(make_policy(cfg), g, cfg)
    # Lanes end r = 1/3 before the arcs (the first lane's start and the last lane's end reach
    # the margin), joined by two half circles of radius 1/3.
    far, r = 1 - 0.2925, 1 / 3
    inner = far - r
    expected = ((far + inner) + 2 * inner + (inner + far) + 2 * math.pi * r) * PLATE_SCALE
    assert path_length(ep.points) == pytest.approx(expected, rel=2e-3)  # arcs as chords
    assert s_dgamma(yaw(g.uvmap, ep.poses)) == pytest.approx(2 * math.pi, abs=0.05)
    assert ep.coverage_ratio[-1] > 0.9


def test_spiral_covers_the_disk_with_the_expected_length():
    cfg = compose_cfg("object=disk_plate", "policy=spiral", "contact=footprint")
    assert cfg.uv.boundary.value == "disk"  # conf/policy/spiral.yaml selects the disk map
    g = geometry("disk_plate", "disk")
    policy = make_policy(cfg)
    # A sponge that touches its whole rectangle (no curl: the calibrated model's ends lift off
    # a flat plate, as MuJoCo's do), so the coverage checks the planner's lane spacing alone.
    flat = FootprintContact.from_config(cfg, [g], FootprintParams(curl=0.0, free_curl=0.0))
    ep = evaluate(policy, g, cfg, backend=flat)
    lay = policy.layout(PolicyContext(g, cfg))
    s_uv = 0.0945 / 0.1  # the 10 cm disk maps to the unit disk: 0.1 m per UV unit
    assert lay["interval_uv"] == pytest.approx(s_uv, rel=1e-3)
    assert lay["r_max"] == pytest.approx(1 - s_uv / 2, rel=1e-3)
    expected = spiral_length_uv(s_uv / (2 * math.pi), (1 - s_uv / 2) / (s_uv / (2 * math.pi)),
                                1 - s_uv / 2) * 0.1
    assert path_length(ep.points) == pytest.approx(expected, rel=5e-3)
    assert ep.coverage_ratio[-1] >= 0.99
    assert ep.stop_reason == "policy_done"
    # The poses start at the centre and never leave r_max.
    r = np.linalg.norm(ep.poses[:, :2], axis=1)
    assert r[0] == pytest.approx(0.0, abs=1e-12) and r.max() <= lay["r_max"] + 1e-9


def test_planners_refuse_the_wrong_map():
    square = compose_cfg("object=plate", "policy=spiral", "uv=square")
    with pytest.raises(ConfigError, match="uv=disk"):
        make_policy(square).reset(PolicyContext(geometry("plate"), square))
    disk = compose_cfg("object=disk_plate", "policy=zigzag", "uv=disk")
    with pytest.raises(ConfigError, match="uv=square"):
        make_policy(disk).reset(PolicyContext(geometry("disk_plate", "disk"), disk))


def test_resample_keeps_ends_and_spacing():
    pts = resample(np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 0.5]]), 0.2)
    assert np.allclose(pts[0], [0, 0]) and np.allclose(pts[-1], [1, 0.5])
    d = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    assert len(d) == 8 and np.allclose(d[:5], 1.5 / 8)  # ceil(1.5 / 0.2) = 8 equal steps
    assert resample(np.array([[0.3, 0.3], [0.3, 0.3]]), 0.1).shape == (1, 2)


def test_assemble_turns_in_place_at_a_corner():
    poses = assemble([np.array([[0.0, 0.0], [0.1, 0.0]]), np.array([[0.1, 0.0], [0.1, 0.1]])],
                     step=0.05, turn_step=math.radians(15))
    # 2 + 2 moves, and the 90-degree corner as 6 increments: 5 in place, 1 with the move.
    assert len(poses) == 1 + 2 + 5 + 2
    assert np.allclose(poses[3:8, :2], [0.1, 0.0])
    assert np.allclose(np.diff(poses[2:9, 2]), math.radians(15))
    assert poses[0, 2] == 0.0 and poses[-1, 2] == pytest.approx(math.pi / 2)


def test_zigzag_in_metres_of_travel():
    cfg = compose_cfg("object=plate", "policy=zigzag", "contact=footprint",
                      "env.speed_unit=metres", "env.speed=0.004")
    g = geometry("plate")
    ep = evaluate(make_policy(cfg), g, cfg)
    step = np.linalg.norm(np.diff(ep.points, axis=0), axis=1)
    moving = step > 1e-9
    assert step.max() <= 0.004 + 1e-9 and np.median(step[moving]) > 0.0039


def test_random_walk_is_seeded_and_follows_the_env_kinematics():
    cfg = compose_cfg("object=plate", "policy=random", "contact=footprint")
    g = geometry("plate")
    a = evaluate(make_policy(cfg), g, cfg, seed=3, max_steps=80)
    b = evaluate(make_policy(cfg), g, cfg, seed=3, max_steps=80)
    c = evaluate(make_policy(cfg), g, cfg, seed=4, max_steps=80)
    assert np.array_equal(a.poses, b.poses) and not np.array_equal(a.poses, c.poses)
    assert a.n_steps == 80 and a.stop_reason == "max_steps"
    d = np.linalg.norm(np.diff(a.poses[:, :2], axis=0), axis=1)
    assert np.all((np.abs(d - cfg.env.speed) < 1e-9) | (d < 1e-12))  # a step, or refused
    dh = np.abs(np.angle(np.exp(1j * np.diff(a.poses[:, 2]))))
    assert dh.max() <= math.radians(cfg.env.max_turn_deg) + 1e-9
    assert np.abs(a.poses[:, :2]).max() <= 1.0
