"""The learned agent as a planner: a trained agent (SAC or PPO) behind the :class:`Policy`
interface.

``SACPolicy(cfg)`` loads the shipped agent ``cfg.policy.agent`` (:mod:`cpp_rl.agents`) or
``cfg.policy.checkpoint`` (a ``checkpoint.pt`` or ``best.pt`` written by :mod:`cpp_rl.train`,
any ``algo.method``: both train the same actor), warns when the planned object is not one it
was trained on, rebuilds the agent with the model config stored in it, and each step:

1. builds the egocentric maps of the state exactly as in training
   (:func:`cpp_rl.transforms.maps.egocentric_maps` with the checkpoint's map layout);
2. takes the actor's mean action (TanhNormal, deterministic) or, with
   ``policy.deterministic=false``, a sample drawn from the episode seed;
3. advances with :func:`cpp_rl.envs.kinematics.advance` using the speed rules of
   :class:`cpp_rl.envs.coverage.CoverageEnv`: ``env.speed`` UV units a step, or with
   ``env.speed_unit: metres`` ``env.speed / |J d|`` (J the map's Jacobian at the tool's pixel, d
   the new heading); a move that would leave the valid domain is refused (the heading turns).

It stops (returns ``None``) only when the actor's action is not finite.
"""

from __future__ import annotations

import logging
import math
from pathlib import Path

import numpy as np
import torch

from cpp_rl.envs.kinematics import advance, inside_valid, pixel_of, wrap_angle
from cpp_rl.errors import ConfigError
from cpp_rl.policies.base import PolicyContext, PolicyState

log = logging.getLogger(__name__)


def load_agent(checkpoint: str | Path, device: str | torch.device = "cpu"):
    """The agent (:class:`cpp_rl.models.actor_critic.Agent`) of a training checkpoint and the
    training config (a plain dict) stored in it."""
    from cpp_rl.config import MapsConfig, ModelConfig
    from cpp_rl.models.actor_critic import make_agent

    path = Path(checkpoint).expanduser()
    fix = "give the checkpoint.pt of a run of `python -m cpp_rl.train`"
    if path.is_dir():
        inside = path / "checkpoint.pt"
        hint = f"give the file inside it, policy.checkpoint={inside}" if inside.is_file() else fix
        raise ConfigError(f"policy.checkpoint={path} is a folder, not a checkpoint file; {hint}")
    if not path.is_file():
        raise ConfigError(f"policy.checkpoint={path} does not exist; {fix}")
    try:
        state = torch.load(path, map_location=device, weights_only=False)
    except Exception as err:  # pickle, zip and torch raise many types for a foreign file
        why = " ".join(str(err).split())[:200]  # one line
        raise ConfigError(f"policy.checkpoint={path} is not an agent: it cannot be read as a "
                          f"checkpoint ({type(err).__name__}: {why}); {fix}") from None
    if not isinstance(state, dict) or "modules" not in state or "config" not in state:
        raise ConfigError(f"policy.checkpoint={path} is not a cpp_rl.train checkpoint (no "
                          f"modules and config); {fix}")
    tcfg = state["config"]

    def mismatch(err: Exception) -> ConfigError:
        why = " ".join(str(err).split())[:200]
        return ConfigError(f"policy.checkpoint={path} does not match this version's model "
                           f"({type(err).__name__}: {why}); {fix} of this version")

    try:
        model = dict(tcfg["model"])
        model["maps"] = MapsConfig(**model["maps"])
        model["compile"] = False
        model = ModelConfig(**model)
        max_turn = math.radians(tcfg["env"]["max_turn_deg"])
    except (KeyError, TypeError) as err:
        raise mismatch(err) from None
    agent = make_agent(model, max_turn, device)
    try:
        agent.trunk.load_state_dict(state["modules"]["trunk"])
        agent.actor.load_state_dict(state["modules"]["actor"])
    except (KeyError, RuntimeError) as err:  # a missing module, or tensors of other shapes
        raise mismatch(err) from None
    agent.policy.eval()
    return agent, tcfg


