"""The simulation of record: the MuJoCo flex sponge pressed on coacd hulls (meaning tests)."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from cpp_rl.sim.paths import random_walk, stroke, zigzag_sweep
from tests.conftest import REPO, compose_cfg, needs_sponge

SHALLOW_BOWL = ("object=bowl_procedural", "object.params.radius=0.15", "object.params.depth=0.05")
SPONGE_AREA = 0.105 * 0.065

_ENVS: dict = {}


def env_for(*overrides: str, start=(0.0, 0.0, 0.0)):
    """A fresh composer env (hulls are cached on disk after the first build)."""
    from cpp_rl.sim.build import make_environment

    return make_environment(compose_cfg(*overrides), start=start)


def run(env, poses) -> None:
    env.reset()
    for pose in poses:
        ts = env.step(np.asarray(pose, np.float32))
        if ts.last():
            break


def test_still_press_on_a_bowl_touches_the_footprint():
    env = env_for(*SHALLOW_BOWL)
    run(env, [(0.0, 0.0, 0.0)])
    task = env.task
    r = task.raster
    assert task.failure is None, task.failure_detail
    area = r.area[task.touched].sum()
    assert 0.7 * SPONGE_AREA < area < 1.3 * SPONGE_AREA, area
    # located under the sponge: inside its rectangle in the tool frame, centred on S(0, 0)
    pts = r.position[task.touched]
    centre = task.uvmap.point(np.zeros((1, 2)))[0]
    assert np.linalg.norm(pts.mean(axis=0) - centre) < 0.02
    rot = task.tool_rotation(np.zeros(3))
    local = (pts - centre) @ rot
    assert np.abs(local[:, 0]).max() < 0.105 / 2 + 0.015  # long edge along tool x
    assert np.abs(local[:, 1]).max() < 0.065 / 2 + 0.015
    assert task.contact_count > 20 and task.normal_force > 0.5
    assert task.other_contacts == 0


def test_press_limit_backs_off_by_the_sag_under_the_footprint():
    """Hand-computed case: at the bottom of the shallow spherical cap (sphere radius
    R = (0.15^2 + 0.05^2) / (2 * 0.05) = 0.25 m) the surface under the footprint's corner
    (r^2 = 0.0525^2 + 0.0325^2) stands R - sqrt(R^2 - r^2) = 7.74 mm above S."""
    from cpp_rl.sim.build import make_task

    task = make_task(compose_cfg(*SHALLOW_BOWL, "contact.press=position",
                                 "contact.max_compression=0.005"))
    r = task.raster
    task._hull_surface = r.position[r.valid]  # the true surface: no hull protrusion
    centre = task.uvmap.point(np.zeros((1, 2)))[0]
    rot = task.tool_rotation(np.zeros(3))
    sag = 0.25 - np.sqrt(0.25**2 - 0.0525**2 - 0.0325**2)
    h = task.footprint_heights(centre, rot)
    assert h.max() == pytest.approx(sag, abs=1e-3)
    assert h.min() == pytest.approx(0.0, abs=5e-4)  # S is the lowest point
    # deepest press: 7.74 mm + delta 3 mm; the limit allows 5 mm, so back off by 5.74 mm
    assert task.press_retreat(centre, rot, 0.0) == pytest.approx(sag + 0.003 - 0.005, abs=1e-3)
    task.sim.max_compression = 0.02
    assert task.press_retreat(centre, rot, 0.0) == 0.0
    # a limit below delta: back off until the highest point is pressed delta, no further
    task.sim.max_compression = 0.001
    assert task.press_retreat(centre, rot, 0.0) == pytest.approx(sag, abs=1e-3)
    task.sim.max_compression = 0.0  # off: the paper's press
    assert task.press_retreat(centre, rot, 0.0) == 0.0


def test_straight_stroke_on_a_plate_covers_a_strip():
    env = env_for("object=plate", start=(-0.5, 0.0, 0.0))
    run(env, stroke((-0.5, 0.0), (0.5, 0.0)))  # 10 cm along +x on the 20 cm plate
    task = env.task
    assert task.failure is None, task.failure_detail
    cov = task.coverage & task.raster.valid
    pts = task.raster.position[cov]
    width = np.ptp(pts[:, 1])  # across the motion: the sponge's long edge
    length = np.ptp(pts[:, 0])  # along: stroke + the short edge
    assert width == pytest.approx(0.105, rel=0.2)
    assert length == pytest.approx(0.10 + 0.065, rel=0.2)
    assert task.raster.coverage(cov) * 0.04 == pytest.approx(width * length, rel=0.25)
    assert task.other_contacts == 0


def test_same_seed_same_coverage():
    poses = stroke((-0.3, -0.2), (0.3, 0.2))
    a, b = env_for("object=plate", start=poses[0]), env_for("object=plate", start=poses[0])
    run(a, poses)
    run(b, poses)
    np.testing.assert_array_equal(a.task.coverage, b.task.coverage)
    np.testing.assert_array_equal(a.physics.data.qpos, b.physics.data.qpos)


def test_absurd_press_is_a_reported_sim_failure():
    env = env_for("object=plate", "contact.press=position", "contact.press_depth=0.06")
    env.reset()
    ts = env.step(np.zeros(3, np.float32))
    task = env.task
    assert task.failure in ("penetration", "tracking", "inverted_element", "nan")
    assert ts.last() and ts.discount == 0.0
    assert ts.observation["sim_failure"][0] == 1


def _held_press(env, steps: int = 15) -> tuple[np.ndarray, np.ndarray]:
    """Hold the sponge still at (0, 0, 0): the summed contact force (N) and the plunger's
    position (m) after each control step."""
    env.reset()
    task, force, slide = env.task, [], []
    for _ in range(steps):
        env.step(np.zeros(3, np.float32))
        force.append(task.normal_force)
        slide.append(float(env.physics.bind(task.sponge.press_joint).qpos[0]))
    return np.array(force), np.array(slide)


@pytest.mark.parametrize("target", [5.0, 15.0])
def test_force_press_pushes_with_the_set_force(target):
    """On the plate the plunger comes to rest and the hulls carry the set force plus the
    sponge's own weight (0.02 kg: 0.2 N; the plunger's weight is compensated, as an arm's)."""
    env = env_for("object=plate", "contact.press=force", f"contact.press_force={target}")
    force, slide = _held_press(env)
    assert env.task.failure is None, env.task.failure_detail
    assert abs(slide[-1] - slide[-2]) < 1e-4  # at rest
    assert 0.0 < slide[-1] < env.task.sim.press_stroke  # pushed out, not at the end stop
    assert np.median(force[5:]) == pytest.approx(target + 0.02 * 9.81, rel=0.1)


