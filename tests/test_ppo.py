"""PPO training (``algo=ppo``, cpp_rl.ppo): config selection, the run end to end, the advantage
from the acting values, checkpoints the sac policy loads, resume, determinism, and (slow) proof
that it learns."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import pytest
import torch

from cpp_rl.errors import ConfigError
from tests.test_train import random_policy_coverage, train_cfg

# A tiny agent and schedule: 4 envs x 8 steps a batch, 3 batches, 2 minibatches x 2 epochs each.
TINY = ["object=plate", "algo=ppo", "model.channels=[4,8,8,8]", "model.features=16",
        "model.heads=[16]", "model.maps.size=16", "model.maps.n_scales=2",
        "algo.ppo.num_envs=4", "env.max_steps=12", "algo.frames_per_batch=32",
        "algo.ppo.minibatch_size=16", "algo.ppo.epochs=2", "algo.total_frames=96",
        "train.eval_every_frames=64", "train.eval_episodes=2", "train.eval_max_steps=8",
        "train.progress=false", "train.threads=1", "logger.log_every_frames=32"]


def run(tmp: Path, *overrides: str) -> dict:
    from cpp_rl.train import train

    return train(train_cfg(*TINY, *overrides), tmp)


def load(path: Path, name: str = "checkpoint.pt") -> dict:
    return torch.load(path / name, weights_only=False)


def assert_same_state(a: dict, b: dict) -> None:
    for group in ("trunk", "actor", "value"):
        sa, sb = a["modules"][group], b["modules"][group]
        assert sa.keys() == sb.keys()
        for k in sa:
            assert torch.equal(sa[k], sb[k]), f"{group}.{k} differs"
    ea, eb = a["optim"]["ppo"]["state"], b["optim"]["ppo"]["state"]
    assert ea.keys() == eb.keys()
    for i in ea:
        for name in ea[i]:
            assert torch.equal(ea[i][name], eb[i][name]), f"optim {i}.{name} differs"


def test_algo_ppo_selects_the_ppo_learner():
    cfg = train_cfg("object=plate", "algo=ppo")
    assert cfg.algo.method == "ppo" and cfg.algo.init_random_frames == 0
    assert cfg.algo.frames_per_batch % cfg.algo.ppo.num_envs == 0
    assert train_cfg("object=plate").algo.method == "sac"  # SAC stays the default


def test_unknown_method_and_bad_ppo_keys_are_clear_errors(tmp_path):
    from cpp_rl.train import train

    with pytest.raises(ConfigError, match="algo.method='nope'.*sac or ppo"):
        train(train_cfg(*TINY, "algo.method=nope"), tmp_path)
    with pytest.raises(ConfigError, match="algo.init_random_frames=32"):
        train(train_cfg(*TINY, "algo.init_random_frames=32"), tmp_path)
    with pytest.raises(ConfigError, match="algo.ppo.minibatch_size"):
        train(train_cfg(*TINY, "algo.ppo.minibatch_size=64"), tmp_path)
    with pytest.raises(ConfigError, match="algo.prior"):
        train(train_cfg(*TINY, "algo.prior=[zigzag]", "algo.prior_frames=64"), tmp_path)
    with pytest.raises(ConfigError, match="algo.ppo.critic_loss"):
        train_cfg(*TINY, "algo.ppo.critic_loss=huber")


def test_ppo_runs_end_to_end_and_the_sac_policy_loads_it(tmp_path):
    """Frames, updates (batches x epochs x minibatches), evaluations, logged PPO terms; the
    checkpoint and best.pt load as the sac policy's agent with the trained weights."""
    from cpp_rl.policies.sac import load_agent

    out = run(tmp_path)
    assert out["frames"] == 96 and out["updates"] == 3 * 2 * 2
    assert [h["frames"] for h in out["history"]] == [64, 96]
    assert 0.0 < out["eval/coverage"] <= 1.0 and out["eval/steps"] == 8
    ck = load(tmp_path)
    assert ck["config"]["algo"]["method"] == "ppo" and ck["config"]["env"]["num_envs"] == 4
    assert set(ck["modules"]) == {"trunk", "actor", "value"} and ck["replay"] is None
    assert set(load(tmp_path, "best.pt")["modules"]) == {"trunk", "actor", "value"}
    # a fine-tune starts from best.pt (its value head too)
    from cpp_rl.train import make_trainer

    tuned = make_trainer(train_cfg(*TINY, f"train.init_from={tmp_path / 'best.pt'}"),
                         tmp_path / "tune")
    best = load(tmp_path, "best.pt")["modules"]
    for k, v in tuned.value.state_dict().items():
        assert torch.equal(v, best["value"][k])
    for name in ("checkpoint.pt", "best.pt"):
        agent, tcfg = load_agent(tmp_path / name)
        state = load(tmp_path, name)["modules"]
        for k, v in agent.actor.state_dict().items():
            assert torch.equal(v, state["actor"][k])
        for k, v in agent.trunk.state_dict().items():
            assert torch.equal(v, state["trunk"][k])
    for term in ("loss_objective", "loss_critic", "entropy", "clip_fraction", "grad_norm"):
        with open(tmp_path / "logs" / "scalars" / f"{term}.csv") as fh:
            rows = list(csv.reader(fh))
        assert rows and all(math.isfinite(float(r[1])) for r in rows)


