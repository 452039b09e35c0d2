"""Training of the SGCNN agent on the batched coverage environment (Hydra main): SAC here,
PPO with ``algo=ppo`` (:mod:`cpp_rl.ppo`, a subclass of :class:`Trainer`).

    python -m cpp_rl.train object=bowl7                     # default preset (CPU layout)
    python -m cpp_rl.train object=plate algo=ppo
    python -m cpp_rl.train experiment=smoke hydra.run.dir=DIR
    python -m cpp_rl.train model=paper64 algo=sac_paper device=cuda
    python -m cpp_rl.train -m object=bowl1,bowl2 reward=paper,area

The primary config is ``conf/train.yaml``: ``conf/config.yaml`` with the footprint contact
backend (``contact=mujoco`` selects the simulation of record) and a run directory
``outputs/train/<object>/<date_time>`` (``hydra.run.dir=DIR`` picks another). Everything a run
writes goes there: ``checkpoint.pt`` (every ``train.checkpoint_every_min`` minutes and at the
end), ``logs/`` (CSV scalars, or the offline wandb run), ``.hydra/`` (the composed config) and
``summary.json`` (the last evaluation). A run directory that already holds a checkpoint is
resumed: networks, optimisers, temperature, replay buffer (``train.checkpoint_buffer``), step
counters, RNG states and the envs' state (footprint backend), so an interrupted run continues
exactly where its last checkpoint was written (the MuJoCo backend's physics state is not
serialisable: its episodes restart on resume). ``train.checkpoint_buffer=false`` leaves the
buffer out (small checkpoints; a resumed run refills it before updating again).

Threads: ``train.threads=0`` (the default) times an update at 1 torch thread and at every core
at the start of each run and keeps the faster (:meth:`Trainer.choose_threads`: on a shared 2-core
machine 2 threads were 0.6-0.8x the time of 1 when it was quiet and 2x when it was loaded);
``train.threads=N`` fixes it. The env's numba kernels use every core (``train.kernel_threads``;
they run while torch waits, so the two do not compete).

The run is assembled from small factories, as TorchRL's sota-implementations are:
:func:`make_env`, :func:`cpp_rl.models.actor_critic.make_agent`, :func:`make_sac_loss`,
:func:`make_sac_optimizers`, :func:`make_replay`, :func:`make_collector`, :func:`make_logger`;
:class:`Timings` sums the named sections (``collect``, ``sample``, ``update``, ``eval``).

One iteration: a TorchRL :class:`~torchrl.collectors.Collector` (the synchronous collector)
steps the N batched envs ``frames_per_batch / N`` times with the policy (maps -> SGCNN ->
TanhNormal; uniform random actions for the first ``init_random_frames``); the frames go into
:class:`cpp_rl.replay.CompactReplay`; then ``utd_ratio * frames_per_batch`` SAC updates run,
each: sample, build the maps of observation and next observation, one trunk forward for each
(the target trunk for the next observation), :class:`~torchrl.objectives.SACLoss`'s Q, actor and
temperature losses, one Adam step per group, :class:`~torchrl.objectives.SoftUpdate` of the
target Q nets and the target trunk (see :mod:`cpp_rl.models.actor_critic` for the weight
sharing).
"""

from __future__ import annotations

import json
import logging
import math
import os
import random
import time
from contextlib import contextmanager
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch
from tensordict import TensorDict

from cpp_rl import kernels
from cpp_rl.config import Config, object_preset, to_container
from cpp_rl.errors import ConfigError
from cpp_rl.io import git_commit
from cpp_rl.replay import NStepReturns

log = logging.getLogger(__name__)

CHECKPOINT = "checkpoint.pt"
BEST = "best.pt"  # the best evaluated agent so far (its networks, no optimiser or buffer)


def eval_rank(row: dict) -> tuple[float, float, float]:
    """How good an evaluation is, larger is better: the share of starts reaching 95 %, then the
    shorter mean length to 95 %, then the mean coverage."""
    length = row.get("length_to_95_m")
    return (row["reached_95"], -(length if length is not None else math.inf), row["coverage"])


def episode_figures(episodes) -> dict[str, float]:
    """An evaluation's figures over ``episodes`` (:class:`cpp_rl.evaluate.Episode`): mean and
    least coverage, mean steps, mean 3D path length (metres, :func:`cpp_rl.export.path_length`
    of the contact points S(u, v)), and for 90 and 95 % the share of episodes reaching it and
    their mean length to it (NaN when none does)."""
    from cpp_rl.export import path_length

    coverage = np.array([ep.coverage_ratio[-1] for ep in episodes])
    out = {"eval/coverage": float(coverage.mean()),
           "eval/steps": float(np.mean([ep.n_steps for ep in episodes])),
           "eval/path_length_m": float(np.mean([path_length(ep.points) for ep in episodes])),
           "eval/coverage_min": float(coverage.min())}
    for pct in (90, 95):
        lengths = [path_length(ep.points[:int(np.argmax(ep.coverage_ratio >= pct / 100)) + 1])
                   for ep in episodes if ep.coverage_ratio[-1] >= pct / 100]
        out[f"eval/reached_{pct}"] = len(lengths) / len(episodes)
        out[f"eval/length_to_{pct}_m"] = float(np.mean(lengths)) if lengths else math.nan
    return out


def eval_row(figures: dict[str, float]) -> dict[str, Any]:
    """:func:`episode_figures` as a record row: the ``eval/`` prefix dropped, NaN as None (a
    length to a coverage that no episode reached), so that it is JSON."""
    return {k.removeprefix("eval/"): None if isinstance(v, float) and math.isnan(v) else v
            for k, v in figures.items()}


