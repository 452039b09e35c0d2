"""Prior data for SAC: episodes of the registered baselines, run in the training env.

RLPD (Ball et al. 2023, "Efficient Online Reinforcement Learning with Offline Data") trains SAC
on batches drawn half from the agent's own replay and half from a fixed buffer of prior
transitions, with a LayerNorm in the critic. Here the prior transitions come from the
baselines, driven through the very env the agent trains in (same contact backend, same reward,
same random starts), so they are ordinary env transitions: ``(state, omega, reward, next
state)``.

The baselines plan poses, the env takes an angular velocity; each is turned into a TorchRL
policy on the env's observation (``coverage``, ``valid``, ``uv``, ``heading``,
``step_count`` -> ``action``):

* ``zigzag`` / ``spiral``: the planner's UV path, followed by pure pursuit (steer towards the
  path point ``lookahead`` steps past the nearest one, the turn clipped to the env's bound).
  Each env episode starts at a random pose, so each episode follows one of the path's eight
  square symmetries (mirrors and transposes of UV; the spiral's disk is symmetric too) and one of
  a few lane overlaps, the one whose start lies nearest: the approach is short and the
  episodes differ. When the path is done the frontier follower takes over.
* ``frontier``: a greedy frontier follower: the turn whose press a few steps ahead covers
  the most new pixels (the contact backend's own press), else towards the nearest uncovered
  pixel (:class:`FrontierFollower`).

:func:`collect_prior` runs them for ``algo.prior_frames`` frames in all (split evenly) and
returns a :class:`cpp_rl.replay.CompactReplay` holding the transitions.
"""

from __future__ import annotations

import logging
import math
from dataclasses import replace

import numpy as np
import torch
from tensordict.nn import TensorDictModule
from torch import nn

from cpp_rl.errors import ConfigError

log = logging.getLogger(__name__)

PRIOR_POLICIES = ("zigzag", "spiral", "frontier")
# the lane overlaps the path followers draw from (each episode takes one)
OVERLAPS = (0.1, 0.25, 0.4, 0.55)


def symmetries(path: np.ndarray) -> list[np.ndarray]:
    """The eight images of a UV path (T, 2) under the square's symmetries (identity, mirrors,
    transposes, rotations)."""
    out = []
    for transpose in (False, True):
        p = path[:, ::-1] if transpose else path
        for su in (1.0, -1.0):
            for sv in (1.0, -1.0):
                out.append(np.ascontiguousarray(p * np.array([su, sv])))
    return out


def _steer(uv: torch.Tensor, heading: torch.Tensor, target: torch.Tensor,
           max_turn: float) -> torch.Tensor:
    """(N, 1) omega turning ``heading`` (N,) from ``uv`` (N, 2) towards ``target`` (N, 2)."""
    d = target - uv
    want = torch.atan2(d[:, 1], d[:, 0])
    turn = torch.remainder(want - heading + math.pi, 2 * math.pi) - math.pi
    return turn.clamp(-max_turn, max_turn).unsqueeze(-1)


