"""PPO training of the SGCNN agent (``algo=ppo``): :class:`PPOTrainer`.

    python -m cpp_rl.train algo=ppo object=plate
    python -m cpp_rl.train algo=ppo algo.ppo.num_envs=128 algo.frames_per_batch=4096

:class:`PPOTrainer` is :class:`cpp_rl.train.Trainer` with another learner: the env, the agent
(:func:`cpp_rl.models.actor_critic.make_agent`), the collector, the logger, the evaluations
(``best.pt``, ``summary.json``), the time budget, the checkpoints and their resume are the
Trainer's; this module builds the PPO loss and optimiser (:meth:`PPOTrainer.build_learner`) and
the update that runs after each collected batch (:meth:`PPOTrainer.learn`).

The network. One SGCNN trunk forward is shared by the actor and the value: ``maps -> trunk ->
features``, then the agent's actor (``features -> MLP -> TanhNormal``, the SAC actor's own
module, so its weights stay where the ``sac`` policy loads them) and a value head
(``features -> MLP -> state_value``, :func:`make_value_head`). Both losses train the trunk (the
usual shared-trunk PPO; SAC's trunk is trained by its critic only).

One iteration. The collector steps ``algo.ppo.num_envs`` envs (it replaces ``env.num_envs``)
``frames_per_batch / num_envs`` steps with the acting policy ``maps -> trunk -> actor -> value``,
which writes the maps, the sampled action, its log-probability and the state value into the
batch. The advantage (:meth:`PPOTrainer.advantages`) reuses those values: the value of a next
observation is the value acted with at the following step, so only the next observations that
the batch does not act on need a forward, the last step's (the bootstrap) and those of
truncated episodes (their next observation is the final one, the following step's is a reset);
terminated steps do not bootstrap. TorchRL's functional
:func:`~torchrl.objectives.value.functional.generalized_advantage_estimate` gives advantages and
value targets. Then ``algo.ppo.epochs`` passes over the batch in shuffled minibatches of
``algo.ppo.minibatch_size``: the trunk on the stored maps (with gradients), TorchRL's
:class:`~torchrl.objectives.ClipPPOLoss` on the features (clipped surrogate with the ratio
capped at ``algo.ppo.max_ratio``, Monte Carlo entropy bonus of the TanhNormal, value loss), one
Adam step over trunk, actor and value head with the gradient norm clipped.

Threads (``train.threads=0``): :meth:`PPOTrainer.choose_threads` times a rollout's acting
forwards and a batch's minibatch updates at 1 torch thread and at every core and keeps the
faster.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import os
import time
from pathlib import Path
from typing import Callable

import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictSequential
from torch import nn
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator

from cpp_rl.config import Config
from cpp_rl.errors import ConfigError
from cpp_rl.models.actor_critic import MAP_KEYS
from cpp_rl.train import Trainer, keep_faster, set_threads

log = logging.getLogger(__name__)

__all__ = ["PPOTrainer", "make_ppo_actor", "make_ppo_loss", "make_value_head"]

LOG_PROB = "action_log_prob"  # where the acting actor writes log pi(action | obs)


def make_value_head(cfg: Config, device: torch.device) -> ValueOperator:
    """``features -> MLP (algo.ppo.value_heads, or model.heads) -> state_value``."""
    heads = cfg.algo.ppo.value_heads or cfg.model.heads
    mlp = MLP(in_features=cfg.model.features, out_features=1, num_cells=list(heads),
              activation_class=nn.ReLU)
    return ValueOperator(mlp.to(device), in_keys=["features"], out_keys=["state_value"])


def make_ppo_actor(agent) -> ProbabilisticActor:
    """The agent's actor (``features -> loc, scale -> TanhNormal``, the same parameters) that
    also writes the log-probability of the actions it samples (:data:`LOG_PROB`)."""
    prob = agent.actor.module[-1]
    return ProbabilisticActor(agent.actor.module[0], in_keys=["loc", "scale"],
                              spec=agent.actor.spec["action"], distribution_class=TanhNormal,
                              distribution_kwargs=dict(prob.distribution_kwargs),
                              return_log_prob=True)


def make_ppo_loss(cfg: Config, actor: ProbabilisticActor, value: ValueOperator):
    """TorchRL's :class:`~torchrl.objectives.ClipPPOLoss` of ``algo.ppo.*`` on the actor and
    value heads (their input is ``features``; the trunk runs outside the loss, so the modules
    are used as they are: ``functional=False``)."""
    from torchrl.objectives import ClipPPOLoss

    p = cfg.algo.ppo
    loss = ClipPPOLoss(actor, value, clip_epsilon=p.clip_epsilon,
                       entropy_bonus=p.entropy_coef > 0, entropy_coeff=p.entropy_coef,
                       critic_coeff=p.critic_coef, loss_critic_type=p.critic_loss,
                       normalize_advantage=p.normalize_advantage, functional=False,
                       max_importance_ratio=p.max_ratio or None)
    loss.set_keys(sample_log_prob=LOG_PROB)
    return loss


class PPOTrainer(Trainer):
    """PPO on the coverage env (see the module docstring); used as :class:`Trainer` is."""

    def __init__(self, cfg: Config, run_dir: str | Path,
                 announce: Callable[[str], None] | None = None) -> None:
        a, p = cfg.algo, cfg.algo.ppo
        if p.num_envs:
            cfg = dataclasses.replace(cfg, env=dataclasses.replace(cfg.env,
                                                                   num_envs=p.num_envs))
        if a.init_random_frames:
            raise ConfigError(f"algo.init_random_frames={a.init_random_frames}: PPO learns "
                              f"from the policy's own actions only; set it to 0")
        if a.prior:
            raise ConfigError(f"algo.prior={list(a.prior)}: PPO learns on-policy, from its own "
                              f"rollouts only; leave algo.prior empty with algo.method=ppo")
        if p.minibatch_size > a.frames_per_batch:
            raise ConfigError(f"algo.ppo.minibatch_size ({p.minibatch_size}) exceeds "
                              f"algo.frames_per_batch ({a.frames_per_batch}); use at most the "
                              f"batch")
        super().__init__(cfg, run_dir, announce)

    # ------------------------------------------------------------------ the learner
    def build_learner(self) -> None:
        """The value head, the acting policy (maps -> trunk -> actor with log-probability ->
        value), ClipPPOLoss and one Adam over trunk, actor and value head."""
        cfg, agent = self.cfg, self.agent
        self.value = make_value_head(cfg, self.device)
        self.actor = make_ppo_actor(agent)
        self.policy = TensorDictSequential(agent.maps, agent.trunk, self.actor, self.value)
        self.loss = make_ppo_loss(cfg, self.actor, self.value)
        self.params = (list(agent.trunk.parameters()) + list(agent.actor.parameters())
                       + list(self.value.parameters()))
        self.optim = {"ppo": torch.optim.Adam(self.params, lr=cfg.algo.lr, fused=True)}
        # on-policy: no replay buffer and no prior data (the Trainer's loop reads these)
        self.replay = None
        self.prior, self.prior_summary, self.prior_s = None, None, 0.0

    def collector_policy(self):
        return self.policy

    @torch.no_grad()
    def advantages(self, batch: TensorDict) -> TensorDict:
        """GAE of a collected batch (N envs, T steps), flattened to (N T,): ``maps``,
        ``action``, its log-probability, ``state_value`` (all from acting), ``advantage`` and
        ``value_target``. Values of next observations are the following step's acting values,
        except the last step's and truncated steps' (one trunk forward on those)."""
        p = self.cfg.algo.ppo
        nxt = batch.get("next")
        value = batch.get("state_value")
        done, terminated = nxt.get("done"), nxt.get("terminated")
        next_value = torch.zeros_like(value)
        next_value[:, :-1] = value[:, 1:]
        last = torch.zeros_like(done)
        last[:, -1] = True
        need = (~terminated & (done | last)).squeeze(-1)
        if bool(need.any()):
            obs = nxt.select(*MAP_KEYS)[need]
            next_value[need] = self.value(self.agent.trunk(self.agent.maps(obs))).get(
                "state_value")
        from torchrl.objectives.value.functional import generalized_advantage_estimate

        advantage, target = generalized_advantage_estimate(
            self.cfg.algo.gamma, p.gae_lambda, value, next_value, nxt.get("reward"), done,
            terminated, time_dim=-2)
        flat = batch.select("maps", "action", LOG_PROB, "state_value").reshape(-1)
        flat.set("advantage", advantage.reshape(-1, 1))
        flat.set("value_target", target.reshape(-1, 1))
        return flat

    def losses(self, minibatch: TensorDict) -> TensorDict:
        """ClipPPOLoss's terms on a minibatch of :meth:`advantages`: one trunk forward on its
        maps (trained by the surrogate, the entropy bonus and the value loss)."""
        features = self.agent.trunk.module(minibatch.get("maps"))
        td = minibatch.exclude("maps")
        td.set("features", features)
        return self.loss(td)

    def update(self, minibatch: TensorDict) -> dict[str, torch.Tensor]:
        """One PPO step: the loss, one Adam step with the gradient norm clipped."""
        out = self.losses(minibatch)
        total = sum(v for k, v in out.items() if k.startswith("loss_"))
        opt = self.optim["ppo"]
        opt.zero_grad(set_to_none=True)
        total.backward()
        clip = self.cfg.algo.ppo.max_grad_norm
        norm = torch.nn.utils.clip_grad_norm_(self.params, clip if clip > 0 else math.inf)
        opt.step()
        self.counters.updates += 1
        stats = {k: v.detach() for k, v in out.items()
                 if k in ("loss_objective", "loss_critic", "loss_entropy", "entropy",
                          "clip_fraction", "kl_approx", "explained_variance")}
        stats["grad_norm"] = norm.detach()
        return stats

    def learn(self, batch: TensorDict) -> dict[str, torch.Tensor]:
        """After each collected batch: its advantages, then ``algo.ppo.epochs`` shuffled passes
        of minibatch updates (a remainder smaller than a minibatch is left out of each pass).
        Returns the mean of each logged term over the updates."""
        p = self.cfg.algo.ppo
        with self.timing("advantage"):
            flat = self.advantages(batch)
        n = flat.shape[0]
        size = p.minibatch_size
        sums: dict[str, torch.Tensor] = {}
        count = 0
        with self.timing("update"):
            for _ in range(p.epochs):
                perm = torch.randperm(n, device=flat.device)
                for i in range(0, n - size + 1, size):
                    for k, v in self.update(flat[perm[i:i + size]]).items():
                        sums[k] = sums.get(k, 0.0) + v.float().mean()
                    count += 1
        return {k: v / count for k, v in sums.items()}

    def choose_threads(self, repeats: int = 3) -> int:
        """Time what a batch costs at 1 torch thread and at every core, keep the faster and
        return it: a rollout's acting forwards (trunk, actor and value on ``num_envs``
        observations, ``frames_per_batch / num_envs`` times) plus its minibatch updates'
        forward and backward (``epochs x frames_per_batch / minibatch_size``), each timed on
        synthetic maps. Nothing is learnt and the global RNG is not used."""
        cores = os.cpu_count() or 1
        if cores == 1 or self.device.type != "cpu":
            return set_threads(1)
        cfg, p = self.cfg, self.cfg.algo.ppo
        m, n_env, fpb = cfg.model.maps, cfg.env.num_envs, cfg.algo.frames_per_batch
        g = torch.Generator().manual_seed(0)
        b = p.minibatch_size
        maps = lambda k: torch.rand((k, 3 * m.n_scales, m.size, m.size), generator=g)  # noqa
        mini = TensorDict(maps=maps(b), action=0.5 * self.agent.max_turn
                          * (2 * torch.rand(b, 1, generator=g) - 1),
                          state_value=torch.zeros(b, 1),
                          advantage=torch.randn(b, 1, generator=g),
                          value_target=torch.randn(b, 1, generator=g), batch_size=[b])
        mini.set(LOG_PROB, torch.zeros(b))
        obs = TensorDict(maps=maps(n_env), batch_size=[n_env])
        acting = TensorDictSequential(self.agent.trunk, self.actor, self.value)
        steps, updates = fpb // n_env, p.epochs * (fpb // b)
        times = {}
        for n in (1, cores):
            set_threads(n)
            act = upd = math.inf
            for _ in range(repeats + 1):  # the first is a warm-up
                with torch.random.fork_rng(devices=[]):
                    t0 = time.perf_counter()
                    with torch.no_grad():
                        acting(obs.clone())
                    t1 = time.perf_counter()
                    out = self.losses(mini)
                    sum(v for k, v in out.items() if k.startswith("loss_")).backward()
                    t2 = time.perf_counter()
                act, upd = min(act, t1 - t0), min(upd, t2 - t1)
                self.optim["ppo"].zero_grad(set_to_none=True)
            times[n] = steps * act + updates * upd
        self.thread_times = times
        return keep_faster(times, "a batch's acting forwards and updates")

    # ------------------------------------------------------------------ checkpoints
    def _modules_state(self) -> dict:
        # "trunk" and "actor" as the SAC Trainer writes them: the sac policy loads either
        return {"trunk": self.agent.trunk.state_dict(), "actor": self.agent.actor.state_dict(),
                "value": self.value.state_dict()}

    def _best_modules(self) -> dict:
        # with the value head: a PPO fine-tune (train.init_from) can start from best.pt
        return self._modules_state()

    def _load_modules(self, modules: dict) -> None:
        self.agent.trunk.load_state_dict(modules["trunk"])
        self.agent.actor.load_state_dict(modules["actor"])
        self.value.load_state_dict(modules["value"])