class SACPolicy:
    """A trained SAC agent (see the module docstring)."""

    name = "sac"

    def __init__(self, cfg, agent=None, deterministic: bool | None = None) -> None:
        """``agent``: act with this :class:`~cpp_rl.models.actor_critic.Agent` (a training
        run's current one, as :meth:`cpp_rl.train.Trainer.evaluate` does) instead of loading
        ``cfg.policy.checkpoint``; ``deterministic``: None follows ``cfg.policy.deterministic``.
        """
        self.cfg = cfg
        p = cfg.policy
        if agent is not None:
            self.agent, self.train_cfg = agent, None
        elif p.agent and p.checkpoint:
            raise ConfigError(f"policy.agent={p.agent} and policy.checkpoint={p.checkpoint}: "
                              f"give one of them")
        elif p.agent:
            from cpp_rl.agents import agent_path

            self.agent, self.train_cfg = load_agent(agent_path(p.agent))
        elif not p.checkpoint:
            raise ConfigError("policy=sac needs policy.agent=NAME (a shipped agent: python -m "
                              "cpp_rl.agents lists them) or policy.checkpoint=PATH (the "
                              "checkpoint.pt of a `python -m cpp_rl.train` run)")
        else:
            self.agent, self.train_cfg = load_agent(p.checkpoint)
        if self.train_cfg is not None:
            from cpp_rl.agents import trained_objects

            seen = trained_objects(self.train_cfg)
            if cfg.object.name not in seen:
                log.warning("the agent %s was trained on %s, not on %s: it plans an object it "
                            "never saw", p.agent or p.checkpoint, ", ".join(seen),
                            cfg.object.name)
        self.device = next(self.agent.actor.parameters()).device
        self.max_turn = math.radians(cfg.env.max_turn_deg)
        self.deterministic = bool(cfg.policy.deterministic if deterministic is None
                                  else deterministic)
        self.rng = np.random.default_rng(0)
        self._gen = torch.Generator().manual_seed(0)
        self._valid: torch.Tensor | None = None
        self._jac: torch.Tensor | None = None

    def _inside(self, uv: torch.Tensor) -> torch.Tensor:
        return inside_valid(self._valid, uv)

    def reset(self, ctx: PolicyContext) -> np.ndarray:
        env = self.cfg.env
        self.rng = np.random.default_rng(ctx.seed)
        self._gen = torch.Generator().manual_seed(int(ctx.seed))
        g = ctx.geometry
        # where the tool may go, as in the env: the valid pixels less the holes with a margin
        from cpp_rl.policies.holes import move_mask

        self._valid = torch.as_tensor(np.asarray(move_mask(self.cfg, g), bool))
        self._jac = None
        if env.speed_unit == "metres":
            self._jac = torch.as_tensor(g.uvmap.face_jacobians[g.raster.face.clip(0)],
                                        dtype=torch.float32)
        if env.start == "fixed":
            uv = np.asarray(env.start_uv, np.float64)
            if not bool(self._inside(torch.as_tensor(uv[None], dtype=torch.float32))[0]):
                raise ConfigError(f"env.start_uv={list(env.start_uv)} is outside the valid UV "
                                  f"domain of '{g.name}'; pick a point inside it")
            return np.array([uv[0], uv[1], math.radians(env.start_heading_deg)])
        for _ in range(1000):
            uv = self.rng.uniform(-1.0, 1.0, 2)
            if bool(self._inside(torch.as_tensor(uv[None], dtype=torch.float32))[0]):
                return np.array([uv[0], uv[1], self.rng.uniform(-math.pi, math.pi)])
        raise ConfigError(f"no valid start point found on '{g.name}'; check its UV raster")

    @torch.no_grad()
    def action(self, state: PolicyState) -> float:
        """The angular velocity (radians a step) the actor picks in ``state``."""
        from tensordict import TensorDict

        td = TensorDict(
            coverage=torch.as_tensor(np.asarray(state.coverage, bool))[None],
            valid=self._valid[None],  # where it may go, as the env observes it
            uv=torch.as_tensor(np.asarray(state.uv, np.float32)).reshape(1, 2),
            heading=torch.tensor([[float(state.heading)]], dtype=torch.float32),
            batch_size=[1]).to(self.device)
        td = self.agent.maps(td)
        td = self.agent.trunk(td)
        dist = self.agent.actor.get_dist(td)
        if self.deterministic:
            omega = dist.deterministic_sample
        else:
            with torch.random.fork_rng(devices=[]):
                torch.manual_seed(int(torch.randint(2**62, (1,), generator=self._gen)))
                omega = dist.sample()
        return float(omega.reshape(-1)[0])

    def next_pose(self, state: PolicyState) -> np.ndarray | None:
        omega = self.action(state)
        if not math.isfinite(omega):
            return None
        env = self.cfg.env
        uv = torch.as_tensor(np.asarray(state.uv, np.float32)).reshape(1, 2)
        heading = torch.tensor([float(state.heading)], dtype=torch.float32)
        om = torch.tensor([omega], dtype=torch.float32)
        step = torch.tensor([float(env.speed)])
        if env.speed_unit == "metres":  # as CoverageEnv: speed / |J d| along the new heading
            h = wrap_angle(heading + om.clamp(-self.max_turn, self.max_turn))
            d = torch.stack([torch.cos(h), torch.sin(h)], dim=-1)
            ij = pixel_of(uv, self._jac.shape[0])
            jac = self._jac[ij[:, 0], ij[:, 1]]
            stretch = torch.linalg.vector_norm(jac @ d.unsqueeze(-1), dim=(-2, -1))
            step = env.speed / stretch.clamp_min(1e-6)
        uv, heading, _ = advance(uv, heading, om, step, self._inside, self.max_turn)
        return np.array([float(uv[0, 0]), float(uv[0, 1]), float(heading[0])])
