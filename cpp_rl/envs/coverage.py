"""The batched coverage environment (TorchRL ``EnvBase``): UV kinematics, coverage, reward.

N environments step together; each holds one of K objects (its UV raster) and its own state:
UV position, heading, coverage raster, total variation, step count. Which pixels a pose touches
comes from a contact backend (:class:`cpp_rl.contact.ContactBackend`, built by
:func:`cpp_rl.contact.make_backend`): the footprint model or the flex sponge for training, or
the MuJoCo simulation of record.

Action: the angular velocity omega (radians per step, in [-max_turn, max_turn], paper
Sec. III-D: 45 degrees). The heading turns by omega, then the tool moves a fixed step along it:
``speed`` UV units, or ``speed`` metres of 3D travel (``speed_unit: metres``: the UV step is
speed / |J d|, with J the map's Jacobian at the tool and d the heading).

Border (a collision): a step whose end leaves the valid domain is not taken: the tool stays
where it is (the heading still turns, so the agent can turn away), the step's contact is
pressed in place, and the ``collision`` penalty is added to the reward.

Reward (paper Sec. III-E): r = lambda_c N_new - lambda_TV (V_C(t) - V_C(t-1)) + r_const
(+ collision penalty), with N_new the newly covered pixels (or ROI area fraction, when
``area_weighted``) and V the isotropic total variation of the coverage map; beyond the paper,
``reward.turn`` > 0 adds - turn |omega| (in the reward's unit, after ``reward.scale``), a cost on
the heading's turn that favours straight strokes. Every term is in the step's output
(``reward_coverage``, ``reward_tv``, ``reward_const``, ``reward_collision``, ``reward_turn``).

Termination at ``target_coverage`` (area-weighted, holes excluded); truncation at ``max_steps``.

Speed: a step touches a bounded part of the raster, so the state is updated incrementally on
8 x 8 pixel blocks (when R is a multiple of 8): the backend's touched pixels come as blocks
(:meth:`cpp_rl.contact.footprint.FootprintContact.touched_blocks`, which also skips blocks
that are already fully covered or invalid; any other backend's full mask is cut into blocks),
a block row is one int64 word of the bool raster, and the newly covered pixels, their area and
the change of the total variation (kept as exact integer counts of its 1 and sqrt(2) terms, so
the TV equals the full recomputation bit for bit) are computed on the changed blocks and their
neighbours only. Small batches (N R^2 below ``BLOCKED_MIN_PIXELS``) use the plain full-raster
update, as fast there; both give the same state (the covered area to float32 rounding). On the
CPU the block update runs in a fused numba kernel (:func:`cpp_rl.kernels.update_blocks`; the
torch code when ``CPP_RL_NUMBA=0``), with the same result; a backend with ``press_into`` (the
footprint model, the flex backend on outline tables) writes its press into that state itself
(:meth:`CoverageEnv.block_state`), in one kernel with the update. The kinematic step and the
reward terms then run in kernels too (:func:`cpp_rl.kernels.turn`, :func:`cpp_rl.kernels.move`,
:func:`cpp_rl.kernels.step_terms`), which write the state (uv, heading, TV, ratio, step count)
in place and hand the observation fresh copies; the torch path replaces the state's tensors
instead and clones them.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Sequence

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from cpp_rl import kernels
from cpp_rl.config import EnvConfig, RewardConfig
from cpp_rl.contact import BlockState, make_backend
from cpp_rl.envs.kinematics import advance, pixel_of, wrap_angle
from cpp_rl.errors import ConfigError
from cpp_rl.geometry.raster import UVRaster
from cpp_rl.transforms.maps import tv_counts, tv_from_counts

BLOCK = 8  # the incremental updates work on 8 x 8 pixel blocks: one int64 word per block row
BLOCKED_MIN_PIXELS = 4 * 128 * 128  # below (N R^2), the plain full-raster update is as fast
NONFINITE_ACTION = "the action (angular velocity) holds NaN or inf; check the policy"


class CoverageEnv(EnvBase):
    """Batched coverage path planning in UV (see the module docstring).

    Args:
        rasters: one :class:`UVRaster` per object, all with the same resolution.
        backend: contact backend: ``touched(object_index (N,), poses (N, 3)) -> (N, R, R)``
            for all envs; a stateful one also has ``reset(env_ids (M,), object_index (M,),
            poses (M, 3)) -> (M, R, R)`` and ``failures(n) -> (N,) bool``.
        env: :class:`EnvConfig`.
        reward: :class:`RewardConfig`.
        object_index: which object each env holds (length ``env.num_envs``); default round
            robin over the objects.
        jacobians: per object (R, R, 3, 2) dS/d(u, v) at the pixels (needed for
            ``speed_unit: metres``).
        seed: seed of the start poses.
        reward_scale: per object, the factor the reward is multiplied by
            (:func:`reward_scales`); default 1 (the terms' own unit).

    >>> env = CoverageEnv([raster], FootprintContact([raster], [uvmap]), EnvConfig(num_envs=4))
    ... # doctest: +SKIP
    >>> td = env.rollout(10)                                                    # doctest: +SKIP
    """

    def __init__(self, rasters: Sequence[UVRaster], backend, env: EnvConfig | None = None,
                 reward: RewardConfig | None = None, object_index: Sequence[int] | None = None,
                 jacobians: Sequence | None = None, seed: int = 0, device="cpu",
                 reward_scale: Sequence[float] | None = None,
                 move_masks: Sequence | None = None) -> None:
        self.cfg, self.rcfg = env or EnvConfig(), reward or RewardConfig()
        n = self.cfg.num_envs
        super().__init__(device=device, batch_size=torch.Size([n]))
        res = {r.resolution for r in rasters}
        if len(res) != 1:
            raise ConfigError(f"all objects need the same raster resolution, got {sorted(res)}")
        self.R = res.pop()
        self.backend = backend
        as_t = lambda a, dt: torch.as_tensor(a, dtype=dt, device=device)  # noqa: E731
        self.valid_k = torch.stack([as_t(r.valid, torch.bool) for r in rasters])
        self.hole_k = torch.stack([as_t(r.hole, torch.bool) for r in rasters])
        # where the tool's centre may go: the valid pixels, less each hole with a margin
        # (``move_masks``, per object; default the valid pixels)
        self.move_k = (self.valid_k if move_masks is None else
                       torch.stack([as_t(m, torch.bool) for m in move_masks]) & self.valid_k)
        # Pixel weights: 3D area over the summed area of the valid pixels (the ROI area up to
        # the raster's quadrature error), so full coverage is exactly 1 (cpp_rl.metrics).
        self.area_k = torch.stack([as_t(r.area * r.valid / (r.area * r.valid).sum(),
                                        torch.float32) for r in rasters])
        self.jac_k = None if jacobians is None else torch.stack(
            [as_t(j, torch.float32) for j in jacobians])
        if self.cfg.speed_unit == "metres" and self.jac_k is None:
            raise ConfigError("env.speed_unit=metres needs the maps' Jacobians")
        k = len(rasters)
        idx = list(object_index) if object_index is not None else [i % k for i in range(n)]
        if len(idx) != n or min(idx) < 0 or max(idx) >= k:
            raise ConfigError(f"object_index must give one object in [0, {k}) per env ({n})")
        self.object_index = torch.as_tensor(idx, dtype=torch.long, device=device)
        self.max_turn = math.radians(self.cfg.max_turn_deg)
        # the reward's unit: per env, the scale of the whole reward and (area_weighted) the
        # ROI's pixel count, which turns the new area's ROI fraction into area-weighted pixels;
        # None where both are 1
        scale = torch.ones(k) if reward_scale is None else torch.as_tensor(
            list(reward_scale), dtype=torch.float32)
        if len(scale) != k or not bool(torch.isfinite(scale).all() and (scale > 0).all()):
            raise ConfigError(f"reward_scale must give one finite positive factor per object "
                              f"({k}), got {scale.tolist()}")
        pixels = (self.valid_k.sum(dim=(-2, -1)).float().cpu() if self.rcfg.area_weighted
                  else torch.ones(k))
        self._reward_unit = None if bool((scale == 1).all() and (pixels == 1).all()) else (
            scale[self.object_index.cpu()].to(device), pixels[self.object_index.cpu()].to(device))
        # incremental block updates (see the module docstring); the full-raster path otherwise
        self._blockable = self.R % BLOCK == 0 and sys.byteorder == "little"
        self._blocked = self._blockable and n * self.R ** 2 >= BLOCKED_MIN_PIXELS
        if self._blockable:
            nb = self.R // BLOCK
            self._nb = nb
            area = self.area_k.view(k, nb, BLOCK, nb, BLOCK).permute(0, 1, 3, 2, 4)
            self._area_b = area.reshape(k * nb * nb, BLOCK * BLOCK).contiguous()  # (K*NB, 64)
            self._valid_w = self.valid_k.view(torch.int64).view(-1)  # (K*R*R/8,) row words
            self._tables(device)
        self._valid_obj, self._valid_n = None, None
        self.kernel = kernels.ENABLED  # the fused numba kernels (cpp_rl.kernels): the
        # block update and the inside test
        # ... and the step's kinematics and reward (not for steps in metres, or off the CPU)
        self._kernel_step = (kernels.ENABLED and self.cfg.speed_unit != "metres"
                             and torch.device(device).type == "cpu")
        self._make_specs()
        self.set_seed(seed)
        self._state_init()

    # ------------------------------------------------------------------ specs and state
    def _make_specs(self) -> None:
        n, R = self.batch_size[0], self.R
        self.observation_spec = Composite(
            coverage=Categorical(2, shape=(n, R, R), dtype=torch.bool),
            valid=Categorical(2, shape=(n, R, R), dtype=torch.bool),
            uv=Bounded(-1.0, 1.0, shape=(n, 2), dtype=torch.float32),
            heading=Bounded(-math.pi, math.pi, shape=(n, 1), dtype=torch.float32),
            coverage_ratio=Bounded(0.0, 1.0, shape=(n, 1), dtype=torch.float32),
            step_count=Unbounded(shape=(n, 1), dtype=torch.int64),
            collision=Categorical(2, shape=(n, 1), dtype=torch.bool),
            sim_failure=Categorical(2, shape=(n, 1), dtype=torch.bool),
            **{f"reward_{t}": Unbounded(shape=(n, 1), dtype=torch.float32)
               for t in ("coverage", "tv", "const", "collision", "turn")},
            shape=(n,))
        self.action_spec = Bounded(-self.max_turn, self.max_turn, shape=(n, 1),
                                   dtype=torch.float32)
        self.reward_spec = Unbounded(shape=(n, 1), dtype=torch.float32)
        flag = Categorical(2, shape=(n, 1), dtype=torch.bool)
        self.done_spec = Composite(done=flag.clone(), terminated=flag.clone(),
                                   truncated=flag.clone(), shape=(n,))

    def _state_init(self) -> None:
        n, R, dev = self.batch_size[0], self.R, self.device
        self.uv = torch.zeros(n, 2, device=dev)
        self.heading = torch.zeros(n, device=dev)
        self.coverage = torch.zeros(n, R, R, dtype=torch.bool, device=dev)
        self.tv = torch.zeros(n, device=dev)
        self._tv_e = torch.zeros(n, dtype=torch.long, device=dev)  # TV terms equal to 1 ...
        self._tv_b = torch.zeros(n, dtype=torch.long, device=dev)  # ... and to sqrt(2)
        if self._blockable:  # per block: pixels covered or invalid (64: nothing left to touch),
            nb2 = self._nb ** 2  # and the TV terms (equal to 1, to sqrt(2)) at its pixels
            self._done = torch.zeros(n * nb2, dtype=torch.long, device=dev)
            self._tv_blk = torch.zeros(n * nb2, 2, dtype=torch.long, device=dev)
        self.steps = torch.zeros(n, dtype=torch.long, device=dev)
        self.ratio = torch.zeros(n, device=dev)  # covered ROI fraction, updated incrementally

    def _set_seed(self, seed: int | None) -> None:
        self.rng = torch.Generator(device="cpu").manual_seed(int(seed or 0))

    # ------------------------------------------------------------------ helpers
    def _pixel(self, uv: torch.Tensor) -> torch.Tensor:
        """(N, 2) long (row, col) of UV points, clipped to the grid."""
        return pixel_of(uv, self.R)

    def _inside(self, obj: torch.Tensor, uv: torch.Tensor) -> torch.Tensor:
        """(N,) bool: UV points inside the square and where the tool may go on their object
        (a valid pixel, not in a hole's margin)."""
        if self.kernel and uv.dtype == torch.float32 and kernels.available(uv):
            return kernels.inside(self.move_k, obj, uv)  # the same test, one loop
        ij = self._pixel(uv)
        in_box = (uv.abs() <= 1.0).all(dim=-1)
        return in_box & self.move_k[obj, ij[:, 0], ij[:, 1]]

    def inside(self, obj: torch.Tensor, uv: torch.Tensor) -> torch.Tensor:
        """(N,) bool: UV points (N, 2) inside the square and where the tool may go on their
        objects ``obj`` (N,), the env's own test of a move."""
        return self._inside(obj, uv)

    def _valid_envs(self) -> torch.Tensor:
        """(N, R, R) bool: where the tool may go on each env's object (the observation's
        ``valid``: the valid pixels less the holes with their margin, so that the maps draw a
        hole's margin as a border; cached per ``object_index``)."""
        key = (self.object_index, self.object_index._version)
        if self._valid_obj is None or key[0] is not self._valid_obj[0] or key[1] != \
                self._valid_obj[1]:
            self._valid_obj, self._valid_n = key, self.move_k[self.object_index]
        return self._valid_n

    def _coverage_ratio(self, obj: torch.Tensor, coverage: torch.Tensor) -> torch.Tensor:
        return (self.area_k[obj] * (coverage & self.valid_k[obj])).sum(dim=(-2, -1))

    def _random_starts(self, m: int, obj: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Uniform valid UV points (rejection sampling) and uniform headings."""
        uv = torch.empty(m, 2, device=self.device)
        todo = torch.ones(m, dtype=torch.bool, device=self.device)
        for _ in range(100):
            k = int(todo.sum())
            if k == 0:
                break
            cand = (torch.rand(k, 2, generator=self.rng) * 2 - 1).to(self.device)
            ok = self._inside(obj[todo], cand)
            rows = torch.nonzero(todo).squeeze(-1)
            uv[rows[ok]] = cand[ok]
            todo[rows[ok]] = False
        uv[todo] = 0.0
        heading = (torch.rand(m, generator=self.rng) * 2 - 1).to(self.device) * math.pi
        return uv, heading

    def _observation(self, extra: dict | None = None) -> TensorDict:
        out = {
            "coverage": self.coverage.clone(),
            # the same read-only tensor every step (the mask never changes; a clone would cost
            # 1 MB a step at N = 64, R = 128): do not write into it
            "valid": self._valid_envs(),
            "uv": self.uv.clone(),
            "heading": self.heading.unsqueeze(-1).clone(),
            "coverage_ratio": self.ratio.unsqueeze(-1).clone(),
            "step_count": self.steps.unsqueeze(-1).clone(),
        }
        out.update(extra or {})
        # every value is a tensor of the env's batch size on its device, built above (the
        # specs say so): skip TensorDict's per-key checks (about 25 us a step at N = 64)
        return TensorDict._new_unsafe(out, batch_size=self.batch_size, device=self.device)

    # ------------------------------------------------------------------ reset / step
    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        n = self.batch_size[0]
        mask = torch.ones(n, dtype=torch.bool, device=self.device)
        if tensordict is not None and "_reset" in tensordict:
            mask = tensordict.get("_reset").reshape(n).to(self.device)
        ids = torch.nonzero(mask).squeeze(-1)
        obj = self.object_index[ids]
        if self.cfg.start == "fixed":
            uv = torch.tensor(self.cfg.start_uv, dtype=torch.float32,
                              device=self.device).expand(len(ids), 2).clone()
            heading = torch.full((len(ids),), math.radians(self.cfg.start_heading_deg),
                                 device=self.device)
            if not bool(self._inside(obj, uv).all()):
                raise ConfigError(f"env.start_uv={list(self.cfg.start_uv)} is outside the "
                                  f"valid UV domain of an object; pick a point inside it")
        else:
            uv, heading = self._random_starts(len(ids), obj)
        self.uv[ids], self.heading[ids] = uv, heading
        self.steps[ids] = 0
        poses = torch.cat([uv, heading.unsqueeze(-1)], dim=-1)
        # A stateful backend (MuJoCo) presses each reset slot at its start pose; a stateless
        # one (the footprint) just evaluates the poses.
        if hasattr(self.backend, "reset"):
            touched = self.backend.reset(ids, obj, poses)
        else:
            touched = self.backend.touched(obj, poses)
        touched = touched.to(self.device) & self.valid_k[obj]
        cov = self.hole_k[obj] | touched
        self.coverage[ids] = cov
        self._tv_e[ids], self._tv_b[ids] = tv_counts(cov)
        self.tv = tv_from_counts(self._tv_e, self._tv_b)
        self.ratio[ids] = self._coverage_ratio(obj, cov)
        if self._blocked:  # (set before the first reset)
            nb, m, R = self._nb, len(ids), self.R
            done = (cov | ~self.valid_k[obj]).view(m, nb, BLOCK, nb, BLOCK)
            rows = (ids.unsqueeze(1) * nb * nb + torch.arange(nb * nb, device=self.device)).view(-1)
            self._done[rows] = done.sum(dim=(2, 4), dtype=torch.long).view(-1)
            base = cov[:, :-1, :-1]  # the TV terms at each pixel, summed per block
            di, dj = cov[:, 1:, :-1] ^ base, cov[:, :-1, 1:] ^ base
            terms = torch.zeros(2, m, R, R, dtype=torch.uint8, device=self.device)
            terms[0, :, :-1, :-1] = di | dj
            terms[1, :, :-1, :-1] = di & dj
            per_block = terms.view(2, m, nb, BLOCK, nb, BLOCK).sum(dim=(3, 5), dtype=torch.long)
            self._tv_blk[rows] = per_block.view(2, -1).T
        zeros = torch.zeros(n, 1, device=self.device)
        return self._observation({
            "collision": torch.zeros(n, 1, dtype=torch.bool, device=self.device),
            "sim_failure": torch.zeros(n, 1, dtype=torch.bool, device=self.device),
            **{f"reward_{t}": zeros.clone()
               for t in ("coverage", "tv", "const", "collision", "turn")},
            "done": torch.zeros(n, 1, dtype=torch.bool, device=self.device),
            "terminated": torch.zeros(n, 1, dtype=torch.bool, device=self.device),
            "truncated": torch.zeros(n, 1, dtype=torch.bool, device=self.device),
        })

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        omega = tensordict.get("action")
        if (self.kernel and self._kernel_step and omega.dtype == torch.float32
                and omega.device.type == "cpu" and omega.numel() == len(self.uv)):
            return self._step_kernels(omega.reshape(-1))
        omega = omega.reshape(-1).to(self.device)
        if not bool(torch.isfinite(omega).all()):
            raise ConfigError(NONFINITE_ACTION)
        obj = self.object_index
        step = self.cfg.speed  # UV units a step (a scalar for every env)
        if self.cfg.speed_unit == "metres":
            # The UV step of `speed` metres along the new heading: speed / |J d|.
            heading = wrap_angle(self.heading + omega.clamp(-self.max_turn, self.max_turn))
            d = torch.stack([torch.cos(heading), torch.sin(heading)], dim=-1)
            ij = self._pixel(self.uv)
            jac = self.jac_k[obj, ij[:, 0], ij[:, 1]]  # (N, 3, 2)
            stretch = torch.linalg.vector_norm(jac @ d.unsqueeze(-1), dim=(-2, -1))
            step = self.cfg.speed / stretch.clamp_min(1e-6)
        self.uv, heading, ok = advance(self.uv, self.heading, omega, step,
                                       lambda p: self._inside(obj, p), self.max_turn)
        self.heading = heading
        self.steps += 1
        new_area, new_count = self._press_state(obj, torch.cat([self.uv, heading.unsqueeze(-1)],
                                                               dim=-1))
        sim_failure = self._failures(len(obj))
        if sim_failure is None:
            sim_failure = torch.zeros(len(obj), dtype=torch.bool, device=self.device)
        tv = tv_from_counts(self._tv_e, self._tv_b)
        r = self.rcfg
        self.ratio = self.ratio + new_area
        gain = new_area if r.area_weighted else new_count
        terms = {
            "coverage": r.coverage * gain,
            "tv": -r.tv * (tv - self.tv),
            "const": torch.full_like(gain, r.const),
            "collision": torch.where(ok, 0.0, r.collision).to(gain.dtype),
        }
        self.tv = tv
        reward = sum(terms.values()).unsqueeze(-1)
        ratio = self.ratio
        terminated = (ratio >= self.cfg.target_coverage) | sim_failure
        truncated = (self.steps >= self.cfg.max_steps) & ~terminated
        out = {f"reward_{k}": v.unsqueeze(-1).float() for k, v in terms.items()}
        out["reward"] = reward.float()
        self._rescale(out)
        self._turn_cost(out, omega)
        return self._observation({
            "collision": (~ok).unsqueeze(-1),
            "sim_failure": sim_failure.unsqueeze(-1),
            **out,
            "terminated": terminated.unsqueeze(-1),
            "truncated": truncated.unsqueeze(-1),
            "done": (terminated | truncated).unsqueeze(-1),
        })

    def _step_kernels(self, omega: torch.Tensor) -> TensorDictBase:
        """:meth:`_step` in the numba kernels (float32 actions on the CPU, UV speed): the
        same float32 operations, bit for bit (tested). The turn, the move and the step's end
        write the state in place and return fresh copies for the observation, so a step makes
        no torch ops beyond the coverage's clone and the cosines."""
        if not kernels.turn(self.heading, omega, self.max_turn):
            raise ConfigError(NONFINITE_ACTION)
        obj = self.object_index
        ok, uv, heading, poses = kernels.move(self.uv, self.heading, self.cfg.speed,
                                              self.move_k, obj)
        new_area, new_count = self._press_state(obj, poses)
        out = kernels.step_terms(new_area, new_count, self._tv_e, self._tv_b, self.tv,
                                 self.ratio, self.steps, ok, self._failures(len(obj)), self.rcfg,
                                 self.cfg.target_coverage, self.cfg.max_steps)
        self._rescale(out)
        self._turn_cost(out, omega)
        out.update(coverage=self.coverage.clone(), valid=self._valid_envs(), uv=uv,
                   heading=heading)
        # every value is a fresh tensor of the env's batch size on its device (the specs
        # say so): skip TensorDict's per-key checks
        return TensorDict._new_unsafe(out, batch_size=self.batch_size, device=self.device)

    def _rescale(self, out: dict) -> None:
        """The reward in its unit (``reward.scale``, ``reward.area_weighted``), in place on a
        step's outputs (both step paths, the same float32 ops): when area-weighted,
        ``reward_coverage`` counts area-weighted pixels (the new ROI fraction times the ROI's
        pixel count: each pixel weighs its 3D area over the mean pixel's), so that every term
        is in pixels as in the paper; ``reward`` = the terms' sum times the object's scale. The
        ``reward_*`` terms stay in the config's weights (the raw reward is their sum)."""
        if self._reward_unit is None:
            return
        scale, pixels = self._reward_unit
        out["reward_coverage"] = out["reward_coverage"] * pixels.unsqueeze(-1)
        raw = (out["reward_coverage"] + out["reward_tv"] + out["reward_const"]
               + out["reward_collision"])
        out["reward"] = raw * scale.unsqueeze(-1)

    def _turn_cost(self, out: dict, omega: torch.Tensor) -> None:
        """``reward_turn`` = - ``reward.turn`` times the step's turn |omega| (radians, clamped
        to the turn bound), in the reward's unit, added to ``reward`` in place (both step
        paths; with ``reward.turn`` = 0 the term is zero and the reward untouched)."""
        w = float(self.rcfg.turn)
        if not w:
            out["reward_turn"] = torch.zeros_like(out["reward"])
            return
        cost = omega.reshape(-1, 1).to(out["reward"]).clamp(-self.max_turn, self.max_turn)
        out["reward_turn"] = cost.abs_().mul_(-w)
        out["reward"] = out["reward"] + out["reward_turn"]

    def _press_state(self, obj: torch.Tensor, poses: torch.Tensor
                     ) -> tuple[torch.Tensor, torch.Tensor]:
        """Press every env at ``poses`` (N, 3): float32, or float64 holding float32 values
        (:func:`cpp_rl.kernels.move`'s); update the coverage and its TV counts. Returns the
        new area (N,) and new pixel count (N,) float32."""
        if self._blocked:
            return self._update_blocks(obj, poses)
        touched = self.backend.touched(obj, poses.float()).to(self.device) & self.valid_k[obj]
        new = touched & ~self.coverage
        self.coverage |= touched
        self._tv_e, self._tv_b = tv_counts(self.coverage)
        return (self.area_k[obj] * new).sum(dim=(-2, -1)), new.sum(dim=(-2, -1)).float()

    def _failures(self, n: int) -> torch.Tensor | None:
        """(N,) bool: the stateful backend's failed simulations this step; None for a
        stateless one."""
        failure = getattr(self.backend, "failures", None)
        return failure(n) if callable(failure) else None

    # ------------------------------------------------------------------ incremental update
    def _tables(self, device) -> None:
        """Per block b (bi = b // nb, bj = b % nb) of the row words (R / 8 a raster row):
        ``_blk_word`` (NB,) its first word within a raster, ``_blk_up`` / ``_blk_left`` (NB,)
        the block above / left (itself on the border), and the masks (-1 / 0, int64) of the
        words its TV terms read (``_tv_m0`` (NB, 9): rows 8 bi .. 8 bi + 8 inside the raster;
        ``_tv_m1`` (NB, 8): a next word exists) and of the terms themselves (``_tv_mt`` (NB, 8):
        the raster's last row and column have none)."""
        R, nb = self.R, self._nb
        b = torch.arange(nb * nb, device=device)
        bi, bj = b // nb, b % nb
        self._blk_word = bi * BLOCK * nb + bj
        self._blk_up = torch.where(bi > 0, b - nb, b)
        self._blk_left = torch.where(bj > 0, b - 1, b)
        self._row8 = torch.arange(BLOCK, device=device) * nb  # word offsets of a block's rows
        self._row9 = torch.arange(BLOCK + 1, device=device) * nb
        rows = bi.unsqueeze(1) * BLOCK + torch.arange(BLOCK + 1, device=device)
        ones = torch.full((), -1, dtype=torch.long, device=device)
        self._tv_m0 = torch.where(rows < R, ones, 0)
        self._tv_m1 = torch.where((bj < nb - 1).unsqueeze(1), ones, 0).expand(-1, BLOCK)
        last_col = torch.where(bj == nb - 1, (1 << 56) - 1, ones).unsqueeze(1)  # no byte 7
        self._tv_mt = torch.where(rows[:, :BLOCK] < R - 1, ones, 0) & last_col

    def _touched_blocks(self, obj: torch.Tensor, poses: torch.Tensor
                        ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The touched pixels as blocks: env (P,), block (P,) and its 8 row words (P, 8)
        int64 (a byte per pixel, 0 or 1), from the backend's block evaluation when it has one
        (skipping finished blocks), else cut out of its full (N, R, R) mask."""
        be, n, nb = self.backend, len(obj), self._nb
        if getattr(be, "has_blocks", False) and be.resolution == self.R:
            skip = (self._done == BLOCK * BLOCK).view(n, nb * nb)
            env, block, hit = be.touched_blocks(obj, poses, skip=skip)
            return env.to(self.device), block.to(self.device), hit.to(self.device).view(
                torch.int64)
        touched = be.touched(obj, poses).to(self.device)
        env, block = torch.nonzero(touched.view(n, nb, BLOCK, nb, BLOCK).any(4).any(2)
                                   .view(n, nb * nb), as_tuple=True)
        idx = (env * (self.R * nb) + self._blk_word[block]).unsqueeze(1) + self._row8
        return env, block, torch.take(touched.view(torch.int64), idx)

    def _tv_block_counts(self, flat: torch.Tensor, block: torch.Tensor) -> torch.Tensor:
        """TV term counts (Q, 2) long (either, both: :func:`cpp_rl.transforms.maps.tv_counts`)
        of the terms at the pixels of blocks ``block`` (Q,) whose first row word in the
        coverage is ``flat`` (Q,).

        A term at (i, j) reads pixels (i, j), (i + 1, j), (i, j + 1): a block's terms need its
        8 row words, the row below and the first byte of the next word of each row (zero past
        the raster; the last row and column of the raster have no term)."""
        cov_w = self.coverage.view(torch.int64)
        last = cov_w.numel() - 1
        f = flat.unsqueeze(1)
        w0 = torch.take(cov_w, (f + self._row9).clamp_(max=last)) & self._tv_m0[block]
        w1 = torch.take(cov_w, (f + self._row8 + 1).clamp_(max=last)) & self._tv_m1[block]
        x = w0[:, :BLOCK]
        di = x ^ w0[:, 1:]  # byte c: pixel (i + 1, j) vs (i, j)
        dj = x ^ ((x >> 8) | (w1 << 56))  # byte c: pixel (i, j + 1) vs (i, j)
        mask = self._tv_mt[block]
        terms = torch.stack([(di | dj) & mask, (di & dj) & mask], 1)  # (Q, 2, 8) words
        return terms.view(torch.uint8).view(len(flat), 2, BLOCK * BLOCK).sum(dim=2)

    def block_state(self) -> BlockState:
        """The env's state on 8 x 8 blocks (:class:`cpp_rl.contact.BlockState`: coverage,
        valid masks, finished-pixel and TV counts per block, TV counts per env, pixel areas
        per block), the tensors themselves: a backend's ``press_into`` writes a step's press
        into them in place, as :func:`cpp_rl.kernels.update_blocks` does. Only with the
        block updates (R a multiple of 8); take it afresh for each press."""
        return BlockState(self.coverage, self.valid_k, self._done, self._tv_blk, self._tv_e,
                          self._tv_b, self._area_b)

    def _update_blocks(self, obj: torch.Tensor, poses: torch.Tensor
                       ) -> tuple[torch.Tensor, torch.Tensor]:
        """Press every env at ``poses``: update coverage, TV counts and finished-block counts
        from the touched blocks only. Returns the new area (N,) and new pixel count (N,)
        float32."""
        n, nb, R, dev = len(obj), self._nb, self.R, self.device
        nb2, env_words = nb * nb, R * nb
        press = getattr(self.backend, "press_into", None)
        if (self.kernel and press is not None and self.backend.resolution == R
                and kernels.available(self.coverage)):  # the backend presses the state itself
            out = press(obj, poses, self.block_state())
            if out is not None:
                return out
        env, block, hit = self._touched_blocks(obj, poses.float())
        if self.kernel and kernels.available(self.coverage):  # the same update, one loop
            return kernels.update_blocks(self.coverage, self.valid_k, obj, env, block,
                                         hit.view(torch.bool).view(-1, BLOCK * BLOCK),
                                         self._done, self._tv_blk, self._tv_e, self._tv_b,
                                         self._area_b)
        word = self._blk_word[block]
        idx = (env * env_words + word).unsqueeze(1) + self._row8  # (P, 8) coverage words
        cov_w = self.coverage.view(torch.int64).view(-1)
        old = cov_w[idx]
        single = self.valid_k.shape[0] == 1
        vidx = idx - (env * env_words).unsqueeze(1) if single else \
            idx + ((obj[env] - env) * env_words).unsqueeze(1)
        # bytes are 0/1: ~old is 0xFE/0xFF per byte, so the AND keeps exactly the new pixels
        new = hit & torch.take(self._valid_w, vidx) & ~old
        cov_w[idx] = old | new
        new_b = new.view(torch.uint8).view(len(env), BLOCK * BLOCK)
        count = new_b.sum(dim=1)  # (P,)
        pair = env * nb2 + block
        self._done.index_add_(0, pair, count)
        # blocks whose TV terms can change: the changed ones and those above and left of them
        changed = count > 0
        env_c, block_c = env[changed], block[changed]
        base = env_c * nb2
        touch = torch.zeros(n * nb2, dtype=torch.bool, device=dev)
        touch[torch.cat([base + block_c, base + self._blk_up[block_c],
                         base + self._blk_left[block_c]])] = True
        tpair = torch.nonzero(touch).squeeze(1)
        te, tb = tpair // nb2, tpair % nb2
        counts = self._tv_block_counts(te * env_words + self._blk_word[tb], tb)
        delta = counts - self._tv_blk[tpair]
        self._tv_blk[tpair] = counts
        self._tv_e = self._tv_e.index_add(0, te, delta[:, 0])
        self._tv_b = self._tv_b.index_add(0, te, delta[:, 1])
        flat = block if single else block + obj[env] * nb2
        area = (self._area_b[flat] * new_b).sum(dim=1)
        zeros = torch.zeros(n, dtype=torch.float32, device=dev)
        return zeros.index_add(0, env, area), zeros.index_add(0, env, count.float())

def make_coverage_env(cfg, geometries=None, device="cpu") -> CoverageEnv:
    """The coverage env of ``cfg`` (its ``object``, ``env``, ``reward``, ``contact``) on the
    contact backend ``contact.backend`` (:func:`cpp_rl.contact.make_backend`). ``geometries``
    (a list) puts several objects in one batch (round robin)."""
    from cpp_rl.geometry.objects import build_geometry

    if geometries is None:
        geometries = [build_geometry(cfg.object, cfg.uv, cfg.data_dir, cfg.cache_dir,
                                     cfg.use_cache)]
    rasters = [g.raster for g in geometries]
    jacobians = [g.uvmap.face_jacobians[g.raster.face.clip(0)] for g in geometries]
    index = [i % len(geometries) for i in range(cfg.env.num_envs)]
    backend = make_backend(cfg, geometries, index, device)
    scales = reward_scales(cfg, geometries)
    from cpp_rl.policies.holes import move_mask

    return CoverageEnv(rasters, backend, cfg.env, cfg.reward, index, jacobians, cfg.seed, device,
                       reward_scale=scales, move_masks=[move_mask(cfg, g) for g in geometries])


def reward_scales(cfg, geometries) -> list[float]:
    """Per object, the factor of ``reward.scale`` (1 / the unit; the terms are in pixels, or
    area-weighted pixels with ``reward.area_weighted``):

    - ``sweep``: what one step of the sponge over fresh ground covers: its long edge times the
      step (``env.speed``), both in pixels at the object's median pixel size (the square root
      of the valid pixels' median 3D area); a full-width step onto uncovered surface then earns
      about ``reward.coverage``;
    - ``footprint``: the sponge's bottom (long x short edge) in pixels;
    - ``none``: 1 (the paper's raw pixel reward).
    """
    import numpy as np

    out = []
    for g in geometries:
        r = g.raster
        if cfg.reward.scale == "none":
            out.append(1.0)
            continue
        area = np.asarray(r.area)[np.asarray(r.valid, bool)]
        side = float(np.sqrt(np.median(area)))  # metres per pixel
        long_px, short_px = (float(x) / side for x in cfg.sponge.size[:2])
        step_px = (cfg.env.speed * r.resolution / 2 if cfg.env.speed_unit == "uv"
                   else cfg.env.speed / side)
        out.append(1.0 / (long_px * (step_px if cfg.reward.scale == "sweep" else short_px)))
    return out
