"""The SPONGE baseline's turning: the tool's yaw gamma held between presses, the yaw choice
among presses of near-equal gain, the turn-aware tour (cpp_rl.policies.sponge.planner).

The hand cases run on a flat plate whose UV map is the identity (S(u, v) = (u, v, 0), normal
+z): there the tool frame is x = (-sin h, cos h, 0), y = (cos h, sin h, 0), z = (0, 0, -1)
(cpp_rl.geometry.frames), so its yaw is gamma = atan2(-cos h, -sin h) = -h - pi/2 and a turn
of the heading by dh turns gamma by -dh.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from cpp_rl.export import s_dgamma
from cpp_rl.metrics import yaw as metric_yaw
from tests.conftest import compose_cfg, geometry


class Plate:
    """The UV map S(u, v) = (a u, v, 0) of the plane z = 0 (what tool_frames and the planner
    read); a = 1: the identity."""

    def __init__(self, a: float = 1.0) -> None:
        self.a = a

    def point(self, uv):
        uv = np.asarray(uv, np.float64).reshape(-1, 2)
        return np.c_[self.a * uv[:, 0], uv[:, 1], np.zeros(len(uv))]

    def normal(self, uv):
        return np.tile([0.0, 0.0, 1.0], (len(np.asarray(uv).reshape(-1, 2)), 1))

    def jacobian(self, uv):
        n = len(np.asarray(uv).reshape(-1, 2))
        return np.tile(np.array([[self.a, 0.0], [0.0, 1.0], [0.0, 0.0]]), (n, 1, 1))


def _s(poses: np.ndarray) -> float:
    """S_|dgamma| of plate poses, through the metric the evaluation reports."""
    from scipy.spatial.transform import Rotation

    from cpp_rl.geometry.frames import tool_frames

    T = tool_frames(Plate(), poses[:, :2], poses[:, 2])
    return s_dgamma(np.unwrap(Rotation.from_matrix(T).as_euler("XYZ")[:, 2]))


def test_world_yaw_on_the_plate_and_the_bowl():
    from cpp_rl.policies.sponge.planner import heading_for_yaw, world_yaw, wrap_angles

    h = np.array([0.0, math.pi / 3, -2.0, 3.0])
    g = world_yaw(Plate(), np.zeros((4, 2)), h)
    assert np.allclose(wrap_angles(g - (-h - math.pi / 2)), 0.0, atol=1e-12)
    # on a curved map: the metric's own angle, and heading_for_yaw inverts it
    geo = geometry("bowl_procedural", "square", "uv.resolution=64")
    rng = np.random.default_rng(0)
    uv = rng.uniform(-0.8, 0.8, (50, 2))
    hh = rng.uniform(-math.pi, math.pi, 50)
    g = world_yaw(geo.uvmap, uv, hh)
    want = np.array([metric_yaw(geo.uvmap, np.array([[*p, x]]))[0] for p, x in zip(uv, hh)])
    assert np.allclose(wrap_angles(g - want), 0.0, atol=1e-9)
    target = rng.uniform(-math.pi, math.pi, 50)
    back = heading_for_yaw(geo.uvmap, uv, target)
    assert np.allclose(wrap_angles(world_yaw(geo.uvmap, uv, back) - target), 0.0, atol=1e-8)


def test_heading_for_yaw_on_a_stretched_plate():
    """S = (2u, v, 0): the UV heading h moves along (2 cos h, sin h), so the tool yaw
    -135 degrees (its y along (1, 1) / sqrt 2) needs tan h = 2, and -90 degrees needs h = 0."""
    from cpp_rl.policies.sponge.planner import heading_for_yaw, world_yaw

    plate = Plate(2.0)
    h = heading_for_yaw(plate, np.zeros((2, 2)), np.array([-3 * math.pi / 4, -math.pi / 2]))
    assert np.allclose(h, [math.atan(2.0), 0.0], atol=1e-12)
    assert np.allclose(world_yaw(plate, np.zeros((2, 2)), h), [-3 * math.pi / 4, -math.pi / 2])


def test_choose_press_hand_case():
    from cpp_rl.policies.sponge.planner import choose_press

    gain = np.array([1.0, 0.95, 0.5, 0.93])
    gamma = np.array([0.8, 0.1, 0.0, math.pi - 0.05])  # the last: 0.05 from 0 modulo pi
    assert choose_press(gain, gamma, 0.0, 0.01) == 0       # only the best is within 1 %
    assert choose_press(gain, gamma, 0.0, 0.06) == 1       # 0.95 >= 0.94: turn 0.1, not 0.8
    assert choose_press(gain, gamma, 0.0, 0.1) == 3        # 0.93 >= 0.9: turn 0.05
    assert choose_press(gain, gamma, 0.0, 0.6) == 2        # everything: no turn at all
    assert choose_press(gain, np.zeros(4), 0.0, 0.6) == 0  # equal turns: the larger gain


def test_hold_tour_turns_while_moving():
    """Two presses 0.1 apart along u, yaws 0 and 60 degrees: gamma -90 -> -150 degrees, the 60
    degree turn spread over the move's five 0.02 steps (12 degrees each); S = pi / 3."""
    from cpp_rl.policies.sponge.planner import hold_tour_poses

    c = np.array([[0.0, 0.0], [0.1, 0.0]])
    p = hold_tour_poses(c, np.array([0.0, math.pi / 3]), Plate(), 0.02, math.radians(15))
    assert p.shape == (6, 3)
    assert np.allclose(p[:, 0], np.linspace(0, 0.1, 6)) and np.allclose(p[:, 1], 0)
    assert np.allclose(p[:, 2], np.linspace(0, math.pi / 3, 6))
    assert _s(p) == pytest.approx(math.pi / 3, abs=1e-9)
    # 120 degrees is the same press as -60: the tool turns 60 degrees the other way
    q = hold_tour_poses(c, np.array([0.0, 2 * math.pi / 3]), Plate(), 0.02, math.radians(15))
    assert np.allclose(q[:, 2], np.linspace(0, -math.pi / 3, 6))
    assert _s(q) == pytest.approx(math.pi / 3, abs=1e-9)