def test_force_press_presses_deeper_the_harder_it_pushes():
    _, soft = _held_press(env_for("object=plate", "contact.press_force=5"))
    _, hard = _held_press(env_for("object=plate", "contact.press_force=15"))
    assert hard[-1] > soft[-1] + 1e-3


@needs_sponge
@pytest.mark.slow
def test_force_press_conforms_where_the_position_press_bridges():
    """Near the rim of bowl1 (u = 0.7) the wall under the sponge's footprint rises: the
    position press with its back-off touches under half of the footprint, the force press most
    of it (measured: 28 against 48 cm^2 of the 68 cm^2 sponge)."""
    def touched(*overrides):
        env = env_for("object=bowl1", *overrides, start=(0.7, 0.0, 0.0))
        env.reset()
        for _ in range(10):
            env.step(np.array([0.7, 0.0, 0.0], np.float32))
        assert env.task.failure is None, env.task.failure_detail
        return env.task.raster.area[env.task.touched].sum()

    assert touched("contact.press=position") < 0.5 * SPONGE_AREA
    assert touched("contact.press=force") > 0.6 * SPONGE_AREA


def test_unknown_press_is_a_config_error():
    from cpp_rl.config import ContactConfig
    from cpp_rl.errors import ConfigError

    with pytest.raises(ConfigError, match="contact.press='spring'"):
        ContactConfig(press="spring")
    with pytest.raises(ConfigError, match="contact.press_force"):
        ContactConfig(press_force=-1.0)
    with pytest.raises(ConfigError, match="contact.press_stroke"):
        ContactConfig(press_stroke=float("nan"))


