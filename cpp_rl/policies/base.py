"""The policy interface shared by the learned agent and every baseline.

Every policy is called the same way by the same evaluation loop (:mod:`cpp_rl.evaluate`):

1. ``start = policy.reset(ctx)`` gives the first tool pose ``(u, v, heading)`` on the object;
2. each step, ``pose = policy.next_pose(state)`` gives the next pose, or ``None`` when the
   policy is finished (an open-loop plan is exhausted). The loop presses the sponge there
   through the contact backend (footprint model or MuJoCo), updates the coverage and calls
   the policy again, until the policy stops, the target coverage is reached or the step
   limit is hit.

Poses are UV points with a heading in radians (0 = +u, pi/2 = +v); consecutive poses should be
about one control step apart (``env.speed``), since the MuJoCo backend moves the sponge from one
to the next within one control step. Closed-loop policies (``sac``, ``random``) turn by an
angular velocity and advance with :func:`cpp_rl.envs.kinematics.advance`, the very kinematics of
the training environment; open-loop ones (``zigzag``, ``spiral``, ``sponge``) plan a whole pose
sequence in ``reset``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Optional, Protocol, runtime_checkable

import numpy as np


@dataclass
class PolicyContext:
    """What a policy may know about the episode before it starts.

    Attributes
    ----------
    geometry : cpp_rl.geometry.objects.Geometry
        The object: mesh, UV map, raster.
    cfg : cpp_rl.config.Config
        The whole composed config (``env``, ``sponge``, ``policy`` ...).
    seed : int
        Seed of this episode (all policy randomness comes from it).
    """

    geometry: Any
    cfg: Any
    seed: int = 0


@dataclass
class PolicyState:
    """The state the evaluation loop hands a policy each step.

    Attributes
    ----------
    coverage : (R, R) bool
        Covered pixels so far (holes pre-covered), row = v, column = u.
    valid : (R, R) bool
        Pixels inside the region of interest.
    uv : (2,) float
        Current tool position in UV.
    heading : float
        Current heading (radians).
    step : int
        Steps taken so far.
    coverage_ratio : float
        Area-weighted covered fraction of the ROI.
    extra : dict
        Anything else a backend reports (contact count, forces ...).
    """

    coverage: np.ndarray
    valid: np.ndarray
    uv: np.ndarray
    heading: float
    step: int
    coverage_ratio: float
    extra: dict = field(default_factory=dict)


@runtime_checkable
class Policy(Protocol):
    """A coverage policy (see the module docstring)."""

    name: str

    def reset(self, ctx: PolicyContext) -> np.ndarray:
        """Prepare an episode; return the start pose (3,) ``(u, v, heading)``."""
        ...

    def next_pose(self, state: PolicyState) -> Optional[np.ndarray]:
        """The next pose (3,), or ``None`` when finished."""
        ...