def test_hold_tour_moves_sideways_and_turns_in_place_when_the_move_is_short():
    from cpp_rl.policies.sponge.planner import hold_tour_poses, tour_poses

    # a move along +v with both presses at yaw 0: held, the tool slides sideways (S = 0);
    # facing the motion it turns 90 degrees there and 90 back (S = pi)
    c = np.array([[0.0, 0.0], [0.0, 0.1]])
    p = hold_tour_poses(c, np.zeros(2), Plate(), 0.02, math.radians(15))
    assert p.shape == (6, 3) and np.allclose(p[:, 2], 0.0) and _s(p) == pytest.approx(0.0)
    m = tour_poses(c, np.zeros(2), 0.02, math.radians(15))
    assert _s(m) == pytest.approx(math.pi, abs=1e-9)
    # one 0.02 step and a 60 degree turn at 15 degrees a step: three turns in place at the
    # first press, the fourth increment with the move
    c = np.array([[0.0, 0.0], [0.02, 0.0]])
    r = hold_tour_poses(c, np.array([0.0, math.pi / 3]), Plate(), 0.02, math.radians(15))
    want = [[0, 0, 0], [0, 0, 15], [0, 0, 30], [0, 0, 45], [0.02, 0, 60]]
    assert np.allclose(r[:, :2], np.array(want)[:, :2])
    assert np.allclose(np.degrees(r[:, 2]), np.array(want)[:, 2])
    assert _s(r) == pytest.approx(math.pi / 3, abs=1e-9)


def test_turn_matrix_and_distinct_yaws():
    from cpp_rl.policies.sponge.planner import distinct_yaws, turn_matrix

    t = turn_matrix(np.array([0.0, 0.5, math.pi - 0.2]))
    assert np.allclose(t, [[0, 0.5, 0.2], [0.5, 0, 0.7], [0.2, 0.7, 0]])
    assert distinct_yaws(np.array([0.0, math.pi, 0.3, 0.3 + 1e-4, -math.pi + 0.3])) == 2


class _DiskPredictor:
    """A yaw-blind patch: every point within 3 cm of the press point (tests)."""

    radius, threshold = 0.08, 0.5

    def probabilities(self, features, cond):
        from cpp_rl.policies.sponge.dataset import XYZ_SCALE

        return [(np.linalg.norm(f[:, :3], axis=1) * XYZ_SCALE <= 0.03).astype(float)
                for f in features]


