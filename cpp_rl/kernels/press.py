"""Fused CPU kernels (numba) for the hot loops of a batched coverage step.

Why hand-written: a step of N = 64 environments touches a few thousand raster pixels per env and
samples ~4,000 map pixels per env; torch expresses either as hundreds of small batched ops whose
fixed cost (dispatch, intermediates, gathers) dominated on 2 cores (profiled in session 4: most
of a ~15 ms step). One compiled loop over the environments does the same arithmetic without
intermediates (benchmarks/throughput.py times both in the same run). No library offers these
loops.

The loops over environments run on all cores through numba's TBB threading layer (the
``tbb`` wheel from PyPI), the only one that survives TorchRL's ``ParallelEnv`` forking a process
that already used it: the GNU OpenMP layer of pip's numba aborts it, and the workqueue layer is
not thread-safe. Without TBB the kernels run serially (``PARALLEL`` is False). Set the threads
with :func:`set_threads`, ``CPP_RL_NUMBA_THREADS`` (1: serial kernels) or
``NUMBA_NUM_THREADS``; more cores can also go to more ``ParallelEnv`` processes. (torch's own
OpenMP pool, unlike TBB, hangs a forked child once it has run on several threads: TorchRL's
workers, and this project's defaults, keep torch on one thread.) The kernels, like the env, are
not meant to be called from several Python threads at once (they share scratch arrays).

- :func:`egocentric_maps` fuses :func:`cpp_rl.transforms.maps.egocentric_maps` (bit-packed
  frontier, 4 x 4 block counts, bilinear sampling with zero padding, grid_sample's
  ``align_corners=False`` convention; the raster scale and the 4-pixel level read each
  sample's 2 x 2 neighbourhood of all three layers as one packed word);
- :func:`press_rise` fuses the footprint model's press-limit search (block culling and the
  highest pixel under the sponge, :meth:`cpp_rl.contact.footprint.FootprintContact._retreat`);
- :func:`touched_blocks` fuses its block culling and block evaluation
  (:meth:`cpp_rl.contact.footprint.FootprintContact.touched_blocks`), :func:`tool_frames` and
  :func:`operators` its per-pose frames and operators;
- :func:`update_blocks` presses the touched blocks into the coverage environment's state
  (:meth:`cpp_rl.envs.coverage.CoverageEnv._update_blocks`), and :func:`inside` is its
  inside test (:meth:`cpp_rl.envs.coverage.CoverageEnv._inside`);
- :func:`press_blocks` runs the footprint's whole press per env in one pass (frame, press
  limit, operators, blocks, the env's update: the helpers of the kernels above, so the same
  results), :meth:`cpp_rl.contact.footprint.FootprintContact.press_into`; the sponge
  backend's outline tables have the same (:meth:`cpp_rl.contact.sponge.SpongeContact.press_into`).
  One parallel loop does what several kernels and the Python between them did, so the second
  core takes a share of it;
- :func:`turn` (the heading's turn and wrap), :func:`move` (the kinematic step after it, with
  the inside test) and :func:`step_terms` (the TV, the ratio, the step count, the reward terms
  and the done flags) are the env step's remaining torch ops, in the same float32 arithmetic,
  written into the env's state in place; they return fresh copies for the observation.

The maps kernel keeps the valid layer's work (its bits, 4 x 4 counts and pooled planes) between
calls with the same valid tensor, which the env passes unchanged every step (see
:func:`egocentric_maps`).

The torch implementations stay the reference (and the path for other devices); the tests check
that these kernels give the same results. Set ``CPP_RL_NUMBA=0`` to switch the kernels off.
Compiled code is cached on disk (numba's ``cache=True``), so only the first run compiles.
"""

from __future__ import annotations

import ctypes
import functools
import math
import os
import sys
import warnings

import numpy as np
import torch

try:  # numba is a dependency; the torch paths remain usable without it (e.g. on a GPU)
    import numba
    from numba import njit
except ImportError:  # pragma: no cover - exercised only without numba
    numba = None

ENABLED = numba is not None and os.environ.get("CPP_RL_NUMBA", "1") != "0"
_THREADS_ENV = os.environ.get("CPP_RL_NUMBA_THREADS", "").strip()
if _THREADS_ENV and not (_THREADS_ENV.isdigit() and int(_THREADS_ENV) >= 1):
    raise ValueError(f"CPP_RL_NUMBA_THREADS={_THREADS_ENV!r}: give a thread count >= 1 (1: serial "
                     f"kernels), or leave it unset for all cores")


def _load_tbb() -> bool:
    """Select numba's TBB threading layer; False (serial kernels) when TBB cannot be loaded.

    pip's ``tbb`` wheel puts ``libtbb.so.12`` in ``<prefix>/lib``, which the dynamic loader does
    not search from a virtual environment (numba issue #6108): load it by path first."""
    if not ENABLED or _THREADS_ENV == "1":
        return False
    lib = os.path.join(sys.prefix, "lib", "libtbb.so.12")
    if os.path.exists(lib):
        try:
            ctypes.CDLL(lib, mode=ctypes.RTLD_GLOBAL)
        except OSError:
            return False
    try:
        from numba.np.ufunc import tbbpool  # noqa: F401  (the layer's extension module)
    except ImportError:
        return False
    if os.environ.get("NUMBA_THREADING_LAYER") not in (None, "", "tbb", "safe", "forksafe"):
        return False  # the user chose another layer: keep to serial kernels, which need none
    numba.config.THREADING_LAYER = "tbb"
    try:  # start the pool now: numba rejects a TBB older than 2021.6 only at this point
        from numba.np.ufunc.parallel import _launch_threads
        _launch_threads()
    except (ImportError, ValueError) as err:
        warnings.warn(f"cpp_rl.kernels: numba's TBB threading layer did not start ({err}); "
                      f"the kernels run serially")
        return False
    return True


PARALLEL = _load_tbb()
prange = numba.prange if numba is not None else range