def test_advantages_reuse_the_acting_values(tmp_path):
    """GAE from the values written while acting (plus the bootstrap and truncated next
    observations) equals GAE from a value forward on every next observation; both losses
    train the shared trunk."""
    from torchrl.objectives.value.functional import generalized_advantage_estimate

    from cpp_rl.ppo import PPOTrainer
    from cpp_rl.train import make_collector

    tr = PPOTrainer(train_cfg(*TINY, "logger=none", "env.max_steps=5"), tmp_path)
    collector = make_collector(tr.cfg, tr.env, tr.collector_policy(), 32, 0, tr.device)
    batch = next(iter(collector))
    collector.shutdown()
    nxt = batch.get("next")
    assert bool(nxt.get("truncated").any())  # 8 steps, episodes of 5: truncations inside
    flat = tr.advantages(batch)
    with torch.no_grad():
        n, t = batch.shape
        obs = nxt.select("coverage", "valid", "uv", "heading").reshape(-1)
        v_next = tr.value(tr.agent.trunk(tr.agent.maps(obs))).get("state_value").reshape(n, t, 1)
        v = tr.value(tr.agent.trunk(tr.agent.maps(
            batch.select("coverage", "valid", "uv", "heading").reshape(-1))))
        torch.testing.assert_close(v.get("state_value").reshape(n, t, 1),
                                   batch.get("state_value"))
        adv, target = generalized_advantage_estimate(
            tr.cfg.algo.gamma, tr.cfg.algo.ppo.gae_lambda, batch.get("state_value"), v_next,
            nxt.get("reward"), nxt.get("done"), nxt.get("terminated"))
    torch.testing.assert_close(flat.get("advantage"), adv.reshape(-1, 1))
    torch.testing.assert_close(flat.get("value_target"), target.reshape(-1, 1))
    # the surrogate and the value loss each reach the trunk
    out = tr.losses(flat[:16])
    trunk = list(tr.agent.trunk.parameters())
    for term in ("loss_objective", "loss_critic"):
        grads = torch.autograd.grad(out[term], trunk, retain_graph=True, allow_unused=True)
        assert any(g is not None and g.abs().sum() > 0 for g in grads), term
    grads = torch.autograd.grad(out["loss_objective"], list(tr.value.parameters()),
                                retain_graph=True, allow_unused=True)
    assert all(g is None or not g.any() for g in grads)  # the surrogate leaves the value head


def test_resume_matches_uninterrupted_and_is_deterministic(tmp_path):
    """Same seed twice: identical networks and optimiser. Interrupted at 64 frames and
    resumed: it continues from the checkpoint's frames and ends identical to the uninterrupted
    run."""
    full = run(tmp_path / "a")
    again = run(tmp_path / "b")
    assert_same_state(load(tmp_path / "a"), load(tmp_path / "b"))
    assert full["eval/coverage"] == again["eval/coverage"]

    half = run(tmp_path / "c", "train.stop_at_frames=64")
    assert half["frames"] == 64 and load(tmp_path / "c")["counters"]["frames"] == 64
    resumed = run(tmp_path / "c")
    assert resumed["frames"] == 96 and resumed["updates"] == full["updates"]
    assert_same_state(load(tmp_path / "a"), load(tmp_path / "c"))
    assert resumed["eval/coverage"] == full["eval/coverage"]
    assert run(tmp_path / "c")["frames"] == 96  # finished: nothing more


def test_threads_are_measured_without_learning(tmp_path):
    import os

    from cpp_rl.ppo import PPOTrainer

    measured = PPOTrainer(train_cfg(*TINY, "logger=none", "train.threads=0"), tmp_path / "a")
    assert measured.threads in (1, os.cpu_count())
    fixed = PPOTrainer(train_cfg(*TINY, "logger=none", "train.threads=1"), tmp_path / "b")
    for a, b in zip(list(measured.agent.trunk.parameters()) + list(measured.value.parameters()),
                    list(fixed.agent.trunk.parameters()) + list(fixed.value.parameters())):
        assert torch.equal(a, b) and a.grad is None
    torch.set_num_threads(1)


# ---------------------------------------------------------------------------- slow
LEARN = ["object=plate", "algo=ppo", "env.max_steps=60", "env.speed=0.06",
         "model.maps.factor=4", "algo.gamma=0.95", "reward=area", "reward.tv=0.0",
         "algo.total_frames=400000", "train.eval_every_frames=50000", "train.eval_episodes=8",
         "train.max_minutes=6", "train.progress=false", "train.threads=1"]


@pytest.mark.slow
def test_ppo_learns_on_a_flat_plate(tmp_path):
    """A few minutes on 2 cores: the trained agent's deterministic coverage at a fixed step
    budget (60 steps) is clearly above the random policy's on the same plate (the setting of
    the slow SAC learning test, with PPO's default rollout)."""
    from cpp_rl.train import train

    cfg = train_cfg(*LEARN)
    out = train(cfg, tmp_path)
    rand = random_policy_coverage(cfg, 8, seed=cfg.seed + 10_000)
    print(f"PPO {out['eval/coverage']:.3f} vs random {rand:.3f} after {out['frames']} frames, "
          f"{out['updates']} updates, {out['elapsed_s']:.0f} s")
    assert out["eval/coverage"] > rand + 0.1
