"""The one evaluation loop: every registered policy runs through it; its stop rules; its
checks; the MuJoCo backend (slow)."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest

from cpp_rl.errors import CppRLError
from cpp_rl.evaluate import STOP_REASONS, evaluate, make_backend
from cpp_rl.metrics import coverage_ratio
from cpp_rl.policies import known_policies, make_policy
from cpp_rl.policies.registry import _REGISTRY
from tests.conftest import compose_cfg, geometry

BOUNDARY = {"spiral": "disk"}
METRIC_KEYS = {"path_length_m", "coverage", "s_dgamma_rad", "n_steps", "length_to_90_m",
               "length_to_95_m", "coverage_efficiency", "stop_reason", "sim_failure"}


def _skip_reason(name: str) -> str | None:
    module = _REGISTRY[name].split(":")[0]
    if importlib.util.find_spec(module) is None:
        return f"{module} does not exist yet"
    return None


@pytest.mark.parametrize("name", known_policies())
def test_every_registered_policy_runs_through_the_loop(name):
    if (why := _skip_reason(name)) is not None:
        pytest.skip(why)
    boundary = BOUNDARY.get(name, "square")
    agent = ["policy.agent=generalist"] if name == "sac" else []  # the shipped generalist
    cfg = compose_cfg("object=bowl_procedural", f"policy={name}", f"uv={boundary}",
                      "contact=footprint", *agent)
    g = geometry("bowl_procedural", boundary)
    try:
        policy = make_policy(cfg)
        ep = evaluate(policy, g, cfg, max_steps=40)
    except CppRLError as err:  # sponge without a trained model
        if name == "sponge":
            pytest.skip(f"{name} cannot run here: {err}")
        raise
    T = len(ep.poses)
    assert ep.n_steps == T - 1 <= 40
    assert ep.poses.shape == (T, 3) and ep.points.shape == (T, 3)
    assert ep.coverage_ratio.shape == (T,)
    assert np.all(np.diff(ep.coverage_ratio) >= -1e-12)  # coverage never shrinks
    assert np.allclose(ep.points, g.uvmap.point(ep.poses[:, :2]))
    assert ep.coverage.shape == g.raster.valid.shape
    assert ep.coverage_ratio[-1] == pytest.approx(coverage_ratio(ep.coverage, g.raster))
    assert ep.coverage_ratio[-1] == pytest.approx(g.raster.coverage(ep.coverage), rel=3e-3)
    assert ep.stop_reason in STOP_REASONS and not ep.sim_failure
    m = ep.metrics(g, cfg)
    assert METRIC_KEYS <= set(m) and m["policy"] == name and m["backend"] == "footprint"


def test_stop_rules():
    cfg = compose_cfg("object=plate", "contact=footprint")
    g = geometry("plate")
    backend = make_backend(cfg, g)
    full = evaluate(make_policy(cfg), g, cfg, backend=backend)
    assert full.stop_reason == "policy_done"  # the default stop coverage 1.0 runs the plan
    half = evaluate(make_policy(cfg), g, cfg, backend=backend, stop_coverage=0.5)
    assert half.stop_reason == "stop_coverage"
    assert half.coverage_ratio[-1] >= 0.5 > half.coverage_ratio[-2]
    assert np.array_equal(half.poses, full.poses[: len(half.poses)])  # the same plan, cut
    short = evaluate(make_policy(cfg), g, cfg, backend=backend, max_steps=7)
    assert short.stop_reason == "max_steps" and short.n_steps == 7


class _Bad:
    name = "bad"

    def __init__(self, pose):
        self.pose = pose

    def reset(self, ctx):
        return np.zeros(3)

    def next_pose(self, state):
        return self.pose


@pytest.mark.parametrize("pose, match", [([0.0, np.nan, 0.0], "finite"),
                                         ([1.5, 0.0, 0.0], "left the UV domain"),
                                         ([0.0, 0.0], "three finite numbers")])
def test_bad_poses_are_reported(pose, match):
    cfg = compose_cfg("object=plate", "contact=footprint")
    with pytest.raises(CppRLError, match=match):
        evaluate(_Bad(np.array(pose)), geometry("plate"), cfg)


def test_unknown_backend():
    cfg = compose_cfg("object=plate")
    cfg.contact.backend = "nope"
    with pytest.raises(CppRLError, match="use one of flex, flex_solve, footprint, mujoco"):
        make_backend(cfg, geometry("plate"))


@pytest.mark.slow
def test_zigzag_in_the_mujoco_simulation_of_record():
    cfg = compose_cfg("object=plate", "contact=mujoco")
    g = geometry("plate")
    ep = evaluate(make_policy(cfg), g, cfg, max_steps=60)
    assert ep.backend == "mujoco" and ep.n_steps == 60 and not ep.sim_failure
    assert ep.tool_pose.shape == (61, 7)
    # The handle follows the commanded contact points (it sits above them by the sponge).
    assert np.linalg.norm(ep.tool_pose[:, :2] - ep.points[:, :2], axis=1).max() < 0.02
    assert ep.coverage_ratio[-1] > 0.1
