"""SAC training: presets, checkpoints and exact resume, determinism, sweeps, the SAC planner,
and (slow) proof that it learns."""

from __future__ import annotations

import csv
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from cpp_rl.errors import ConfigError

REPO = Path(__file__).resolve().parents[1]

# A tiny agent and schedule: the pipeline end to end in a few seconds.
TINY = ["object=plate", "model.channels=[4,8,8,8]", "model.features=16", "model.heads=[16]",
        "model.maps.size=16", "model.maps.n_scales=2", "env.num_envs=4", "env.max_steps=12",
        "algo.batch_size=16", "algo.buffer_size=2000", "algo.frames_per_batch=16",
        "algo.total_frames=96", "algo.init_random_frames=32", "algo.utd_ratio=0.25",
        "train.eval_every_frames=48", "train.eval_episodes=2", "train.eval_max_steps=8",
        "train.progress=false", "train.threads=1"]


def train_cfg(*overrides: str):
    """The typed config of ``conf/train.yaml`` with ``overrides``."""
    from cpp_rl.config import compose

    return compose(overrides, "train")


def run(tmp: Path, *overrides: str) -> dict:
    from cpp_rl.train import train

    return train(train_cfg(*TINY, *overrides), tmp)


def load(path: Path) -> dict:
    return torch.load(path / "checkpoint.pt", weights_only=False)


def assert_same_state(a: dict, b: dict) -> None:
    for group in ("trunk", "target_trunk", "actor", "loss"):
        sa, sb = a["modules"][group], b["modules"][group]
        assert sa.keys() == sb.keys()
        for k in sa:
            assert torch.equal(sa[k], sb[k]), f"{group}.{k} differs"
    for k in ("critic", "actor", "alpha"):
        ea, eb = a["optim"][k]["state"], b["optim"][k]["state"]
        for i in ea:
            for name in ea[i]:
                assert torch.equal(ea[i][name], eb[i][name]), f"optim {k}.{i}.{name} differs"


def test_train_defaults_to_footprint_and_mujoco_stays_selectable():
    assert train_cfg("object=plate").contact.backend == "footprint"
    assert train_cfg("object=plate", "contact=mujoco").contact.backend == "mujoco"
    smoke = train_cfg("experiment=smoke")
    assert smoke.algo.total_frames == 2048 and smoke.model.name == "cpu16"


def test_training_runs_on_the_flex_solve_backend(tmp_path):
    """The calibrated flex sponge, solved every step, behind the same trainer: collection,
    updates, eval."""
    out = run(tmp_path, "contact=flex_solve")
    assert out["frames"] == 96 and out["updates"] > 0
    assert 0.0 < out["eval/coverage"] <= 1.0
    assert load(tmp_path)["config"]["contact"]["backend"] == "flex_solve"


def test_training_runs_on_outline_tables(tmp_path):
    """The flex backend read from outline tables (coarse ones, built here) trains too."""
    out = run(tmp_path, "contact=flex", "contact.flex.table_stride=16",
              "contact.flex.table_headings=8")
    assert out["frames"] == 96 and out["updates"] > 0
    assert 0.0 < out["eval/coverage"] <= 1.0
    saved = load(tmp_path)["config"]["contact"]
    assert saved["backend"] == "flex" and saved["flex"]["table_outline"] == 16


def test_device_auto():
    from cpp_rl.train import resolve_device

    assert resolve_device("auto").type == ("cuda" if torch.cuda.is_available() else "cpu")
    if not torch.cuda.is_available():
        with pytest.raises(ConfigError, match="CUDA"):
            resolve_device("cuda")


def test_negative_kernel_threads_is_a_clear_error(tmp_path):
    from cpp_rl.train import Trainer

    with pytest.raises(ConfigError, match="train.kernel_threads=-1"):
        Trainer(train_cfg(*TINY, "logger=none", "train.kernel_threads=-1"), tmp_path)


@pytest.mark.parametrize("algo,model", [("sac_cpu", "cpu16"), ("sac_cpu", "cpu32"),
                                        ("sac_paper", "paper64")])