def as_list(geometry) -> list:
    """One geometry or a list of them, as a list."""
    return list(geometry) if isinstance(geometry, (list, tuple)) else [geometry]


# ---------------------------------------------------------------------------- small helpers
def resolve_device(name: str) -> torch.device:
    """``auto`` -> CUDA when present, else CPU; otherwise ``torch.device(name)``."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    dev = torch.device(name)
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise ConfigError(f"device={name} but CUDA is not available; use device=auto or cpu")
    return dev


def set_threads(threads: int) -> int:
    """Torch intra-op threads (0: all cores); returns the number set."""
    n = threads if threads > 0 else (os.cpu_count() or 1)
    torch.set_num_threads(n)
    return n


def keep_faster(times: dict[int, float], what: str) -> int:
    """Set torch's threads to the count of ``times`` (threads -> seconds of ``what``) that
    was fastest, log the figures and return it."""
    n = min(times, key=times.get)
    log.info("torch threads: %d (%s: %s)", n, what,
             ", ".join(f"{k} thread{'s' * (k > 1)} {1e3 * v:.0f} ms" for k, v in times.items()))
    return set_threads(n)


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


def rng_state() -> dict:
    out = {"python": random.getstate(), "numpy": np.random.get_state(),
           "torch": torch.get_rng_state()}
    if torch.cuda.is_available():
        out["cuda"] = torch.cuda.get_rng_state_all()
    return out


def set_rng_state(state: dict) -> None:
    random.setstate(state["python"])
    np.random.set_state(state["numpy"])
    torch.set_rng_state(state["torch"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def env_snapshot(env) -> dict | None:
    """The batched env's state: its tensors and start-pose RNG (``None`` for a stateful
    contact backend such as MuJoCo, whose physics cannot be saved)."""
    if hasattr(getattr(env, "backend", None), "reset") or not hasattr(env, "rng"):
        return None
    tensors = {k: v.detach().clone() for k, v in vars(env).items()
               if isinstance(v, torch.Tensor)}
    return {"tensors": tensors, "rng": env.rng.get_state()}


def env_restore(env, snap: dict, collector) -> None:
    """Put ``snap`` back into ``env`` and make ``collector`` continue from that state.

    The collector holds the last observation; :meth:`Collector.reset` refreshes it by
    resetting the env, so for that one call the env's ``_reset`` resets no env (an all-False
    ``_reset`` mask) and just reports the restored state."""
    for k, v in snap["tensors"].items():
        setattr(env, k, v.clone())
    env.rng.set_state(snap["rng"])
    original = env._reset
    n = env.batch_size[0]

    def report(tensordict=None, **kwargs):
        mask = torch.zeros(n, 1, dtype=torch.bool, device=env.device)
        return original(TensorDict(_reset=mask, batch_size=env.batch_size))

    env._reset = report
    try:
        collector.reset()
    finally:
        del env._reset


# ---------------------------------------------------------------------------- the pieces
def make_env(cfg: Config, geometry, device: torch.device):
    """The batched coverage env of ``cfg`` on ``geometry`` (one, or a list: round robin over
    the envs; its contact backend, reward unit and start poses from ``cfg``;
    :func:`cpp_rl.envs.coverage.make_coverage_env`)."""
    from cpp_rl.envs.coverage import make_coverage_env

    return make_coverage_env(cfg, as_list(geometry), device=device)


def make_sac_loss(cfg: Config, agent, action_spec):
    """TorchRL's :class:`~torchrl.objectives.SACLoss` on the agent's actor and twin Q heads
    (automatic temperature, ``algo.*``) and its :class:`~torchrl.objectives.SoftUpdate`."""
    from torchrl.objectives import SACLoss, SoftUpdate

    a = cfg.algo
    loss = SACLoss(agent.actor, agent.qvalue, num_qvalue_nets=a.num_qvalue_nets,
                   loss_function=a.loss_function, alpha_init=a.init_alpha,
                   action_spec=action_spec,
                   target_entropy="auto" if a.target_entropy is None else a.target_entropy)
    loss.make_value_estimator(gamma=a.gamma)
    return loss, SoftUpdate(loss, tau=a.tau)


def make_sac_optimizers(cfg: Config, loss, agent) -> tuple[dict, list, list]:
    """One Adam per parameter group: the critic (the Q heads and the shared trunk, which the Q
    loss trains), the actor, the temperature. Returns ``(optimizers, critic parameters, actor
    parameters)``. Fused Adam: one kernel over all tensors, several times faster than the
    per-tensor loop for the ~1-2 M parameters here."""
    critic = list(loss.qvalue_network_params.values(True, True))
    critic += list(agent.trunk.parameters())
    actor = list(loss.actor_network_params.values(True, True))
    adam = {"lr": cfg.algo.lr, "fused": True}
    optim = {"critic": torch.optim.Adam(critic, **adam),
             "actor": torch.optim.Adam(actor, **adam),
             "alpha": torch.optim.Adam([loss.log_alpha], **adam)}
    return optim, critic, actor


def make_replay(cfg: Config, geometry, device: torch.device):
    """The compact replay buffer (:class:`cpp_rl.replay.CompactReplay`) of ``algo.*`` with the
    model's map layout."""
    from cpp_rl.policies.holes import move_mask
    from cpp_rl.replay import CompactReplay

    a, m = cfg.algo, cfg.model.maps
    # the maps' valid mask, as the env observes it (holes with their margin left out)
    valid = torch.stack([torch.as_tensor(move_mask(cfg, g), dtype=torch.bool)
                         for g in as_list(geometry)])
    return CompactReplay(a.buffer_size, a.storage, valid,
                         (m.n_scales, m.factor, m.size, m.base_extent), device, a.batch_size)