def set_threads(n: int) -> None:
    """Threads of the parallel kernels in this process: ``n``, or 0 for the default
    (``CPP_RL_NUMBA_THREADS`` when set, else all cores; numba's ``NUMBA_NUM_THREADS``, by
    default the number of cores, is the most); no effect on serial kernels."""
    if n < 0:
        raise ValueError(f"kernel threads must be >= 0 (0: the default, all cores), got {n}")
    if PARALLEL:
        top = numba.config.NUMBA_NUM_THREADS
        n = n or (int(_THREADS_ENV) if _THREADS_ENV else top)
        numba.set_num_threads(min(int(n), top))


set_threads(0)  # CPP_RL_NUMBA_THREADS, else all cores


def threads() -> int:
    """Threads the parallel kernels use in this process (1 when they are serial)."""
    return numba.get_num_threads() if PARALLEL else 1

__all__ = ["ENABLED", "PARALLEL", "available", "egocentric_maps", "inside",
           "maps_supported", "move", "operators", "press_blocks", "press_operators",
           "press_rise", "set_threads", "step_terms", "threads", "tool_frames",
           "touched_blocks", "turn", "update_blocks"]


def available(*tensors: torch.Tensor) -> bool:
    """Whether the kernels can run on these tensors (numba present and enabled, CPU)."""
    return ENABLED and all(t.device.type == "cpu" for t in tensors)


if numba is not None:
    _U = np.uint64
    _PACK = _U(0x0102040810204080)  # (bytes 0/1) * _PACK >> 56: byte j's bit lands on bit j
    _M55, _M33 = _U(0x5555555555555555), _U(0x3333333333333333)
    _M0F, _FF = _U(0x0F0F0F0F0F0F0F0F), _U(0xFF)

    @njit(cache=True, inline="always", error_model="numpy")
    def _pack_row(src, dst):
        """Bytes 0/1 ``src`` (R / 8,) uint64 -> bits ``dst`` (R / 64,) uint64 (pixel 64 m + p
        is bit p of word m; little-endian bytes)."""
        for w in range(dst.shape[0]):
            bits = _U(0)
            for m in range(8):
                bits |= ((src[8 * w + m] * _PACK) >> _U(56)) << _U(8 * m)
            dst[w] = bits

    @njit(cache=True, inline="always", error_model="numpy")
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

    @njit(cache=True, inline="always", error_model="numpy")
    def _bit(x, i, j):
        """Bit (i, j) of packed rows ``x`` (R, R / 64) uint64, as an int64."""
        return np.int64((x[i, j >> 6] >> _U(j & 63)) & _U(1))

    @njit(cache=True, error_model="numpy", parallel=PARALLEL)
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

    @njit(cache=True, inline="always", error_model="numpy")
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

    @njit(cache=True, inline="always", error_model="numpy")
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

    @njit(cache=True, inline="always", error_model="numpy")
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

    @njit(cache=True, inline="always", error_model="numpy")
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

    @njit(cache=True, inline="always", error_model="numpy")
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

    @njit(cache=True, error_model="numpy", fastmath=True)  # not inlined: its own flags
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

    @njit(cache=True, error_model="numpy", fastmath=True)  # not inlined: its own flags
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
    @njit(cache=True, error_model="numpy", fastmath={"nnan", "ninf", "nsz"})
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

