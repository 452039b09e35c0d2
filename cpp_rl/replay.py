"""Compact replay storage: transitions stored small, observations built when sampling.

1e6 float observations of 12 x 64 x 64 would need ~393 GB (FACTS.md), so the buffer (a TorchRL
:class:`~torchrl.data.ReplayBuffer` over a :class:`~torchrl.data.LazyTensorStorage`) holds one of
two compact forms, chosen by ``algo.storage``:

``packed``
    the env's raw state, observation and next observation: the coverage raster bit-packed
    (R * R / 8 bytes: 2 KiB at R = 128), ``uv`` (2 float), ``heading`` (1 float) and the object
    index (the ``valid`` mask comes from the object's raster), plus action, reward, done and
    terminated. Sampling unpacks the rasters and builds the egocentric maps of observation and
    next observation with :func:`cpp_rl.transforms.maps.egocentric_maps`. ~4.1 KiB a transition
    at R = 128 whatever the map layout: the choice for the paper's 64 x 64 maps and 1e6 buffer
    (~4.1 GB).

``maps``
    the egocentric maps of observation and next observation quantised to uint8 (value * 255;
    maps lie in [0, 1], so the error is at most 1/510). ``2 * 3 S * H * W`` bytes (24 KiB for
    4 x 3 x 32 x 32): no map building when sampling, which on 2 CPU cores costs more than the
    network update itself (the CPU preset's choice).

:meth:`CompactReplay.nbytes_per_transition` gives the exact figure for a layout.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.data.replay_buffers.samplers import RandomSampler

from cpp_rl.errors import ConfigError
from cpp_rl.transforms.maps import egocentric_maps

__all__ = ["CompactReplay", "NStepReturns", "pack_bits", "unpack_bits"]

_SHIFTS = torch.arange(8, dtype=torch.uint8)


def pack_bits(mask: torch.Tensor) -> torch.Tensor:
    """Bit-pack boolean rasters: ``(..., R, R) bool -> (..., ceil(R*R / 8)) uint8``, bit b of
    byte i holding pixel ``8 i + b`` of the row-major raster (numpy's ``packbits`` with
    ``bitorder="little"``; done in torch so it runs on the storage's device)."""
    flat = mask.reshape(*mask.shape[:-2], -1)
    n = flat.shape[-1]
    pad = (-n) % 8
    if pad:
        flat = torch.nn.functional.pad(flat, (0, pad))
    bits = flat.reshape(*flat.shape[:-1], -1, 8).to(torch.uint8)
    return (bits << _SHIFTS.to(bits.device)).sum(dim=-1, dtype=torch.uint8)


def unpack_bits(packed: torch.Tensor, resolution: int) -> torch.Tensor:
    """Inverse of :func:`pack_bits`: ``(..., B) uint8 -> (..., R, R) bool``."""
    bits = (packed.unsqueeze(-1) >> _SHIFTS.to(packed.device)) & 1
    flat = bits.reshape(*packed.shape[:-1], -1)[..., :resolution * resolution]
    return flat.reshape(*packed.shape[:-1], resolution, resolution).bool()


class CompactReplay:
    """A replay buffer of compact transitions (see the module docstring).

    Args:
        capacity: transitions kept (FIFO).
        storage: ``packed`` or ``maps``.
        valid: (K, R, R) bool, the valid mask of each object (``packed`` needs it).
        maps: the map layout ``(n_scales, factor, size[, base_extent])``
            (:func:`cpp_rl.transforms.maps.egocentric_maps`).
        device: where the storage lives (and where sampled batches are built).
        batch_size: transitions per sample.

    ``extend(batch)`` takes a collector batch (any batch dims) with ``coverage``, ``uv``,
    ``heading``, ``action`` and ``("next", ...)`` the same plus ``reward``, ``done``,
    ``terminated``; ``object_index`` (batch dims) says which object each env holds.
    ``sample()`` returns a ``(batch_size,)`` TensorDict with ``maps``, ``action`` and ``next``:
    ``maps``, ``reward``, ``done``, ``terminated`` (float maps, on ``device``).
    """

    def __init__(self, capacity: int, storage: str, valid: torch.Tensor,
                 maps: tuple, device: torch.device | str = "cpu",
                 batch_size: int = 256) -> None:
        if storage not in ("packed", "maps"):
            raise ConfigError(f"algo.storage must be packed or maps, got '{storage}'")
        self.kind, self.device = storage, torch.device(device)
        self.valid = valid.to(self.device)
        self.resolution = int(valid.shape[-1])
        self.n_scales, self.factor, self.size = int(maps[0]), float(maps[1]), int(maps[2])
        self.base_extent = None if len(maps) < 4 or maps[3] is None else float(maps[3])
        self.batch_size = batch_size
        self.buffer = ReplayBuffer(storage=LazyTensorStorage(capacity, device=self.device),
                                   sampler=RandomSampler(), batch_size=batch_size)

    # ------------------------------------------------------------------ writing
    def _maps(self, coverage, obj, uv, heading) -> torch.Tensor:
        return egocentric_maps(coverage, self.valid[obj], uv, heading, self.n_scales,
                               self.factor, self.size, self.base_extent)

    def compact(self, batch: TensorDictBase, object_index: torch.Tensor) -> TensorDict:
        """The stored form of ``batch`` (flattened to one batch dim)."""
        b = batch.reshape(-1)
        lead = object_index.to(b.device).reshape(-1, *([1] * (batch.ndim - 1)))
        obj = lead.expand(batch.shape).reshape(-1)
        nxt = b.get("next")
        out = {"action": b.get("action").float(),
               "reward": nxt.get("reward").float(),
               **({"steps_to_next_obs": b.get("steps_to_next_obs").to(torch.uint8)}
                  if "steps_to_next_obs" in b.keys() else {}),
               "done": nxt.get("done").bool(),
               "terminated": nxt.get("terminated").bool()}
        if self.kind == "packed":
            out.update(obj=obj.to(torch.int16),
                       coverage=pack_bits(b.get("coverage")), uv=b.get("uv").float(),
                       heading=b.get("heading").float(),
                       next_coverage=pack_bits(nxt.get("coverage")),
                       next_uv=nxt.get("uv").float(), next_heading=nxt.get("heading").float())
        else:
            maps = b.get("maps", None)
            if maps is None:  # random frames: the policy did not run, so build them here
                maps = self._maps(b.get("coverage"), obj, b.get("uv"), b.get("heading"))
            nmaps = self._maps(nxt.get("coverage"), obj, nxt.get("uv"), nxt.get("heading"))
            out.update(maps=(maps * 255.0).round_().to(torch.uint8),
                       next_maps=(nmaps * 255.0).round_().to(torch.uint8))
        return TensorDict(out, batch_size=b.shape).to(self.device)

    def extend(self, batch: TensorDictBase, object_index: torch.Tensor) -> None:
        """Store a collector batch; ``object_index`` (N,) is the object of each env (the
        batch's first dim)."""
        self.buffer.extend(self.compact(batch, object_index))

    # ------------------------------------------------------------------ reading
    def expand(self, stored: TensorDictBase) -> TensorDict:
        """Training batch (float maps of observation and next observation) of stored
        transitions."""
        if self.kind == "packed":
            obj = stored.get("obj").long()
            cov = unpack_bits(torch.cat([stored.get("coverage"), stored.get("next_coverage")]),
                              self.resolution)
            maps = self._maps(cov, torch.cat([obj, obj]),
                              torch.cat([stored.get("uv"), stored.get("next_uv")]),
                              torch.cat([stored.get("heading"), stored.get("next_heading")]))
            maps, nmaps = maps.chunk(2)
        else:
            maps = stored.get("maps").float().mul_(1.0 / 255.0)
            nmaps = stored.get("next_maps").float().mul_(1.0 / 255.0)
        n = stored.shape[0]
        nxt = TensorDict(maps=nmaps, reward=stored.get("reward"), done=stored.get("done"),
                         terminated=stored.get("terminated"), batch_size=[n])
        out = TensorDict(maps=maps, action=stored.get("action"), next=nxt, batch_size=[n])
        if "steps_to_next_obs" in stored.keys():  # n-step transitions (NStepReturns)
            out.set("steps_to_next_obs", stored.get("steps_to_next_obs").float())
        return out

    def sample(self, batch_size: int | None = None) -> TensorDict:
        """A random batch of transitions (uniform, with replacement), expanded."""
        return self.expand(self.buffer.sample(batch_size or self.batch_size))

    def __len__(self) -> int:
        return len(self.buffer)

    def nbytes_per_transition(self) -> int:
        """Bytes one stored transition takes."""
        if len(self.buffer) == 0:
            raise RuntimeError("nbytes_per_transition needs at least one stored transition")
        one = self.buffer.storage[0]
        return int(sum(v.numel() * v.element_size() for v in one.values(True, True)))

    def state_dict(self) -> dict:
        """The stored transitions (only the filled part: the storage is allocated at full
        capacity on the first write, and saving it whole would write gigabytes of zeros) and
        the writer's cursor."""
        n = len(self.buffer)
        data = self.buffer.storage[torch.arange(n)] if n else None
        return {"data": data, "writer": self.buffer.writer.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        """Inverse of :meth:`state_dict`: rewrites the transitions at their indices, then
        restores the cursor (the next write position of the ring buffer)."""
        if state.get("data") is not None:
            self.buffer.extend(state["data"].to(self.device))
        self.buffer.writer.load_state_dict(state["writer"])


class NStepReturns:
    """n-step transitions of collector batches ``(N envs, T steps)``, carried across batches.

    The transition of step t becomes ``(s_t, a_t, sum_{j<k} gamma^j r_{t+j}, s_{t+k})`` with
    ``k = min(n, steps to the episode's end)``, its ``done`` / ``terminated`` those of step
    ``t + k - 1``, and ``steps_to_next_obs = k`` (the key TorchRL's value estimators read to
    bootstrap with ``gamma^k``). The last ``n - 1`` steps of each env wait for the next batch,
    so every transition gets its full horizon. Written here rather than with TorchRL's
    ``MultiStep`` post-processor, which sums within one batch only: at the CPU preset's 4
    steps per env a batch, 3 of every 4 transitions of a 3-step return would be cut short.

    ``n = 1`` passes batches through unchanged.
    """

    OBS = ("coverage", "uv", "heading")

    def __init__(self, n: int, gamma: float) -> None:
        if n < 1:
            raise ConfigError(f"algo.n_step={n}: give the number of steps, an integer >= 1")
        self.n, self.gamma = int(n), float(gamma)
        self.carry: TensorDictBase | None = None

    def _select(self, batch: TensorDictBase) -> TensorDictBase:
        keys = [*self.OBS, "action", *[("next", k) for k in
                                       (*self.OBS, "reward", "done", "terminated")]]
        if "maps" in batch.keys():
            keys.append("maps")
        return batch.select(*keys)

    def __call__(self, batch: TensorDictBase) -> TensorDictBase | None:
        """The n-step transitions ready after ``batch`` (None when none is)."""
        if self.n == 1:
            return batch
        b = self._select(batch)
        if self.carry is not None:
            if ("maps" in self.carry.keys()) != ("maps" in b.keys()):  # random -> policy
                self.carry, b = self.carry.exclude("maps"), b.exclude("maps")
            b = torch.cat([self.carry, b], dim=1)
        length = b.shape[1]
        ready = length - (self.n - 1)
        if ready <= 0:
            self.carry = b
            return None
        nxt = b.get("next")
        reward = nxt.get("reward").squeeze(-1)  # (N, L)
        done = nxt.get("done").squeeze(-1)
        ret = torch.zeros_like(reward[:, :ready])
        alive = torch.ones_like(ret, dtype=torch.bool)
        steps = torch.zeros(ret.shape, dtype=torch.long, device=ret.device)
        for j in range(self.n):
            ret = ret + alive * (self.gamma ** j) * reward[:, j:j + ready]
            steps = steps + alive.long()
            alive = alive & ~done[:, j:j + ready]
        last = torch.arange(ready, device=ret.device)[None] + steps - 1  # (N, ready)
        rows = torch.arange(b.shape[0], device=ret.device)[:, None].expand_as(last)
        out = b[:, :ready].clone(False)
        picked = nxt[rows, last]
        picked.set("reward", ret.unsqueeze(-1))
        out.set("next", picked)
        out.set("steps_to_next_obs", steps.unsqueeze(-1).to(torch.float32))
        self.carry = b[:, ready:]
        return out