class FrontierFollower(nn.Module):
    """Greedy frontier follower (see the module docstring).

    Each step it looks ``horizon`` steps ahead along ``candidates`` turns (turn now, then
    straight) and presses the contact backend at each end pose: the turn whose press would
    cover the most new valid pixels wins (ties to the smallest turn). Where no candidate
    covers anything new it steers towards the uncovered valid pixel cheapest to reach,
    ``distance x (1 + |turn| / pi)``, leaving out pixels nearer than ``min_dist`` and those
    inside the two circles of the tightest turn (radius ``speed / (2 sin(max_turn / 2))``
    either side of the heading), which the tool cannot drive onto. The lookahead matters on
    curved objects: where the sponge bridges a concave bottom, driving onto an uncovered pixel
    does not cover it, passing beside it does."""

    def __init__(self, backend, inside, resolution: int, max_turn: float, speed: float,
                 candidates: int = 9, horizon: int = 4) -> None:
        super().__init__()
        # the nearest-pixel search runs on blocks of coarse x coarse pixels (a block is free
        # when at least half of its pixels are: stray uncovered pixels the sponge cannot
        # reach are not chased): 16x fewer candidates
        self.coarse = 4 if resolution % 4 == 0 else 1
        from cpp_rl.policies.zigzag import pixel_uv

        centres = pixel_uv(resolution // self.coarse).reshape(-1, 2)  # row = v, column = u
        self.register_buffer("centres", torch.as_tensor(centres, dtype=torch.float32))
        self.register_buffer("turns", torch.linspace(-max_turn, max_turn, candidates))
        self.backend, self.inside = backend, inside
        self.max_turn, self.speed, self.horizon = float(max_turn), float(speed), horizon
        self.min_dist = 2.0 * speed
        self.radius = 1.1 * speed / (2.0 * math.sin(max_turn / 2.0))

    def nearest(self, coverage, valid, uv, heading) -> torch.Tensor:
        """(N, 2) the cheapest uncovered valid pixel to drive to (``uv`` where none is)."""
        free = (valid & ~coverage).float().unsqueeze(1)
        free = torch.nn.functional.avg_pool2d(free, self.coarse).reshape(free.shape[0], -1) >= 0.5
        d = self.centres[None] - uv[:, None]  # (N, R^2, 2)
        dist = d.norm(dim=-1)
        h = heading.reshape(-1, 1)
        turn = torch.remainder(torch.atan2(d[..., 1], d[..., 0]) - h + math.pi,
                               2 * math.pi) - math.pi
        cost = dist * (1.0 + turn.abs() / math.pi)
        left = self.radius * torch.stack([-torch.sin(h), torch.cos(h)], dim=-1)  # (N, 1, 2)
        unreachable = (((d - left).norm(dim=-1) < self.radius)
                       | ((d + left).norm(dim=-1) < self.radius))
        cost = cost.masked_fill(~free | (dist < self.min_dist) | unreachable, math.inf)
        idx = cost.argmin(dim=-1)
        none = ~torch.isfinite(cost.gather(1, idx[:, None]).squeeze(-1))
        return torch.where(none[:, None], uv, self.centres[idx])

    def forward(self, coverage, valid, uv, heading, step_count) -> torch.Tensor:
        n, k = uv.shape[0], len(self.turns)
        h = heading.reshape(-1, 1) + self.turns[None]  # (N, K)
        d = torch.stack([torch.cos(h), torch.sin(h)], dim=-1)
        end = (uv[:, None] + self.horizon * self.speed * d).reshape(-1, 2)
        obj = torch.zeros(n * k, dtype=torch.long)
        poses = torch.cat([end, h.reshape(-1, 1)], dim=-1).float()
        ok = self.inside(obj, end)
        touched = self.backend.touched(obj, poses).reshape(n, k, *coverage.shape[1:])
        gain = (touched & (valid & ~coverage)[:, None]).sum(dim=(-2, -1)).float()
        gain = gain.masked_fill(~ok.reshape(n, k), -1.0)
        # ties to the smallest turn: a tiny penalty per radian of turn
        best = (gain - 1e-3 * self.turns.abs()[None]).argmax(dim=-1)
        omega = self.turns[best]
        stuck = gain.max(dim=-1).values <= 0
        if bool(stuck.any()):
            tgt = self.nearest(coverage[stuck], valid[stuck], uv[stuck], heading[stuck])
            omega[stuck] = _steer(uv[stuck], heading[stuck].reshape(-1), tgt,
                                  self.max_turn).reshape(-1)
        return omega.unsqueeze(-1)


class PathFollower(nn.Module):
    """Pure pursuit of per-episode planned UV paths (see the module docstring).

    Args:
        paths: UV paths (T_k, 2), the candidates an episode picks from (the one whose start is
            nearest to the episode's start, ties to the first).
        frontier: steers once the path is done.
        lookahead: path points (steps) the target lies past the nearest one.
        window: how far along the path (points) the nearest one is searched, from the last.
    """

    def __init__(self, paths: list[np.ndarray], frontier: FrontierFollower, n_envs: int,
                 lookahead: int = 3, window: int = 12, seed: int = 0) -> None:
        super().__init__()
        length = max(len(p) for p in paths)
        padded = np.stack([np.concatenate([p, np.repeat(p[-1:], length - len(p), 0)])
                           for p in paths])
        self.register_buffer("paths", torch.as_tensor(padded, dtype=torch.float32))
        self.register_buffer("lengths", torch.as_tensor([len(p) for p in paths]))
        self.frontier, self.lookahead, self.window = frontier, lookahead, window
        self.which = torch.zeros(n_envs, dtype=torch.long)
        self.index = torch.zeros(n_envs, dtype=torch.long)
        self.rng = torch.Generator().manual_seed(seed)

    def forward(self, coverage, valid, uv, heading, step_count) -> torch.Tensor:
        fresh = step_count.reshape(-1) == 0
        if bool(fresh.any()):  # a new episode: the candidate path starting nearest
            start = self.paths[:, 0]  # (P, 2)
            d = (uv[fresh][:, None] - start[None]).norm(dim=-1)  # (m, P)
            # a little noise so that equally near starts alternate
            d = d + 1e-3 * torch.rand(d.shape, generator=self.rng)
            self.which[fresh] = d.argmin(dim=-1)
            self.index[fresh] = 0
        path = self.paths[self.which]  # (N, T, 2)
        n, t = path.shape[:2]
        rows = torch.arange(n)
        ahead = self.index[:, None] + torch.arange(self.window)[None]  # (N, W)
        ahead = ahead.clamp(max=t - 1)
        dist = (path[rows[:, None], ahead] - uv[:, None]).norm(dim=-1)
        self.index = torch.maximum(self.index, ahead.gather(1, dist.argmin(1, keepdim=True))
                                   .squeeze(1))
        last = self.lengths[self.which] - 1
        tgt = path[rows, torch.minimum(self.index + self.lookahead, last)]
        done = self.index >= last
        h = heading.reshape(-1)
        omega = _steer(uv, h, tgt, self.frontier.max_turn)
        if bool(done.any()):
            omega[done] = self.frontier(coverage[done], valid[done], uv[done], heading[done],
                                        step_count[done])
        return omega


def planned_paths(name: str, cfg, geometry) -> list[np.ndarray]:
    """The UV paths of planner ``name`` on ``geometry``: every overlap of :data:`OVERLAPS`
    and every square symmetry."""
    from cpp_rl.policies import make_policy
    from cpp_rl.policies.base import PolicyContext

    out = []
    for overlap in OVERLAPS:
        pcfg = replace(cfg, policy=replace(cfg.policy, name=name, overlap=overlap,
                                           turn_step_deg=None, lane_spacing=None))
        policy = make_policy(pcfg)
        poses = np.asarray(policy.plan(PolicyContext(geometry, pcfg, seed=0)), np.float64)
        out += symmetries(poses[:, :2])
    return out


def make_prior_policy(name: str, cfg, geometry, env) -> TensorDictModule:
    """The TorchRL policy (``coverage, valid, uv, heading, step_count -> action``) of the
    prior source ``name`` (:data:`PRIOR_POLICIES`) in ``env`` (a one-object
    :class:`cpp_rl.envs.coverage.CoverageEnv`; its contact backend serves the lookahead)."""
    if name not in PRIOR_POLICIES:
        raise ConfigError(f"algo.prior: unknown source '{name}'; known: "
                          f"{', '.join(PRIOR_POLICIES)}")
    if cfg.env.speed_unit != "uv":
        raise ConfigError("algo.prior steers in UV steps: it needs env.speed_unit=uv")
    max_turn = math.radians(cfg.env.max_turn_deg)
    resolution = int(geometry.raster.valid.shape[-1])
    frontier = FrontierFollower(env.backend, env.inside, resolution, max_turn, cfg.env.speed)
    if name == "frontier":
        module = frontier
    else:
        shape = geometry.uvmap.shape
        if (name == "zigzag") != (shape == "square"):
            raise ConfigError(f"algo.prior: '{name}' plans on the UV "
                              f"{'square' if name == 'zigzag' else 'disk'} but "
                              f"'{geometry.name}' is mapped to the {shape}; use "
                              f"{'spiral' if name == 'zigzag' else 'zigzag'} or frontier")
        module = PathFollower(planned_paths(name, cfg, geometry), frontier,
                              cfg.env.num_envs, seed=cfg.seed)
    return TensorDictModule(module, in_keys=["coverage", "valid", "uv", "heading",
                                             "step_count"], out_keys=["action"])


@torch.no_grad()
def collect_prior(cfg, geometry, device, make_env, make_replay, make_collector,
                  batch_size: int):
    """The prior buffer of ``cfg.algo.prior`` (``algo.prior_frames`` frames in all, stored as
    ``algo.n_step`` transitions like the agent's own; sampled ``batch_size`` at a time) and a
    summary per source (frames, episodes, mean coverage at episode end). The factories are
    the trainer's (:func:`cpp_rl.train.make_env` ...). Runs in its own env with its own seed
    and leaves the global RNG untouched."""
    from cpp_rl.replay import NStepReturns

    a = cfg.algo
    if a.prior_frames <= 0:
        raise ConfigError(f"algo.prior={list(a.prior)} needs algo.prior_frames > 0, got "
                          f"{a.prior_frames}")
    n = cfg.env.num_envs
    per = -(-a.prior_frames // len(a.prior))
    per = -(-per // a.frames_per_batch) * a.frames_per_batch
    replay = make_replay(replace(cfg, algo=replace(a, buffer_size=per * len(a.prior),
                                                   batch_size=batch_size)), geometry, device)
    index = torch.zeros(n, dtype=torch.long)
    summary = {}
    with torch.random.fork_rng(devices=[]):
        for k, name in enumerate(a.prior):
            env = make_env(cfg, geometry, device)
            policy = make_prior_policy(name, cfg, geometry, env)
            env.set_seed(cfg.seed + 20_000 + k)
            collector = make_collector(cfg, env, policy, per, 0, device)
            cov, frames = [], 0
            nstep = NStepReturns(a.n_step, a.gamma)
            for batch in collector:
                ready = nstep(batch)
                if ready is not None:
                    replay.extend(ready, index)
                frames += batch.numel()
                done = batch.get(("next", "done")).reshape(-1)
                cov += batch.get(("next", "coverage_ratio")).reshape(-1)[done].tolist()
            collector.shutdown()
            env.close()
            summary[name] = {"frames": frames, "episodes": len(cov),
                             "coverage": float(np.mean(cov)) if cov else None}
            log.info("prior data %s: %d frames, %d episodes ended, mean final coverage %s",
                     name, frames, len(cov),
                     "-" if not cov else f"{np.mean(cov):.3f}")
    return replay, summary
