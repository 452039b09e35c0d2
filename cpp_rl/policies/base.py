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

The baselines' lane overlap (:func:`resolve_overlap`) comes from ``policy.overlap`` when set,
else from the object's tuned value ``object.baselines.<policy>.overlap`` (``conf/object/``,
found by ``benchmarks/paper/tune_baselines.py``), else :data:`DEFAULT_OVERLAP`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Optional, Protocol, runtime_checkable

import numpy as np

# The lane overlap of a baseline where neither the policy nor the object sets one.
DEFAULT_OVERLAP = 0.1


def resolve_tuned(cfg, key: str, default):
    """Policy key ``key`` of ``cfg.policy`` on ``cfg.object`` and where it comes from.

    Returns
    -------
    (value, source)
        ``policy.<key>`` when it is set (an explicit value wins); else the object's tuned
        ``object.baselines.<policy>.<key>``; else ``default`` (source ``"default"``).

    Raises
    ------
    ConfigError
        A tuned value out of its range (:func:`cpp_rl.config.check_baseline_key`), naming it.
    """
    from cpp_rl.config import check_baseline_key

    p = cfg.policy
    if getattr(p, key) is not None:
        return getattr(p, key), f"policy.{key}"
    obj = getattr(cfg, "object", None)
    tuned = (getattr(obj, "baselines", None) or {}).get(p.name) or {}
    if tuned.get(key) is not None:
        return (check_baseline_key(p.name, key, tuned[key]),
                f"object.baselines.{p.name}.{key} of {obj.name}")
    return default, "default"


def resolve_overlap(cfg) -> tuple[float, str]:
    """The lane overlap of policy ``cfg.policy.name`` on ``cfg.object`` and where it comes from
    (:func:`resolve_tuned`; :data:`DEFAULT_OVERLAP` by default)."""
    value, source = resolve_tuned(cfg, "overlap", DEFAULT_OVERLAP)
    return float(value), source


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