def test_plan_presses_holds_one_yaw_when_gains_tie():
    """With a patch that does not depend on the yaw, the largest gain alone keeps the first
    UV yaw everywhere (whose tool yaw varies over the bowl); the tolerance keeps one tool yaw."""
    from cpp_rl.geometry.raster import pixel_centers
    from cpp_rl.policies.sponge.dataset import ObjectCloud
    from cpp_rl.policies.sponge.planner import distinct_yaws, plan_presses

    geo = geometry("bowl_procedural", "square", "uv.resolution=64")
    ok = np.flatnonzero((geo.raster.valid & ~geo.raster.hole).ravel())
    pick = np.sort(np.random.default_rng(0).choice(ok, 600, replace=False))
    cloud = ObjectCloud(geo, pick)
    uv = pixel_centers(64).reshape(-1, 2)[pick]
    a = plan_presses(cloud, _DiskPredictor(), uv, 6, 4, 10, 200, 0, 0.0, geo.uvmap)
    b = plan_presses(cloud, _DiskPredictor(), uv, 6, 4, 10, 200, 0, 0.1, geo.uvmap)
    assert np.allclose(a["yaw"], -math.pi / 2) and distinct_yaws(a["gamma"]) > 3
    assert distinct_yaws(b["gamma"]) == 1 and len(b["uv"]) >= 5
    assert (~b["covered"]).sum() < 10


def test_config_checks():
    from cpp_rl.errors import ConfigError
    from cpp_rl.policies.sponge.planner import SpongePolicy

    for key, value in (("sponge_heading", "sideways"), ("sponge_yaw_tolerance", 1.0),
                       ("sponge_turn_cost", -0.1), ("sponge_steep_deg", 90.0),
                       ("sponge_plan_threshold", 1.0)):
        cfg = compose_cfg("policy=sponge", "contact=footprint")
        setattr(cfg.policy, key, value)
        with pytest.raises(ConfigError, match=f"policy.{key}"):
            SpongePolicy(cfg)


class TiltedPlate:
    """S(u, v) = (u, v cos 60, v sin 60): a plane tilted 60 degrees from level, +v uphill."""

    c, s = math.cos(math.radians(60)), math.sin(math.radians(60))

    def point(self, uv):
        uv = np.asarray(uv, np.float64).reshape(-1, 2)
        return np.c_[uv[:, 0], self.c * uv[:, 1], self.s * uv[:, 1]]

    def normal(self, uv):
        return np.tile([0.0, -self.s, self.c], (len(np.asarray(uv).reshape(-1, 2)), 1))

    def jacobian(self, uv):
        n = len(np.asarray(uv).reshape(-1, 2))
        return np.tile(np.array([[1.0, 0.0], [0.0, self.c], [0.0, self.s]]), (n, 1, 1))


def test_a_lengthwise_climb_faces_the_motion():
    """Uphill by 0.1 on the 60 degree plate: at yaw 0 (tool y along +u) the sponge would slide
    along its long edge, so with steep_deg 50 the tool turns 90 degrees in place (six 15 degree
    steps), climbs facing the motion and turns 90 degrees back: S = pi. At yaw 90 degrees (tool y
    uphill) the held move already faces it: S = 0; with steep_deg 70 the plate is not steep."""
    from cpp_rl.policies.sponge.planner import _climbs_lengthwise, hold_tour_poses

    plate, step, turn = TiltedPlate(), 0.02, math.radians(15)
    c = np.array([[0.0, 0.0], [0.0, 0.1]])
    pts = np.c_[np.zeros(6), np.linspace(0, 0.1, 6)]
    from cpp_rl.policies.sponge.planner import world_yaw

    g0 = world_yaw(plate, pts, np.zeros(6))
    assert _climbs_lengthwise(plate, pts, g0, 50.0)
    assert not _climbs_lengthwise(plate, pts, g0, 70.0)
    assert not _climbs_lengthwise(plate, pts, world_yaw(plate, pts, np.full(6, math.pi / 2)), 50.0)

    def s_of(poses):
        return s_dgamma(np.unwrap(metric_yaw(plate, poses)))

    p = hold_tour_poses(c, np.zeros(2), plate, step, turn, steep_deg=50.0)
    assert len(p) == 1 + 6 + 5 + 6
    assert np.allclose(p[:7, :2], 0.0) and np.allclose(p[-7:, :2], [0.0, 0.1])
    assert np.allclose(np.abs(np.cos(p[7:12, 2])), 0.0, atol=1e-12)  # facing +-v on the way
    assert s_of(p) == pytest.approx(math.pi, abs=1e-9)
    q = hold_tour_poses(c, np.zeros(2), plate, step, turn, steep_deg=70.0)
    assert len(q) == 6 and s_of(q) == pytest.approx(0.0, abs=1e-9)
    r = hold_tour_poses(c, np.full(2, math.pi / 2), plate, step, turn, steep_deg=50.0)
    assert len(r) == 6 and s_of(r) == pytest.approx(0.0, abs=1e-9)
