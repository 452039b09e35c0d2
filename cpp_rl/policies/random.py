"""The random baseline: a random angular velocity each step, through the env's kinematics.

Each step draws omega uniformly in ``[-b, b]``, ``b = policy.turn_step_deg`` (default: the
env's bound ``env.max_turn_deg``, the agent's 45 degrees), and moves the tool with
:func:`cpp_rl.envs.kinematics.advance`, exactly like the training environment: a fixed step
(``policy.step`` or ``env.speed``; ``env.speed_unit: metres`` divides by the map's stretch along
the heading), a move that would leave the valid domain is refused (the heading still turns).
It never stops by itself: the evaluation loop ends it at the step limit or the stop coverage.
The start is ``env.start`` (``fixed``: ``env.start_uv`` / ``env.start_heading_deg``;
``random``: a uniform valid UV point and heading). All randomness comes from the episode seed.
"""

from __future__ import annotations

import math
from typing import Optional

import numpy as np
import torch

from cpp_rl.envs.kinematics import advance, inside_valid
from cpp_rl.errors import ConfigError
from cpp_rl.policies.base import PolicyContext, PolicyState


class RandomPolicy:
    """Uniformly random angular velocity each step (see the module docstring)."""

    name = "random"

    def __init__(self, cfg) -> None:
        self.cfg = cfg
        self.rng = np.random.default_rng(0)
        self._valid: Optional[torch.Tensor] = None
        self._uvmap = None

    def _inside(self, uv: torch.Tensor) -> torch.Tensor:
        return inside_valid(self._valid, uv)

    def reset(self, ctx: PolicyContext) -> np.ndarray:
        env = self.cfg.env
        self.rng = np.random.default_rng(ctx.seed)
        r = ctx.geometry.raster
        self._valid = torch.as_tensor(r.valid & ~r.hole)
        self._uvmap = ctx.geometry.uvmap
        if env.start == "fixed":
            uv = np.asarray(env.start_uv, np.float64)
            if not bool(self._inside(torch.as_tensor(uv[None]))[0]):
                raise ConfigError(f"env.start_uv={list(env.start_uv)} is outside the valid UV "
                                  f"domain of '{ctx.geometry.name}'; pick a point inside it")
            return np.array([uv[0], uv[1], math.radians(env.start_heading_deg)])
        for _ in range(1000):
            uv = self.rng.uniform(-1.0, 1.0, 2)
            if bool(self._inside(torch.as_tensor(uv[None]))[0]):
                return np.array([uv[0], uv[1], self.rng.uniform(-math.pi, math.pi)])
        raise ConfigError(f"no valid start point found on '{ctx.geometry.name}'; check its "
                          f"UV raster")

    def next_pose(self, state: PolicyState) -> Optional[np.ndarray]:
        env = self.cfg.env
        max_turn = math.radians(self.cfg.policy.turn_step_deg or env.max_turn_deg)
        omega = self.rng.uniform(-max_turn, max_turn)
        step = float(self.cfg.policy.step or env.speed)
        if env.speed_unit == "metres":  # UV step of `step` metres along the new heading
            h = state.heading + omega
            jac = self._uvmap.jacobian(np.asarray(state.uv, np.float64)[None])[0]
            step = step / max(float(np.linalg.norm(jac @ [math.cos(h), math.sin(h)])), 1e-6)
        uv, heading, _ = advance(torch.as_tensor(state.uv, dtype=torch.float64)[None],
                                 torch.tensor([state.heading], dtype=torch.float64),
                                 torch.tensor([omega], dtype=torch.float64),
                                 torch.tensor(step, dtype=torch.float64), self._inside, max_turn)
        return np.array([float(uv[0, 0]), float(uv[0, 1]), float(heading[0])])