def test_preset_smoke(tmp_path, algo, model):
    """Every algo / model preset with its real network, a few dozen frames and updates."""
    over = [f"algo={algo}", f"model={model}", "object=plate", "env.num_envs=4",
            "env.max_steps=12", "algo.batch_size=16", "algo.buffer_size=1000",
            "algo.frames_per_batch=16", "algo.total_frames=48", "algo.init_random_frames=32",
            "algo.utd_ratio=0.0625", "train.eval_every_frames=0", "train.eval_episodes=1",
            "train.eval_max_steps=6", "train.progress=false"]
    from cpp_rl.train import train

    cfg = train_cfg(*over)
    out = train(cfg, tmp_path)
    assert out["frames"] == 48 and out["updates"] == 2  # 1 update after batches 2 and 3
    assert 0.0 < out["eval/coverage"] <= 1.0 and out["eval/steps"] == 6
    assert out["eval/path_length_m"] > 0.0
    ck = load(tmp_path)
    assert ck["counters"]["frames"] == 48 and ck["config"]["algo"]["name"] == algo
    stored = ck["replay"]["data"]
    assert stored.shape == (48,)  # only the filled part of the buffer
    key = "coverage" if cfg.algo.storage == "packed" else "maps"
    assert key in stored
    with open(tmp_path / "logs" / "scalars" / "eval" / "coverage.csv") as fh:
        rows = list(csv.reader(fh))
    assert len(rows) == 1


def test_weight_sharing_gradients(tmp_path):
    """The Q loss trains the trunk and the Q heads; the actor loss reaches the actor only."""
    from tensordict import TensorDict

    from cpp_rl.train import Trainer

    tr = Trainer(train_cfg(*TINY, "logger=none"), tmp_path)
    n = 8
    g = torch.Generator().manual_seed(0)
    maps = torch.rand(n, 6, 16, 16, generator=g)
    batch = TensorDict(maps=maps, action=torch.rand(n, 1, generator=g) - 0.5,
                       next=TensorDict(maps=maps.flip(0), reward=torch.rand(n, 1, generator=g),
                                       done=torch.zeros(n, 1, dtype=torch.bool),
                                       terminated=torch.zeros(n, 1, dtype=torch.bool),
                                       batch_size=[n]), batch_size=[n])
    trunk = list(tr.agent.trunk.parameters())
    q_params = list(tr.loss.qvalue_network_params.values(True, True))

    def grads(params):
        return [p.grad for p in params]

    loss_q, loss_actor, _, _ = tr.losses(batch)
    loss_actor.backward(retain_graph=True)
    assert all(gr is None or not gr.any() for gr in grads(trunk))
    assert all(gr is None or not gr.any() for gr in grads(q_params))
    assert any(gr is not None and gr.any() for gr in grads(tr.actor_params))
    for p in tr.actor_params:
        p.grad = None
    loss_q.backward()
    assert all(gr is not None and gr.any() for gr in grads(trunk[:2]))
    assert any(gr is not None and gr.any() for gr in grads(q_params))
    assert all(gr is None or not gr.any() for gr in grads(tr.actor_params))


def test_resume_matches_uninterrupted_and_is_deterministic(tmp_path):
    """Same seed twice: identical networks and optimisers. Interrupted at 48 frames (a
    checkpoint, then a new process state) and resumed: identical to the uninterrupted run."""
    full = run(tmp_path / "a")
    again = run(tmp_path / "b")
    assert_same_state(load(tmp_path / "a"), load(tmp_path / "b"))
    assert full["eval/coverage"] == again["eval/coverage"]

    half = run(tmp_path / "c", "train.stop_at_frames=48")
    assert half["frames"] == 48 and load(tmp_path / "c")["counters"]["frames"] == 48
    resumed = run(tmp_path / "c")
    assert resumed["frames"] == 96 and resumed["updates"] == full["updates"]
    assert_same_state(load(tmp_path / "a"), load(tmp_path / "c"))
    assert resumed["eval/coverage"] == full["eval/coverage"]
    assert resumed["eval/path_length_m"] == full["eval/path_length_m"]
    # a finished run resumed again does nothing more
    assert run(tmp_path / "c")["frames"] == 96
    # a ring buffer that wrapped before the interruption (40 < 48 transitions)
    run(tmp_path / "d", "algo.buffer_size=40")
    run(tmp_path / "e", "algo.buffer_size=40", "train.stop_at_frames=48")
    run(tmp_path / "e", "algo.buffer_size=40")
    assert_same_state(load(tmp_path / "d"), load(tmp_path / "e"))