def make_collector(cfg: Config, env, policy, frames: int, random_frames: int,
                   device: torch.device):
    """TorchRL's synchronous :class:`~torchrl.collectors.Collector`: ``frames`` frames in
    batches of ``algo.frames_per_batch``, the first ``random_frames`` with uniform actions."""
    from torchrl.collectors import Collector

    return Collector(env, policy, frames_per_batch=cfg.algo.frames_per_batch,
                     total_frames=frames, init_random_frames=random_frames or None,
                     device=device, reset_at_each_iter=False,
                     auto_register_policy_transforms=False)


def make_logger(cfg: Config, run_dir: Path):
    """TorchRL's CSV or wandb logger in ``run_dir`` (``logger.*``), or None."""
    from torchrl.record.loggers import CSVLogger, WandbLogger

    lc = cfg.logger
    if lc.backend == "none":
        return None
    if lc.backend == "csv":
        return CSVLogger(exp_name="logs", log_dir=str(run_dir))
    if lc.backend == "wandb":
        if lc.mode not in ("offline", "online", "disabled"):
            raise ConfigError(f"logger.mode must be offline, online or disabled, got "
                              f"{lc.mode}")
        os.environ.setdefault("WANDB_MODE", lc.mode)
        return WandbLogger(exp_name=run_dir.name, offline=lc.mode != "online",
                           save_dir=str(run_dir / "logs"), project=lc.project,
                           config=to_container(cfg))
    raise ConfigError(f"unknown logger.backend '{lc.backend}'; use csv, wandb or none")


class Timings(dict):
    """Seconds spent per named section: ``with timings("update"): ...`` adds the block's wall
    time to ``timings["update"]``."""

    @contextmanager
    def __call__(self, name: str):
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self[name] = self.get(name, 0.0) + time.perf_counter() - t0


# ---------------------------------------------------------------------------- state
@dataclass
class Counters:
    frames: int = 0
    updates: int = 0
    episodes: int = 0
    elapsed_s: float = 0.0  # wall time over every segment of the run (a resume starts one)
    eval_s: float = 0.0  # of which evaluating
    update_debt: float = 0.0  # fractional updates owed (utd_ratio * frames - updates)
    last_eval_frames: int = 0
    last_eval_train_s: float = 0.0  # training seconds (evaluations excluded) at the last eval
    last_log_frames: int = 0
    last_ckpt_frames: int = 0


class EpisodeLog:
    """The training episodes since the last log line, and each env's running returns: what
    ``train/episode_*`` averages. Kept in the checkpoint, so that a resumed run logs the same
    figures as an uninterrupted one."""

    TERMS = [("next", f"reward_{t}") for t in ("coverage", "tv", "const", "collision")]

    def __init__(self, n_envs: int) -> None:
        self.ended: dict[str, list[float]] = {"coverage": [], "steps": [], "return": [],
                                              "return_raw": []}
        # per env: the reward the agent learns from (reward.scale) and the same in the
        # terms' own unit (reward.scale=none)
        self.running = torch.zeros(n_envs, dtype=torch.float64)
        self.running_raw = torch.zeros(n_envs, dtype=torch.float64)

    def add(self, batch: TensorDict) -> int:
        """Account a collector batch (N envs, T steps); the number of episodes it ended."""
        n = self.running.shape[0]
        nxt = batch.get("next")
        done = nxt.get("done").reshape(-1)
        if bool(done.any()):
            self.ended["coverage"] += nxt.get("coverage_ratio").reshape(-1)[done].tolist()
            self.ended["steps"] += nxt.get("step_count").reshape(-1)[done].float().tolist()
        reward = nxt.get("reward").reshape(n, -1).double()
        raw = sum(nxt.get(k[1]).reshape(n, -1).double() for k in self.TERMS)
        dones = nxt.get("done").reshape(n, -1)
        for t in range(reward.shape[1]):
            self.running += reward[:, t]
            self.running_raw += raw[:, t]
            ended = dones[:, t]
            if bool(ended.any()):
                self.ended["return"] += self.running[ended].tolist()
                self.ended["return_raw"] += self.running_raw[ended].tolist()
                self.running[ended] = 0.0
                self.running_raw[ended] = 0.0
        return int(done.sum())

    def flush(self) -> dict[str, float]:
        """The means to log (``train/episode_coverage`` ...; empty when no episode ended),
        and a fresh start."""
        if not self.ended["coverage"]:
            return {}
        out = {f"train/episode_{k}": float(np.mean(v)) for k, v in self.ended.items()}
        for v in self.ended.values():
            v.clear()
        return out

    def state_dict(self) -> dict:
        return {"ended": {k: list(v) for k, v in self.ended.items()},
                "running": self.running.clone(), "running_raw": self.running_raw.clone()}

    def load_state_dict(self, state: dict) -> None:
        self.ended = {k: list(v) for k, v in state["ended"].items()}
        self.running, self.running_raw = state["running"].clone(), state["running_raw"].clone()