if numba is not None:
    @njit(cache=True, inline="always", error_model="numpy")
    def _tool_xyz(dx, dy, dz, T, e):
        """A world offset (dx, dy, dz) in pose e's tool frame (the columns of T[e])."""
        return (dx * T[e, 0, 0] + dy * T[e, 1, 0] + dz * T[e, 2, 0],
                dx * T[e, 0, 1] + dy * T[e, 1, 1] + dz * T[e, 2, 1],
                dx * T[e, 0, 2] + dy * T[e, 1, 2] + dz * T[e, 2, 2])

    @njit(cache=True, error_model="numpy", fastmath=True)
    def _block_rise(f, s, T, e, hx, hy, b2):
        """The highest rise (-z in the tool frame) of the block's pixels ``f`` (6, 64) under
        the rectangle (half sides hx, hy) and in the ball (squared radius b2), else 0;
        branch-free, so that it vectorises."""
        top = 0.0
        for p in range(f.shape[1]):
            x, y, z = _tool_xyz(f[0, p] - s[e, 0], f[1, p] - s[e, 1], f[2, p] - s[e, 2], T, e)
            inside = (abs(x) <= hx) & (abs(y) <= hy) & (x * x + y * y + z * z <= b2)
            top = max(top, -z if inside else 0.0)
        return top

    @njit(cache=True, error_model="numpy", fastmath={"nnan", "ninf", "nsz", "contract"})
    def _block_bounds(e, k, s, T, centre, radius, bvalid, plane, hx, hy, ball, up):
        """Per block of object k, ``up`` (NB,): how far its pixels can rise above pose e's
        contact point along the tool z (-inf when the block cannot reach the rectangle within
        the ball), branch-free so that it vectorises. A pixel's offset from the block centre
        along z is at most the lesser of the block's radius and rho sin(angle between its
        plane normal and z) + its distance off the plane; 1e-4 m of slack covers rounding."""
        for blk in range(centre.shape[2]):
            q0, q1, q2 = _tool_xyz(centre[k, 0, blk] - s[e, 0], centre[k, 1, blk] - s[e, 1],
                                   centre[k, 2, blk] - s[e, 2], T, e)  # the block centre
            slack = radius[k, blk] + 1e-4
            c = (plane[k, 0, blk] * T[e, 0, 2] + plane[k, 1, blk] * T[e, 1, 2]
                 + plane[k, 2, blk] * T[e, 2, 2])
            extent = plane[k, 3, blk] * math.sqrt(max(1.0 - c * c, 0.0)) + plane[k, 4, blk] \
                + 1e-4
            reach = ((q0 * q0 + q1 * q1 + q2 * q2 <= (ball + slack) ** 2)
                     & (abs(q0) <= hx + slack) & (abs(q1) <= hy + slack) & bvalid[k, blk])
            up[blk] = min(slack, extent) - q2 if reach else -np.inf

    @njit(cache=True, inline="always", error_model="numpy")
    def _rise_one(e, s, T, obj, centre, radius, bvalid, feat, hx, hy, ball, plane, floor):
        """Pose e's rise (:func:`press_rise`)."""
        nb = centre.shape[2]
        k = obj[e]
        up = np.empty(nb)
        _block_bounds(e, k, s, T, centre, radius, bvalid, plane, hx, hy, ball, up)
        order = np.empty(nb, np.int64)
        bound = np.empty(nb)
        m = 0
        for blk in range(nb):  # the blocks that may rise above the floor
            if up[blk] > floor:
                order[m], bound[m] = blk, up[blk]
                m += 1
        # branch and bound: the blocks in decreasing bound, until none can beat the top
        top = floor
        while True:
            best, cut = -1, top
            for t in range(m):
                if bound[t] > cut:
                    best, cut = t, bound[t]
            if best < 0:
                break
            bound[best] = -np.inf  # evaluated
            top = max(top, _block_rise(feat[k * nb + order[best]], s, T, e, hx, hy,
                                       ball * ball))
        return top

    @njit(cache=True, error_model="numpy", parallel=PARALLEL)
    def _rise_kernel(s, T, obj, centre, radius, bvalid, feat, hx, hy, ball, plane, floor,
                     rise):
        for e in prange(s.shape[0]):
            rise[e] = _rise_one(e, s, T, obj, centre, radius, bvalid, feat, hx, hy, ball,
                                plane, floor)


    @njit(cache=True, error_model="numpy", parallel=PARALLEL)
    def _profile_kernel(s, T, obj, bottom, centre, radius, bvalid, feat, hx, hy, span, gx, gy,
                        out):
        n, nb = s.shape[0], centre.shape[2]
        cells = gx * gy
        for e in prange(n):
            k = obj[e]
            for c in range(cells):
                out[e, c] = -span
                out[e, cells + c] = span
            for blk in range(nb):
                q0, q1, q2 = _tool_xyz(centre[k, 0, blk] - s[e, 0], centre[k, 1, blk] - s[e, 1],
                                       centre[k, 2, blk] - s[e, 2], T, e)
                r = radius[k, blk] + 1e-4
                if not (bvalid[k, blk] and abs(q0) <= hx + r and abs(q1) <= hy + r
                        and abs(q2 - bottom[e]) <= span + r):
                    continue
                f = feat[k * nb + blk]
                for row in range(0, 8, 2):  # the even rows and columns of the block
                    for col in range(0, 8, 2):
                        px = 8 * row + col
                        x, y, z = _tool_xyz(f[0, px] - s[e, 0], f[1, px] - s[e, 1],
                                            f[2, px] - s[e, 2], T, e)
                        h = z - bottom[e]
                        if abs(x) <= hx and abs(y) <= hy and abs(h) < span:
                            cx = min(max(int(math.floor((x + hx) / (2 * hx) * gx)), 0), gx - 1)
                            cy = min(max(int(math.floor((y + hy) / (2 * hy) * gy)), 0), gy - 1)
                            c = cx * gy + cy
                            out[e, c] = max(out[e, c], h)
                            out[e, cells + c] = min(out[e, cells + c], h)


    @njit(cache=True, inline="always", error_model="numpy")
    def _frame_one(e, p, obj, r, pos, nrm, jac, seat, s_out, T_out, work):
        """Pose e's bilinear S, normal and seated normal, the heading's tangent, the frame;
        ``work`` (N, 6, 3) holds each pose's vectors (no allocation in the loop)."""
        sp, n, m, t, y, ys = work[e, 0], work[e, 1], work[e, 2], work[e, 3], work[e, 4], \
            work[e, 5]
        base = obj[e] * r * r
        uv0 = (min(max(p[e, 0], -1.0), 1.0) + 1.0) * (0.5 * r)
        uv1 = (min(max(p[e, 1], -1.0), 1.0) + 1.0) * (0.5 * r)
        lo0 = min(max(math.floor(uv0 - 0.5), 0.0), r - 2.0)
        lo1 = min(max(math.floor(uv1 - 0.5), 0.0), r - 2.0)
        fu = min(max(uv0 - 0.5 - lo0, 0.0), 1.0)
        fv = min(max(uv1 - 0.5 - lo1, 0.0), 1.0)
        c00 = base + int(lo1) * r + int(lo0)
        idx = (c00, c00 + 1, c00 + r, c00 + r + 1)
        w = ((1 - fu) * (1 - fv), fu * (1 - fv), (1 - fu) * fv, fu * fv)
        for d in range(3):
            sp[d] = n[d] = m[d] = 0.0
        for c in range(4):
            for d in range(3):
                sp[d] += w[c] * pos[idx[c], d]
                n[d] += w[c] * nrm[idx[c], d]
                if seat.shape[0]:
                    m[d] += w[c] * seat[idx[c], d]
        nn = math.sqrt(n[0] ** 2 + n[1] ** 2 + n[2] ** 2)
        for d in range(3):
            n[d] /= nn
        near = base + int(min(max(math.floor(uv1), 0.0), r - 1.0)) * r + \
            int(min(max(math.floor(uv0), 0.0), r - 1.0))
        ch, sh = math.cos(p[e, 2]), math.sin(p[e, 2])
        for d in range(3):
            t[d] = jac[near, d, 0] * ch + jac[near, d, 1] * sh
        tn = t[0] * n[0] + t[1] * n[1] + t[2] * n[2]
        for d in range(3):
            t[d] -= tn * n[d]
        tt = max(math.sqrt(t[0] ** 2 + t[1] ** 2 + t[2] ** 2), 1e-12)
        for d in range(3):
            y[d] = t[d] / tt
        seated = False
        if seat.shape[0]:  # the seated tool: y projected onto the seated plane
            mm = max(math.sqrt(m[0] ** 2 + m[1] ** 2 + m[2] ** 2), 1e-12)
            for d in range(3):
                m[d] /= mm
            ym = y[0] * m[0] + y[1] * m[1] + y[2] * m[2]
            for d in range(3):
                ys[d] = y[d] - ym * m[d]
            norm = math.sqrt(ys[0] ** 2 + ys[1] ** 2 + ys[2] ** 2)
            if norm > 1e-9:
                seated = True
                for d in range(3):
                    y[d] = ys[d] / max(norm, 1e-300)
        nz = m if seated else n  # z = -(the normal)
        z0, z1, z2 = -nz[0], -nz[1], -nz[2]
        x0, x1, x2 = y[1] * z2 - y[2] * z1, y[2] * z0 - y[0] * z2, y[0] * z1 - y[1] * z0
        for d in range(3):
            s_out[e, d] = sp[d]
        T_out[e, 0, 0], T_out[e, 1, 0], T_out[e, 2, 0] = x0, x1, x2
        T_out[e, 0, 1], T_out[e, 1, 1], T_out[e, 2, 1] = y[0], y[1], y[2]
        T_out[e, 0, 2], T_out[e, 1, 2], T_out[e, 2, 2] = z0, z1, z2

    @njit(cache=True, error_model="numpy", parallel=PARALLEL)
    def _frames_kernel(p, obj, r, pos, nrm, jac, seat, s_out, T_out, work):
        """:func:`_frame_one` for every pose."""
        for e in prange(p.shape[0]):
            _frame_one(e, p, obj, r, pos, nrm, jac, seat, s_out, T_out, work)


    @njit(cache=True, inline="always", error_model="numpy")
    def _operator_one(e, s, T, retreat, scale, sag, z_mid, c_mid, c_half, A, b):
        for i in range(3):
            for d in range(3):
                A[e, i, d] = T[e, d, i] * scale[i]
            A[e, i, 3] = A[e, i, 4] = A[e, i, 5] = 0.0
            A[e, 3, i] = 0.0
            A[e, 3, 3 + i] = -T[e, i, 2] / c_half
            b[e, i, 0] = (s[e, 0] * T[e, 0, i] + s[e, 1] * T[e, 1, i]
                          + s[e, 2] * T[e, 2, i]) * scale[i]
        b[e, 0, 0] += sag * -T[e, 2, 0] * scale[0]
        b[e, 2, 0] += z_mid * scale[2] - retreat * scale[2]
        b[e, 3, 0] = c_mid / c_half

    @njit(cache=True, error_model="numpy")
    def _operators_kernel(s, T, retreat, scale, sag, z_mid, c_mid, c_half, A, b):
        for e in range(s.shape[0]):
            _operator_one(e, s, T, retreat[e], scale, sag, z_mid, c_mid, c_half, A, b)

    @njit(cache=True, inline="always", error_model="numpy")
    def _press_one(e, s, T, rise, pd, mc, curl, free_curl, span, curl_scale, scale, sag,
                   z_mid, c_mid, c_half, retreat, A, b, ck):
        """Pose e's back-off (footprint._back_off) from its rise, its curl
        (FootprintParams.curl_at, in float32 as the torch code computes it from the float32
        back-off) and its operators."""
        f32 = np.float32
        ret = min(max(rise + pd - mc, 0.0), rise)
        retreat[e] = ret
        fade = min(max(f32(1.0) - f32(ret) / f32(span), f32(0.0)), f32(1.0))
        ck[e] = (f32(curl) + f32(free_curl) * fade) * f32(curl_scale)
        _operator_one(e, s, T, ret, scale, sag, z_mid, c_mid, c_half, A, b)

    @njit(cache=True, error_model="numpy")
    def _press_operators_kernel(s, T, rise, pd, mc, curl, free_curl, span, curl_scale, scale,
                                sag, z_mid, c_mid, c_half, retreat, A, b, ck):
        for e in range(s.shape[0]):
            _press_one(e, s, T, rise[e], pd, mc, curl, free_curl, span, curl_scale, scale, sag,
                       z_mid, c_mid, c_half, retreat, A, b, ck)