def test_a_resumed_run_logs_what_an_uninterrupted_one_does(tmp_path):
    """The episodes that ended before the checkpoint but were not logged yet, and each env's
    running return, are in the checkpoint: after the resume every train/ figure is logged as
    in the uninterrupted run."""
    often = ["logger.log_every_frames=32", "env.max_steps=5"]  # episodes end inside a log span

    def logged(run_dir: Path, name: str) -> list[list[str]]:
        with open(run_dir / "logs" / "scalars" / "train" / f"{name}.csv") as fh:
            return list(csv.reader(fh))

    run(tmp_path / "a", *often)
    run(tmp_path / "b", *often, "train.stop_at_frames=48")
    run(tmp_path / "b", *often)
    for name in ("episode_coverage", "episode_steps", "episode_return", "episode_return_raw"):
        full = logged(tmp_path / "a", name)
        assert len(full) >= 2 and logged(tmp_path / "b", name) == full, name


def test_init_from_starts_the_networks_of_another_run(tmp_path):
    """train.init_from: a fresh run (counters at 0) whose networks are the other run's; a
    file that is not a checkpoint, another method or another model: one-line errors."""
    from cpp_rl.train import Trainer

    run(tmp_path / "a")
    src = tmp_path / "a" / "checkpoint.pt"
    tr = Trainer(train_cfg(*TINY, f"train.init_from={src}"), tmp_path / "b")
    assert tr.counters.frames == 0 and not tr.resumed
    a = load(tmp_path / "a")["modules"]
    for group, module in (("trunk", tr.agent.trunk), ("target_trunk", tr.agent.target_trunk),
                          ("loss", tr.loss)):
        for k, v in module.state_dict().items():
            assert torch.equal(v, a[group][k]), f"{group}.{k}"
    text = tmp_path / "notes.txt"
    text.write_text("not a checkpoint\n")
    other = tmp_path / "ppo.pt"
    state = load(tmp_path / "a")
    state["config"]["algo"]["method"] = "ppo"
    torch.save(state, other)
    for value, match in ((tmp_path / "none.pt", "is not a file"),
                         (text, "cannot be read as a checkpoint"),
                         (other, "algo.method=ppo"),
                         (src, "does not fit this run's model")):
        extra = ["model.features=24"] if value == src else []
        with pytest.raises(ConfigError, match=match):
            Trainer(train_cfg(*TINY, *extra, f"train.init_from={value}"), tmp_path / "c")


def test_other_seed_differs(tmp_path):
    run(tmp_path / "a", "algo.total_frames=48")
    run(tmp_path / "b", "algo.total_frames=48", "seed=1")
    a, b = load(tmp_path / "a"), load(tmp_path / "b")
    key = next(iter(a["modules"]["trunk"]))
    assert not torch.equal(a["modules"]["trunk"][key], b["modules"]["trunk"][key])


