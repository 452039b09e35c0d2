"""The SPONGE baseline: contact-patch data, the PointNet predictor, the planner.

The unit tests train on patches of the footprint model (milliseconds a press) on the procedural
bowl, since a MuJoCo press costs about a second; the shipped model is trained on MuJoCo presses
(``python -m cpp_rl.policies.sponge generate && python -m cpp_rl.policies.sponge train``), and
the slow test below runs the MuJoCo generation itself.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from cpp_rl.errors import CppRLError
from tests.conftest import compose_cfg, geometry

N_TRAIN, N_TEST = 64, 16


def _footprint_touched(geo, cfg, poses: np.ndarray) -> np.ndarray:
    from cpp_rl.contact.footprint import FootprintContact

    fc = FootprintContact.from_config(cfg, [geo])
    return fc.touched(torch.zeros(len(poses), dtype=torch.long),
                      torch.as_tensor(poses, dtype=torch.float32)).numpy()


@pytest.fixture(scope="module")
def bowl():
    # The unlimited press: whole-rectangle patches, learnable from 64 presses in seconds (the
    # limited press's partial patches need the shipped model's hundreds of MuJoCo presses).
    cfg = compose_cfg("object=bowl_procedural", "contact=footprint", "policy=sponge",
                      "uv.resolution=64", "contact.max_compression=0")
    return cfg, geometry("bowl_procedural", "square", "uv.resolution=64")


@pytest.fixture(scope="module")
def data(bowl):
    from cpp_rl.policies.sponge.dataset import make_samples, press_poses

    cfg, geo = bowl
    poses = press_poses(geo, N_TRAIN + N_TEST, seed=1)
    touched = _footprint_touched(geo, cfg, poses)
    samples = make_samples(geo, poses, touched)
    return poses, touched, samples


@pytest.fixture(scope="module")
def trained(data):
    from cpp_rl.policies.sponge.train import TrainConfig, fit

    _, _, samples = data
    train = samples.subset(np.arange(len(samples)) < N_TRAIN)
    tc = TrainConfig(epochs=25, points=256, batch=16, lr=3e-3, hidden=32, seed=0, threads=1)
    return fit(train, tc)


def test_press_poses_cover_the_roi_and_yaw_range(bowl):
    from cpp_rl.policies.sponge.dataset import press_poses

    _, geo = bowl
    p = press_poses(geo, 500, seed=0)
    assert np.array_equal(p, press_poses(geo, 500, seed=0))  # deterministic
    assert (np.abs(p[:, :2]) <= 1).all()
    assert p[:, 2].min() >= -math.pi / 2 and p[:, 2].max() < math.pi / 2
    R = geo.raster.resolution
    i = np.clip(((p[:, 1] + 1) / 2 * R).astype(int), 0, R - 1)
    j = np.clip(((p[:, 0] + 1) / 2 * R).astype(int), 0, R - 1)
    assert geo.raster.valid[i, j].all()


def test_press_set_round_trip(tmp_path, data):
    from cpp_rl.policies.sponge.dataset import PressSet

    poses, touched, _ = data
    fail = np.array([""] * (len(poses) - 1) + ["tracking"])
    ps = PressSet("bowl_procedural", poses, touched, fail, 12.5, "abc")
    ps.save(tmp_path / "p.npz")
    back = PressSet.load(tmp_path / "p.npz")
    assert np.array_equal(back.touched, touched) and np.array_equal(back.poses, poses)
    assert back.ok.sum() == len(poses) - 1 and back.seconds == 12.5 and back.sim == "abc"


def test_local_cloud_is_in_the_tool_frame(bowl, data):
    from cpp_rl.policies.sponge.dataset import CROP_RADIUS, XYZ_SCALE, ObjectCloud

    _, geo = bowl
    poses, _, samples = data
    cloud = ObjectCloud(geo)
    idx, feat, cond = cloud.local(poses[:1])[0]
    d = np.linalg.norm(cloud.position[idx] - geo.uvmap.point(poses[:1, :2]), axis=1)
    assert d.max() <= CROP_RADIUS + 1e-12
    assert np.allclose(np.linalg.norm(feat[:, :3], axis=1) * XYZ_SCALE, d, atol=1e-5)
    assert np.allclose(np.linalg.norm(feat[:, 3:], axis=1), 1.0, atol=1e-5)
    # the normal at the press point is the tool's -z; gravity is a unit vector
    assert feat[np.argmin(d), 5] < -0.95
    assert np.linalg.norm(cond[:3]) == pytest.approx(1.0, abs=1e-5)
    assert cond[3] == pytest.approx(math.sin(poses[0, 2]), abs=1e-6)
    # the footprint's patch lies inside the crop
    assert samples.inside.min() > 0.99
    assert 0.05 < samples.positive_fraction < 0.8


def test_pointnet_beats_constant_predictor(data, trained):
    from cpp_rl.policies.sponge.train import constant_scores, score

    _, _, samples = data
    pred, hist = trained
    train = samples.subset(np.arange(len(samples)) < N_TRAIN)
    test = samples.subset(np.arange(len(samples)) >= N_TRAIN)
    assert hist["loss"][-1] < 0.7 * hist["loss"][0]
    w = hist["pos_weight"]
    got = score(pred.probabilities(test.features, test.cond), test, pred.threshold, w)
    const = constant_scores(test, train.positive_fraction, w)
    assert got["iou"] > const["iou"] + 0.2, (got, const)
    assert got["iou"] > 0.6
    assert got["bce"] < 0.8 * const["bce"], (got, const)


def test_predictor_save_load_and_masked_batches(tmp_path, data, trained):
    from cpp_rl.policies.sponge.pointnet import ContactPredictor

    _, _, samples = data
    pred, _ = trained
    pred.save(tmp_path / "m.pt")
    back = ContactPredictor.load(tmp_path / "m.pt")
    a = pred.probabilities(samples.features[:5], samples.cond[:5], batch=5)  # padded together
    b = [back.probabilities([f], c[None])[0] for f, c in zip(samples.features[:5],
                                                             samples.cond[:5])]
    for x, y in zip(a, b):
        assert np.allclose(x, y, atol=1e-5)
    assert back.threshold == pred.threshold
    with pytest.raises(CppRLError, match="python -m cpp_rl.policies.sponge generate"):
        ContactPredictor.load(tmp_path / "missing.pt")


def test_tour_poses_hand_case():
    from cpp_rl.policies.sponge.planner import tour_poses

    centres = np.array([[0.0, 0.0], [0.1, 0.0]])
    p = tour_poses(centres, np.array([0.0, 0.0]), 0.02, math.radians(15))
    assert len(p) == 6 and np.allclose(p[:, 1], 0) and np.allclose(p[:, 2], 0)
    assert np.allclose(p[:, 0], np.linspace(0, 0.1, 6))
    # a yaw of 90 degrees at the end: six 15-degree turns in place
    q = tour_poses(centres, np.array([0.0, math.pi / 2]), 0.02, math.radians(15))
    assert len(q) == 12 and np.allclose(q[6:, :2], [0.1, 0.0])
    assert q[-1, 2] == pytest.approx(math.pi / 2)
    # yaw -80 deg at the start = +100: the nearer equivalent is used only at later centres;
    # the first pose is the first press at its own yaw, then the tool turns to the move
    r = tour_poses(centres[::-1], np.array([-math.radians(80), 0.0]), 0.02, math.radians(15),
                   turn_at_centres=False)
    assert r[0, 2] == pytest.approx(-math.radians(80))
    assert np.all(np.abs(np.diff(np.unwrap(r[:, 2]))) <= math.radians(15) + 1e-9)
    assert r[-1, 0] == pytest.approx(0.0) and abs(abs(r[-1, 2]) - math.pi) < 1e-9


def test_sponge_policy_through_the_evaluation_loop(tmp_path, bowl, trained):
    from cpp_rl.evaluate import evaluate
    from cpp_rl.policies.registry import make_policy

    cfg, geo = bowl
    pred, _ = trained
    pred.save(tmp_path / "pointnet.pt")
    cfg.policy.model_path = str(tmp_path / "pointnet.pt")
    policy = make_policy(cfg)
    ep = evaluate(policy, geo, cfg, seed=3)
    info = policy.info
    assert ep.stop_reason == "policy_done"
    assert ep.n_steps == policy.n_planned
    assert info["presses"] >= 3 and info["predicted_coverage"] > 0.95
    assert ep.coverage_ratio[-1] > 0.85
    # consecutive poses: at most one step apart, the tool's yaw at most one turn step apart
    from cpp_rl.metrics import yaw

    d = np.linalg.norm(np.diff(ep.poses[:, :2], axis=0), axis=1)
    assert d.max() <= cfg.env.speed + 1e-9
    dg = np.abs(np.diff(yaw(geo.uvmap, ep.poses)))
    assert dg.max() <= math.radians(cfg.policy.turn_step_deg) + 1e-9
    # every press centre is on the path; the tour is the TSP order
    res = policy.plan_result
    for c in res["uv"]:
        assert np.min(np.linalg.norm(ep.poses[:, :2] - c, axis=1)) < 1e-9
    assert sorted(res["order"].tolist()) == list(range(len(res["uv"])))


def test_held_yaw_turns_only_between_presses(tmp_path, bowl, trained):
    """The held yaw (every move holding it: sponge_steep_deg null) turns the tool by the
    tour's press-to-press turns and nothing else; facing each move turns it several times as
    much on the same presses."""
    from cpp_rl.evaluate import evaluate
    from cpp_rl.policies.registry import make_policy

    cfg, geo = bowl
    pred, _ = trained
    pred.save(tmp_path / "pointnet.pt")
    out = {}
    for heading in ("hold", "motion"):
        c = compose_cfg("object=bowl_procedural", "contact=footprint", "policy=sponge",
                        "uv.resolution=64", "contact.max_compression=0",
                        f"policy.sponge_heading={heading}", "policy.sponge_yaw_tolerance=0",
                        "policy.sponge_turn_cost=0", "policy.sponge_steep_deg=null")
        c.policy.model_path = str(tmp_path / "pointnet.pt")
        policy = make_policy(c)
        ep = evaluate(policy, geo, c, seed=3)
        out[heading] = (ep.metrics(geo, c)["s_dgamma_rad"], policy.info, ep.coverage_ratio[-1])
    (s_hold, info, cov), (s_motion, info_m, _) = out["hold"], out["motion"]
    assert info["presses"] == info_m["presses"]  # the same presses: only the moves differ
    assert s_hold == pytest.approx(info["tour_turn_rad"], rel=1e-3, abs=1e-3)
    assert s_hold < 0.5 * s_motion and cov > 0.85


def test_plan_threshold_shrinks_the_planned_patches(bowl, trained):
    from cpp_rl.geometry.raster import pixel_centers
    from cpp_rl.policies.sponge.dataset import ObjectCloud
    from cpp_rl.policies.sponge.planner import plan_presses

    cfg, geo = bowl
    pred, _ = trained
    cloud = ObjectCloud(geo)
    uv = pixel_centers(geo.raster.resolution).reshape(-1, 2)[cloud.pixels]
    own = plan_presses(cloud, pred, uv, 6, 4, 10, 200, 0)
    same = plan_presses(cloud, pred, uv, 6, 4, 10, 200, 0, threshold=pred.threshold)
    small = plan_presses(cloud, pred, uv, 6, 4, 10, 200, 0, threshold=0.95)
    assert np.array_equal(own["uv"], same["uv"])
    assert len(small["uv"]) > len(own["uv"])
    assert small["gain"].mean() < own["gain"].mean()


def test_sponge_policy_missing_model(tmp_path, bowl):
    from cpp_rl.policies.base import PolicyContext
    from cpp_rl.policies.sponge.planner import SpongePolicy

    cfg, geo = bowl
    cfg.policy.model_path = str(tmp_path / "nope.pt")
    with pytest.raises(CppRLError, match="python -m cpp_rl.policies.sponge train"):
        SpongePolicy(cfg).reset(PolicyContext(geo, cfg, 0))


@pytest.mark.slow
def test_mujoco_generation_resumes(tmp_path):
    from cpp_rl.geometry.objects import build_geometry
    from cpp_rl.policies.sponge.dataset import generate_presses, press_file

    cfg = compose_cfg("object=bowl_procedural")
    geo = build_geometry(cfg.object, cfg.uv, cfg.data_dir, cfg.cache_dir, cfg.use_cache)
    first = generate_presses(cfg, geo, 2, seed=0, cache_dir=tmp_path, save_every=1)
    assert press_file(cfg, 0, tmp_path).is_file()
    assert first.ok.all() and (first.touched.sum(axis=(1, 2)) > 50).all()
    again = generate_presses(cfg, geo, 3, seed=0, cache_dir=tmp_path)  # 2 cached + 1 new
    assert np.array_equal(again.touched[:2], first.touched)
    assert again.seconds > first.seconds


def test_training_needs_generated_presses(tmp_path, bowl):
    from cpp_rl.policies.sponge.dataset import generate_presses

    cfg, geo = bowl
    with pytest.raises(CppRLError, match="python -m cpp_rl.policies.sponge generate"):
        generate_presses(cfg, geo, 5, seed=0, cache_dir=tmp_path, simulate=False)


def test_registry_and_command_line(capsys):
    from cpp_rl.policies.registry import policy_class
    from cpp_rl.policies.sponge.__main__ import main

    assert policy_class("sponge").__module__ == "cpp_rl.policies.sponge.planner"
    with pytest.raises(SystemExit) as exit_:
        main(["--help"])
    assert exit_.value.code == 0
    out = capsys.readouterr().out
    assert "python -m cpp_rl.policies.sponge" in out and "generate,train,evaluate" in out
