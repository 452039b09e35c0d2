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

import functools
import math
import sys
from collections.abc import Sequence

import torch
import torch.nn.functional as F
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import Bounded, Composite
from torchrl.envs.transforms import Transform

from cpp_rl import kernels

__all__ = ["LAYERS", "EgocentricMaps", "dilate", "egocentric_maps", "frontier", "total_variation"]

LAYERS = ("coverage", "border", "frontier")  # layer k of every scale: channel 3 * s + k
_FAST_PATH = True  # False: always the plain implementation (benchmarks compare the two)
_KERNEL = kernels.ENABLED  # the fused numba kernel (cpp_rl.kernels) where it applies
FAST_MIN_PIXELS = 8 * 128 * 128  # below (n R^2 raster pixels), the plain implementation is faster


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
        return tv_from_counts(*tv_counts(x))
    x = x.float() if not x.is_floating_point() else x
    di = x[..., 1:, :-1] - x[..., :-1, :-1]
    dj = x[..., :-1, 1:] - x[..., :-1, :-1]
    return torch.hypot(di, dj).sum(dim=(-2, -1))


def tv_counts(x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The integer counts behind the total variation of boolean maps.

    Args:
        x: (..., H, W) bool.

    Returns:
        ``(either, both)``, each (...,) int64: the number of pixels (i < H-1, j < W-1) whose
        forward differences are not both zero, and the number where both are nonzero (terms 1
        and sqrt(2) of the TV). :func:`tv_from_counts` turns them into the TV.
    """
    base = x[..., :-1, :-1]
    di, dj = x[..., 1:, :-1] ^ base, x[..., :-1, 1:] ^ base
    return (di | dj).sum(dim=(-2, -1)), (di & dj).sum(dim=(-2, -1))


def tv_from_counts(either: torch.Tensor, both: torch.Tensor) -> torch.Tensor:
    """(...,) float32 total variation ``either + (sqrt(2) - 1) both`` of :func:`tv_counts`
    (the same float32 operations for a full and an incrementally updated count)."""
    return either.float() + (math.sqrt(2.0) - 1.0) * both.float()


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

    Three implementations give these maps: the plain one (float layers over the whole raster,
    average pooling, ``grid_sample``); for bool rasters with R a multiple of 64 on the CPU, the
    fused numba kernel (:func:`cpp_rl.kernels.egocentric_maps`, equal to the plain one to
    float32 rounding, a few 1e-6); elsewhere, for batches of at least ``FAST_MIN_PIXELS`` raster
    pixels, a torch one (:func:`_maps_fast`) equal to it bit for bit on the pooled scales and to
    float32 rounding of the sample coordinates on the raster-resolution ones.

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
    if (_KERNEL and coverage.dtype == torch.bool and valid.dtype == torch.bool
            and uv.dtype == torch.float32 and heading.dtype == torch.float32
            and coverage.dim() == 3 and coverage.shape == valid.shape and coverage.is_cpu
            and valid.is_cpu and uv.is_cpu and heading.is_cpu):
        # the env's layout ((N, R, R) bool, float32 poses on the CPU): straight to the kernel
        n, r = coverage.shape[0], coverage.shape[-1]
        ks, pxs, supported = _scales(size * 2.0 / r if base_extent is None else base_extent,
                                     factor, size, r, n_scales)
        if (n and supported and _FAST_PATH and _PACKING_OK and coverage.shape[1] == r
                and uv.shape == (n, 2) and heading.shape == (n, 1)):
            out = torch.empty(n, n_scales * 3, size, size, dtype=torch.float32)
            return kernels.egocentric_maps(coverage, valid, uv, heading, out, pxs, ks, size)
    if coverage.shape != valid.shape:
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
    ks, pxs, supported = _scales(base_extent, factor, size, r, n_scales)
    cov = coverage.reshape(n, r, r)
    val = valid.reshape(n, r, r).bool()
    uv, heading = uv.reshape(n, 2).float(), heading.reshape(n, 1).float()
    packed = _FAST_PATH and cov.dtype == torch.bool and _PACKING_OK and supported
    if n and packed and _KERNEL and kernels.available(cov, val, uv, heading):
        out = kernels.egocentric_maps(cov, val, uv, heading, out, pxs, ks, size)  # checks uv
        return out if len(batch) == 1 else out.reshape(*batch, *out.shape[1:])
    if not (bool(torch.isfinite(uv).all()) and bool(torch.isfinite(heading).all())):
        raise ValueError(kernels.NONFINITE_POSES)
    if n == 0:
        return out.reshape(*batch, *out.shape[1:])
    if packed and n * r * r >= FAST_MIN_PIXELS:
        out = _maps_fast(cov, val, uv, heading, out, n_scales, factor, size, base_extent)
    else:
        out = _maps_reference(cov, val, uv, heading, out, n_scales, factor, size,
                              base_extent).clamp_(0.0, 1.0)
    return out.reshape(*batch, *out.shape[1:])


@functools.lru_cache(maxsize=64)
def _scales(base_extent: float, factor: float, size: int, r: int, n_scales: int
            ) -> tuple[list[int], list[float], bool]:
    """Per scale its level's raster pixels (:func:`_level_k`) and its output pixel's side (UV
    units), and whether the fused kernel handles them (:func:`cpp_rl.kernels.maps_supported`);
    the lists are shared: do not write into them."""
    ks = [_level_k(base_extent, factor, size, r, s) for s in range(n_scales)]
    pxs = [base_extent * factor**s / size for s in range(n_scales)]
    return ks, pxs, kernels.maps_supported(r, ks)


def _level_k(base_extent: float, factor: float, size: int, r: int, s: int) -> int:
    """Raster pixels per pooled-level pixel of scale s (its output pixel, rounded, >= 1)."""
    return max(1, round(base_extent * factor**s / size * r / 2.0))


def _sample_offsets(heading: torch.Tensor, rows: torch.Tensor, cols: torch.Tensor
                    ) -> tuple[torch.Tensor, torch.Tensor]:
    """UV offsets (per output pixel unit) ``du, dv`` (n, h, w) of output pixels with forward
    offsets ``rows`` (n|1, h) and right offsets ``cols`` (n|1, w) (pixel centres)."""
    h = heading.view(-1, 1, 1)
    cos, sin = torch.cos(h), torch.sin(h)
    fwd, right = rows.unsqueeze(-1), cols.unsqueeze(-2)  # row = forward, column = right
    return fwd * cos + right * sin, fwd * sin - right * cos


def _maps_reference(cov: torch.Tensor, val: torch.Tensor, uv: torch.Tensor,
                    heading: torch.Tensor, out: torch.Tensor, n_scales: int, factor: float,
                    size: int, base_extent: float) -> torch.Tensor:
    """:func:`egocentric_maps` the plain way: float layers over the whole raster, average
    pooling, ``grid_sample`` per scale. cov, val (n, R, R); uv (n, 2); heading (n, 1)."""
    n, r = cov.shape[0], cov.shape[-1]
    layers = torch.empty(n, 3, r, r, dtype=torch.float32, device=cov.device)
    layers[:, 0] = cov
    layers[:, 1] = val
    layers[:, 2] = frontier(cov, val)

    t = torch.arange(size, dtype=torch.float32, device=cov.device) + 0.5 - size / 2.0
    du, dv = _sample_offsets(heading, t.view(1, size), t.view(1, size))
    u0, v0 = uv.unbind(-1)
    u0, v0 = u0.view(n, 1, 1), v0.view(n, 1, 1)

    level, k_level, centre, half = layers, 1, 0.0, 1.0
    for s in range(n_scales):
        px = base_extent * factor**s / size                        # output pixel, UV units
        k = _level_k(base_extent, factor, size, r, s)              # in raster pixels
        if k != k_level:                                           # pool the finest exact source
            exact = k % k_level == 0 and centre == 0.0 and half == 1.0
            level, centre, half = _pool(level, k // k_level) if exact else _pool(layers, k)
            k_level = k
        grid = torch.stack([(u0 + px * du - centre) / half, (v0 + px * dv - centre) / half], -1)
        out[:, 3 * s:3 * s + 3] = F.grid_sample(level, grid, mode="bilinear",
                                                padding_mode="zeros", align_corners=False)
    return out


# ---------------------------------------------------------------- the fast path
# Bit tricks (hand-written: no library packs bits or counts them per block in torch). A bool
# raster row of R pixels is R / 8 int64 words of one byte per pixel (little-endian: pixel 8m + j
# is byte j of word m), or, packed, R / 64 words of one bit per pixel (pixel 64m + p is bit p).
_PACK = 0x0102040810204080  # (bytes 0/1) * _PACK >> 56: byte j's bit lands on bit j (no carry)
_M55, _M33, _M0F = 0x5555555555555555, 0x3333333333333333, 0x0F0F0F0F0F0F0F0F


def _pack_bits(x: torch.Tensor) -> torch.Tensor:
    """(n, R, R) bool -> (n, R, R / 64) int64, bit p of word m = pixel 64 m + p of the row."""
    w = x.contiguous().view(torch.int64)  # (n, R, R / 8), a byte per pixel
    return w.mul(_PACK).bitwise_right_shift_(56).to(torch.uint8).view(torch.int64)


def _check_packing() -> bool:
    """The packing relies on little-endian bytes and wrapping int64 products: check once."""
    if sys.byteorder != "little":
        return False
    g = torch.Generator().manual_seed(0)
    x = torch.rand(2, 64, 64, generator=g) < 0.5
    bits = _pack_bits(x)
    unpacked = (bits.unsqueeze(-1) >> torch.arange(64)) & 1
    return bool(torch.equal(unpacked.view(2, 64, 64).bool(), x))


_PACKING_OK = _check_packing()


def _frontier_words(c: torch.Tensor, v: torch.Tensor, bits: int) -> torch.Tensor:
    """:func:`frontier` on rows of int64 words, a pixel every ``bits`` bits (1: packed bits,
    8: bool bytes): c, v (n, R, W) int64 -> (n, R, W) int64 (outside the array is False)."""
    d = c.clone()  # 3 x 3 dilation: rows, then pixels within and across the row's words
    d[:, 1:] |= c[:, :-1]
    d[:, :-1] |= c[:, 1:]
    top = 64 - bits
    h = d | (d << bits) | ((d >> bits) & ((1 << top) - 1))  # logical shift right
    h[..., 1:] |= (d[..., :-1] >> top) & ((1 << bits) - 1)
    h[..., :-1] |= d[..., 1:] << top
    return h & v & ~c


def _count4(x: torch.Tensor) -> torch.Tensor:
    """Set bits per 4 x 4 pixel block of packed rows: (..., R, W) int64 -> (..., R/4, 16 W)
    uint8 (0..16).

    SWAR popcount: 2-bit, then 4-bit (nibble = 4 pixels of a row) counts; even and odd nibbles
    go to separate bytes so that the sum over 4 rows (<= 16) fits a byte."""
    *lead, r, w = x.shape
    y = x - ((x >> 1) & _M55)
    y = (y & _M33) + ((y >> 2) & _M33)
    rows = torch.stack([y & _M0F, (y >> 4) & _M0F], -1).view(*lead, r // 4, 4, w, 2)
    rows4 = rows.select(-3, 0) + rows.select(-3, 1) + rows.select(-3, 2) + rows.select(-3, 3)
    b = rows4.view(torch.uint8).view(*lead, r // 4, w, 2, 8)  # byte j: nibble 2j (+1)
    return b.transpose(-1, -2).reshape(*lead, r // 4, 16 * w)


_SPREAD = -0x7FBFDFEFF7FBFDFF  # 0x8040201008040201 as int64: bit j of byte j


def _crop_layers(bits: torch.Tensor, ij: torch.Tensor, reach: int
                 ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Float layers (n, 3, H, W) of a crop around pixel ``ij`` (n, 2) long (row, col) that
    holds every pixel within ``reach`` of it, cut out of packed rows ``bits`` (3, n, R, R/64)
    int64 (coverage, valid, frontier); H is a power of two and W a multiple of 64; pixels
    outside the raster are 0. Returns (layers, r0 (n,), c0 (n,)): the crop's first row and
    column."""
    _, n, r, nw = bits.shape
    dev = bits.device
    need = 2 * reach + 2  # ij - reach .. ij + reach, centred: ij - H / 2 .. ij + H / 2 - 1
    hc = 1 << (need - 1).bit_length()
    ww = -(-need // 64)  # window words per row
    wc = 64 * ww
    r0, c0 = ij[:, 0] - hc // 2, ij[:, 1] - wc // 2
    rows = r0.unsqueeze(1) + _arange(hc, dev)  # (n, hc)
    rows_c = rows.clamp(0, r - 1)
    # window word j is bits c0 + 64 j .. + 63 of the row (zero outside): the top of word q >>
    # s and the bottom of word q + 1 << (64 - s), q = floor((c0 + 64 j) / 64), s = c0 mod 64
    q0 = torch.div(c0, 64, rounding_mode="floor")
    sh = (c0 - 64 * q0).view(n, 1, 1, 1)
    words = q0.unsqueeze(1) + _arange(ww + 1, dev)  # (n, ww + 1)
    words_c = words.clamp(0, nw - 1)
    inside = (rows == rows_c).unsqueeze(2) & (words == words_c).unsqueeze(1)
    flat = ((_arange(n, dev).view(n, 1, 1) * r + rows_c.unsqueeze(2)) * nw
            + words_c.unsqueeze(1))  # (n, hc, ww + 1)
    layer = (_arange(3, dev) * (n * r * nw)).view(1, 3, 1, 1)
    w = torch.where(inside.unsqueeze(1), torch.take(bits, flat.unsqueeze(1) + layer), 0)
    lo, hi = w[..., :ww], w[..., 1:]  # (n, 3, hc, ww)
    keep = ~((-1 << 1) << (63 - sh))  # the low 64 - s bits: a logical right shift
    window = ((lo >> sh) & keep) | ((hi << 1) << (63 - sh))  # (n, 3, hc, ww)
    # unpack each byte to 8 pixel bytes: copy it to all 8 bytes, keep bit j in byte j, then
    # turn nonzero bytes into 1 (adding 0x7F sets a byte's top bit iff it is nonzero)
    x = window.view(torch.uint8).long().mul_(0x0101010101010101).bitwise_and_(_SPREAD)
    x = x.add_(0x7F7F7F7F7F7F7F7F).bitwise_right_shift_(7).bitwise_and_(0x0101010101010101)
    layers = x.view(torch.uint8).view(n, 3, hc, wc).float()
    return layers, r0, c0


def _valid_counts(val: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Packed valid rows (n, R, R/64) and their 4 x 4 counts (n, R/4, R/4), memoised on the
    last mask's content (an environment sends the same valid masks every step)."""
    hit = _VALID_CACHE.get("key")
    if (hit is not None and hit.shape == val.shape and hit.device == val.device
            and torch.equal(hit.view(torch.int64), val.view(torch.int64))):
        return _VALID_CACHE["bits"], _VALID_CACHE["count"]
    bits = _pack_bits(val)
    count = _count4(bits)
    _VALID_CACHE.update(key=val.clone(), bits=bits, count=count)
    return bits, count


_VALID_CACHE: dict[str, torch.Tensor] = {}


_CONSTANTS: dict[tuple, torch.Tensor] = {}


def _pool_matrix(n: int, m: int, device: torch.device) -> torch.Tensor:
    """(n, n / m) float32 0/1: column j sums entries j m .. j m + m - 1 (cached)."""
    key = ("pool", n, m, str(device))
    if key not in _CONSTANTS:
        rows = torch.arange(n, device=device) // m
        _CONSTANTS[key] = (rows.unsqueeze(1) == torch.arange(n // m, device=device)).float()
    return _CONSTANTS[key]


def _arange(n: int, device: torch.device, offset: float | None = None) -> torch.Tensor:
    """``torch.arange(n)`` (long), or ``arange(n) + offset`` (float32), cached."""
    key = ("arange", n, offset, str(device))
    if key not in _CONSTANTS:
        a = torch.arange(n, device=device)
        _CONSTANTS[key] = a if offset is None else a.float() + offset
    return _CONSTANTS[key]


def _maps_fast(cov: torch.Tensor, val: torch.Tensor, uv: torch.Tensor, heading: torch.Tensor,
               out: torch.Tensor, n_scales: int, factor: float, size: int,
               base_extent: float) -> torch.Tensor:
    """:func:`egocentric_maps` without full-raster float layers (the same maps as
    :func:`_maps_reference`: bit for bit on the pooled scales, to float32 rounding of the
    sample coordinates on the raster-resolution ones).

    - scales of raster resolution (k = 1) sample a crop around the agent that holds all their
      samples, cut out of the packed rows;
    - the frontier is computed on packed bits (64 pixels a word); pooled scales (k a multiple
      of 4) sample levels of 4 x 4 counts by SWAR popcount, coarser levels summing counts
      (the same exact values as average pooling);
    - a scale whose output pixel is so large that the domain covers only part of the map
      samples only the square of output pixels that can see the domain; the rest is 0, as
      zero padding gives.
    """
    n, r, dev = cov.shape[0], cov.shape[-1], cov.device
    ks = [_level_k(base_extent, factor, size, r, s) for s in range(n_scales)]
    half_r = r / 2.0
    h = heading.view(n, 1, 1, 1)
    cos, sin = torch.cos(h), torch.sin(h)
    dir_f = torch.cat([cos, sin], -1)  # (n, 1, 1, 2): UV of one pixel forward ...
    dir_r = torch.cat([sin, -cos], -1)  # ... and to the right
    t_all = _arange(size, dev, 0.5 - size / 2.0)  # pixel centres' offsets from the agent
    base = uv.view(n, 1, 1, 2)
    levels: dict[int, torch.Tensor] = {}
    c = _pack_bits(cov)
    v, v4 = _valid_counts(val)
    f = _frontier_words(c, v, 1)
    if any(k > 1 for k in ks):
        cf = _count4(torch.stack([c, f], 1))  # (n, 2, R/4, R/4)
        level4 = torch.stack([cf[:, 0], v4, cf[:, 1]], dim=1).float().div_(16.0)
        for k in sorted({k for k in ks if k > 1}):  # (n, 3, R/k, R/k): block means
            # block sums as two small GEMMs (exact: sums of multiples of 1/16 below 2^20)
            pool = _pool_matrix(r // 4, k // 4, dev)
            levels[k] = level4 if k == 4 else (pool.T @ level4 @ pool).div_(float(k * k // 16))
    crop = None
    if any(k == 1 for k in ks):
        cpx = max(base_extent * factor**s / size * half_r for s in range(n_scales) if ks[s] == 1)
        reach = math.ceil(cpx * (size / 2.0 - 0.5) * math.sqrt(2.0)) + 2  # the taps
        # the agent in pixel coordinates (column, row), as grid_sample unnormalises
        ij = ((uv + 1.0) * half_r - 0.5).clamp(-1e6, 1e6).floor().long().flip(-1)
        layers, r0, c0 = _crop_layers(torch.stack([c, v, f]), ij, reach)
        hc, wc = layers.shape[-2:]
        shift = torch.stack([c0, r0], -1).float().view(n, 1, 1, 2)
        norm = torch.tensor([2.0 / wc, 2.0 / hc], device=dev)
        crop = layers, shift, norm
    centre = None

    for s in range(n_scales):
        px = base_extent * factor**s / size  # output pixel, UV units
        k = ks[s]
        rows = cols = t_all.view(1, size, 1, 1)
        sub = None
        if k > 1:  # output pixels that can see the domain: a square of side m around its centre
            pxl = k * 2.0 / r
            rho = math.sqrt(2.0) * (1.0 + pxl) / px
            m = math.ceil(2.0 * rho) + 2
            if m < size:
                if centre is None:  # the domain centre's (forward, right) offsets, UV units
                    centre = -torch.stack([(base * dir_f).sum(-1), (base * dir_r).sum(-1)],
                                          -1).view(n, 2)
                first = (centre / px + (size / 2.0 - 0.5 - rho)).floor_().long().clamp_(
                    0, size - m)  # (n, 2): first row and column of the square
                o = first.unsqueeze(-1) + _arange(m, dev)  # (n, 2, m)
                rows, cols = t_all[o[:, 0]].view(n, m, 1, 1), t_all[o[:, 1]]
                sub = o
        cols = cols.view(cols.shape[0], 1, -1, 1)
        grid = (rows * dir_f + cols * dir_r).mul_(px).add_(base)  # (n, h, w, 2) sample UVs
        if k == 1:
            layers, shift, norm = crop
            # (g + 1) R / 2 - 0.5 is grid_sample's pixel coordinate: shifted by the crop's
            # integer start and renormalised by a power of two, exact at pixel centres
            grid = grid.add_(1.0).mul_(half_r).sub_(shift).mul_(norm).sub_(1.0)
            source = layers
        else:
            source = levels[k]
        sampled = F.grid_sample(source, grid, mode="bilinear", padding_mode="zeros",
                                align_corners=False)
        dst = out[:, 3 * s:3 * s + 3]
        if sub is None:
            torch.clamp(sampled, 0.0, 1.0, out=dst)
        else:
            m = sub.shape[-1]
            idx = (sub[:, 0].unsqueeze(2) * size + sub[:, 1].unsqueeze(1)).view(n, 1, m * m)
            idx = idx.expand(n, 3, -1)
            dst.zero_()
            dst.view(n, 3, size * size).scatter_(2, idx, sampled.clamp_(0.0, 1.0).view(n, 3, -1))
    return out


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
        """The maps of the reset tensordict. On a partial reset (a ``"_reset"`` mask in
        ``tensordict`` with some rows False) only the reset rows are computed and the others
        are zeros: TorchRL's reset keeps the input's rows there (or pads them with zeros), so
        their values are never read; a partial reset of one env then costs one env's maps."""
        reset = None if tensordict is None else tensordict.get("_reset", None)
        batch = tensordict_reset.batch_size
        if reset is None or reset.numel() != batch.numel() or not batch.numel():
            return self._call(tensordict_reset)
        reset = reset.reshape(batch)
        if bool(reset.all()):
            return self._call(tensordict_reset)
        rows = reset.nonzero(as_tuple=True)
        values = [tensordict_reset.get(key, None) for key in self.in_keys]
        if any(v is None for v in values) or any(v.shape[:len(batch)] != batch for v in values):
            return self._call(tensordict_reset)  # (its errors)
        part = egocentric_maps(*(v[rows] for v in values), n_scales=self.n_scales,
                               factor=self.factor, size=self.size, base_extent=self.base_extent)
        maps = part.new_zeros((*batch, *part.shape[1:]))
        maps[rows] = part
        tensordict_reset.set(self.out_keys[0], maps)
        if self.del_keys:
            tensordict_reset.exclude(*self.in_keys, inplace=True)
        return tensordict_reset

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