@pytest.mark.parametrize("unit", ["uv", "metres"])
def test_sac_policy_acts_like_the_training_agent(tmp_path, unit):
    """SACPolicy builds the training maps (its mean action on an env state equals the training
    policy's deterministic action there) and moves like the env (same next pose)."""
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from cpp_rl.envs.coverage import make_coverage_env
    from cpp_rl.geometry.objects import build_geometry
    from cpp_rl.policies import PolicyContext, PolicyState, make_policy
    from cpp_rl.policies.sac import load_agent

    run(tmp_path, "algo.total_frames=48", "logger=none")
    speed = "env.speed=0.02" if unit == "uv" else "env.speed=0.004"
    cfg = train_cfg(*TINY, "policy=sac", f"policy.checkpoint={tmp_path / 'checkpoint.pt'}",
                    f"env.speed_unit={unit}", speed)
    policy = make_policy(cfg)
    geo = build_geometry(cfg.object, cfg.uv, cfg.data_dir, cfg.cache_dir, cfg.use_cache)
    start = policy.reset(PolicyContext(geo, cfg, seed=3))
    assert start.shape == (3,)
    env = make_coverage_env(cfg, [geo])
    td = env.reset()
    agent, _ = load_agent(tmp_path / "checkpoint.pt")
    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        ref = agent.policy(td.clone())["action"]
    nxt = env.step(td.clone().set("action", ref))["next"]
    for i in range(env.batch_size[0]):
        state = PolicyState(coverage=td["coverage"][i].numpy(), valid=td["valid"][i].numpy(),
                            uv=td["uv"][i].numpy(), heading=float(td["heading"][i]),
                            step=0, coverage_ratio=float(td["coverage_ratio"][i]))
        assert math.isclose(policy.action(state), float(ref[i, 0]), abs_tol=1e-5)
        pose = policy.next_pose(state)
        assert np.allclose(pose[:2], nxt["uv"][i].numpy(), atol=1e-5)
        assert math.isclose(pose[2], float(nxt["heading"][i]), abs_tol=1e-5)
    with pytest.raises(ConfigError, match="checkpoint"):
        make_policy(train_cfg(*TINY, "policy=sac", "policy.checkpoint=/nonexistent.pt"))


def _cli(args: list[str], timeout: float = 240) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    return subprocess.run([sys.executable, "-m", "cpp_rl.train", *args], cwd=REPO, env=env,
                          capture_output=True, text=True, timeout=timeout, check=False)


def test_a_failed_run_leaves_no_run_directory(tmp_path):
    """A run stopped by bad input before it wrote anything: exit 2, one line, and its run
    directory (Hydra's .hydra/ alone) does not remain."""
    run_dir = tmp_path / "runs" / "plate" / "now"
    res = _cli(["object=plate", "train.kernel_threads=-1", f"hydra.run.dir={run_dir}"],
               timeout=120)
    assert res.returncode == 2 and "train.kernel_threads=-1" in res.stderr
    assert not run_dir.exists()


def test_a_run_directory_with_outputs_is_kept(tmp_path):
    from cpp_rl.train import remove_empty_run_dir

    kept = tmp_path / "a" / "run"
    (kept / ".hydra").mkdir(parents=True)
    (kept / "logs").mkdir()
    (kept / "logs" / "x.csv").write_text("1,2\n")
    assert not remove_empty_run_dir(kept, top=tmp_path) and (kept / "logs" / "x.csv").is_file()
    gone = tmp_path / "b" / "c" / "run"
    (gone / ".hydra").mkdir(parents=True)
    (gone / "logs").mkdir()
    (gone / ".hydra" / "config.yaml").write_text("seed: 0\n")
    assert remove_empty_run_dir(gone, top=tmp_path)
    assert not (tmp_path / "b").exists() and (tmp_path / "a").is_dir()


def test_cli_multirun_basic_launcher(tmp_path):
    """``-m object=plate,disk_plate``: two jobs, each with its own run dir and checkpoint;
    the run says where its checkpoint and logs go."""
    tiny = [a for a in TINY if not a.startswith("object=")]
    res = _cli(["-m", "object=plate,disk_plate", *tiny, "algo.total_frames=32",
                "algo.init_random_frames=16", "train.eval_every_frames=0",
                f"hydra.sweep.dir={tmp_path}"])
    assert res.returncode == 0, res.stderr[-2000:]
    jobs = sorted(p.parent for p in tmp_path.glob("*/checkpoint.pt"))
    assert len(jobs) == 2 and all((j / ".hydra" / "config.yaml").is_file() for j in jobs)
    assert "checkpoint" in res.stdout and "logs" in res.stdout