class Trainer:
    """SAC on the coverage env (see the module docstring). ``Trainer(cfg, run_dir).run()``;
    ``announce`` receives the lines a user must see (where the run writes, the final figures):
    ``log.info`` by default, stdout from the CLI."""

    def __init__(self, cfg: Config, run_dir: str | Path,
                 announce: Callable[[str], None] | None = None) -> None:
        from cpp_rl.geometry.objects import build_geometry
        from cpp_rl.models.actor_critic import make_agent

        self.cfg, self.run_dir = cfg, Path(run_dir)
        self.announce = announce or log.info
        self.code_revision = git_commit()  # recorded in the checkpoints and the summary
        self.run_dir.mkdir(parents=True, exist_ok=True)
        a, m = cfg.algo, cfg.model
        if a.frames_per_batch % cfg.env.num_envs:
            raise ConfigError(f"algo.frames_per_batch ({a.frames_per_batch}) must be a multiple "
                              f"of env.num_envs ({cfg.env.num_envs})")
        self.device = resolve_device(cfg.device)
        self.threads = set_threads(max(cfg.train.threads, 1))
        if cfg.train.kernel_threads < 0:
            raise ConfigError(f"train.kernel_threads={cfg.train.kernel_threads}: give a thread "
                              f"count, or 0 for all cores")
        kernels.set_threads(cfg.train.kernel_threads)
        seed_everything(cfg.seed)
        # the objects of train.objects (round robin over the envs), else `object` alone
        objects = [object_preset(n) for n in cfg.train.objects] or [cfg.object]
        self.geometries = [build_geometry(o, cfg.uv, cfg.data_dir, cfg.cache_dir,
                                          cfg.use_cache) for o in objects]
        self.geometry = self.geometries[0]
        self.env = make_env(cfg, self.geometries, self.device)
        self.max_turn = math.radians(cfg.env.max_turn_deg)
        self.agent = make_agent(m, self.max_turn, self.device,
                                critic_layer_norm=a.critic_layer_norm)
        self.object_index = self.env.object_index.cpu()  # which object each env holds
        self.prior, self.prior_summary, self.prior_s = None, None, 0.0  # (SAC's prior data)
        self.build_learner()
        self.counters = Counters()
        self.episodes = EpisodeLog(cfg.env.num_envs)
        self.logger = None
        self.last_eval: dict[str, float] = {}
        self.last_eval_objects: dict[str, dict[str, float]] = {}
        self.resumed = False
        self._env_snap: dict | None = None
        ckpt = self.run_dir / CHECKPOINT
        if cfg.train.resume and ckpt.is_file():
            self._load(ckpt)
            self.resumed = True
        else:  # collecting the prior data is part of the run's wall time
            self.counters.elapsed_s += self.prior_s
            if cfg.train.init_from:
                self.init_from(Path(cfg.train.init_from))
        self.timing = Timings(collect=0.0, sample=0.0, update=0.0, eval=0.0)
        # every evaluation, with its time and load (kept across a resume)
        self.history: list[dict[str, float]] = getattr(self, "_history", [])
        if cfg.train.threads == 0:
            self.threads = self.choose_threads()

    def build_learner(self) -> None:
        """The learner's parts: SAC's loss and Polyak updater, its optimisers and the replay
        buffer (a subclass with another learner, :class:`cpp_rl.ppo.PPOTrainer`, overrides
        this, :meth:`learn`, :meth:`update` and the checkpoint's modules)."""
        cfg = self.cfg
        if cfg.algo.method != "sac":
            raise ConfigError(f"algo.method={cfg.algo.method!r}: this is the SAC trainer; build "
                              f"the learner with cpp_rl.train.make_trainer")
        self.loss, self.target_updater = make_sac_loss(cfg, self.agent, self.env.action_spec[0])
        self.optim, self.critic_params, self.actor_params = make_sac_optimizers(
            cfg, self.loss, self.agent)
        self.nstep = NStepReturns(cfg.algo.n_step, cfg.algo.gamma)
        online = cfg
        if cfg.algo.prior and len(self.geometries) > 1:
            raise ConfigError(f"algo.prior={list(cfg.algo.prior)} collects prior data on one "
                              f"object; leave it empty with train.objects")
        if cfg.algo.prior:  # each batch: k rows of prior data, the rest the agent's own
            a = cfg.algo
            if not 0.0 < a.prior_ratio < 1.0:
                raise ConfigError(f"algo.prior_ratio={a.prior_ratio} must lie in (0, 1): the "
                                  f"share of each batch drawn from the prior data")
            k = min(a.batch_size - 1, max(1, round(a.prior_ratio * a.batch_size)))
            self.prior, self.prior_summary, self.prior_s = self.collect_prior(k)
            online = replace(cfg, algo=replace(a, batch_size=a.batch_size - k))
        self.replay = make_replay(online, self.geometries, self.device)

    def collect_prior(self, batch_size: int):
        """The prior buffer of ``algo.prior`` (:func:`cpp_rl.prior.collect_prior`, sampled
        ``batch_size`` rows at a time), its summary and the seconds it took (they count as
        training time). Collected afresh on a resume: the same seed gives the same
        transitions, and the checkpoint stays small."""
        from cpp_rl.prior import collect_prior

        t0 = time.perf_counter()
        replay, summary = collect_prior(self.cfg, self.geometry, self.device, make_env,
                                        make_replay, make_collector, batch_size)
        return replay, summary, time.perf_counter() - t0

    def sample(self) -> TensorDict:
        """A training batch of ``algo.batch_size`` transitions from the agent's replay, or with
        prior data ``round(prior_ratio x batch_size)`` of them from the prior buffer and the
        rest from the agent's (RLPD's symmetric sampling at the default 0.5)."""
        if self.prior is None:
            return self.replay.sample()
        return torch.cat([self.prior.sample(), self.replay.sample()])

    def choose_threads(self, repeats: int = 3) -> int:
        """Time the update's forward and backward on a synthetic batch at 1 and at every core
        (torch intra-op threads), keep the faster and return it. Nothing is learnt: the
        gradients are dropped and no optimiser steps; the global RNG is not used. On a quiet
        2-core machine 2 threads were 0.6-0.8x the time of 1, on a loaded one 2x: the state of
        the machine decides, so it is measured per run (``train.threads=0``)."""
        cores = os.cpu_count() or 1
        if cores == 1 or self.device.type != "cpu":
            return set_threads(1)
        m, b = self.cfg.model.maps, self.cfg.algo.batch_size
        g = torch.Generator().manual_seed(0)
        shape = (b, 3 * m.n_scales, m.size, m.size)
        maps = lambda: torch.rand(shape, generator=g)  # noqa: E731
        batch = TensorDict(
            maps=maps(), action=torch.rand(b, 1, generator=g) - 0.5,
            next=TensorDict(maps=maps(), reward=torch.rand(b, 1, generator=g),
                            done=torch.zeros(b, 1, dtype=torch.bool),
                            terminated=torch.zeros(b, 1, dtype=torch.bool), batch_size=[b]),
            batch_size=[b])
        times = {}
        for n in (1, cores):
            set_threads(n)
            best = math.inf
            for _ in range(repeats + 1):  # the first is a warm-up
                t0 = time.perf_counter()
                with torch.random.fork_rng(devices=[]):
                    q, actor, alpha, _ = self.losses(batch)
                    (q + actor + alpha).backward()
                best = min(best, time.perf_counter() - t0)
                for o in self.optim.values():
                    o.zero_grad(set_to_none=True)
            times[n] = best
        self.thread_times = times
        return keep_faster(times, "an update's forward + backward")

    # ------------------------------------------------------------------ checkpoints
    def _modules_state(self) -> dict:
        # "actor" duplicates the actor's entries of "loss" (the loss shares the actor's
        # parameters) so that a planner can load the policy without building the loss
        return {"trunk": self.agent.trunk.state_dict(),
                "target_trunk": self.agent.target_trunk.state_dict(),
                "actor": self.agent.actor.state_dict(),
                "loss": self.loss.state_dict()}

    def save(self, path: Path | None = None) -> Path:
        """Write the checkpoint atomically (``<run dir>/checkpoint.pt``)."""
        path = path or self.run_dir / CHECKPOINT
        state = {
            "version": 1,
            "config": to_container(self.cfg),
            "code_revision": self.code_revision,
            "modules": self._modules_state(),
            "optim": {k: o.state_dict() for k, o in self.optim.items()},
            "counters": asdict(self.counters),
            "rng": rng_state(),
            "env": env_snapshot(self.env),
            "replay": (self.replay.state_dict() if self.cfg.train.checkpoint_buffer
                       and self.replay is not None else None),
            "last_eval": self.last_eval,
            "history": self.history,
            "episodes": self.episodes.state_dict(),
            "logger": self.logger.state_dict() if self.logger is not None else None,
        }
        tmp = path.with_suffix(".tmp")
        torch.save(state, tmp)
        os.replace(tmp, path)
        self.counters.last_ckpt_frames = self.counters.frames
        return path

    def save_best(self, row: dict) -> Path:
        """Write the agent of the evaluation ``row`` to ``<run dir>/best.pt`` (atomically): the
        trunk and actor weights, the config and the row; loadable by the ``sac`` policy like
        a checkpoint (``policy.checkpoint=RUN/best.pt``)."""
        path = self.run_dir / BEST
        state = {"version": 1, "config": to_container(self.cfg), "eval": row,
                 "code_revision": self.code_revision, "counters": asdict(self.counters),
                 "modules": self._best_modules()}
        tmp = path.with_suffix(".tmp")
        torch.save(state, tmp)
        os.replace(tmp, path)
        return path

    def _best_modules(self) -> dict:
        """What ``best.pt`` keeps: the trunk and actor (what the ``sac`` policy acts with)."""
        return {"trunk": self.agent.trunk.state_dict(), "actor": self.agent.actor.state_dict()}

    def _load_modules(self, mods: dict) -> None:
        """Put the networks of a checkpoint's ``modules`` (:meth:`_modules_state`) back."""
        self.agent.trunk.load_state_dict(mods["trunk"])
        self.agent.target_trunk.load_state_dict(mods["target_trunk"])
        self.loss.load_state_dict(mods["loss"])

    def init_from(self, path: Path) -> None:
        """Start the networks from the checkpoint at ``path`` (``train.init_from``)."""
        key = f"train.init_from={path}"
        if not path.is_file():
            raise ConfigError(f"{key} is not a file; give the checkpoint.pt of a training run")
        try:
            state = torch.load(path, map_location=self.device, weights_only=False)
        except Exception as err:  # not a torch file
            raise ConfigError(f"{key} cannot be read as a checkpoint ({type(err).__name__}); "
                              f"give the checkpoint.pt of a training run") from None
        if not isinstance(state, dict) or "modules" not in state or "config" not in state:
            raise ConfigError(f"{key} is not a cpp_rl.train checkpoint; give the checkpoint.pt "
                              f"of a training run")
        method = state["config"].get("algo", {}).get("method", "sac")
        if method != self.cfg.algo.method:
            raise ConfigError(f"{key} was trained with algo.method={method}, this run is "
                              f"{self.cfg.algo.method}; give a {self.cfg.algo.method} checkpoint")
        try:
            self._load_modules(state["modules"])
        except (KeyError, RuntimeError) as err:
            first = str(err).strip().splitlines()[0]
            raise ConfigError(f"{key} does not fit this run's model ({first}); train with the "
                              f"model config it was trained with") from None
        log.info("networks from %s (%s, %s frames)", path, state["config"]["object"]["name"],
                 state.get("counters", {}).get("frames", "?"))

    def _load(self, path: Path) -> None:
        state = torch.load(path, map_location=self.device, weights_only=False)
        self._load_modules(state["modules"])
        for k, o in self.optim.items():
            o.load_state_dict(state["optim"][k])
        self.counters = Counters(**state["counters"])
        if state.get("replay") is not None:
            self.replay.load_state_dict(state["replay"])
        self.last_eval = state.get("last_eval") or {}
        self._history = state.get("history") or []
        if state.get("episodes") is not None:
            self.episodes.load_state_dict(state["episodes"])
        self._rng = state["rng"]
        self._env_snap = state.get("env")
        self._logger_state = state.get("logger")
        log.info("resumed %s at %d frames, %d updates", path, self.counters.frames,
                 self.counters.updates)

    # ------------------------------------------------------------------ logging
    def _log(self, values: dict[str, float]) -> None:
        if self.logger is None:
            return
        for k, v in values.items():
            self.logger.log_scalar(k, float(v), step=self.counters.frames)

    # ------------------------------------------------------------------ the update
    def losses(self, batch: TensorDict) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor,
                                                  dict]:
        """SAC's Q, actor and temperature losses on a sampled batch (``maps``, ``action``,
        ``next``: ``maps``, ``reward``, ``done``, ``terminated``): one trunk forward on the
        observations (trained through the Q loss only), one target-trunk forward on the next
        observations."""
        agent, loss = self.agent, self.loss
        features = agent.trunk.module(batch.get("maps"))
        with torch.no_grad():
            next_features = agent.target_trunk.module(batch.get(("next", "maps")))
        nxt = batch.get("next")
        td = TensorDict(
            features=features, action=batch.get("action"),
            next=TensorDict(features=next_features, reward=nxt.get("reward"),
                            done=nxt.get("done"), terminated=nxt.get("terminated"),
                            batch_size=batch.batch_size),
            batch_size=batch.batch_size)
        if "steps_to_next_obs" in batch.keys():  # n-step returns: bootstrap with gamma^k
            td.set("steps_to_next_obs", batch.get("steps_to_next_obs"))
        loss_q, _ = loss.qvalue_v2_loss(td)               # trains the Q heads and the trunk
        td_actor = td.clone(False)
        td_actor.set("features", features.detach())       # the actor reads detached features
        loss_actor, meta = loss.actor_loss(td_actor)
        loss_alpha = loss.alpha_loss(meta["log_prob"]).mean()
        return loss_q, loss_actor, loss_alpha, meta

    def collector_policy(self):
        """The policy the collector acts with: maps -> trunk -> actor."""
        return self.agent.policy

    def learn(self, batch: TensorDict) -> dict[str, torch.Tensor] | None:
        """After each collected batch: store it, then ``utd_ratio`` updates a frame once
        ``init_random_frames`` are collected; the last update's statistics (None: none ran)."""
        c, a = self.counters, self.cfg.algo
        ready = self.nstep(batch)  # (n-step returns wait n - 1 steps for their rewards)
        if ready is not None:
            self.replay.extend(ready, self.object_index)
        stats = None
        # (a resume without the buffer, train.checkpoint_buffer=false, refills first)
        if c.frames >= a.init_random_frames and len(self.replay) >= a.batch_size:
            c.update_debt += a.utd_ratio * batch.numel()
            while c.update_debt >= 1.0:
                with self.timing("sample"):
                    sample = self.sample()
                with self.timing("update"):
                    stats = self.update(sample)
                c.update_debt -= 1.0
        return stats

    def update(self, batch: TensorDict) -> dict[str, torch.Tensor]:
        """One SAC update: the three losses, one Adam step each, Polyak targets."""
        agent, loss = self.agent, self.loss
        loss_q, loss_actor, loss_alpha, meta = self.losses(batch)
        for o in self.optim.values():
            o.zero_grad(set_to_none=True)
        (loss_q + loss_actor + loss_alpha).backward()
        clip = self.cfg.algo.grad_clip
        if clip > 0:
            torch.nn.utils.clip_grad_norm_(self.critic_params, clip)
            torch.nn.utils.clip_grad_norm_(self.actor_params, clip)
        for o in self.optim.values():
            o.step()
        self.target_updater.step()
        agent.update_target_trunk(self.cfg.algo.tau)
        self.counters.updates += 1
        return {"loss_qvalue": loss_q.detach(), "loss_actor": loss_actor.detach(),
                "loss_alpha": loss_alpha.detach(), "alpha": loss._alpha.detach(),
                "entropy": -meta["log_prob"].mean()}

    # ------------------------------------------------------------------ evaluation
    @torch.no_grad()
    def evaluate(self) -> dict[str, float]:
        """The current actor as the ``sac`` policy (:class:`cpp_rl.policies.sac.SACPolicy`,
        its mean action) through the one evaluation loop
        (:func:`cpp_rl.evaluate.evaluate_episodes`): on each trained object,
        ``train.eval_episodes`` episodes from the start poses of seeds ``seed + 10_000 + i``
        (the same at every evaluation), each until ``env.target_coverage`` or
        ``train.eval_max_steps`` steps (0: ``env.max_steps``); :func:`episode_figures` over
        all of them. Leaves the training RNG untouched."""
        from cpp_rl.evaluate import evaluate_episodes
        from cpp_rl.policies.sac import SACPolicy

        cfg = self.cfg
        max_steps = cfg.train.eval_max_steps or cfg.env.max_steps
        seeds = [cfg.seed + 10_000 + i for i in range(cfg.train.eval_episodes)]
        t0 = time.perf_counter()
        by_object: dict[str, list] = {}
        with self.timing("eval"), torch.random.fork_rng(devices=[]):
            policy = SACPolicy(cfg, agent=self.agent, deterministic=True)
            for g in self.geometries:
                by_object[g.name] = evaluate_episodes(policy, g, cfg, seeds,
                                                      stop_coverage=cfg.env.target_coverage,
                                                      max_steps=max_steps)
        self.counters.eval_s += time.perf_counter() - t0
        # with several objects, each one's figures too (kept in the history, not logged)
        self.last_eval_objects = ({name: eval_row(episode_figures(eps))
                                   for name, eps in by_object.items()}
                                  if len(by_object) > 1 else {})
        return episode_figures([ep for eps in by_object.values() for ep in eps])

    def _evaluate_and_record(self) -> dict[str, float]:
        """:meth:`evaluate`, logged and appended to :attr:`history` with the frames, updates,
        training minutes (evaluations excluded) and the machine's 1-minute load average."""
        c = self.counters
        train_s = c.elapsed_s - c.eval_s  # (the caller has just brought elapsed_s up to date)
        self.last_eval = self.evaluate()
        self._log(self.last_eval)
        c.last_eval_frames, c.last_eval_train_s = c.frames, train_s
        row = {"frames": c.frames, "updates": c.updates, "train_minutes": round(train_s / 60, 3),
               "load_1min": round(os.getloadavg()[0], 2) if hasattr(os, "getloadavg") else None,
               **eval_row(self.last_eval)}
        if self.last_eval_objects:
            row["objects"] = self.last_eval_objects
        if not self.history or eval_rank(row) > max(map(eval_rank, self.history)):
            self.save_best(row)
        self.history.append(row)
        e = self.last_eval
        log.info("eval at %d frames (%.1f training min, load %s): coverage %.3f, steps %.0f, "
                 "95 %% reached by %.0f %% of starts, length to 95 %% %s", c.frames,
                 train_s / 60, row["load_1min"], e["eval/coverage"], e["eval/steps"],
                 100 * e["eval/reached_95"],
                 "-" if row["length_to_95_m"] is None else f"{row['length_to_95_m']:.3f} m")
        return self.last_eval

    # ------------------------------------------------------------------ the loop
    def run(self) -> dict[str, Any]:
        """Train until ``algo.total_frames`` (or ``train.stop_at_frames`` / ``max_minutes``);
        returns the summary (also written to ``summary.json``)."""
        cfg, a, c = self.cfg, self.cfg.algo, self.counters
        fpb = a.frames_per_batch
        total = a.total_frames - a.total_frames % fpb
        stop = min(total, cfg.train.stop_at_frames or total)
        if self.logger is None:
            self.logger = make_logger(self.cfg, self.run_dir)
            # CSV: continue the same files (appended); a resumed wandb run starts a new run
            if (getattr(self, "_logger_state", None) and self.logger is not None
                    and self.cfg.logger.backend == "csv"):
                try:
                    self.logger.load_state_dict(self._logger_state)
                except (KeyError, ValueError, TypeError) as err:  # another kind: start afresh
                    log.warning("logger state not restored: %s", err)
        remaining = stop - c.frames
        summary_path = self.run_dir / "summary.json"
        self.announce(f"run dir {self.run_dir.resolve()}: checkpoint {CHECKPOINT}, logs "
                      f"{self._log_location()}; device {self.device}, {self.threads} threads "
                      f"(env kernels {kernels.threads()})"
                      + (f"; resumed at {c.frames} frames" if self.resumed else ""))
        if remaining <= 0:
            if not self.last_eval:
                self.last_eval = self.evaluate()
            return self._summary(summary_path)
        init_left = max(0, a.init_random_frames - c.frames)
        init_left = -(-init_left // fpb) * fpb
        collector = make_collector(cfg, self.env, self.collector_policy(), remaining, init_left,
                                   self.device)
        if self.resumed:
            set_rng_state(self._rng)
            if self._env_snap is not None:
                env_restore(self.env, self._env_snap, collector)
            else:
                collector.reset()
        bar = self._progress(stop)
        segment_t0 = time.perf_counter()
        prior_s = 0.0 if self.resumed else self.prior_s  # (part of this segment's budget)
        elapsed0, eval0 = c.elapsed_s, c.eval_s
        last_ckpt_t = time.perf_counter()
        episodes = self.episodes
        stats: dict[str, torch.Tensor] = {}
        batches = iter(collector)
        try:
            while True:
                with self.timing("collect"):
                    batch = next(batches, None)
                if batch is None:
                    break
                c.frames += batch.numel()
                c.episodes += episodes.add(batch)
                stats = self.learn(batch) or stats
                c.elapsed_s = elapsed0 + time.perf_counter() - segment_t0
                if c.frames - c.last_log_frames >= cfg.logger.log_every_frames:
                    values = {k: float(v) for k, v in stats.items()}
                    values.update(episodes.flush())
                    values["train/fps"] = c.frames / max(c.elapsed_s, 1e-9)
                    values["train/updates"] = c.updates
                    self._log(values)
                    c.last_log_frames = c.frames
                every = cfg.train.eval_every_frames
                every_s = 60 * cfg.train.eval_every_min
                train_s = c.elapsed_s - c.eval_s
                if c.frames < stop and (
                        (every and c.frames - c.last_eval_frames >= every)
                        or (every_s and train_s - c.last_eval_train_s >= every_s)):
                    self._evaluate_and_record()
                if bar is not None:
                    bar.update(batch.numel())
                    bar.set_postfix(fps=f"{c.frames / max(c.elapsed_s, 1e-9):.0f}",
                                    cov=f"{batch.get(('next', 'coverage_ratio')).mean():.2f}",
                                    eval=f"{self.last_eval.get('eval/coverage', float('nan')):.2f}")
                out_of_time = (cfg.train.max_minutes > 0 and time.perf_counter() - segment_t0
                               - (c.eval_s - eval0) + prior_s >= 60 * cfg.train.max_minutes)
                due = (time.perf_counter() - last_ckpt_t >= 60 * cfg.train.checkpoint_every_min
                       or (cfg.train.checkpoint_every_frames and
                           c.frames - c.last_ckpt_frames >= cfg.train.checkpoint_every_frames))
                if due and c.frames < stop and not out_of_time:
                    self.save()
                    last_ckpt_t = time.perf_counter()
                if out_of_time:
                    log.info("train.max_minutes reached at %d frames", c.frames)
                    break
        finally:
            collector.shutdown()
            if bar is not None:
                bar.close()
        c.elapsed_s = elapsed0 + time.perf_counter() - segment_t0
        if not self.history or self.history[-1]["frames"] != c.frames:  # not just evaluated
            self._evaluate_and_record()
        c.elapsed_s = elapsed0 + time.perf_counter() - segment_t0
        self.save()
        return self._summary(summary_path)

    def _summary(self, path: Path) -> dict[str, Any]:
        c = self.counters
        train_s = max(c.elapsed_s - c.eval_s, 1e-9)
        summary = {"frames": c.frames, "updates": c.updates, "episodes": c.episodes,
                   "elapsed_s": round(c.elapsed_s, 2), "eval_s": round(c.eval_s, 2),
                   "frames_per_s": round(c.frames / train_s, 2),
                   "updates_per_s": round(c.updates / train_s, 3),
                   "torch_threads": self.threads, "code_revision": self.code_revision,
                   **self.last_eval,
                   "timing_s": {k: round(v, 3) for k, v in self.timing.items()},
                   "history": self.history,
                   **({"prior": self.prior_summary, "prior_s": round(self.prior_s, 2)}
                      if self.prior_summary else {}),
                   "checkpoint": str((self.run_dir / CHECKPOINT).resolve())}
        path.write_text(json.dumps(summary, indent=2) + "\n")
        self.announce(f"{c.frames} frames, {c.updates} updates; eval coverage "
                      f"{self.last_eval.get('eval/coverage', float('nan')):.3f}, steps "
                      f"{self.last_eval.get('eval/steps', float('nan')):.0f}, 3D path "
                      f"{self.last_eval.get('eval/path_length_m', float('nan')):.2f} m; "
                      f"checkpoint {summary['checkpoint']}")
        return summary

    def _log_location(self) -> str:
        b = self.cfg.logger.backend
        if b == "csv":
            return str(self.run_dir / "logs" / "scalars")
        if b == "wandb":
            return f"{self.run_dir / 'logs'} (wandb {self.cfg.logger.mode})"
        return "none"

    def _progress(self, total: int):
        if not self.cfg.train.progress:
            return None
        from tqdm import tqdm

        return tqdm(total=total, initial=self.counters.frames, unit="frame",
                    dynamic_ncols=True, mininterval=1.0)


def make_trainer(cfg: Config, run_dir: str | Path,
                 announce: Callable[[str], None] | None = None) -> Trainer:
    """The trainer of ``algo.method`` (sac: :class:`Trainer`, ppo:
    :class:`cpp_rl.ppo.PPOTrainer`) for ``cfg`` in ``run_dir`` (resuming a checkpoint
    there)."""
    method = cfg.algo.method
    if method == "sac":
        trainer = Trainer
    elif method == "ppo":
        from cpp_rl.ppo import PPOTrainer as trainer
    else:
        raise ConfigError(f"algo.method={method!r} is not a learner; use sac or ppo")
    return trainer(cfg, run_dir, announce)


def train(cfg: Config, run_dir: str | Path,
          announce: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Train with ``cfg`` in ``run_dir`` (:func:`make_trainer`); the summary."""
    return make_trainer(cfg, run_dir, announce).run()



def _main(cfg) -> dict[str, Any]:
    from hydra.core.hydra_config import HydraConfig
    from omegaconf import OmegaConf

    from cpp_rl.cli import announcer

    run_dir = Path(HydraConfig.get().runtime.output_dir)
    try:
        typed = OmegaConf.to_object(cfg)
        return train(typed, run_dir, announce=announcer("cpp_rl.train"))
    except BaseException:
        remove_empty_run_dir(run_dir)
        raise


def remove_empty_run_dir(run_dir: Path, top: Path | None = None) -> bool:
    """After a run that failed before writing anything: remove ``run_dir`` when it holds only
    Hydra's ``.hydra/`` (and empty folders), then its parents that are left empty, up to
    ``top`` (the working directory) exclusive. True if it was removed."""
    import shutil

    run_dir = Path(run_dir).resolve()
    if not run_dir.is_dir():
        return False
    for p in run_dir.iterdir():
        if p.name == ".hydra":
            continue
        if not p.is_dir() or any(f.is_file() for f in p.rglob("*")):
            return False
    shutil.rmtree(run_dir, ignore_errors=True)
    top = Path(top or Path.cwd()).resolve()
    parent = run_dir.parent
    while parent != top and top in parent.parents:
        try:
            parent.rmdir()  # only when empty
        except OSError:
            break
        parent = parent.parent
    return not run_dir.exists()


def main() -> None:
    from cpp_rl.cli import hydra_entry

    hydra_entry("train")(_main)()


if __name__ == "__main__":
    main()