def operators(s: torch.Tensor, T: torch.Tensor, retreat: torch.Tensor | None,
              scale: tuple[float, float, float], sag: float, z_mid: float, c_mid: float,
              c_half: float) -> tuple[torch.Tensor, torch.Tensor]:
    """The footprint's per-pose operators A (N, 4, 6), b (N, 4, 1) float32
    (:meth:`cpp_rl.contact.footprint.FootprintContact._operators`: float64, then rounded)."""
    n = len(s)
    A, b = np.empty((n, 4, 6)), np.empty((n, 4, 1))
    ret = np.zeros(n) if retreat is None else retreat.double().contiguous().numpy()
    _operators_kernel(s.contiguous().numpy(), T.contiguous().numpy(), ret,
                      np.asarray(scale, np.float64), float(sag), float(z_mid), float(c_mid),
                      float(c_half), A, b)
    return torch.from_numpy(A.astype(np.float32)), torch.from_numpy(b.astype(np.float32))


def press_operators(s: torch.Tensor, T: torch.Tensor, rise: torch.Tensor, press_depth: float,
                    max_compression: float, curl: float, free_curl: float, span: float,
                    curl_scale: float, scale: tuple[float, float, float], sag: float,
                    z_mid: float, c_mid: float, c_half: float
                    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """:func:`press_rise`'s rises (N,) to the press limit's back-off (N,) float64, then the
    curl coefficients (N,) float32 and the operators A, b (:func:`operators`) in one loop: what
    :meth:`cpp_rl.contact.footprint.FootprintContact._pose_operators` computes with torch ops
    (``_back_off``, ``FootprintParams.curl_at``, ``_curl_coeffs``, ``_operators``)."""
    n = len(s)
    retreat, ck = np.empty(n), np.empty(n, np.float32)
    A, b = np.empty((n, 4, 6)), np.empty((n, 4, 1))
    _press_operators_kernel(s.contiguous().numpy(), T.contiguous().numpy(),
                            rise.contiguous().numpy(), float(press_depth),
                            float(max_compression), float(curl), float(free_curl), float(span),
                            float(curl_scale), np.asarray(scale, np.float64), float(sag),
                            float(z_mid), float(c_mid), float(c_half), retreat, A, b, ck)
    return (torch.from_numpy(retreat), torch.from_numpy(A.astype(np.float32)),
            torch.from_numpy(b.astype(np.float32)), torch.from_numpy(ck))


def surface_profile(s: torch.Tensor, T: torch.Tensor, obj: torch.Tensor, bottom: torch.Tensor,
                    centre: torch.Tensor, radius: torch.Tensor, bvalid: torch.Tensor,
                    feat: torch.Tensor, hx: float, hy: float, span: float,
                    grid: tuple[int, int]) -> torch.Tensor:
    """The depth head's surface profile (:func:`cpp_rl.contact.depth_head.profile_reference`:
    the same cells and pixels, float64 from the float32 block features), over the 8 x 8 blocks
    whose bounding sphere can reach the rectangle within ``span`` of the bottom.

    Args:
        s: (N, 3) float64 contact points; T: (N, 3, 3) float64 tool frames; obj: (N,) long;
            bottom: (N,) float64 the pressed bottom along the tool z; centre (K, 3, NB), radius
            and bvalid (K, NB), feat (K * NB, 6, 64): the blocks (:func:`press_rise`).

    Returns:
        (N, 2 * cells) float64: the deepest per cell, then the highest.
    """
    gx, gy = grid
    out = np.empty((len(s), 2 * gx * gy), np.float64)
    _profile_kernel(s.contiguous().numpy(), T.contiguous().numpy(), obj.contiguous().numpy(),
                    bottom.to(torch.float64).contiguous().numpy(), centre.numpy(),
                    radius.numpy(), bvalid.numpy(), feat.numpy(), float(hx), float(hy),
                    float(span), int(gx), int(gy), out)
    return torch.from_numpy(out)


def tool_frames(poses: torch.Tensor, obj: torch.Tensor, r: int, pos: torch.Tensor,
                nrm: torch.Tensor, jac: torch.Tensor, seat: torch.Tensor | None
                ) -> tuple[torch.Tensor, torch.Tensor]:
    """The footprint's contact points S (N, 3) and tool frames T (N, 3, 3) float64
    (:meth:`cpp_rl.contact.footprint.FootprintContact._frames`, the same float64 arithmetic
    per pose): poses (N, 3) float64, obj (N,) long, the K objects' per-pixel positions and
    normals (K R R, 3), Jacobians (K R R, 3, 2) and seated normals (or None) float64."""
    n = len(poses)
    s, T = np.empty((n, 3)), np.empty((n, 3, 3))
    seat_np = np.zeros((0, 3)) if seat is None else seat.numpy()
    _frames_kernel(poses.contiguous().numpy(), obj.contiguous().numpy(), int(r), pos.numpy(),
                   nrm.numpy(), jac.numpy(), seat_np, s, T, np.empty((n, 6, 3)))
    return torch.from_numpy(s), torch.from_numpy(T)


def press_rise(s: torch.Tensor, T: torch.Tensor, obj: torch.Tensor, centre: torch.Tensor,
               radius: torch.Tensor, bvalid: torch.Tensor, feat: torch.Tensor, hx: float,
               hy: float, ball: float, plane: torch.Tensor | None = None,
               floor: float = 0.0) -> torch.Tensor:
    """The rise (N,) float64, >= ``floor`` >= 0, of the highest pixel under the sponge's
    nominal rectangle (half sides hx, hy) and within ``ball`` of the contact point, per pose
    (the press limit's input, :func:`cpp_rl.contact.footprint.press_retreat`), or ``floor``
    where none rises above it. A branch and bound over the 8 x 8 blocks whose bounding sphere
    can reach the rectangle: highest bound first, stopping when no block can rise above the
    highest pixel found. Exact: a block's pixels rise at most its centre's rise plus the lesser
    of its radius and its extent along the tool z (from its plane, ``plane``).

    Args:
        s: (N, 3) float64 contact points; T: (N, 3, 3) float64 tool frames (columns x, y, z).
        obj: (N,) long object of each pose.
        centre: (K, 3, NB) float32 block centres; radius, bvalid: (K, NB) block radii, blocks
            holding a valid pixel; feat: (K * NB, 6, 64) float32 block features (positions in
            rows 0-2, far away for invalid pixels).
        plane: (K, 5, NB) float64 per block its plane's unit normal, the largest in-plane and
            off-plane distance of its pixels to the centre; None: radii only.
        floor: rises up to this are not told apart (the back-off is 0 below it).
    """
    n = len(s)
    rise = np.zeros(n, np.float64)
    if plane is None:  # an extent that never beats the radius
        plane = torch.zeros(centre.shape[0], 5, centre.shape[2], dtype=torch.float64)
        plane[:, 4] = np.inf
    _rise_kernel(s.contiguous().numpy(), T.contiguous().numpy(), obj.contiguous().numpy(),
                 centre.numpy(), radius.numpy(), bvalid.numpy(), feat.numpy(), float(hx),
                 float(hy), float(ball), plane.numpy(), float(floor), rise)
    return torch.from_numpy(rise)


if numba is not None:
    @njit(cache=True, inline="always", error_model="numpy")
    def _blocks_one(e, A, b, ck, obj, centre, radius, bvalid, feat, skip, lim, cand, hits):
        """Pose e's block culling and evaluation (:func:`touched_blocks`): its candidate blocks
        (not ``skip`` (NB,)) to ``cand`` (NB,), their pixels to ``hits`` (NB, 64); returns
        how many."""
        nb, k = centre.shape[2], obj[e]
        sc0 = math.sqrt(A[e, 0, 0] ** 2 + A[e, 0, 1] ** 2 + A[e, 0, 2] ** 2)
        sc1 = math.sqrt(A[e, 1, 0] ** 2 + A[e, 1, 1] ** 2 + A[e, 1, 2] ** 2)
        sc2 = math.sqrt(A[e, 2, 0] ** 2 + A[e, 2, 1] ** 2 + A[e, 2, 2] ** 2)
        c = ck[e]
        up, down = max(c, 0.0), min(c, 0.0)
        m = 0
        for blk in range(nb):
            if not bvalid[k, blk] or skip[blk]:
                continue
            cx, cy, cz = centre[k, 0, blk], centre[k, 1, blk], centre[k, 2, blk]
            q0 = A[e, 0, 0] * cx + A[e, 0, 1] * cy + A[e, 0, 2] * cz - b[e, 0, 0]
            q1 = A[e, 1, 0] * cx + A[e, 1, 1] * cy + A[e, 1, 2] * cz - b[e, 1, 0]
            q2 = A[e, 2, 0] * cx + A[e, 2, 1] * cy + A[e, 2, 2] * cz - b[e, 2, 0]
            rb = radius[k, blk]
            a0 = abs(q0)
            if a0 - rb * sc0 > lim or abs(q1) - rb * sc1 > lim:
                continue
            m0 = max(a0 - rb * sc0, 0.0) ** 2  # the block's smallest and largest q0^2
            big = (a0 + rb * sc0) ** 2
            lo = q2 - rb * sc2 + up * m0 + down * big
            hi = q2 + rb * sc2 + up * big + down * m0
            if lo > lim or hi < -lim:
                continue
            f = feat[k * nb + blk]
            for p in range(64):
                x = (A[e, 0, 0] * f[0, p] + A[e, 0, 1] * f[1, p] + A[e, 0, 2] * f[2, p]
                     - b[e, 0, 0])
                y = (A[e, 1, 0] * f[0, p] + A[e, 1, 1] * f[1, p] + A[e, 1, 2] * f[2, p]
                     - b[e, 1, 0])
                z = (A[e, 2, 0] * f[0, p] + A[e, 2, 1] * f[1, p] + A[e, 2, 2] * f[2, p]
                     - b[e, 2, 0]) + c * x * x
                w = (A[e, 3, 3] * f[3, p] + A[e, 3, 4] * f[4, p] + A[e, 3, 5] * f[5, p]
                     - b[e, 3, 0])
                hits[m, p] = (abs(x) <= 1.0) & (abs(y) <= 1.0) & (abs(z) <= 1.0) \
                    & (abs(w) <= 1.0)
            cand[m] = blk
            m += 1
        return m

    @njit(cache=True, error_model="numpy", parallel=PARALLEL)
    def _blocks_kernel(A, b, ck, obj, centre, radius, bvalid, feat, skip, lim, count, cand,
                       hits):
        for e in prange(A.shape[0]):
            count[e] = _blocks_one(e, A, b, ck, obj, centre, radius, bvalid, feat, skip[e], lim,
                                   cand[e], hits[e])

    @njit(cache=True, error_model="numpy")
    def _compact(count, cand, hits, env, block, hit):
        j = 0
        for e in range(count.shape[0]):
            for m in range(count[e]):
                env[j], block[j] = e, cand[e, m]
                for p in range(hits.shape[2]):  # element-wise: no array views in the loop
                    hit[j, p] = hits[e, m, p]
                j += 1


def touched_blocks(A: torch.Tensor, b: torch.Tensor, ck: torch.Tensor | None, obj: torch.Tensor,
                   centre: torch.Tensor, radius: torch.Tensor, bvalid: torch.Tensor,
                   feat: torch.Tensor, skip: torch.Tensor | None, slack: float
                   ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The footprint's block culling and block evaluation in one loop
    (:meth:`cpp_rl.contact.footprint.FootprintContact.touched_blocks`: the same tests, the
    pixels in float64 from the float32 operators).

    Args:
        A: (N, 4, 6), b: (N, 4, 1) float32 per-pose operators; ck: (N,) float32 normalised curl
            or None; obj: (N,) long; centre (K, 3, NB), radius and bvalid (K, NB), feat
            (K * NB, 6, 64): the blocks; skip: (N, NB) bool or None; slack: of the culling.

    Returns:
        env (P,), block (P,) long, in increasing order, and hit (P, 64) bool.
    """
    n, nb = A.shape[0], centre.shape[2]
    count = np.zeros(n, np.int64)
    cand = np.empty((n, nb), np.int64)
    hits = _hits_scratch(n, nb)
    skip_np = (np.zeros((n, nb), np.bool_) if skip is None
               else skip.contiguous().numpy())
    ck_np = np.zeros(n, np.float32) if ck is None else ck.contiguous().numpy()
    _blocks_kernel(A.contiguous().numpy(), b.contiguous().numpy(), ck_np,
                   obj.contiguous().numpy(), centre.numpy(), radius.numpy(), bvalid.numpy(),
                   feat.numpy(), skip_np, 1.0 + slack, count, cand, hits)
    total = int(count.sum())
    env, block = np.empty(total, np.int64), np.empty(total, np.int64)
    hit = np.empty((total, 64), np.bool_)
    _compact(count, cand, hits, env, block, hit)
    return torch.from_numpy(env), torch.from_numpy(block), torch.from_numpy(hit)


_HITS: dict[tuple, np.ndarray] = {}


def _hits_scratch(n: int, nb: int) -> np.ndarray:
    if (n, nb) not in _HITS:
        if len(_HITS) > 8:
            _HITS.clear()
        _HITS[(n, nb)] = np.empty((n, nb, 64), np.bool_)
    return _HITS[(n, nb)]


if numba is not None:
    @njit(cache=True, inline="always", error_model="numpy")
    def _update_one(e, cov, valid, obj, block, hit, t0, t1, done, tv_blk, tv_e, tv_b, area_b,
                    new_area, new_count, mk):
        """Press env e's touched blocks ``block[t0:t1]`` (pixels ``hit[t0:t1]`` (., 64)) into
        its state (:func:`update_blocks`); ``mk`` (NB,) its block marks, left clear."""
        r = cov.shape[1]
        nb = r // 8
        nb2 = nb * nb
        k = obj[e]
        marked = 0
        for t in range(t0, t1):  # press the touched blocks
            b = block[t]
            bi, bj = b // nb, b % nb
            cnt = 0
            area = np.float32(0.0)
            for p in range(64):
                i, j = 8 * bi + p // 8, 8 * bj + p % 8
                if hit[t, p] and valid[k, i, j] and not cov[e, i, j]:
                    cov[e, i, j] = True
                    cnt += 1
                    area += area_b[k * nb2 + b, p]
            done[e * nb2 + b] += cnt
            new_count[e] += cnt
            new_area[e] += area
            if cnt:  # its TV terms and those of the blocks above and left of it change
                for c in (b, b - nb if bi > 0 else b, b - 1 if bj > 0 else b):
                    if not mk[c]:
                        mk[c] = True
                        marked += 1
        if marked:
            for b in range(nb2):
                if not mk[b]:
                    continue
                mk[b] = False
                bi, bj = b // nb, b % nb
                either = both = 0
                for i in range(8 * bi, min(8 * bi + 8, r - 1)):
                    for j in range(8 * bj, min(8 * bj + 8, r - 1)):
                        base = cov[e, i, j]
                        di, dj = cov[e, i + 1, j] != base, cov[e, i, j + 1] != base
                        either += di or dj
                        both += di and dj
                q = e * nb2 + b
                tv_e[e] += either - tv_blk[q, 0]
                tv_b[e] += both - tv_blk[q, 1]
                tv_blk[q, 0], tv_blk[q, 1] = either, both

    @njit(cache=True, error_model="numpy", parallel=PARALLEL)
    def _update_kernel(cov, valid, obj, env, block, hit, done, tv_blk, tv_e, tv_b, area_b,
                       new_area, new_count, starts, mark):
        for e in prange(cov.shape[0]):  # env e's touched blocks: starts[e] .. starts[e + 1]
            _update_one(e, cov, valid, obj, block, hit, starts[e], starts[e + 1], done, tv_blk,
                        tv_e, tv_b, area_b, new_area, new_count, mark[e])


if numba is not None:
    @njit(cache=True, error_model="numpy", parallel=PARALLEL)
    def _press_kernel(p, obj, r, pos, nrm, jac, seat, work, s, T, centre, radius, bvalid,
                      feat, hx, hy, ball, plane, floor, pd, mc, curl, free_curl, span,
                      curl_scale, scale, sag, z_mid, c_mid, c_half, retreat, A64, b64, A, b, ck,
                      limit, lim, skip, cand, hits, cov, valid, done, tv_blk, tv_e, tv_b,
                      area_b, new_area, new_count, mark):
        nb2 = centre.shape[2]  # blocks a raster
        for e in prange(p.shape[0]):  # each env's whole press in one pass, env by env
            _frame_one(e, p, obj, r, pos, nrm, jac, seat, s, T, work)
            if limit:  # the press limit's back-off, and the curl that follows from it
                rise = _rise_one(e, s, T, obj, centre, radius, bvalid, feat, hx, hy, ball,
                                 plane, floor)
                _press_one(e, s, T, rise, pd, mc, curl, free_curl, span, curl_scale, scale,
                           sag, z_mid, c_mid, c_half, retreat, A64, b64, ck)
            else:  # no back-off; ck holds the curl
                retreat[e] = 0.0
                _operator_one(e, s, T, 0.0, scale, sag, z_mid, c_mid, c_half, A64, b64)
            for i in range(4):  # the float32 operators, as press_operators rounds them
                b[e, i, 0] = np.float32(b64[e, i, 0])
                for j in range(6):
                    A[e, i, j] = np.float32(A64[e, i, j])
            sk = skip[e]
            for blk in range(nb2):  # finished blocks (nothing left to touch) are skipped
                sk[blk] = done[e * nb2 + blk] == 64
            m = _blocks_one(e, A, b, ck, obj, centre, radius, bvalid, feat, sk, lim, cand[e],
                            hits[e])
            _update_one(e, cov, valid, obj, cand[e], hits[e], 0, m, done, tv_blk, tv_e, tv_b,
                        area_b, new_area, new_count, mark[e])


def press_blocks(poses: torch.Tensor, obj: torch.Tensor, frames: tuple, blocks: tuple,
                 operator_terms: tuple, limit: tuple | None, curl: torch.Tensor | None,
                 slack: float, coverage: torch.Tensor, valid: torch.Tensor,
                 done: torch.Tensor, tv_blk: torch.Tensor, tv_e: torch.Tensor,
                 tv_b: torch.Tensor, area_b: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The footprint's press of every env straight into the coverage environment's state, in
    one parallel pass over the envs: per env, :func:`tool_frames`, :func:`press_rise` and
    :func:`press_operators` (or :func:`operators` without the press limit),
    :func:`touched_blocks` (finished blocks, ``done`` = 64, skipped) and
    :func:`update_blocks`: the same functions in the same order (so the same results, bit for
    bit), without tensors between the steps.

    Args:
        poses: (n, 3) float64 finite poses; obj: (n,) long.
        frames: (r, pos, nrm, jac, seat or None) of :func:`tool_frames`.
        blocks: (centre, radius, bvalid, feat, hx, hy, ball, plane, floor) of
            :func:`press_rise` (plane not None).
        operator_terms: (scale, sag, z_mid, c_mid, c_half) of :func:`operators`.
        limit: (press_depth, max_compression, curl, free_curl, span, curl_scale) of
            :func:`press_operators`, or None: no press limit (no back-off).
        curl: without the press limit, the (n,) float32 curl of :func:`touched_blocks`
            (None: 0); with it, ignored (the back-off sets the curl).
        slack: of the block culling (:func:`touched_blocks`).
        coverage ... area_b: the env's state, as :func:`update_blocks` takes it.

    Returns the new area (n,) and new pixel count (n,) float32."""
    n = len(poses)
    r, pos, nrm, jac, seat = frames
    centre, radius, bvalid, feat, hx, hy, ball, plane, floor = blocks
    scale, sag, z_mid, c_mid, c_half = operator_terms
    pd, mc, c0, free_curl, span, curl_scale = (0.0,) * 5 + (1.0,) if limit is None else limit
    ck = (np.zeros(n, np.float32) if limit is not None or curl is None
          else curl.to(torch.float32).contiguous().numpy())  # read only (no limit)
    nb2 = centre.shape[2]
    new_area, new_count = np.zeros(n, np.float32), np.zeros(n, np.float32)
    _press_kernel(poses.contiguous().numpy(), obj.contiguous().numpy(), int(r), pos.numpy(),
                  nrm.numpy(), jac.numpy(), np.zeros((0, 3)) if seat is None else seat.numpy(),
                  np.empty((n, 6, 3)), np.empty((n, 3)), np.empty((n, 3, 3)), centre.numpy(),
                  radius.numpy(), bvalid.numpy(), feat.numpy(), float(hx), float(hy),
                  float(ball), plane.numpy(), float(floor), float(pd), float(mc), float(c0),
                  float(free_curl), float(span), float(curl_scale),
                  np.asarray(scale, np.float64), float(sag), float(z_mid), float(c_mid),
                  float(c_half), np.empty(n), np.empty((n, 4, 6)), np.empty((n, 4, 1)),
                  np.empty((n, 4, 6), np.float32), np.empty((n, 4, 1), np.float32), ck,
                  limit is not None, 1.0 + slack, np.empty((n, nb2), np.bool_),
                  np.empty((n, nb2), np.int64), _hits_scratch(n, nb2), coverage.numpy(),
                  valid.numpy(), done.numpy(), tv_blk.numpy(), tv_e.numpy(), tv_b.numpy(),
                  area_b.numpy(), new_area, new_count, _mark_scratch(n, nb2))
    return torch.from_numpy(new_area), torch.from_numpy(new_count)


def update_blocks(coverage: torch.Tensor, valid: torch.Tensor, obj: torch.Tensor,
                  env: torch.Tensor, block: torch.Tensor, hit: torch.Tensor, done: torch.Tensor,
                  tv_blk: torch.Tensor, tv_e: torch.Tensor, tv_b: torch.Tensor,
                  area_b: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Press the touched blocks into the coverage environment's state, in place
    (:meth:`cpp_rl.envs.coverage.CoverageEnv._update_blocks`): coverage (n, R, R) bool,
    per-block finished-pixel counts ``done`` (n NB,) and TV term counts ``tv_blk`` (n NB, 2),
    per-env TV counts ``tv_e``, ``tv_b`` (n,) long. ``env`` (P,) must be sorted; ``hit``
    (P, 64) bool; valid (K, R, R) bool; area_b (K NB, 64) float32.

    Returns the new area (n,) and new pixel count (n,) float32."""
    n, nb2 = coverage.shape[0], (coverage.shape[-1] // 8) ** 2
    new_area, new_count = np.zeros(n, np.float32), np.zeros(n, np.float32)
    env_np = env.contiguous().numpy()
    starts = np.searchsorted(env_np, np.arange(n + 1))  # env sorted: each env's run
    _update_kernel(coverage.numpy(), valid.numpy(), obj.contiguous().numpy(), env_np,
                   block.contiguous().numpy(), hit.contiguous().numpy(), done.numpy(),
                   tv_blk.numpy(), tv_e.numpy(), tv_b.numpy(), area_b.numpy(), new_area,
                   new_count, starts, _mark_scratch(n, nb2))
    return torch.from_numpy(new_area), torch.from_numpy(new_count)


if numba is not None:
    @njit(cache=True, inline="always", error_model="numpy")
    def _inside_at(u, v, valid, k):
        """Whether the float32 UV point (u, v) lies in ``[-1, 1]^2`` on a valid pixel of
        ``valid[k]``: pixel_of's float32 arithmetic, in its order (floor((x + 1) * 0.5 * R),
        clipped)."""
        r = valid.shape[1]
        one, half, side = np.float32(1.0), np.float32(0.5), np.float32(r)
        i = min(max(int(math.floor((v + one) * half * side)), 0), r - 1)
        j = min(max(int(math.floor((u + one) * half * side)), 0), r - 1)
        return abs(u) <= one and abs(v) <= one and valid[k, i, j]

    @njit(cache=True, error_model="numpy")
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


if numba is not None:
    @njit(cache=True, error_model="numpy")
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

    @njit(cache=True, error_model="numpy")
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

    @njit(cache=True, error_model="numpy")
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


def turn(heading: torch.Tensor, omega: torch.Tensor, max_turn: float) -> bool:
    """Turn the headings ``heading`` (N,) float32, in place, by the angular velocities
    ``omega`` (N,) float32 clipped to ``[-max_turn, max_turn]``, wrapped to [-pi, pi):
    :func:`cpp_rl.envs.kinematics.advance`'s turn in torch's float32 operations, bit for bit.
    False, with nothing written, when ``omega`` holds NaN or inf."""
    return bool(_turn_kernel(heading.numpy(), omega.detach().contiguous().numpy(),
                             float(max_turn)))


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


_MARK: dict[tuple, np.ndarray] = {}


def _mark_scratch(n: int, nb2: int) -> np.ndarray:
    """The update kernel's per-env block marks (all False between calls: it clears them)."""
    if (n, nb2) not in _MARK:
        if len(_MARK) > 8:
            _MARK.clear()
        _MARK[(n, nb2)] = np.zeros((n, nb2), np.bool_)
    return _MARK[(n, nb2)]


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
