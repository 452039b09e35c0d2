"""Sample efficiency of SAC: n-step returns, prior data from the baselines (RLPD), the critic's
LayerNorm and Q ensemble."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from cpp_rl.errors import ConfigError
from cpp_rl.replay import NStepReturns
from tests.test_train import TINY, train_cfg


def stream(rewards, dones, start=0):
    """A (1 env, T steps) collector batch whose heading counts the steps from ``start``."""
    t = len(rewards)
    idx = torch.arange(start, start + t, dtype=torch.float32).reshape(1, t, 1)
    r = torch.tensor(rewards, dtype=torch.float32).reshape(1, t, 1)
    d = torch.tensor(dones).reshape(1, t, 1)
    cov = torch.zeros(1, t, 2, 2, dtype=torch.bool)
    return TensorDict(
        coverage=cov, uv=idx.expand(1, t, 2).clone(), heading=idx, action=idx.clone(),
        next=TensorDict(coverage=cov.clone(), uv=(idx + 1).expand(1, t, 2).clone(),
                        heading=idx + 1, reward=r, done=d, terminated=d.clone(),
                        batch_size=[1, t]),
        batch_size=[1, t])


def test_n_step_returns_by_hand_across_batches_and_episode_ends():
    ns = NStepReturns(3, 0.5)
    # steps 0..3, the episode ends at step 2: 0 -> 1 + 2/2 + 4/4 over 3 steps; 1 -> 2 + 4/2
    # over 2 (cut by the end); steps 2 and 3 wait for the next batch
    out = ns(stream([1, 2, 4, 8], [False, False, True, False]))
    assert out["next", "reward"].flatten().tolist() == [3.0, 4.0]
    assert out["steps_to_next_obs"].flatten().tolist() == [3.0, 2.0]
    assert out["next", "heading"].flatten().tolist() == [3.0, 3.0]  # s_{t+k}: after step 2
    assert out["next", "done"].flatten().tolist() == [True, True]
    assert out["heading"].flatten().tolist() == [0.0, 1.0]
    out = ns(stream([16, 32, 64, 128], [False] * 4, start=4))
    # step 2: its own end (1 step); 3: 8 + 16/2 + 32/4; 4: 16 + 32/2 + 64/4; 5: 32 + 32 + 32
    assert out["next", "reward"].flatten().tolist() == [4.0, 24.0, 48.0, 96.0]
    assert out["steps_to_next_obs"].flatten().tolist() == [1.0, 3.0, 3.0, 3.0]
    assert out["next", "heading"].flatten().tolist() == [3.0, 6.0, 7.0, 8.0]  # after t + 2
    assert out["heading"].flatten().tolist() == [2.0, 3.0, 4.0, 5.0]


def test_one_step_returns_pass_batches_through():
    b = stream([1, 2], [False, False])
    assert NStepReturns(1, 0.99)(b) is b
    with pytest.raises(ConfigError, match="algo.n_step=0"):
        NStepReturns(0, 0.99)


def test_symmetries_are_the_eight_of_the_square():
    from cpp_rl.prior import symmetries

    path = np.array([[0.5, -0.25], [0.75, 0.0]])
    images = symmetries(path)
    assert len(images) == 8
    assert len({tuple(p.ravel()) for p in images}) == 8
    assert any(np.array_equal(p, path) for p in images)
    assert any(np.array_equal(p, [[-0.25, 0.5], [0.0, 0.75]]) for p in images)  # transposed
    assert any(np.array_equal(p, [[-0.5, 0.25], [-0.75, 0.0]]) for p in images)  # rotated


@pytest.fixture(scope="module")
def plate():
    from cpp_rl.geometry.objects import build_geometry

    cfg = train_cfg("object=plate", "env.num_envs=4")
    return cfg, build_geometry(cfg.object, cfg.uv, cfg.data_dir, cfg.cache_dir, cfg.use_cache)


@pytest.mark.parametrize("name", ["frontier", "zigzag"])
def test_prior_policies_cover_the_plate(plate, name):
    """Meaning: each prior source, acting in the training env, covers the plate to its target
    (95 %) within 600 steps from every one of 4 random starts."""
    from cpp_rl.prior import make_prior_policy
    from cpp_rl.train import make_env

    cfg, geometry = plate
    env = make_env(cfg, geometry, torch.device("cpu"))
    env.set_seed(5)
    policy = make_prior_policy(name, cfg, geometry, env)
    td = env.reset()
    reached = torch.zeros(4, dtype=torch.bool)
    for _ in range(600):
        td = env.step(policy(td))
        reached |= td["next", "done"].reshape(-1)
        assert td["action"].abs().max() <= math.radians(cfg.env.max_turn_deg) + 1e-6
        td = env.step_mdp(td)
    assert bool(reached.all())


def test_prior_sources_fail_clearly(plate):
    from cpp_rl.prior import make_prior_policy
    from cpp_rl.train import make_env

    cfg, geometry = plate
    env = make_env(cfg, geometry, torch.device("cpu"))
    with pytest.raises(ConfigError, match="unknown source 'greedy'"):
        make_prior_policy("greedy", cfg, geometry, env)
    with pytest.raises(ConfigError, match="'spiral' plans on the UV disk"):
        make_prior_policy("spiral", cfg, geometry, env)


def test_training_with_prior_data_n_step_and_a_normalised_ensemble(tmp_path):
    """Prior data (frontier), 3-step returns, a LayerNorm critic of 3 Q nets: the run trains,
    half of each batch comes from the prior buffer, the summary says what the prior data was."""
    from cpp_rl.train import Trainer

    cfg = train_cfg(*TINY, "algo.prior=[frontier]", "algo.prior_frames=64", "algo.n_step=3",
                    "algo.critic_layer_norm=true", "algo.num_qvalue_nets=3")
    trainer = Trainer(cfg, tmp_path)
    assert len(trainer.prior) == 64 - 2 * cfg.env.num_envs  # 3-step: 2 steps an env wait
    assert trainer.loss.num_qvalue_nets == 3
    assert any(isinstance(m, torch.nn.LayerNorm) for m in trainer.agent.qvalue.modules())
    out = trainer.run()
    assert out["updates"] > 0 and out["prior"]["frontier"]["frames"] == 64
    # the online replay holds 3-step transitions: 2 steps of each env still wait
    assert len(trainer.replay) == out["frames"] - 2 * cfg.env.num_envs
    steps = trainer.replay.buffer.storage[torch.arange(len(trainer.replay))]["steps_to_next_obs"]
    assert int(steps.max()) == 3 and int(steps.min()) >= 1
    batch = trainer.sample()
    assert batch.shape[0] == cfg.algo.batch_size and "steps_to_next_obs" in batch.keys()


@pytest.mark.parametrize("override, match", [
    ("algo.prior_frames=0", "needs algo.prior_frames > 0"),
    ("algo.prior_ratio=1.0", "algo.prior_ratio=1.0 must lie in"),
])
def test_prior_settings_are_checked(tmp_path, override, match):
    from cpp_rl.train import Trainer

    cfg = train_cfg(*TINY, "algo.prior=[frontier]", "algo.prior_frames=64", override)
    with pytest.raises(ConfigError, match=match):
        Trainer(cfg, tmp_path)
