"""The arm's reachability of a path (cpp_rl.reach): IK on poses in and out of reach, the files
agree, the reach mask pre-covers the pixels out of the arm's reach."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cpp_rl.config import RobotConfig
from cpp_rl.errors import ConfigError, CppRLError
from cpp_rl.export import CSV_COLUMNS
from cpp_rl.reach import (Arm, apply_reach_mask, flange_targets, read_joints_csv, reach_mask,
                          reach_path, solve_poses)
from tests.conftest import compose_cfg

SHOULDER_Z = 0.15675 + 0.11875  # the Jaco's joint 2 above its base (jaco_arm.xml)


def tool_down(points: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """Tool frames pointing straight down (tool z = -world z), turned by ``yaw``."""
    return Rotation.from_euler("XZ", np.stack([np.full(len(yaw), math.pi), yaw], 1)).as_matrix()


def write_path(folder, points: np.ndarray, rot: np.ndarray) -> None:
    quat = Rotation.from_matrix(rot).as_quat(scalar_first=True)
    euler = Rotation.from_matrix(rot).as_euler("XYZ")
    table = np.hstack([points, euler, np.zeros((len(points), 2)), quat])
    np.savetxt(folder / "path.csv", table, delimiter=",", header=",".join(CSV_COLUMNS),
               comments="")


@pytest.fixture(scope="module")
def arm():
    return Arm()


def test_a_pose_in_front_of_the_arm_is_reached_and_one_far_away_is_not(arm):
    robot = RobotConfig()
    points = np.array([[0.45, 0.0, 0.05], [3.0, 0.0, 0.05]])
    fp, fr = flange_targets(points, tool_down(points, np.zeros(2)), robot.flange_offset)
    sol = solve_poses(arm, np.zeros(4), fp, fr, robot)
    assert sol["reachable"].tolist() == [True, False]
    assert sol["pos_err"][0] < 1e-6 and sol["rot_err"][0] < 1e-3
    assert sol["pos_err"][1] > 1.5  # 3 m out: the arm stretches towards it and stops short
    p, r = arm.fk(sol["q"][0])  # the solution's forward kinematics is the flange target
    np.testing.assert_allclose(p, fp[0], atol=1e-6)
    np.testing.assert_allclose(r, fr[0], atol=1e-5)


def test_joints_csv_agrees_with_reach_json(tmp_path):
    # a circle of 40 poses 5 cm above the table in front of the arm, turning with the path,
    # the last 5 poses 2 m away
    theta = np.linspace(0, 2 * math.pi, 40)
    points = np.stack([0.45 + 0.08 * np.cos(theta), 0.08 * np.sin(theta),
                       np.full(40, 0.05)], 1)
    points[-5:, 0] += 2.0
    write_path(tmp_path, points, tool_down(points, theta))
    report = reach_path(tmp_path, RobotConfig(base=[0.0, 0.0, 0.0, 0.0]))
    saved = json.loads((tmp_path / "reach.json").read_text())
    joints = read_joints_csv(tmp_path / "joints.csv")
    assert saved == report
    assert len(joints["t"]) == report["n_poses"] == 40
    assert report["n_unreachable"] == int((joints["reachable"] == 0).sum()) == 5
    assert report["reachable_fraction"] == pytest.approx(35 / 40)
    np.testing.assert_allclose(np.diff(joints["t"]), 0.02)  # the default control step
    ok = joints["reachable"] == 1
    assert joints["pos_err_m"][ok].max() == pytest.approx(report["position_error_m_max"])
    q = np.stack([joints[f"q{i}"] for i in range(1, 7)], 1)
    # no joint moves more than the tool's own turn (9.2 degrees a pose) plus the bound
    assert np.degrees(np.abs(np.diff(q[ok], axis=0))).max() <= (
        RobotConfig().max_joint_step_deg + 360 / 39)
    v = report["joint_velocity"]
    assert v["max_ratio_to_limit"] == pytest.approx(
        np.max(np.degrees(np.abs(np.diff(q[:35], axis=0))) / 0.02 / v["limit_deg_s"]))
    assert report["base"] == {"x": 0.0, "y": 0.0, "z": 0.0, "yaw_deg": 0.0, "searched": False}
    assert v["limit_deg_s"] == pytest.approx([36, 36, 36, 48, 48, 48])  # the arm's actuators


def test_auto_base_reaches_a_small_path(tmp_path):
    theta = np.linspace(0, 2 * math.pi, 30)
    points = np.stack([0.05 * np.cos(theta), 0.05 * np.sin(theta), np.full(30, 0.04)], 1)
    write_path(tmp_path, points, tool_down(points, theta))
    report = reach_path(tmp_path, RobotConfig(search_angles=4, search_poses=8))
    assert report["reachable_fraction"] == 1.0
    assert report["base"]["searched"] and len(report["base"]["candidates"]) == 16
    r = math.hypot(report["base"]["x"], report["base"]["y"])
    assert r == pytest.approx(min(RobotConfig().search_radii, key=lambda x: abs(x - r)))


def test_bad_robot_settings_and_paths_are_clear_errors(tmp_path):
    with pytest.raises(ConfigError, match="robot.base must be auto or x,y,z,yaw_deg"):
        RobotConfig(base=[0.5, 0.0])
    with pytest.raises(ConfigError, match="robot.pos_tol must be a positive number"):
        RobotConfig(pos_tol=0.0)
    with pytest.raises(ConfigError, match="robot.search_angles must be an integer >= 1"):
        RobotConfig(search_angles=0)
    with pytest.raises(CppRLError, match="is not a folder"):
        reach_path(tmp_path / "none", RobotConfig())
    with pytest.raises(CppRLError, match="path.csv. not found; write it"):
        reach_path(tmp_path, RobotConfig())
    assert RobotConfig(base="0.5, 0, 0, 180").base == "0.5, 0, 0, 180"


def test_reach_mask_precovers_exactly_the_pixels_beyond_the_arm(tmp_path):
    """The flat plate (20 cm) with the arm's base 70 cm from its centre: the pixels whose
    surface point lies more than 76 cm from the shoulder are out of reach (the stretched arm
    holding the sponge straight down 10 cm above the surface), those within 74 cm in reach;
    the mask pre-covers the first like a hole and takes them out of the ROI's area."""
    from cpp_rl.geometry.objects import build_geometry

    cfg = compose_cfg("object=plate", "uv.resolution=16", f"cache_dir={tmp_path}")
    g = build_geometry(cfg.object, cfg.uv, cfg.data_dir, cfg.cache_dir, cfg.use_cache)
    robot = RobotConfig(base=[-0.7, 0.0, 0.0, 0.0])
    mask, info = reach_mask(g, robot, stride=1)
    r = g.raster
    d = np.linalg.norm(r.position - [-0.7, 0.0, SHOULDER_Z], axis=-1)
    roi = r.valid & ~r.hole
    assert not (mask & ~roi).any()
    assert mask[roi & (d > 0.76)].all() and (roi & (d > 0.76)).sum() > 20
    assert not mask[roi & (d < 0.74)].any() and (roi & (d < 0.74)).sum() > 20
    masked = apply_reach_mask(g, robot, stride=1)
    assert np.array_equal(masked.raster.hole, r.hole | mask)
    assert masked.raster.roi_area == pytest.approx(r.roi_area - r.area[mask].sum())
    assert masked.info["reach_mask"]["removed_fraction"] == pytest.approx(
        r.area[mask].sum() / r.roi_area)
    assert info["base"] == [-0.7, 0.0, 0.0, 0.0]