def test_non_finite_action_is_a_reported_sim_failure():
    env = env_for("object=plate")
    env.reset()
    ts = env.step(np.array([np.nan, 0.0, 0.0], np.float32))
    assert env.task.failure == "nan" and ts.last()


def test_torchrl_wrapper_passes_the_spec_check():
    from torchrl.envs.utils import check_env_specs

    from cpp_rl.envs.dmc import make_mujoco_env

    env = make_mujoco_env(compose_cfg("object=plate"), time_limit=0.1)
    check_env_specs(env, seed=0)
    td = env.reset()
    assert td["coverage"].shape == (128, 128)
    assert env.action_spec.shape == (3,)


def test_render_writes_an_image(tmp_path):
    out = tmp_path / "press.png"
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    res = subprocess.run([sys.executable, "-m", "cpp_rl.render", "object=plate", f"out={out}"],
                         cwd=REPO, env=env, capture_output=True, text=True, timeout=600,
                         check=False)
    assert res.returncode == 0, res.stderr[-2000:]
    import matplotlib.image

    img = matplotlib.image.imread(out)
    assert img.shape[0] == 720 and img.shape[1] == 960
    assert img[..., :3].std() > 0.05  # not a blank frame


def test_random_walk_moves_like_the_agent():
    w = random_walk(3, n=500, step=0.02, limit=0.9, max_turn=0.3)
    assert w.shape == (500, 3) and np.abs(w[:, :2]).max() <= 0.9 + 1e-12
    d = np.linalg.norm(np.diff(w[:, :2], axis=0), axis=1)
    assert d.max() <= 0.02 + 1e-12 and np.median(d) == pytest.approx(0.02)
    turn = np.abs(np.diff(np.unwrap(w[:, 2])))
    assert turn.max() <= 2 * 0.3 + 1e-9  # one draw, plus one max_turn at the border
    np.testing.assert_array_equal(w, random_walk(3, n=500, step=0.02, limit=0.9, max_turn=0.3))


# The position press's limit: without it (contact.max_compression=0) every one of these folded
# the sponge (inverted_element within 46-227 poses); see benchmarks/RESULTS.md. The force press
# folds it on bowl1 (both seeds) and bowl6 (seed 0), 2-6 tetrahedra past the guard's bounds.
_FOLDS_BOWL6 = pytest.mark.xfail(strict=True, reason="the position press folds the sponge on "
                                 "bowl6's seed-0 walk (6 of 288 tetrahedra inverted)")


@pytest.mark.slow
@needs_sponge
@pytest.mark.parametrize("name, seed", [
    (name, seed) if (name, seed) != ("bowl6", 0) else pytest.param(name, seed,
                                                                    marks=_FOLDS_BOWL6)
    for name in ("bowl1", "bowl4", "bowl6") for seed in (0, 1)])
def test_random_walk_on_the_small_deep_bowls_without_sim_failure(name, seed):
    path = random_walk(seed)
    env = env_for(f"object={name}", "contact.press=position", start=path[0])
    run(env, path)
    assert env.task.failure is None, env.task.failure_detail


# The force press folds the sponge on bowl4's fixed sweep (inverted elements, an open problem:
# the tuned zigzag of Tables I-II runs through bowl4); strict, so a fix shows up as a failure.
_FOLDS = pytest.mark.xfail(strict=True, reason="the force press folds the sponge on bowl4's "
                           "fixed 429-pose sweep")


@pytest.mark.slow
@pytest.mark.parametrize("name", [pytest.param(f"bowl{i}", marks=[needs_sponge]
                                               + ([_FOLDS] if i == 4 else []))
                                  for i in range(1, 11)]
                         + ["bowl_procedural", "plate", "saddle", "wavy", "car_door", "window",
                            "torso_back", "disk_plate"])
def test_zigzag_sweep_without_sim_failure(name):
    path = zigzag_sweep()
    env = env_for(f"object={name}", start=path[0])
    run(env, path)
    assert env.task.failure is None, env.task.failure_detail
    # The fixed 429-pose sweep spans the middle 80 % of the UV square; on the 60 dm² car door it
    # covers 43 % (benchmarks/RESULTS.md, "Simulation of record"), on every other object over 75 %.
    floor = 0.35 if name == "car_door" else 0.5
    assert env.task.raster.coverage(env.task.coverage) > floor


