"""Planning around holes: the UV region a tool centre may not enter, and paths that avoid it.

A hole of the region of interest (a window in a door panel) is filled with virtual faces for
the harmonic map; its pixels are pre-covered (``raster.hole``) and there is no surface to press
there. :class:`HoleMap` is the raster of the pixels the tool's centre must keep out of: the
hole dilated by a margin (the planners use half the sponge's short edge, so that its front edge
reaches the hole's border and no more) and gives the pieces the planners need:

- :meth:`HoleMap.free_intervals`: the free stretches of a lane at constant v (for the
  boustrophedon decomposition of :class:`cpp_rl.policies.zigzag.ZigzagPolicy`);
- :meth:`HoleMap.route`: the shortest path between two free UV points that stays free: the
  straight segment when it is free, else Dijkstra's shortest path (``scipy.sparse.csgraph``) on
  the 8-connected graph of free pixels, shortened by keeping only the corners a straight line
  cannot skip;
- :meth:`HoleMap.avoid`: a path with its stretches through the forbidden region replaced by
  routes around it (the spiral, the SPONGE baseline's moves between presses).

:func:`move_mask` is where the learned agent may go (the env's move test and the maps'
border), the hole dilated by half the sponge's short edge.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import ndimage, sparse
from scipy.sparse.csgraph import dijkstra

from cpp_rl.errors import ConfigError
from cpp_rl.geometry.raster import uv_to_pixel


class HoleMap:
    """The pixels a tool centre may not enter (see the module docstring).

    Args:
        hole: (R, R) bool, the hole pixels (row = v, column = u).
        valid: (R, R) bool, the UV domain.
        margin_uv: dilation of the hole, UV units.
    """

    def __init__(self, hole: np.ndarray, valid: np.ndarray, margin_uv: float) -> None:
        hole = np.asarray(hole, bool)
        self.R = hole.shape[0]
        self.pixel = 2.0 / self.R  # UV size of a pixel
        r = margin_uv / self.pixel
        self.radius_px = max(r, 0.0)  # the margin in pixels
        if r > 0:
            k = int(math.ceil(r))
            y, x = np.mgrid[-k:k + 1, -k:k + 1]
            forbidden = ndimage.binary_dilation(hole, structure=(x * x + y * y) <= r * r)
        else:
            forbidden = hole.copy()
        self.forbidden = forbidden | ~np.asarray(valid, bool)
        self.any = bool(hole.any())
        self._graph = None

    @classmethod
    def of(cls, geometry, margin_m: float) -> "HoleMap":
        """The hole map of ``geometry`` with a margin of ``margin_m`` metres (UV through the
        median of the map's local scale over the pixels around the holes)."""
        r = geometry.raster
        margin_uv = 0.0
        if r.hole.any():
            ring = ndimage.binary_dilation(r.hole, iterations=3) & ~r.hole & r.valid & (r.face >= 0)
            if ring.any():
                jac = geometry.uvmap.face_jacobians[r.face[ring]]  # (n, 3, 2) metres per UV
                scale = float(np.median(np.linalg.norm(jac, axis=1).mean(axis=1)))
                margin_uv = margin_m / max(scale, 1e-9)
        return cls(r.hole, r.valid, margin_uv)

    # ------------------------------------------------------------------ queries
    def _ij(self, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        ij = uv_to_pixel(np.atleast_2d(uv), self.R)
        return ij[:, 0], ij[:, 1]

    def is_free(self, uv: np.ndarray) -> np.ndarray:
        """(N,) bool: the UV points (N, 2) lie on free pixels."""
        i, j = self._ij(uv)
        return ~self.forbidden[i, j]

    def segment_free(self, a: np.ndarray, b: np.ndarray) -> bool:
        """Whether the straight segment a-b (UV) crosses no forbidden pixel (sampled every
        quarter pixel)."""
        n = max(2, int(math.ceil(np.linalg.norm(np.asarray(b) - a) / (0.25 * self.pixel))) + 1)
        t = np.linspace(0.0, 1.0, n)[:, None]
        return bool(self.is_free(a + t * (np.asarray(b) - a)).all())

    def free_intervals(self, v: float, u0: float, u1: float, min_length: float = 0.0
                       ) -> list[tuple[float, float]]:
        """The free stretches ``(a, b)``, a < b, of the lane at ``v`` between ``u0`` < ``u1``,
        in order, those shorter than ``min_length`` left out."""
        n = max(2, int(math.ceil((u1 - u0) / (0.25 * self.pixel))) + 1)
        u = np.linspace(u0, u1, n)
        free = self.is_free(np.column_stack([u, np.full(n, v)]))
        out, start = [], None
        for k in range(n):
            if free[k] and start is None:
                start = k
            if (not free[k] or k == n - 1) and start is not None:
                end = k if free[k] else k - 1
                if u[end] - u[start] >= min_length and end > start:
                    out.append((float(u[start]), float(u[end])))
                start = None
        return out

    # ------------------------------------------------------------------ routes
    def _pixel_graph(self):
        if self._graph is None:
            R = self.R
            free = ~self.forbidden.ravel()
            i, j = np.meshgrid(np.arange(R), np.arange(R), indexing="ij")
            rows, cols, w = [], [], []
            for di, dj in ((0, 1), (1, 0), (1, 1), (1, -1)):
                i2, j2 = i + di, j + dj
                ok = (i2 < R) & (j2 >= 0) & (j2 < R)
                a, b = (i * R + j)[ok], (i2 * R + j2)[ok]
                keep = free[a] & free[b]
                rows.append(a[keep])
                cols.append(b[keep])
                w.append(np.full(int(keep.sum()), math.hypot(di, dj) * self.pixel))
            rows, cols, w = map(np.concatenate, (rows, cols, w))
            self._graph = sparse.csr_matrix((w, (rows, cols)), shape=(R * R, R * R))
        return self._graph

    def route(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """A free UV polyline (K, 2) from ``a`` to ``b`` (both free; see the module
        docstring)."""
        a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
        if self.segment_free(a, b):
            return np.stack([a, b])
        (ia,), (ja,) = self._ij(a)
        (ib,), (jb,) = self._ij(b)
        src, dst = ia * self.R + ja, ib * self.R + jb
        dist, pred = dijkstra(self._pixel_graph(), directed=False, indices=src,
                              return_predecessors=True)
        if not np.isfinite(dist[dst]):
            raise ConfigError("no free path joins two parts of the region around its holes; "
                              "lower the planner's hole margin (the sponge's short edge)")
        nodes = [dst]
        while nodes[-1] != src:
            nodes.append(pred[nodes[-1]])
        nodes = np.array(nodes[::-1])
        from cpp_rl.policies.zigzag import pixel_uv

        centres = pixel_uv(self.R).reshape(-1, 2)[nodes]
        pts = np.vstack([a, centres[1:-1], b]) if len(centres) > 2 else np.stack([a, b])
        # keep only the corners a straight free line cannot skip (string pulling)
        out, k = [pts[0]], 0
        while k < len(pts) - 1:
            far = k + 1
            for m in range(len(pts) - 1, k + 1, -1):
                if self.segment_free(pts[k], pts[m]):
                    far = m
                    break
            out.append(pts[far])
            k = far
        return np.asarray(out)

    def avoid(self, path: np.ndarray) -> list[np.ndarray]:
        """``path`` (K, 2, dense) as polylines with its forbidden stretches replaced by
        :meth:`route` around them: the free runs in order, each joined to the next by a
        route. Empty when no point of the path is free."""
        path = np.asarray(path, np.float64)
        free = self.is_free(path)
        runs, start = [], None
        for k in range(len(path)):
            if free[k] and start is None:
                start = k
            if (not free[k] or k == len(path) - 1) and start is not None:
                end = k + 1 if free[k] else k
                runs.append(path[start:end])
                start = None
        out: list[np.ndarray] = []
        for run in runs:
            if out:
                out.append(self.route(out[-1][-1], run[0]))
            out.append(run if len(run) > 1 else np.vstack([run, run]))
        return out


def move_mask(cfg, geometry):
    """(R, R) bool: where the tool's centre may go on ``geometry``: the valid pixels less each
    hole dilated by half the sponge's short edge (so that no press lies mostly over a hole;
    :class:`HoleMap`, the planners' margin at overlap 0); the env's and the agent's."""
    r = geometry.raster
    if not r.hole.any():
        return r.valid
    return ~HoleMap.of(geometry, 0.5 * float(cfg.sponge.size[1])).forbidden


def hole_fraction(geometry, sponge_size, poses: np.ndarray, n: int = 7) -> np.ndarray:
    """(T,) the share of the sponge's footprint over a hole at each pose ``(u, v, heading)``
    (T, 3): its ``sponge_size`` (long edge across the heading, short edge along it, metres)
    rectangle laid out in UV through the map's local scale at the pose (``|J d|`` along the
    heading and across it), sampled on an ``n x n`` grid, each sample looked up in
    ``raster.hole``."""
    r = geometry.raster
    poses = np.atleast_2d(np.asarray(poses, np.float64))
    R = r.resolution
    ij = uv_to_pixel(poses[:, :2], R)
    jac = geometry.uvmap.face_jacobians[r.face[ij[:, 0], ij[:, 1]].clip(0)]  # (T, 3, 2)
    d = np.column_stack([np.cos(poses[:, 2]), np.sin(poses[:, 2])])
    e = np.column_stack([-d[:, 1], d[:, 0]])
    along = 0.5 * float(sponge_size[1]) / np.maximum(np.linalg.norm(
        np.einsum("tij,tj->ti", jac, d), axis=1), 1e-9)
    across = 0.5 * float(sponge_size[0]) / np.maximum(np.linalg.norm(
        np.einsum("tij,tj->ti", jac, e), axis=1), 1e-9)
    s = np.linspace(-1.0, 1.0, n)
    a, b = np.meshgrid(s, s)
    pts = (poses[:, None, :2] + (a.ravel()[None, :, None] * along[:, None, None]) * d[:, None]
           + (b.ravel()[None, :, None] * across[:, None, None]) * e[:, None])  # (T, n^2, 2)
    pij = np.floor((pts[..., ::-1] + 1.0) * 0.5 * R).astype(np.int64)
    inside = ((pij >= 0) & (pij < R)).all(axis=-1)
    pij = pij.clip(0, R - 1)
    over = r.hole[pij[..., 0], pij[..., 1]] & inside
    return over.mean(axis=1)
