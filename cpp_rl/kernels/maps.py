"""The egocentric maps in one fused loop over the environments (numba).

:func:`egocentric_maps` computes :func:`cpp_rl.transforms.maps.egocentric_maps`: the bit-packed
frontier, the 4 x 4 block counts and pooled levels, and per scale bilinear samples with zero
padding in grid_sample's ``align_corners=False`` convention. The raster scale and the 4-pixel
level read each sample's 2 x 2 neighbourhood of all three layers (coverage, valid, frontier) as
one packed word. The valid layer's work (its bits, 4 x 4 counts and pooled planes) is kept
between calls with the same valid tensor, which the env passes unchanged every step.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import torch

from cpp_rl.kernels.base import PARALLEL, jit, prange

__all__ = ["NONFINITE_POSES", "egocentric_maps", "maps_supported"]

_U = np.uint64
_PACK = _U(0x0102040810204080)  # (bytes 0/1) * _PACK >> 56: byte j's bit lands on bit j
_M55, _M33 = _U(0x5555555555555555), _U(0x3333333333333333)
_M0F, _FF = _U(0x0F0F0F0F0F0F0F0F), _U(0xFF)


@jit(inline="always")
def _pack_row(src, dst):
    """Bytes 0/1 ``src`` (R / 8,) uint64 -> bits ``dst`` (R / 64,) uint64 (pixel 64 m + p
    is bit p of word m; little-endian bytes)."""
    for w in range(dst.shape[0]):
        bits = _U(0)
        for m in range(8):
            bits |= ((src[8 * w + m] * _PACK) >> _U(56)) << _U(8 * m)
        dst[w] = bits


@jit(inline="always")
def _count4(x, out, r4):
    """Set bits of the 4 x 4 pixel blocks of rows ``4 r4 .. 4 r4 + 3`` of packed rows ``x``
    (R, W) uint64 into ``out[r4, :]`` (R / 4 columns): SWAR nibble counts, even and odd
    nibbles in separate bytes so that the sum over 4 rows (<= 16) fits a byte."""
    for w in range(x.shape[1]):
        even, odd = _U(0), _U(0)
        for a in range(4):
            y = x[4 * r4 + a, w]
            y = y - ((y >> _U(1)) & _M55)
            y = (y & _M33) + ((y >> _U(2)) & _M33)
            even += y & _M0F
            odd += (y >> _U(4)) & _M0F
        for j in range(8):
            out[r4, 16 * w + 2 * j] = (even >> _U(8 * j)) & _FF
            out[r4, 16 * w + 2 * j + 1] = (odd >> _U(8 * j)) & _FF


@jit(inline="always")
def _bit(x, i, j):
    """Bit (i, j) of packed rows ``x`` (R, R / 64) uint64, as an int64."""
    return np.int64((x[i, j >> 6] >> _U(j & 63)) & _U(1))


@jit(parallel=PARALLEL)
def _maps_kernel(cov8, val8, cov1, val1, uv, heading, out, pxs, ks, offs, size, bits,
                 counts, lev, quads, valid_kept):
    """:func:`egocentric_maps`, env by env (in parallel): pack, frontier, counts, levels,
    then every scale sampled into ``out``. The 4-pixel level goes to ``quads`` (its 2 x 2
    neighbourhoods packed, :func:`_level_quads`) instead of ``lev``. ``valid_kept``: the
    valid layer's bits, counts and pooled planes are already those of ``val8`` (from the
    last call): not computed again. False, with nothing written, where a position or a
    heading is not finite."""
    n, r = cov8.shape[0], cov8.shape[1]
    nw = r // 64
    for e in range(n):
        if not (np.isfinite(uv[e, 0]) and np.isfinite(uv[e, 1]) and np.isfinite(heading[e])):
            return False
    for e in prange(n):
        c, v, f = bits[e, 0], bits[e, 1], bits[e, 2]
        for i in range(r):
            _pack_row(cov8[e, i], c[i])
            if not valid_kept:
                _pack_row(val8[e, i], v[i])
        # frontier = dilate_3x3(coverage) & valid & ~coverage, on 64 pixels a word
        for i in range(r):
            for w in range(nw):
                d = c[i, w]
                if i > 0:
                    d |= c[i - 1, w]
                if i < r - 1:
                    d |= c[i + 1, w]
                f[i, w] = d  # vertical dilation first, in place of the frontier
        for i in range(r):
            prev = _U(0)
            for w in range(nw):
                d = f[i, w]
                h = d | (d << _U(1)) | (d >> _U(1)) | (prev >> _U(63))
                if w < nw - 1:
                    h |= f[i, w + 1] << _U(63)
                prev = d
                f[i, w] = h
        for i in range(r):
            for w in range(nw):
                f[i, w] &= v[i, w] & ~c[i, w]
        rs = np.empty(counts.shape[-1], np.int32)  # a row of summed counts
        # the 4-pixel level's quads, this env's only (its padded border zero): allocated
        # here, in the thread's recently freed memory, rather than kept per env (a
        # smaller working set: each step's kernels stream the rest through the caches)
        qe = np.zeros(quads, np.int64)
        if counts.shape[-1] > 0:  # 4 x 4 block counts of the three layers
            for layer in range(3):
                if layer == 1 and valid_kept:
                    continue
                for r4 in range(r // 4):
                    _count4(bits[e, layer], counts[e, layer], r4)
            for s in range(ks.shape[0]):  # pooled levels: block means, 3 padded planes
                k = ks[s]
                if k == 1:
                    continue
                m, g = r // k, k // 4
                if g == 1:  # the 4 x 4 counts themselves, packed with their neighbours
                    _level_quads(counts[e], m, qe)
                    continue
                inv = np.float32(1.0) / np.float32(k * k)
                le = lev[e, offs[s]:]
                plane = (m + 3) * (m + 3)
                for layer in range(3):
                    if layer == 1 and valid_kept:
                        continue
                    cl = counts[e, layer]
                    for y in range(m):
                        row = layer * plane + (y + 1) * (m + 3) + 1
                        # the g rows of 4 x 4 counts summed column-wise (vectorises),
                        # then g columns at a time
                        for q in range(rs.shape[0]):
                            rs[q] = 0
                        for p in range(y * g, y * g + g):
                            for q in range(rs.shape[0]):
                                rs[q] += cl[p, q]
                        for x in range(m):
                            t = 0
                            for q in range(x * g, x * g + g):
                                t += rs[q]
                            le[row + x] = np.float32(t) * inv
        cs, sn = np.float32(math.cos(heading[e])), np.float32(math.sin(heading[e]))
        # the samples' fractions and indices (a window's worth: the passes over them run
        # over the whole window, not row by row), and their packed neighbourhoods
        fx, fy = np.empty(size * size, np.float32), np.empty(size * size, np.float32)
        idx, qv = np.empty(size * size, np.int32), np.empty(size * size, np.int64)
        for s in range(ks.shape[0]):
            if ks[s] == 1:
                _sample_raster(out[e], 3 * s, pxs[s], r, size, cs, sn, uv[e, 0], uv[e, 1],
                               cov1[e], val1[e], f, fx, fy, idx, qv)
            elif ks[s] == 4:
                _sample_quads(out[e], 3 * s, pxs[s], r // 4, size, cs, sn, uv[e, 0],
                              uv[e, 1], qe, fx, fy, idx, qv)
            else:
                _sample_level(out[e], 3 * s, pxs[s], r // ks[s], size, cs, sn, uv[e, 0],
                              uv[e, 1], lev[e], offs[s], fx, fy, idx)
    return True


@jit(inline="always")
def _span(c0, d, lo, hi, size):
    """Integer range [b0, b1) of b in 0 .. size holding every b with lo < c0 + b d < hi
    (widened by one on each side: the samples are clamped, so extra ones read zeros)."""
    if abs(d) < 1e-12:
        return (0, size) if lo < c0 < hi else (0, 0)
    t0, t1 = (lo - c0) / d, (hi - c0) / d
    if t0 > t1:
        t0, t1 = t1, t0
    if t1 < -1.0 or t0 > size + 1.0:
        return 0, 0
    t0, t1 = max(t0, -2.0), min(t1, size + 2.0)  # far-away agents: no int overflow
    return max(int(math.floor(t0)) - 1, 0), min(int(math.ceil(t1)) + 2, size)


@jit(inline="always")
def _sample_xy(ta, tb, cs, sn, px, u0, v0, hm, top):
    """The pixel coordinates, clamped to [-1, m] (``top`` = m), of the sample at forward
    offset ``ta`` and right offset ``tb`` (output pixels) of an agent at (u0, v0) heading
    (cs, sn), ``px`` UV units an output pixel, ``hm`` = m / 2 level pixels a UV unit
    (grid_sample's ``(g + 1) m / 2 - 0.5``)."""
    one = np.float32(1.0)
    u = (ta * cs + tb * sn) * px + u0
    v = (ta * sn - tb * cs) * px + v0
    return (min(max((u + one) * hm - np.float32(0.5), -one), top),
            min(max((v + one) * hm - np.float32(0.5), -one), top))


@jit(inline="always")
def _bilinear_row(o, c, base, w, idx, fx, fy, b0, b1):
    """``o[b]`` for b in b0 .. b1: the bilinear sample, clamped to [0, 1], of the plane
    ``c[base:]`` (rows of ``w``) at pixel ``idx[b]`` with fractions ``fx[b]``, ``fy[b]``
    (the caller's pass computed them; one layer at a time, so that the loop vectorises)."""
    one, zero = np.float32(1.0), np.float32(0.0)
    for b in range(b0, b1):
        i = base + idx[b]
        gx, gy = one - fx[b], one - fy[b]
        acc = (gy * (gx * c[i] + fx[b] * c[i + 1])
               + fy[b] * (gx * c[i + w] + fx[b] * c[i + w + 1]))
        o[b] = min(max(acc, zero), one)


@jit(inline="always")
def _bilinear_quads(o, qv, shift, tap, mask, inv, fx, fy):
    """:func:`_bilinear_row` over all of ``o`` from packed neighbourhoods: ``qv[b]`` holds
    the sample's 4
    taps (top left, top right, bottom left, bottom right) ``tap`` bits apart, each an
    integer count of ``mask`` bits at bit ``shift``; the tap's value is count * ``inv``
    (the same float the plane would hold, so the same arithmetic and the same result)."""
    one, zero = np.float32(1.0), np.float32(0.0)
    for b in range(o.shape[0]):
        v = qv[b] >> shift
        c00 = np.float32(v & mask) * inv
        c01 = np.float32((v >> tap) & mask) * inv
        c10 = np.float32((v >> (2 * tap)) & mask) * inv
        c11 = np.float32((v >> (3 * tap)) & mask) * inv
        gx, gy = one - fx[b], one - fy[b]
        acc = gy * (gx * c00 + fx[b] * c01) + fy[b] * (gx * c10 + fx[b] * c11)
        o[b] = min(max(acc, zero), one)


# Why packed neighbourhoods: a bilinear sample of 3 layers reads 12 values at a computed
# index, which the vectorised loop does as 12 gathers, the costliest part of the maps
# (about 4 ns a sample here). Packing each pixel's 2 x 2 neighbourhood of all three layers
# in one word reads it with one gather.
_QBITS = 5  # bits of a 4 x 4 count (0 .. 16) in the 4-pixel level's quads
_QTAP = 3 * _QBITS  # a tap's three counts


@jit(inline="always")
def _level_quads(cnt, m, q):
    """The 4-pixel level's packed neighbourhoods in ``q``: first the padded plane
    ``q[P:]`` (P = (m + 3)^2; entry (i + 1, j + 1) = the three 4 x 4 counts ``cnt[:, i, j]``
    ``_QBITS`` bits apart; its border is never written, so stays 0), then ``q[i]`` for
    i < P = the plane's entries i, i + 1, i + w, i + w + 1 (w = m + 3) ``_QTAP`` bits
    apart."""
    w = m + 3
    p = w * w
    for y in range(m):
        row = p + (y + 1) * w + 1
        for x in range(m):
            q[row + x] = (np.int64(cnt[0, y, x]) | (np.int64(cnt[1, y, x]) << _QBITS)
                          | (np.int64(cnt[2, y, x]) << (2 * _QBITS)))
    for i in range((m + 2) * w):  # rows 0 .. m + 1: every index a sample can read
        q[i] = (q[p + i] | (q[p + i + 1] << _QTAP) | (q[p + i + w] << (2 * _QTAP))
                | (q[p + i + w + 1] << (3 * _QTAP)))


@jit(fastmath=True)  # not inlined: its own flags
def _sample_level(out, ch, px, m, size, cs, sn, u0, v0, lev, off, fx, fy, idx):
    """One pooled scale (channels ch .. ch + 2) of one env's maps: bilinear samples with
    zero padding (grid_sample's pixel coordinate ``((g + 1) m - 1) / 2``) of the padded
    level ``lev[off:]`` (3 planes of (m + 3)^2, entry (i + 1, j + 1) = level pixel (i, j),
    zeros around), branch-free: coordinates clamped to [-1, m] read only zeros outside;
    per output row only the span of samples that can see the level is computed (the
    coarse levels fill a small part of their window)."""
    one, zero = np.float32(1.0), np.float32(0.0)
    half, hm, top = np.float32(0.5 * size), np.float32(0.5 * m), np.float32(m)
    w, plane = m + 3, (m + 3) * (m + 3)
    tb0 = np.float32(0.5) - half
    out[ch:ch + 3] = zero  # the samples outside the spans
    for a in range(size):
        ta = np.float32(a) + np.float32(0.5) - half  # forward offset
        # the span of right offsets whose sample lies within the level (linear in b)
        cx = ((ta * cs + tb0 * sn) * px + u0 + 1.0) * hm - 0.5
        cy = ((ta * sn - tb0 * cs) * px + v0 + 1.0) * hm - 0.5
        bx0, bx1 = _span(cx, sn * px * hm, -1.0, m, size)
        by0, by1 = _span(cy, -cs * px * hm, -1.0, m, size)
        b0, b1 = max(bx0, by0), min(bx1, by1)
        if b1 <= b0:
            continue  # the row misses the level: zeros (written above)
        for b in range(b0, b1):
            tb = np.float32(b) + np.float32(0.5) - half  # right offset
            x, y = _sample_xy(ta, tb, cs, sn, px, u0, v0, hm, top)
            x0, y0 = int(x + one), int(y + one)  # floor + 1: the padded index
            fx[b], fy[b] = x + one - np.float32(x0), y + one - np.float32(y0)
            idx[b] = np.int32(y0 * w + x0)
        for layer in range(3):
            _bilinear_row(out[ch + layer, a], lev, off + layer * plane, w, idx, fx, fy, b0,
                          b1)


@jit(fastmath=True)  # not inlined: its own flags
def _sample_quads(out, ch, px, m, size, cs, sn, u0, v0, quads, fx, fy, idx, qv):
    """The 4-pixel level's scale (channels ch .. ch + 2): :func:`_sample_level`'s samples
    of its packed neighbourhoods ``quads`` (:func:`_level_quads`), over the whole window
    (the level fills most of it): the coordinates of all samples first, then one gather
    and one pass per layer over the window."""
    one = np.float32(1.0)
    half, hm, top = np.float32(0.5 * size), np.float32(0.5 * m), np.float32(m)
    w = m + 3
    inv = np.float32(1.0) / np.float32(16.0)  # a count over 4 x 4 pixels
    for a in range(size):
        ta = np.float32(a) + np.float32(0.5) - half  # forward offset
        for b in range(size):
            tb = np.float32(b) + np.float32(0.5) - half  # right offset
            x, y = _sample_xy(ta, tb, cs, sn, px, u0, v0, hm, top)
            x0, y0 = int(x + one), int(y + one)  # floor + 1: the padded index
            i = a * size + b
            fx[i], fy[i] = x + one - np.float32(x0), y + one - np.float32(y0)
            idx[i] = np.int32(y0 * w + x0)
    n2 = size * size
    for i in range(n2):
        qv[i] = quads[idx[i]]
    for layer in range(3):
        _bilinear_quads(out[ch + layer].reshape(n2), qv, _QBITS * layer, _QTAP,
                        (1 << _QBITS) - 1, inv, fx, fy)


# no NaN / inf here (finite inputs, checked by the caller): min / max compile to plain
# instructions; no reassociation or contraction, so the arithmetic is grid_sample's
@jit(fastmath={"nnan", "ninf", "nsz"})
def _sample_raster(out, ch, px, m, size, cs, sn, u0, v0, cov, val, f, fx, fy, idx, qv):
    """The raster-resolution scale (channels ch .. ch + 2) of one env's maps: bilinear
    samples with zero padding (grid_sample's pixel coordinate ``(g + 1) m / 2 - 0.5``) of
    the coverage and valid bytes ``cov``, ``val`` (m, m) uint8 and the packed frontier
    ``f``. The pixels the samples can reach (the window's bounding box plus a pixel, zeros
    outside the raster) are first copied to a crop (coverage, valid, frontier at bits 0, 1,
    2) and packed with their neighbours (the crop's entries i, i + 1, i + w, i + w + 1 at
    bits 0, 3, 6, 9), so that each sample reads one word, with neither masks nor clamping;
    the passes over the samples run over the whole window."""
    one = np.float32(1.0)
    half, hm, top = np.float32(0.5 * size), np.float32(0.5 * m), np.float32(m)
    # the bounding box of the sample coordinates (the window's corners), in -1 .. m
    lo_x = lo_y = np.float32(np.inf)
    hi_x = hi_y = np.float32(-np.inf)
    for a in (0, size - 1):
        ta = np.float32(a) + np.float32(0.5) - half
        for b in (0, size - 1):
            tb = np.float32(b) + np.float32(0.5) - half
            x, y = _sample_xy(ta, tb, cs, sn, px, u0, v0, hm, top)
            lo_x, hi_x = min(lo_x, x), max(hi_x, x)
            lo_y, hi_y = min(lo_y, y), max(hi_y, y)
    x_lo = max(int(math.floor(lo_x)) - 1, -1)  # one pixel of slack for rounding
    x_hi = min(int(math.floor(hi_x)) + 2, m)
    y_lo = max(int(math.floor(lo_y)) - 1, -1)
    y_hi = min(int(math.floor(hi_y)) + 2, m)
    w = x_hi - x_lo + 2  # columns x_lo .. x_hi + 1 (the last tap of a sample at x_hi)
    rows = y_hi - y_lo + 2
    crop = np.zeros(rows * w + 1, np.int32)  # one spare entry: the last quad's tap
    for y in range(max(y_lo, 0), min(y_hi + 2, m)):
        row = (y - y_lo) * w - x_lo
        for x in range(max(x_lo, 0), min(x_hi + 2, m)):
            crop[row + x] = (np.int32(cov[y, x]) | (np.int32(val[y, x]) << 1)
                             | (np.int32(_bit(f, y, x)) << 2))
    quad = np.empty((rows - 1) * w, np.int32)
    for i in range(quad.shape[0]):
        quad[i] = crop[i] | (crop[i + 1] << 3) | (crop[i + w] << 6) | (crop[i + w + 1] << 9)
    for a in range(size):  # the coordinates of all samples, then passes over them all
        ta = np.float32(a) + np.float32(0.5) - half  # forward offset
        for b in range(size):
            tb = np.float32(b) + np.float32(0.5) - half  # right offset
            x, y = _sample_xy(ta, tb, cs, sn, px, u0, v0, hm, top)
            # floor, kept inside the crop (it always is; the clamp guards the reads)
            x0 = min(max(int(x + one) - 1, x_lo), x_hi)
            y0 = min(max(int(y + one) - 1, y_lo), y_hi)
            i = a * size + b
            fx[i], fy[i] = x - np.float32(x0), y - np.float32(y0)
            idx[i] = np.int32((y0 - y_lo) * w + (x0 - x_lo))
    n2 = size * size
    for i in range(n2):
        qv[i] = quad[idx[i]]
    for layer in range(3):
        _bilinear_quads(out[ch + layer].reshape(n2), qv, layer, 3, 1, one, fx, fy)


_SCRATCH: dict[tuple, tuple] = {}
_VALID_OF: dict[tuple, tuple] = {}  # per maps scratch: the valid tensor its valid layer holds


def _scratch(n: int, r: int, levels: int, pooled: bool, quads: int) -> tuple:
    """Work arrays of the maps kernel, kept between calls: the padded borders of the levels are
    written once (zeros) and never again; the valid layer's work stays in them (see
    :func:`egocentric_maps`). The last entry is the length of an env's 4-pixel level quads
    (allocated in the kernel)."""
    key = (n, r, levels, pooled, quads)
    if key not in _SCRATCH:
        if len(_SCRATCH) > 8:
            _SCRATCH.clear()
            _VALID_OF.clear()
        # 4 x 4 counts (0 .. 16) in bytes: a quarter of the memory
        counts = np.zeros((n, 3, r // 4, r // 4) if pooled else (n, 3, 0, 0), np.uint8)
        _SCRATCH[key] = (np.zeros((n, 3, r, r // 64), np.uint64), counts,
                         np.zeros((n, levels), np.float32), quads)
    return _SCRATCH[key]


def maps_supported(r: int, ks: list[int]) -> bool:
    """Whether :func:`egocentric_maps` handles rasters of side ``r`` with pooled levels of
    ``ks`` raster pixels (R a multiple of 64; each k 1 or a multiple of 4 dividing R)."""
    return r % 64 == 0 and all(k == 1 or (k % 4 == 0 and r % k == 0) for k in ks)


NONFINITE_POSES = ("egocentric_maps: uv or heading holds NaN or inf; pass finite agent positions "
                   "and headings")


@functools.lru_cache(maxsize=16)
def _maps_layout(r: int, ks: tuple[int, ...], pxs: tuple[float, ...]) -> tuple:
    """The maps kernel's constant arguments for a layout (kept: read only, never written):
    pxs and ks as arrays, the offsets of the float levels in the level buffer and its length,
    whether any level is pooled, the length of the 4-pixel level's quads."""
    sizes = [0 if k in (1, 4) else 3 * (r // k + 3) ** 2 for k in ks]  # the float levels
    offs = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)
    quads = 2 * (r // 4 + 3) ** 2 if 4 in ks else 0  # the 4-pixel level (:func:`_level_quads`)
    return (np.asarray(pxs, np.float32), np.asarray(ks, np.int64), offs, int(sum(sizes)),
            any(k > 1 for k in ks), quads)


def egocentric_maps(cov: torch.Tensor, val: torch.Tensor, uv: torch.Tensor,
                    heading: torch.Tensor, out: torch.Tensor, pxs: list[float], ks: list[int],
                    size: int) -> torch.Tensor:
    """The egocentric maps (:func:`cpp_rl.transforms.maps.egocentric_maps`) in one fused loop.

    Args:
        cov, val: (n, R, R) bool rasters (coverage, valid domain), R a multiple of 64.
        uv: (n, 2) float32; heading: (n, 1) float32.
        out: (n, 3 S, size, size) float32, written in full.
        pxs: per scale the output pixel's side in UV units; ks: per scale raster pixels per
            pooled pixel (:func:`maps_supported`).
        size: output side.
    """
    n, r = cov.shape[0], cov.shape[-1]
    # numpy views (cheaper than torch's): the bytes (n, R, R) and their row words (n, R, R / 8)
    cov1, val1 = cov.contiguous().numpy().view(np.uint8), val.contiguous().numpy().view(np.uint8)
    uv_np, heading_np = uv.contiguous().numpy(), heading.reshape(n).contiguous().numpy()
    pxs_np, ks_np, offs, levels, pooled, quads = _maps_layout(r, tuple(ks), tuple(pxs))
    key = (n, r, levels, pooled, quads)
    bits, counts, lev, quad = _scratch(*key)
    # The valid layer's work (bits, counts, pooled planes) stays in the scratch: when the last
    # call with this scratch had the same valid tensor, unchanged (the env passes the same
    # read-only tensor every step), it is not redone. The tensor is held (so its memory is not
    # reused) and compared by its data, layout and version counter (bumped by every in-place
    # torch write, views included; writes through numpy or .data are not seen).
    seen = (val.data_ptr(), val.shape, val.stride(), val._version)
    last = _VALID_OF.get(key)
    kept = last is not None and last[1] == seen
    if not _maps_kernel(cov1.view(np.uint64), val1.view(np.uint64), cov1, val1, uv_np,
                        heading_np, out.numpy(), pxs_np, ks_np, offs, int(size), bits, counts,
                        lev, quad, kept):  # (the kernel checks the poses first)
        raise ValueError(NONFINITE_POSES)
    _VALID_OF[key] = (val, seen)
    return out