def test_large_turns_are_split_over_control_steps():
    """MujocoContact turns the tool at most contact.max_turn_per_control_deg a control step,
    halving the move until it does: a 45-degree turn between two poses becomes 4 interpolated
    targets 11.25 degrees apart (22.5 is still over 15), ending exactly at the pose
    (hand-checked), across the +-pi seam too."""
    from cpp_rl.contact.mujoco import MujocoContact

    b = MujocoContact.__new__(MujocoContact)  # the interpolation only: no simulation needed
    b.envs = [_FakeEnv(stretch=1.0)]  # an isotropic map: the tool turns as the UV heading
    b.max_turn, b.last = [np.radians(15.0)], [np.array([0.0, 0.0, 0.0])]
    subs = np.array(b._substeps(0, np.array([0.03, 0.0, np.radians(45.0)])))
    np.testing.assert_allclose(subs, [[0.0075, 0, np.radians(11.25)],
                                      [0.015, 0, np.radians(22.5)],
                                      [0.0225, 0, np.radians(33.75)],
                                      [0.03, 0, np.radians(45)]], atol=1e-12)
    assert len(b._substeps(0, np.array([0.05, 0.0, np.radians(55.0)]))) == 1  # 10 degrees
    b.last = [np.array([0.0, 0.0, np.radians(170.0)])]
    subs = np.array(b._substeps(0, np.array([0.0, 0.0, np.radians(-170.0)])))  # +20 degrees
    np.testing.assert_allclose(subs[:, 2], [np.radians(180.0) - 2 * np.pi, np.radians(-170)],
                               atol=1e-12)
    b.max_turn = [0.0]  # off: one control step whatever the turn
    assert len(b._substeps(0, np.array([0.0, 0.0, 2.0]))) == 1


def test_a_jump_of_the_tool_frame_is_spread_over_turns_in_place():
    """Where the frame itself jumps (here by 60 degrees at u = 0.5, as between two stretched
    faces), halving the move cannot shrink the jump: MujocoContact._targets turns the tool in
    place at the pose beyond it, 15 degrees a control step (hand-checked: 15, 30, 45, then the
    pose's own 60), and leaves every other step to its pose's own frame."""
    from scipy.spatial.transform import Rotation

    from cpp_rl.contact.mujoco import MujocoContact

    def tool_rotations(pose):
        pose = np.asarray(pose, np.float64).reshape(-1, 3)
        return Rotation.from_euler("z", np.where(pose[:, 0] < 0.5, 0.0, np.radians(60.0))
                                   [:, None]).as_matrix()

    b = MujocoContact.__new__(MujocoContact)
    b.envs = [type("Env", (), {"task": type("Task", (), {
        "tool_rotations": staticmethod(tool_rotations)})()})()]
    b.max_turn, b.last = [np.radians(15.0)], [np.array([0.0, 0.0, 0.0])]
    targets = b._targets(0, np.array([1.0, 0.0, 0.0]))
    overrides = [rot for _, rot in targets if rot is not None]
    yaws = [np.degrees(Rotation.from_matrix(r).as_euler("xyz")[2]) for r in overrides]
    np.testing.assert_allclose(yaws, [15.0, 30.0, 45.0], atol=1e-9)
    assert targets[-1][1] is None and np.allclose(targets[-1][0], [1.0, 0.0, 0.0])
    first = next(k for k, (_, rot) in enumerate(targets) if rot is not None)
    assert targets[first][0][0] >= 0.5 > targets[first - 1][0][0]  # at the pose beyond it
    b.last = [np.array([0.0, 0.0, 0.0])]
    assert all(rot is None for _, rot in b._targets(0, np.array([0.4, 0.0, 0.0])))


class _FakeEnv:
    """A flat map stretched ``stretch`` times along v: UV heading h points the tool at yaw
    atan2(stretch sin h, cos h) in 3D."""

    def __init__(self, stretch: float) -> None:
        from scipy.spatial.transform import Rotation

        def tool_rotations(pose):
            pose = np.asarray(pose, np.float64).reshape(-1, 3)
            yaw = np.arctan2(stretch * np.sin(pose[:, 2]), np.cos(pose[:, 2]))
            return Rotation.from_euler("z", yaw[:, None]).as_matrix()

        self.task = type("Task", (), {"tool_rotations": staticmethod(tool_rotations)})()


