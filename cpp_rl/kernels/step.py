"""The coverage env's step in fused loops over the environments (numba): the kinematics and
the reward terms.

The same float32 operations, in the same order, as the torch ops of
:meth:`cpp_rl.envs.coverage.CoverageEnv._step`, written into the env's state in place; each
returns fresh copies for the observation:

- :func:`turn`: the heading's clipped turn and wrap (:func:`cpp_rl.envs.kinematics.advance`);
- :func:`move`: the kinematic step after the turn, taken where its end is :func:`inside`;
- :func:`inside`: the inside test (:meth:`cpp_rl.envs.coverage.CoverageEnv._inside`);
- :func:`step_terms`: the total variation, the coverage ratio, the step count, the reward
  terms and the done flags.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from cpp_rl.kernels.base import jit

__all__ = ["inside", "move", "step_terms", "turn"]


@jit(inline="always")
def _inside_at(u, v, valid, k):
    """Whether the float32 UV point (u, v) lies in ``[-1, 1]^2`` on a valid pixel of
    ``valid[k]``: pixel_of's float32 arithmetic, in its order (floor((x + 1) * 0.5 * R),
    clipped)."""
    r = valid.shape[1]
    one, half, side = np.float32(1.0), np.float32(0.5), np.float32(r)
    i = min(max(int(math.floor((v + one) * half * side)), 0), r - 1)
    j = min(max(int(math.floor((u + one) * half * side)), 0), r - 1)
    return abs(u) <= one and abs(v) <= one and valid[k, i, j]


@jit()
def _inside_kernel(uv, valid, obj, ok):
    for e in range(uv.shape[0]):
        ok[e] = _inside_at(uv[e, 0], uv[e, 1], valid, obj[e])


def inside(valid: torch.Tensor, obj: torch.Tensor, uv: torch.Tensor) -> torch.Tensor:
    """(N,) bool: UV points ``uv`` (N, 2) float32 inside ``[-1, 1]^2`` and on a valid pixel of
    their object's mask ``valid[obj]`` ((K, R, R) bool, obj (N,) long): what
    :meth:`cpp_rl.envs.coverage.CoverageEnv._inside` computes with a dozen torch ops (the same
    float32 pixel rule, :func:`cpp_rl.envs.kinematics.pixel_of`; points that are not finite
    are outside, as there)."""
    ok = np.empty(len(uv), np.bool_)
    _inside_kernel(uv.contiguous().numpy(), valid.numpy(), obj.contiguous().numpy(), ok)
    return torch.from_numpy(ok)


@jit()
def _turn_kernel(heading, omega, max_turn):
    for e in range(omega.shape[0]):
        if not np.isfinite(omega[e]):
            return False  # nothing written
    f32 = np.float32
    pi, two_pi, top = f32(math.pi), f32(2.0 * math.pi), f32(max_turn)
    for e in range(omega.shape[0]):
        # kinematics.advance's turn and wrap_angle in torch's float32 operations: clamp,
        # add, then remainder (fmod, moved to the divisor's sign) of a + pi, less pi
        a = heading[e] + min(max(omega[e], -top), top) + pi
        m = np.fmod(a, two_pi)
        if m != f32(0.0) and m < f32(0.0):
            m += two_pi
        heading[e] = m - pi
    return True


def turn(heading: torch.Tensor, omega: torch.Tensor, max_turn: float) -> bool:
    """Turn the headings ``heading`` (N,) float32, in place, by the angular velocities
    ``omega`` (N,) float32 clipped to ``[-max_turn, max_turn]``, wrapped to [-pi, pi):
    :func:`cpp_rl.envs.kinematics.advance`'s turn in torch's float32 operations, bit for bit.
    False, with nothing written, when ``omega`` holds NaN or inf."""
    return bool(_turn_kernel(heading.numpy(), omega.detach().contiguous().numpy(),
                             float(max_turn)))


@jit()
def _move_kernel(uv, heading, cos, sin, step, valid, obj, ok, uv_obs, heading_obs, poses):
    for e in range(uv.shape[0]):
        # kinematics.advance's float32 step, then the inside test of its end
        u = uv[e, 0] + step * cos[e]
        v = uv[e, 1] + step * sin[e]
        ok[e] = _inside_at(u, v, valid, obj[e])
        if ok[e]:
            uv[e, 0], uv[e, 1] = u, v
        uv_obs[e, 0], uv_obs[e, 1], heading_obs[e, 0] = uv[e, 0], uv[e, 1], heading[e]
        poses[e, 0], poses[e, 1], poses[e, 2] = uv[e, 0], uv[e, 1], heading[e]


def move(uv: torch.Tensor, heading: torch.Tensor, step: float, valid: torch.Tensor,
         obj: torch.Tensor) -> tuple[torch.Tensor, ...]:
    """:func:`cpp_rl.envs.kinematics.advance` after the turn, in place on ``uv`` (N, 2)
    float32, with :func:`inside` as its test: the step of ``step`` UV units along the
    headings ``heading`` (N,) float32, taken where its end is inside (``valid`` (K, R, R),
    ``obj`` (N,)). The cosines and sines are torch's (the reference's). Returns ok (N,) bool,
    copies of the new uv (N, 2) and heading (N, 1) (for an observation: the state goes on
    changing in place) and the poses (N, 3) float64 (u, v, heading)."""
    n = len(uv)
    ok, uv_obs = np.empty(n, np.bool_), np.empty((n, 2), np.float32)
    heading_obs, poses = np.empty((n, 1), np.float32), np.empty((n, 3), np.float64)
    _move_kernel(uv.numpy(), heading.numpy(), torch.cos(heading).numpy(),
                 torch.sin(heading).numpy(), np.float32(step), valid.numpy(),
                 obj.contiguous().numpy(), ok, uv_obs, heading_obs, poses)
    return (torch.from_numpy(ok), torch.from_numpy(uv_obs), torch.from_numpy(heading_obs),
            torch.from_numpy(poses))


_TERMS = ("reward_coverage", "reward_tv", "reward_const", "reward_collision", "reward",
          "coverage_ratio")
_FLAGS = ("terminated", "truncated", "done", "collision", "sim_failure")


@jit()
def _terms_kernel(new_area, new_count, tv_e, tv_b, tv, ratio, steps, ok, failure,
                  weighted, w_cov, w_tv, r_const, r_coll, target, max_steps, f32_out,
                  step_obs, flags):
    f32 = np.float32
    c2 = f32(math.sqrt(2.0) - 1.0)
    for e in range(tv.shape[0]):
        # tv_from_counts, then CoverageEnv._step's reward and flags, in float32 as there
        tv_new = f32(tv_e[e]) + c2 * f32(tv_b[e])
        ratio[e] = ratio[e] + new_area[e]
        steps[e] += 1
        gain = new_area[e] if weighted else new_count[e]
        f32_out[0, e, 0] = f32(w_cov) * gain
        f32_out[1, e, 0] = f32(-w_tv) * (tv_new - tv[e])
        f32_out[2, e, 0] = f32(r_const)
        f32_out[3, e, 0] = f32(0.0) if ok[e] else f32(r_coll)
        f32_out[4, e, 0] = (((f32_out[0, e, 0] + f32(0.0)) + f32_out[1, e, 0])
                            + f32_out[2, e, 0]) + f32_out[3, e, 0]  # sum(), from 0
        f32_out[5, e, 0] = ratio[e]
        tv[e] = tv_new
        step_obs[e, 0] = steps[e]
        term = (ratio[e] >= f32(target)) or failure[e]
        trunc = steps[e] >= max_steps and not term
        flags[0, e, 0], flags[1, e, 0], flags[2, e, 0] = term, trunc, term or trunc
        flags[3, e, 0], flags[4, e, 0] = not ok[e], failure[e]


def step_terms(new_area: torch.Tensor, new_count: torch.Tensor, tv_e: torch.Tensor,
               tv_b: torch.Tensor, tv: torch.Tensor, ratio: torch.Tensor, steps: torch.Tensor,
               ok: torch.Tensor, failure: torch.Tensor | None, reward_cfg, target: float,
               max_steps: int) -> dict[str, torch.Tensor]:
    """A coverage step's end, in place on the env's state: the total variation ``tv`` (N,)
    float32 (:func:`cpp_rl.transforms.maps.tv_from_counts` of the counts ``tv_e``, ``tv_b``),
    the ratio ``ratio`` (N,) float32 plus the new area, and the step count ``steps`` (N,)
    int64 plus one; returns the step's outputs, each (N, 1): the reward terms, the reward,
    terminated, truncated, done, collision, sim_failure, and copies of the new ratio
    (``coverage_ratio``) and count (``step_count``). The same float32 operations in the same
    order as :meth:`cpp_rl.envs.coverage.CoverageEnv._step`'s torch ops."""
    n, r = len(tv_e), reward_cfg
    f32_out, flags = np.empty((6, n, 1), np.float32), np.empty((5, n, 1), np.bool_)
    step_obs = np.empty((n, 1), np.int64)
    fail = np.zeros(n, np.bool_) if failure is None else failure.contiguous().numpy()
    _terms_kernel(new_area.numpy(), new_count.numpy(), tv_e.numpy(), tv_b.numpy(), tv.numpy(),
                  ratio.numpy(), steps.numpy(), ok.numpy(), fail, bool(r.area_weighted),
                  float(r.coverage), float(r.tv), float(r.const), float(r.collision),
                  float(target), int(max_steps), f32_out, step_obs, flags)
    out = dict(zip(_TERMS, torch.from_numpy(f32_out).unbind(0)))
    out.update(zip(_FLAGS, torch.from_numpy(flags).unbind(0)))
    out["step_count"] = torch.from_numpy(step_obs)
    return out
