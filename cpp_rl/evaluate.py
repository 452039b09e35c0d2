"""The one evaluation loop: any registered policy, learned or baseline, on any contact backend.

    episode = evaluate(make_policy(cfg), geometry, cfg)        # backend from cfg.contact
    metrics = episode.metrics(geometry, cfg)                    # cpp_rl.metrics

The loop (the training env's semantics, one episode, no reward):

1. ``start = policy.reset(PolicyContext(geometry, cfg, seed))``; the sponge is pressed there
   (the stateful MuJoCo backend's ``reset``, the footprint model's ``touched``); the coverage is
   the holes (pre-covered) plus the touched valid pixels;
2. each step, ``pose = policy.next_pose(state)``; the backend presses the sponge there (MuJoCo
   moves it from the last pose within one control step) and the touched valid pixels are added;
3. it stops when the policy returns ``None`` (``stop_reason = "policy_done"``), when the
   coverage reaches the stop coverage (``"stop_coverage"``; ``policy.stop_coverage`` below 1;
   the default 1.0 never stops early, so that baselines run their whole plan, as in the paper's
   comparison; a learned agent is stopped at its training target by setting it to
   ``env.target_coverage``), at the step limit
   (``"max_steps"``; ``policy.max_steps``, else ``env.max_steps`` or the plan's length if it is
   longer), or when the simulation's stability guard fires (``"sim_failure"``, with its cause).

Path points are the contact points S(u, v) of the commanded poses (the paper's path); with
MuJoCo the handle's actual pose is recorded too (``tool_pose``).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from typing import Any, Optional

import numpy as np
import torch

from cpp_rl.errors import CppRLError
from cpp_rl.metrics import coverage_ratio, path_metrics, yaw
from cpp_rl.policies.base import PolicyContext, PolicyState

log = logging.getLogger(__name__)

STOP_REASONS = ("policy_done", "stop_coverage", "max_steps", "sim_failure")


@dataclass
class Episode:
    """One evaluated episode.

    Attributes
    ----------
    policy, object, backend : str
    poses : (T, 3) float
        Commanded ``(u, v, heading)`` poses, the start pose first.
    points : (T, 3) float
        Contact points S(u, v), metres.
    coverage_ratio : (T,) float
        Covered ROI fraction after each pose's press (:func:`cpp_rl.metrics.coverage_ratio`).
    coverage : (R, R) bool
        Final covered raster (holes included), row = v, column = u.
    n_steps : int
        Moves taken (T - 1).
    stop_reason : str
        One of :data:`STOP_REASONS`.
    sim_failure : bool
    failure_cause, failure_detail : str or None
        The stability guard's cause (``nan``, ``inverted_element``, ``penetration``,
        ``tracking``) and detail.
    wall_time_s : float
    tool_pose : (T, 7) float or None
        MuJoCo only: the handle's position and quaternion (w, x, y, z) after each press.
    """

    policy: str
    object: str
    backend: str
    poses: np.ndarray
    points: np.ndarray
    coverage_ratio: np.ndarray
    coverage: np.ndarray
    n_steps: int
    stop_reason: str
    sim_failure: bool = False
    failure_cause: Optional[str] = None
    failure_detail: Optional[str] = None
    wall_time_s: float = 0.0
    tool_pose: Optional[np.ndarray] = None
    info: dict = field(default_factory=dict)

    def metrics(self, geometry, cfg) -> dict[str, Any]:
        """The paper's metrics and ours (:func:`cpp_rl.metrics.path_metrics`) plus the episode's
        facts (policy, object, backend, stop reason, failure, timing), JSON-able."""
        m = path_metrics(self.points, yaw(geometry.uvmap, self.poses), self.coverage_ratio,
                         geometry.raster.roi_area, float(cfg.sponge.size[0]))
        m.update({
            "policy": self.policy, "object": self.object, "backend": self.backend,
            "boundary": geometry.uvmap.shape, "stop_reason": self.stop_reason,
            "sim_failure": self.sim_failure, "failure_cause": self.failure_cause,
            "failure_detail": self.failure_detail, "wall_time_s": self.wall_time_s,
            "steps_per_s": self.n_steps / self.wall_time_s if self.wall_time_s > 0 else None,
            "swept_width_m": float(cfg.sponge.size[0]),
        })
        m.update(self.info)
        return m


def make_backend(cfg, geometry, device: str = "cpu"):
    """The contact backend ``cfg.contact.backend`` (``mujoco`` | ``footprint`` | ``flex`` |
    ``flex_solve``) for one object and one env slot, from the registry the training env uses
    too (:func:`cpp_rl.contact.make_backend`)."""
    from cpp_rl import contact

    return contact.make_backend(cfg, [geometry], [0], device)


def _check_pose(pose, name: str, step: int) -> np.ndarray:
    p = np.asarray(pose, np.float64).reshape(-1)
    if p.shape != (3,) or not np.isfinite(p).all():
        raise CppRLError(f"policy '{name}' returned pose {p.tolist()} at step {step}; a pose is "
                         f"three finite numbers (u, v, heading)")
    if np.abs(p[:2]).max() > 1.0 + 1e-6:
        raise CppRLError(f"policy '{name}' left the UV domain at step {step} (uv = "
                         f"{p[:2].tolist()}); poses must lie in [-1, 1]^2")
    return p


def _failure(backend) -> tuple[bool, Optional[str], Optional[str]]:
    failures = getattr(backend, "failures", None)
    if not callable(failures) or not bool(failures(1)[0]):
        return False, None, None
    task = backend.envs[0].task if hasattr(backend, "envs") else None
    return (True, getattr(task, "failure", None) or "unknown",
            getattr(task, "failure_detail", None))


def _tool_pose(backend) -> Optional[np.ndarray]:
    envs = getattr(backend, "envs", None)
    if not envs:
        return None
    return np.asarray(envs[0].task.tool_pose(envs[0].physics), np.float64)


def evaluate(policy, geometry, cfg, backend=None, seed: int = 0,
             stop_coverage: Optional[float] = None, max_steps: Optional[int] = None
             ) -> Episode:
    """Run ``policy`` for one episode on ``geometry`` (see the module docstring).

    Parameters
    ----------
    policy : cpp_rl.policies.base.Policy
    geometry : Geometry
    cfg : Config
        The composed config (``contact``, ``env``, ``sponge``, ``policy``).
    backend : ContactBackend or None
        None: built from ``cfg.contact.backend``. A stateful (MuJoCo) backend is reset here.
    seed : int
        Episode seed, handed to the policy.
    stop_coverage, max_steps : override ``policy.stop_coverage`` / the step limit.

    Returns
    -------
    Episode
    """
    t0 = time.perf_counter()
    backend = backend if backend is not None else make_backend(cfg, geometry)
    name = getattr(policy, "name", type(policy).__name__)
    raster = geometry.raster
    valid = np.asarray(raster.valid, bool)
    stop = float(stop_coverage if stop_coverage is not None else cfg.policy.stop_coverage)

    pose = _check_pose(policy.reset(PolicyContext(geometry, cfg, seed)), name, 0)
    limit = max_steps or cfg.policy.max_steps or max(int(cfg.env.max_steps),
                                                     int(getattr(policy, "n_planned", 0)))
    obj = torch.zeros(1, dtype=torch.long)
    pose_t = torch.as_tensor(pose[None], dtype=torch.float32)
    if hasattr(backend, "reset"):
        touched = backend.reset(torch.zeros(1, dtype=torch.long), obj, pose_t)[0]
    else:
        touched = backend.touched(obj, pose_t)[0]
    coverage = raster.initial_coverage() | (np.asarray(touched, bool) & valid)
    ratio = coverage_ratio(coverage, raster)
    poses, ratios = [pose], [ratio]
    tools = [_tool_pose(backend)]
    failed, cause, detail = _failure(backend)
    reason = "sim_failure" if failed else None
    step = 0
    while reason is None:
        if stop < 1.0 and ratio >= stop - 1e-12:
            reason = "stop_coverage"
            break
        if step >= limit:
            reason = "max_steps"
            break
        state = PolicyState(coverage=coverage.copy(), valid=valid, uv=pose[:2].copy(),
                            heading=float(pose[2]), step=step, coverage_ratio=ratio)
        nxt = policy.next_pose(state)
        if nxt is None:
            reason = "policy_done"
            break
        pose = _check_pose(nxt, name, step + 1)
        touched = backend.touched(obj, torch.as_tensor(pose[None], dtype=torch.float32))[0]
        coverage |= np.asarray(touched, bool) & valid
        ratio = coverage_ratio(coverage, raster)
        step += 1
        poses.append(pose)
        ratios.append(ratio)
        tools.append(_tool_pose(backend))
        failed, cause, detail = _failure(backend)
        if failed:
            reason = "sim_failure"
    poses_a = np.asarray(poses)
    wall = time.perf_counter() - t0
    if failed:
        log.warning("%s on %s: sim_failure %s at step %d (%s)", name, geometry.name, cause,
                    step, detail)
    info = {}
    if raster.hole.any():  # presses with most of the sponge over a hole touch little or nothing
        from cpp_rl.policies.holes import hole_fraction

        over = np.flatnonzero(hole_fraction(geometry, cfg.sponge.size, poses_a) > 0.5)
        info["presses_over_holes"] = int(len(over))
        if len(over):
            log.warning("%s on %s: %d presses with most of the sponge over a hole (the first "
                        "at step %d)", name, geometry.name, len(over), int(over[0]))
    return Episode(policy=name, object=geometry.name, backend=str(cfg.contact.backend),
                   poses=poses_a, points=geometry.uvmap.point(poses_a[:, :2]),
                   coverage_ratio=np.asarray(ratios), coverage=coverage, n_steps=step,
                   stop_reason=reason, sim_failure=failed, failure_cause=cause,
                   failure_detail=detail, wall_time_s=wall,
                   tool_pose=None if tools[0] is None else np.stack(tools), info=info)


def evaluate_episodes(policy, geometry, cfg, seeds, backend=None,
                      stop_coverage: Optional[float] = None, max_steps: Optional[int] = None
                      ) -> list[Episode]:
    """:func:`evaluate` once per seed of ``seeds``, in order, on one backend (built once from
    ``cfg.contact.backend`` when None; a stateful backend is reset at each episode's start).
    The other arguments are :func:`evaluate`'s."""
    backend = backend if backend is not None else make_backend(cfg, geometry)
    return [evaluate(policy, geometry, cfg, backend, int(seed), stop_coverage, max_steps)
            for seed in seeds]