@pytest.mark.slow
def test_cli_bad_override_one_line(tmp_path):
    res = _cli(["algo=nope", f"hydra.run.dir={tmp_path}"], timeout=60)
    assert res.returncode == 2 and res.stderr.strip().startswith("error: unknown algo 'nope'")


# ---------------------------------------------------------------------------- slow
@pytest.mark.slow
def test_smoke_experiment_cli(tmp_path):
    """``experiment=smoke`` end to end through the CLI: a checkpoint in hydra.run.dir."""
    import time

    t0 = time.perf_counter()
    res = _cli(["experiment=smoke", "train.progress=false", f"hydra.run.dir={tmp_path}"],
               timeout=900)
    assert res.returncode == 0, res.stderr[-2000:]
    assert (tmp_path / "checkpoint.pt").is_file() and (tmp_path / "summary.json").is_file()
    print(f"smoke: {time.perf_counter() - t0:.0f} s")


LEARN = ["object=plate", "env.num_envs=8", "env.max_steps=60", "env.speed=0.06",
         "model.channels=[16,32,32,32]", "model.features=128", "model.heads=[128,128]",
         "model.maps.size=16", "model.maps.factor=4", "algo.batch_size=128",
         "algo.buffer_size=50000", "algo.frames_per_batch=64", "algo.total_frames=20480",
         "algo.init_random_frames=2048", "algo.utd_ratio=0.5", "algo.gamma=0.95",
         "reward=area", "reward.tv=0.0", "train.eval_every_frames=4096",
         "train.eval_episodes=8", "train.max_minutes=9", "train.progress=false",
         "train.threads=1"]


def random_policy_coverage(cfg, episodes: int, seed: int) -> float:
    """Mean coverage of uniformly random omega over ``episodes`` envs, full step budget."""
    import dataclasses

    from cpp_rl.envs.coverage import make_coverage_env

    ecfg = dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, num_envs=episodes),
                               seed=seed)
    env = make_coverage_env(ecfg)
    td = env.reset()
    g = torch.Generator().manual_seed(seed)
    alive = torch.ones(episodes, dtype=torch.bool)
    cov = td["coverage_ratio"].reshape(-1).clone()
    for _ in range(cfg.env.max_steps):
        td["action"] = (torch.rand(episodes, 1, generator=g) * 2 - 1) * env.max_turn
        nxt = env.step(td)["next"]
        cov = torch.where(alive, nxt["coverage_ratio"].reshape(-1), cov)
        alive &= ~nxt["done"].reshape(-1)
        td = nxt.exclude("reward", "done", "terminated", "truncated")
    return float(cov.mean())


@pytest.mark.slow
def test_sac_learns_on_a_flat_plate(tmp_path):
    """At most 10 minutes on 2 cores: the trained agent's deterministic coverage at a fixed
    step budget (60 steps) is clearly above the random policy's on the same plate."""
    from cpp_rl.train import train

    cfg = train_cfg(*LEARN)
    out = train(cfg, tmp_path)
    rand = random_policy_coverage(cfg, 8, seed=cfg.seed + 10_000)
    print(f"SAC {out['eval/coverage']:.3f} vs random {rand:.3f} after {out['frames']} frames, "
          f"{out['updates']} updates, {out['elapsed_s']:.0f} s")
    assert out["eval/coverage"] > rand + 0.1


