"""Egocentric multi-scale coverage / border / frontier maps (paper Sec. III-C; Jonnarth et al.).

Raster convention (as :mod:`cpp_rl.geometry.raster`): ``(R, R)`` arrays over ``[-1, 1]^2``,
row i follows v, column j follows u, pixel (i, j) centred at ``u = -1 + (j + 0.5) * 2 / R``,
``v = -1 + (i + 0.5) * 2 / R``. Headings are radians in UV (0 = +u, pi/2 = +v).

Egocentric convention (one place for it): an egocentric map ``(size, size)`` has its **row index
growing forward** (along the heading) and its **column index growing to the agent's right**;
the agent sits at the centre of the window. Drawn with ``origin="lower"`` (like the raster) the
agent looks up. This frame is the UV frame turned by ``heading - pi/2``, so at heading pi/2 a map
is an axis-aligned crop of the raster, and turning the heading by +90 degrees turns every map by
``torch.rot90(m, k=1, dims=(-2, -1))``.

Channels are stacked scale-major: channel ``3 * s + k`` is layer k (0 coverage, 1 border, 2
frontier) of scale s, so a grouped convolution with ``groups=n_scales`` sees one scale a group.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
import torch.nn.functional as F
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import Bounded, Composite
from torchrl.envs.transforms import Transform

__all__ = ["LAYERS", "EgocentricMaps", "dilate", "egocentric_maps", "frontier", "total_variation"]

LAYERS = ("coverage", "border", "frontier")  # layer k of every scale: channel 3 * s + k


def total_variation(x: torch.Tensor) -> torch.Tensor:
    """Isotropic total variation of maps, with forward differences.

    ``TV(x) = sum_{i, j < R-1} sqrt((x[i+1, j] - x[i, j])^2 + (x[i, j+1] - x[i, j])^2)``: both
    differences are taken at the same pixel (i, j), only for i < H-1 and j < W-1 (the last row
    and column contribute only as the "+1" neighbour).

    Boolean maps take a fast path: each term is 0, 1 or sqrt(2), so the sum is counted with
    XOR/AND on bytes instead of square roots on floats (4x faster at N = 64, R = 128; the
    environment computes it every step).

    Args:
        x: (..., H, W) maps, float or bool.

    Returns:
        (...,) float32: the total variation of each map.
    """
    if x.dtype == torch.bool:
        base = x[..., :-1, :-1]
        di, dj = x[..., 1:, :-1] ^ base, x[..., :-1, 1:] ^ base
        either = (di | dj).sum(dim=(-2, -1)).float()
        return either + (math.sqrt(2.0) - 1.0) * (di & dj).sum(dim=(-2, -1)).float()
    x = x.float() if not x.is_floating_point() else x
    di = x[..., 1:, :-1] - x[..., :-1, :-1]
    dj = x[..., :-1, 1:] - x[..., :-1, :-1]
    return torch.hypot(di, dj).sum(dim=(-2, -1))


def dilate(mask: torch.Tensor) -> torch.Tensor:
    """3x3 (8-neighbourhood) binary dilation, outside the array counting as False.

    Args:
        mask: (..., H, W) bool.

    Returns:
        (..., H, W) bool.
    """
    m = mask.clone()
    m[..., 1:, :] |= mask[..., :-1, :]
    m[..., :-1, :] |= mask[..., 1:, :]
    out = m.clone()
    out[..., :, 1:] |= m[..., :, :-1]
    out[..., :, :-1] |= m[..., :, 1:]
    return out


def frontier(coverage: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """Frontier pixels: free pixels (valid, not covered) 8-adjacent to a covered pixel.

    ``frontier = dilate_3x3(coverage) & valid & ~coverage``.

    Args:
        coverage: (..., R, R) bool (or numeric; nonzero = covered).
        valid: (..., R, R) bool, broadcastable against ``coverage``.

    Returns:
        (..., R, R) bool.
    """
    cov = coverage if coverage.dtype == torch.bool else coverage != 0
    return dilate(cov) & valid.bool() & ~cov


def _pool(x: torch.Tensor, k: int) -> tuple[torch.Tensor, float, float]:
    """Average ``x`` (N, C, n, n), which spans ``[-1, 1]^2``, over k x k blocks, zero-padding n
    to a multiple of k. Returns the level and its UV extent as (centre, half width)."""
    n = x.shape[-1]
    m = -(-n // k)
    pad = m * k - n
    lo, hi = pad // 2, pad - pad // 2
    if pad:
        x = F.pad(x, (lo, hi, lo, hi))
    level = F.avg_pool2d(x, k) if k > 1 else x
    px = 2.0 / n
    return level, (hi - lo) * px / 2.0, 1.0 + pad * px / 2.0


def egocentric_maps(coverage: torch.Tensor, valid: torch.Tensor, uv: torch.Tensor,
                    heading: torch.Tensor, n_scales: int = 4, factor: float = 4.0,
                    size: int = 32, base_extent: float | None = None) -> torch.Tensor:
    """Egocentric multi-scale coverage, border and frontier maps.

    Scale s samples a square window of side ``base_extent * factor**s`` UV units centred at the
    agent and turned with it (see the module docstring: row index grows forward, column index
    grows to the right). Each scale samples, bilinearly, an average-pooled level of the
    coverage / valid / frontier rasters whose pixel is the integer multiple of the raster pixel
    nearest to the output pixel (at least 1), so a value is the covered (valid, frontier)
    fraction of an area about one output pixel wide. Outside ``[-1, 1]^2`` every layer is 0.

    Args:
        coverage: (..., R, R) bool (or float in [0, 1]): covered pixels (holes pre-covered).
        valid: (..., R, R) bool, broadcastable against ``coverage``: the UV domain.
        uv: (..., 2) float: agent position (u, v).
        heading: (..., 1) float: heading in radians (0 = +u, pi/2 = +v).
        n_scales: number of scales.
        factor: window growth from one scale to the next.
        size: output side in pixels.
        base_extent: side of the smallest window in UV units; default ``size * 2 / R`` (an output
            pixel of the smallest scale is one raster pixel).

    Returns:
        (..., n_scales * 3, size, size) float32 in [0, 1], channel ``3 * s + k`` = layer k
        (coverage, border, frontier) of scale s.
    """
    coverage, valid = torch.broadcast_tensors(coverage, valid)
    batch, r = coverage.shape[:-2], coverage.shape[-1]
    if coverage.shape[-2] != r:
        raise ValueError(f"expected square rasters (..., R, R), got {tuple(coverage.shape)}")
    if uv.shape[:-1] != batch or heading.shape[:-1] != batch:
        raise ValueError(f"uv {tuple(uv.shape)} and heading {tuple(heading.shape)} must have "
                         f"the raster's batch dims {tuple(batch)}")
    if base_extent is None:
        base_extent = size * 2.0 / r
    n = math.prod(batch)
    out = torch.empty(n, n_scales * 3, size, size, dtype=torch.float32, device=coverage.device)
    if n == 0:
        return out.reshape(*batch, *out.shape[1:])

    cov = coverage.reshape(n, r, r)
    val = valid.reshape(n, r, r).bool()
    layers = torch.empty(n, 3, r, r, dtype=torch.float32, device=coverage.device)
    layers[:, 0] = cov
    layers[:, 1] = val
    layers[:, 2] = frontier(cov, val)

    h = heading.reshape(n, 1, 1).float()
    cos, sin = torch.cos(h), torch.sin(h)
    t = torch.arange(size, dtype=torch.float32, device=coverage.device) + 0.5 - size / 2.0
    fwd, right = t.view(1, size, 1), t.view(1, 1, size)            # row = forward, column = right
    du = fwd * cos + right * sin                                   # (n, size, size), per pixel unit
    dv = fwd * sin - right * cos
    u0, v0 = uv.reshape(n, 2).float().unbind(-1)
    u0, v0 = u0.view(n, 1, 1), v0.view(n, 1, 1)

    level, k_level, centre, half = layers, 1, 0.0, 1.0
    for s in range(n_scales):
        px = base_extent * factor**s / size                        # output pixel, UV units
        k = max(1, round(px * r / 2.0))                            # in raster pixels
        if k != k_level:                                           # pool the finest exact source
            exact = k % k_level == 0 and centre == 0.0 and half == 1.0
            level, centre, half = _pool(level, k // k_level) if exact else _pool(layers, k)
            k_level = k
        grid = torch.stack([(u0 + px * du - centre) / half, (v0 + px * dv - centre) / half], -1)
        out[:, 3 * s:3 * s + 3] = F.grid_sample(level, grid, mode="bilinear",
                                                padding_mode="zeros", align_corners=False)
    return out.clamp_(0.0, 1.0).reshape(*batch, *out.shape[1:])


class EgocentricMaps(Transform):
    """Adds egocentric multi-scale coverage / border / frontier maps to a tensordict.

    Reads the coverage raster, valid mask, position and heading and writes
    :func:`egocentric_maps` under ``out_key``: ``(*batch, n_scales * 3, size, size)`` float32 in
    [0, 1]. Stateless; works in a :class:`~torchrl.envs.TransformedEnv` (on reset and step),
    on a bare tensordict with any batch dims, in a ``Compose`` and as a replay-buffer transform
    (applied to sampled batches, so the buffer can hold compact rasters only).

    Args:
        in_keys: keys of coverage (..., R, R), valid (..., R, R), uv (..., 2), heading (..., 1),
            in this order. Default ``["coverage", "valid", "uv", "heading"]``.
        out_key: key of the maps. Default ``"maps"``.
        n_scales: number of scales. Default 4.
        factor: window growth per scale. Default 4.
        size: map side in pixels. Default 32.
        base_extent: smallest window side in UV units; default: one raster pixel per map pixel.
        del_keys: remove the input keys from the output. Default False.

    >>> import torch
    >>> from tensordict import TensorDict
    >>> t = EgocentricMaps(n_scales=2, factor=2.0, size=8)
    >>> td = TensorDict(coverage=torch.zeros(5, 16, 16, dtype=torch.bool),
    ...                 valid=torch.ones(5, 16, 16, dtype=torch.bool),
    ...                 uv=torch.zeros(5, 2), heading=torch.zeros(5, 1), batch_size=[5])
    >>> t(td)["maps"].shape
    torch.Size([5, 6, 8, 8])
    """

    def __init__(self, in_keys: Sequence[NestedKey] | None = None, out_key: NestedKey = "maps",
                 n_scales: int = 4, factor: float = 4.0, size: int = 32,
                 base_extent: float | None = None, del_keys: bool = False) -> None:
        in_keys = list(in_keys) if in_keys is not None else ["coverage", "valid", "uv", "heading"]
        if len(in_keys) != 4:
            raise ValueError(f"in_keys must name coverage, valid, uv, heading; got {in_keys}")
        super().__init__(in_keys=in_keys, out_keys=[out_key])
        self.n_scales, self.factor, self.size = n_scales, factor, size
        self.base_extent, self.del_keys = base_extent, del_keys

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        values = [next_tensordict.get(key, None) for key in self.in_keys]
        if any(v is None for v in values):
            if self.missing_tolerance:
                return next_tensordict
            missing = [k for k, v in zip(self.in_keys, values) if v is None]
            raise KeyError(f"{type(self).__name__}: {missing} not found in {next_tensordict}")
        maps = egocentric_maps(*values, n_scales=self.n_scales, factor=self.factor,
                               size=self.size, base_extent=self.base_extent)
        next_tensordict.set(self.out_keys[0], maps)
        if self.del_keys:
            next_tensordict.exclude(*self.in_keys, inplace=True)
        return next_tensordict

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        return self._call(tensordict)

    def _reset(self, tensordict: TensorDictBase,
               tensordict_reset: TensorDictBase) -> TensorDictBase:
        return self._call(tensordict_reset)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        cov = observation_spec[self.in_keys[0]]
        shape = (*cov.shape[:-2], 3 * self.n_scales, self.size, self.size)
        observation_spec[self.out_keys[0]] = Bounded(0.0, 1.0, shape, dtype=torch.float32,
                                                     device=cov.device)
        if self.del_keys:
            for key in self.in_keys:
                del observation_spec[key]
        return observation_spec

    def __repr__(self) -> str:
        return (f"{type(self).__name__}(in_keys={self.in_keys}, out_keys={self.out_keys}, "
                f"n_scales={self.n_scales}, factor={self.factor}, size={self.size}, "
                f"base_extent={self.base_extent})")