def test_object_reach_mask_key_masks_the_geometry(tmp_path):
    from cpp_rl.geometry.objects import build_geometry

    plain = compose_cfg("object=plate", "uv.resolution=16", f"cache_dir={tmp_path}")
    g0 = build_geometry(plain.object, plain.uv, plain.data_dir, plain.cache_dir, True)
    cfg = compose_cfg("object=plate", "uv.resolution=16", f"cache_dir={tmp_path}",
                      "object.reach_mask=true", "object.reach_base=[-0.7,0,0,0]")
    g = build_geometry(cfg.object, cfg.uv, cfg.data_dir, cfg.cache_dir, cfg.use_cache)
    assert 0.2 < g.info["reach_mask"]["removed_fraction"] < 0.9
    assert g.raster.hole.sum() > g0.raster.hole.sum()
    assert g.info["cached"]  # the mask does not change the map's cache key
    with pytest.raises(ConfigError, match="object.reach_base must be auto"):
        compose_cfg("object=plate", "object.reach_base=[1,2]")


def test_plan_with_reach_and_its_video(tmp_path):
    """A short MuJoCo plan, its arm's joints (cpp_rl.plan reach=true's path) and the video of
    the arm wiping it: one frame a step, a still beside it, the arm and the painted coverage in
    the picture."""
    from PIL import Image

    from cpp_rl.plan import run_plan, write_outputs
    from cpp_rl.render import render_video

    cfg = compose_cfg("object=plate", "contact=mujoco", "policy=zigzag", "policy.max_steps=6",
                      "reach=true")
    geometry, episode, metrics = run_plan(cfg)
    write_outputs(tmp_path, geometry, episode, metrics, cfg, figures=False)
    report = reach_path(tmp_path, cfg.robot, cfg.contact.control_step)
    assert report["reachable_fraction"] == 1.0 and report["base"]["searched"]
    info = render_video(cfg, tmp_path, tmp_path / "wipe.gif", width=160, height=120)
    assert info["frames"] == info["steps"] == len(episode.poses)
    gif = Image.open(tmp_path / "wipe.gif")
    assert gif.n_frames == info["frames"] and gif.size == (160, 120)
    still = np.asarray(Image.open(tmp_path / "wipe.png").convert("RGB")).astype(int)
    dark = (still.max(axis=-1) < 60).mean()  # the black arm
    green = ((still[..., 1] > 150) & (still[..., 0] < 120)).sum()  # the painted coverage
    assert dark > 0.01 and green > 0
    with pytest.raises(ConfigError, match="planned with object.name=plate"):
        render_video(compose_cfg("object=bowl3"), tmp_path,
                     tmp_path / "x.gif")