def test_turns_are_bounded_in_3d_where_the_map_stretches():
    """On a map stretched 10x along v, turning the UV heading from -20 to +20 degrees turns the
    tool from -74.5 to +74.5 degrees (atan(10 tan 20)): split into steps of at most 15 degrees
    of the tool, not of the heading."""
    from scipy.spatial.transform import Rotation

    from cpp_rl.contact.mujoco import MujocoContact

    b = MujocoContact.__new__(MujocoContact)
    b.envs, b.max_turn = [_FakeEnv(stretch=10.0)], [np.radians(15.0)]
    b.last = [np.array([0.0, 0.0, np.radians(-20.0)])]
    subs = np.array(b._substeps(0, np.array([0.02, 0.0, np.radians(20.0)])))
    np.testing.assert_allclose(subs[-1], [0.02, 0.0, np.radians(20.0)])
    frames = b.envs[0].task.tool_rotations(np.vstack([[0.0, 0.0, np.radians(-20.0)], subs]))
    steps = Rotation.from_matrix(np.einsum("kji,kjl->kil", frames[:-1], frames[1:])).magnitude()
    assert np.degrees(steps).max() <= 15.0 + 1e-6
    assert np.degrees(steps).sum() == pytest.approx(2 * np.degrees(np.arctan(10 * np.tan(
        np.radians(20.0)))), abs=1e-6)  # the tool turns the short way, once
    assert len(subs) >= 10  # 149 degrees at most 15 a step


@needs_sponge
@pytest.mark.slow
def test_random_45_degree_turns_run_on_bowl3():
    """The agent's action space (+-45 degrees a step) in the simulation of record: on bowl3 a
    random walk trips the 30-degree tracking guard within a few steps when each turn takes one
    control step, and runs through when turns are split (the default)."""
    import torch

    from cpp_rl.contact.mujoco import MujocoContact
    from cpp_rl.envs.kinematics import advance, inside_valid
    from tests.conftest import geometry

    g = geometry("bowl3")
    valid = torch.as_tensor(g.raster.valid)
    result = {}
    for limit in (0.0, 15.0):
        cfg = compose_cfg("object=bowl3", f"contact.max_turn_per_control_deg={limit}")
        b, k = MujocoContact([cfg], [g], [0]), torch.zeros(1, dtype=torch.long)
        rng = np.random.default_rng(0)
        uv, h = torch.zeros(1, 2), torch.zeros(1)
        b.reset(k, k, torch.cat([uv, h[:, None]], 1))
        for _ in range(60):
            omega = torch.tensor([rng.uniform(-1, 1) * np.pi / 4], dtype=torch.float32)
            uv, h, _ = advance(uv, h, omega, 0.02, lambda p: inside_valid(valid, p), np.pi / 4)
            b.touched(k, torch.cat([uv, h[:, None]], 1))
            if b.envs[0].task.failure:
                break
        result[limit] = b.envs[0].task.failure
    assert result[0.0] == "tracking" and result[15.0] is None


@pytest.mark.parametrize("depth, held", [(0.0, [9, 12, 15]), (0.5, [9, 10, 12, 13, 15, 16])])
def test_pins_follow_the_held_fractions(depth, held):
    """Quadratic dof (3 x 3 x 3 nodes, id (ix * 3 + iy) * 3 + iz): the middle 60 % of the long
    edge is the middle column; pinned_depth 0.5 also holds the mid layer, so the held line is
    no longer a hinge."""
    from cpp_rl.config import SpongeConfig
    from cpp_rl.sim.entities import Sponge

    sponge = Sponge(SpongeConfig(pinned_length=0.6, pinned_depth=depth))
    pins = sponge._flexcomp.pin  # the flexcomp's <pin> children
    assert sorted(int(i) for p in pins for i in p.id) == held


def test_pinned_fraction_outside_0_1_is_a_config_error():
    from cpp_rl.config import SpongeConfig
    from cpp_rl.errors import ConfigError

    with pytest.raises(ConfigError, match="pinned_depth"):
        SpongeConfig(pinned_depth=1.5)
