"""UV kinematics of the tool, shared by the training env and the closed-loop policies.

The heading turns by the angular velocity omega (clipped to +-max_turn), then the tool moves a
fixed step along it. A step whose end would leave the valid domain is not taken (the tool
stays; the heading still turns), and is reported as a collision.
"""

from __future__ import annotations

import math
from typing import Callable

import torch


def wrap_angle(a: torch.Tensor) -> torch.Tensor:
    """Angles wrapped to [-pi, pi)."""
    return torch.remainder(a + math.pi, 2 * math.pi) - math.pi


def advance(uv: torch.Tensor, heading: torch.Tensor, omega: torch.Tensor, step: torch.Tensor,
            inside: Callable[[torch.Tensor], torch.Tensor], max_turn: float
            ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """One kinematic step.

    Args:
        uv: (N, 2) positions.
        heading: (N,) headings (radians).
        omega: (N,) angular velocities (radians a step), clipped to ``[-max_turn, max_turn]``.
        step: (N,) or scalar step length in UV units.
        inside: maps (N, 2) UV points to (N,) bool (inside the valid domain).
        max_turn: the turn bound (radians).

    Returns:
        ``(uv, heading, ok)``: the new positions (N, 2), headings (N,), and (N,) bool, False
        where the move was refused (a collision with the border).
    """
    heading = wrap_angle(heading + omega.clamp(-max_turn, max_turn))
    d = torch.stack([torch.cos(heading), torch.sin(heading)], dim=-1)
    target = uv + torch.as_tensor(step, dtype=uv.dtype, device=uv.device).reshape(-1, 1) * d
    ok = inside(target)
    return torch.where(ok.unsqueeze(-1), target, uv), heading, ok


def pixel_of(uv: torch.Tensor, resolution: int) -> torch.Tensor:
    """(..., 2) long ``(row, col)`` raster pixels of UV points (row = v, column = u), clipped to
    the grid."""
    ij = torch.floor((uv.flip(-1) + 1.0) * 0.5 * resolution).long()
    return ij.clamp_(0, resolution - 1)


def inside_valid(valid: torch.Tensor, uv: torch.Tensor) -> torch.Tensor:
    """(N,) bool: UV points (N, 2) inside ``[-1, 1]^2`` and on a valid pixel of ``valid``
    (R, R) bool."""
    ij = pixel_of(uv, valid.shape[-1])
    return (uv.abs() <= 1.0).all(dim=-1) & valid[ij[:, 0], ij[:, 1]]