def test_sac_policy_runs_through_the_evaluation_loop(tmp_path):
    """A trained (tiny) agent is planned like every baseline: the one evaluation loop, the
    footprint backend, its episode and metrics."""
    import numpy as np

    from cpp_rl.evaluate import evaluate
    from cpp_rl.geometry.objects import build_geometry
    from cpp_rl.policies import make_policy

    run(tmp_path, "algo.total_frames=48", "logger=none")
    cfg = train_cfg(*TINY, "policy=sac", f"policy.checkpoint={tmp_path / 'checkpoint.pt'}")
    geo = build_geometry(cfg.object, cfg.uv, cfg.data_dir, cfg.cache_dir, cfg.use_cache)
    ep = evaluate(make_policy(cfg), geo, cfg, max_steps=20)
    assert ep.n_steps == len(ep.poses) - 1 <= 20 and not ep.sim_failure
    assert np.all(np.diff(ep.coverage_ratio) >= -1e-12) and ep.coverage_ratio[-1] > 0
    steps = np.linalg.norm(np.diff(ep.poses[:, :2], axis=0), axis=1)
    assert np.all((np.isclose(steps, cfg.env.speed, atol=1e-5)) | (steps < 1e-9))  # env speed
    turns = np.abs((np.diff(ep.poses[:, 2]) + np.pi) % (2 * np.pi) - np.pi)
    assert np.all(turns <= np.radians(cfg.env.max_turn_deg) + 1e-5)
    m = ep.metrics(geo, cfg)
    assert m["policy"] == "sac" and m["n_steps"] == ep.n_steps


def test_threads_are_measured_without_learning(tmp_path):
    """train.threads=0 times an update at 1 thread and at every core and keeps the faster; the
    measurement trains nothing (the networks equal those of a run that did not measure)."""
    from cpp_rl.train import Trainer

    measured = Trainer(train_cfg(*TINY, "logger=none", "train.threads=0"), tmp_path / "a")
    assert measured.threads in (1, os.cpu_count())
    assert torch.get_num_threads() == measured.threads
    fixed = Trainer(train_cfg(*TINY, "logger=none", "train.threads=1"), tmp_path / "b")
    if (os.cpu_count() or 1) > 1:
        assert set(measured.thread_times) == {1, os.cpu_count()}
    for a, b in zip(measured.agent.trunk.parameters(), fixed.agent.trunk.parameters()):
        assert torch.equal(a, b) and a.grad is None
    torch.set_num_threads(1)


def test_evaluations_history_and_returns(tmp_path):
    """Each evaluation is kept with its frames, training minutes and load; the lengths to 90 %
    and 95 % and the share of starts reaching them are logged; episode returns are logged
    scaled (what the agent learns from) and raw, the scaled one the raw one times the
    object's reward scale."""
    from cpp_rl.envs.coverage import reward_scales
    from cpp_rl.geometry.objects import build_geometry

    cfg = train_cfg(*TINY, "logger.log_every_frames=16", "env.max_steps=6")
    out = run(tmp_path, "logger.log_every_frames=16", "env.max_steps=6")
    hist = out["history"]
    assert [h["frames"] for h in hist] == [48, 96]  # every 48 frames, and at the end
    for h in hist:
        assert {"updates", "train_minutes", "load_1min", "coverage", "steps", "reached_90",
                "reached_95", "length_to_90_m", "length_to_95_m"} <= set(h)
        assert 0.0 <= h["reached_95"] <= h["reached_90"] <= 1.0
        assert (h["length_to_95_m"] is None) == (h["reached_95"] == 0.0)
    assert hist[0]["train_minutes"] <= hist[1]["train_minutes"]
    # the best evaluation's agent is kept and loads as the sac policy's checkpoint
    from cpp_rl.policies.sac import load_agent
    from cpp_rl.train import eval_rank

    best = torch.load(tmp_path / "best.pt", weights_only=False)
    assert best["eval"] == max(hist, key=eval_rank)
    agent, _ = load_agent(tmp_path / "best.pt")
    assert agent.actor is not None
    assert out["frames_per_s"] > 0 and out["updates_per_s"] > 0 and out["torch_threads"] == 1

    def logged(name):
        with open(tmp_path / "logs" / "scalars" / "train" / f"{name}.csv") as fh:
            return [float(r[1]) for r in csv.reader(fh)]

    scaled, raw = logged("episode_return"), logged("episode_return_raw")
    assert len(scaled) == len(raw) > 0
    g = build_geometry(cfg.object, cfg.uv, cfg.data_dir, cfg.cache_dir, cfg.use_cache)
    factor = reward_scales(cfg, [g])[0]
    np.testing.assert_allclose(scaled, np.array(raw) * factor, rtol=1e-4)
