"""The reward's unit (reward.scale, reward.area_weighted): hand-computed scales, both step paths
scale alike, the raw terms stay in the config's weights."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
import torch

from cpp_rl import kernels
from cpp_rl.config import RewardConfig
from cpp_rl.envs.coverage import make_coverage_env, reward_scales
from cpp_rl.errors import ConfigError
from tests.conftest import compose_cfg, env_rollout, geometry


def test_sweep_and_footprint_scales_of_the_flat_plate_by_hand():
    # plate: 20 cm square on a 128-pixel raster: every pixel is 0.2 / 128 m wide; the sponge's
    # long edge 10.5 cm is 67.2 pixels, its short edge 6.5 cm 41.6 pixels; a step of 0.02 UV
    # units is 0.02 * 64 = 1.28 pixels
    cfg = compose_cfg("object=plate")
    g = geometry("plate")
    px = 0.2 / 128
    sweep, = reward_scales(replace(cfg, reward=replace(cfg.reward, scale="sweep")), [g])
    foot, = reward_scales(replace(cfg, reward=replace(cfg.reward, scale="footprint")), [g])
    none, = reward_scales(replace(cfg, reward=replace(cfg.reward, scale="none")), [g])
    assert 1 / sweep == pytest.approx(0.105 / px * 1.28, rel=1e-3)
    assert 1 / foot == pytest.approx(0.105 / px * 0.065 / px, rel=1e-3)
    assert none == 1.0
    area = replace(cfg, reward=replace(cfg.reward, scale="sweep", area_weighted=True))
    assert reward_scales(area, [g])[0] == sweep  # the terms are in pixels either way


def test_unknown_scale_is_a_clear_error():
    with pytest.raises(ConfigError, match="reward.scale must be sweep, footprint or none"):
        RewardConfig(scale="pixels")


@pytest.mark.parametrize("scale", ["sweep", "none"])
def test_reward_is_the_scaled_sum_of_the_raw_terms(scale, monkeypatch):
    """Both step paths (numba kernels and torch) give the same scaled reward, bit for bit, and
    the reward is the sum of the raw terms times the object's scale."""
    cfg = compose_cfg("object=plate", "contact=footprint", "env.num_envs=4",
                      f"reward.scale={scale}")
    g = geometry("plate")
    factor = reward_scales(cfg, [g])[0]
    outs = []
    for kernel in ([True, False] if kernels.ENABLED else [False]):
        env = make_coverage_env(cfg, [g])
        env._kernel_step = env._kernel_step and kernel
        outs.append(env_rollout(env, 40, seed=3))
    for out in outs:
        raw = (out["reward_coverage"] + out["reward_tv"] + out["reward_const"]
               + out["reward_collision"])
        torch.testing.assert_close(out["reward"], raw * factor)
        assert float(out["reward_coverage"].max()) > 1.0  # the terms stay in pixels
    if len(outs) == 2:
        assert torch.equal(outs[0]["reward"], outs[1]["reward"])


def test_area_weighted_coverage_counts_pixels_by_their_area():
    """With area_weighted the coverage term counts area-weighted pixels: on the flat plate,
    whose pixels all have the same area, the same as the pixel count; the TV stays in pixels."""
    g = geometry("plate")
    px = compose_cfg("object=plate", "contact=footprint", "env.num_envs=2", "reward.scale=none")
    area = compose_cfg("object=plate", "contact=footprint", "env.num_envs=2", "reward=area",
                       "reward.scale=none")
    a = env_rollout(make_coverage_env(px, [g]), 20, seed=1)
    b = env_rollout(make_coverage_env(area, [g]), 20, seed=1)
    assert float(a["reward_coverage"].max()) > 10
    torch.testing.assert_close(b["reward_coverage"], a["reward_coverage"], rtol=1e-3, atol=1e-2)
    torch.testing.assert_close(b["reward_tv"], a["reward_tv"])


def test_turn_cost_is_the_turn_times_its_weight_on_both_step_paths():
    """reward.turn = 0.5: a step turning 0.3 rad costs 0.15 and one asking 2 rad (beyond the
    45-degree bound) costs 0.5 * pi / 4, in the reward's unit; the same on both step paths, and
    reward.turn = 0 leaves the reward as it was."""
    g = geometry("plate")
    omega = torch.tensor([[0.3], [-2.0], [0.0]])
    outs = {}
    for turn in (0.0, 0.5):
        cfg = compose_cfg("object=plate", "contact=footprint", "env.num_envs=3",
                          f"reward.turn={turn}")
        for kernel in ([True, False] if kernels.ENABLED else [False]):
            env = make_coverage_env(cfg, [g])
            env._kernel_step = env._kernel_step and kernel
            env.set_seed(0)
            td = env.reset()
            td["action"] = omega
            outs[turn, kernel] = env.step(td)["next"]
    for kernel in {k for _, k in outs}:
        off, on = outs[0.0, kernel], outs[0.5, kernel]
        assert torch.equal(off["reward_turn"], torch.zeros(3, 1))
        torch.testing.assert_close(on["reward_turn"],
                                   torch.tensor([[-0.15], [-0.5 * math.pi / 4], [0.0]]))
        torch.testing.assert_close(on["reward"], off["reward"] + on["reward_turn"])
    if kernels.ENABLED:
        assert torch.equal(outs[0.5, True]["reward"], outs[0.5, False]["reward"])


def test_negative_turn_cost_is_a_clear_error():
    with pytest.raises(ConfigError, match="reward.turn must be a finite cost >= 0"):
        RewardConfig(turn=-1.0)
