"""Travelling-salesman orderings of press points: LKH (via ``elkai``) or 2-opt + or-opt.

SPONGE orders its patch centres with a TSP solver. :func:`solve_tsp` solves

- a closed tour (a cycle through every point), or
- an open path (every point once, no return), with a free start or a given ``start``,

on a distance matrix. ``method="lkh"`` runs LKH-3 (Helsgaun's Lin-Kernighan heuristic, the
``elkai`` package; optimal on small instances, near-optimal on hundreds of points); an open path is
reduced to a closed tour by one dummy city (distance 0 to every city for a free start; 0 to
``start`` and a prohibitive distance to the others for a fixed start). LKH works on integers, so
the matrix is scaled to at most ``1e6``. ``method="local"`` is a hand-written 2-opt + or-opt local
search from a nearest-neighbour start (numpy; SPONGE's own choice, and the fallback where
``elkai`` is not installed). :func:`brute_force_tsp` enumerates every order (tests, n <= 9).
"""

from __future__ import annotations

import itertools
import logging

import numpy as np

from cpp_rl.errors import ConfigError

log = logging.getLogger(__name__)

_LKH_SCALE = 1_000_000  # the largest distance after scaling to LKH's integers


def distance_matrix(points: np.ndarray) -> np.ndarray:
    """Euclidean distances (n, n) between points (n, d)."""
    p = np.asarray(points, np.float64)
    return np.linalg.norm(p[:, None, :] - p[None, :, :], axis=-1)


def tour_length(order: np.ndarray, dist: np.ndarray, closed: bool = False) -> float:
    """Length of visiting ``order`` (n,) on ``dist`` (n, n); ``closed`` adds the way back."""
    order = np.asarray(order, np.int64)
    if len(order) < 2:
        return 0.0
    total = float(dist[order[:-1], order[1:]].sum())
    return total + float(dist[order[-1], order[0]]) if closed else total


def _check(dist: np.ndarray, start: int | None) -> np.ndarray:
    d = np.asarray(dist, np.float64)
    if d.ndim != 2 or d.shape[0] != d.shape[1]:
        raise ConfigError(f"the TSP needs a square distance matrix, got shape {d.shape}")
    if not np.isfinite(d).all() or (d < 0).any():
        raise ConfigError("TSP distances must be finite and non-negative")
    if start is not None and not 0 <= start < len(d):
        raise ConfigError(f"TSP start {start} is not a city index in [0, {len(d)})")
    return d


def brute_force_tsp(dist: np.ndarray, closed: bool = False, start: int | None = None
                    ) -> tuple[np.ndarray, float]:
    """The optimal order (n,) and its length by enumerating every permutation (n <= 9)."""
    d = _check(dist, start)
    n = len(d)
    if n > 9:
        raise ConfigError(f"brute force over {n} cities is too slow; use n <= 9")
    if closed and start is None:
        start = 0  # a cycle can start anywhere
    rest = [i for i in range(n) if i != start] if start is not None else list(range(n))
    best, best_len = None, np.inf
    for perm in itertools.permutations(rest):
        order = ([start] if start is not None else []) + list(perm)
        length = tour_length(np.array(order), d, closed)
        if length < best_len - 1e-12:
            best, best_len = order, length
    return np.array(best, np.int64), float(best_len)


def _lkh(dist: np.ndarray, closed: bool, start: int | None, runs: int) -> np.ndarray:
    import elkai

    n = len(dist)
    scale = _LKH_SCALE / max(float(dist.max()), 1e-300)
    d = np.rint(dist * scale).astype(np.int64)
    if not closed:
        big = _LKH_SCALE * (n + 1)  # more than any path: the dummy's second edge is forced
        col = np.zeros(n, np.int64) if start is None else np.full(n, big, np.int64)
        if start is not None:
            col[start] = 0
        d = np.block([[d, col[:, None]], [col[None, :], np.zeros((1, 1), np.int64)]])
    d = np.maximum(d, d.T)  # exact symmetry (rounding): LKH then solves the symmetric TSP
    tour = np.array(elkai.DistanceMatrix(d.tolist()).solve_tsp(runs=runs)[:-1], np.int64)
    if closed:
        k = int(np.flatnonzero(tour == (0 if start is None else start))[0])
        return np.roll(tour, -k)
    k = int(np.flatnonzero(tour == n)[0])
    path = np.r_[tour[k + 1:], tour[:k]]
    if start is not None and path[0] != start:
        path = path[::-1]
    return path


def _nearest_neighbour(d: np.ndarray, first: int) -> np.ndarray:
    n = len(d)
    order, seen = [first], np.zeros(n, bool)
    seen[first] = True
    for _ in range(n - 1):
        row = np.where(seen, np.inf, d[order[-1]])
        order.append(int(np.argmin(row)))
        seen[order[-1]] = True
    return np.array(order, np.int64)


def _local_search(d: np.ndarray, order: np.ndarray, closed: bool, fixed_first: bool,
                  max_rounds: int = 1000) -> np.ndarray:
    """2-opt (segment reversals) and or-opt (moving runs of 1-3 cities, either direction)
    until no move shortens the tour. Hand-written: scipy has no TSP heuristics and this keeps
    the solver usable without ``elkai``; each move is checked by recomputing the length."""
    order = order.copy()
    n = len(order)
    best = tour_length(order, d, closed)
    lo = 1 if (fixed_first or closed) else 0
    for _ in range(max_rounds):
        improved = False
        # 2-opt: reverse order[i:j+1]
        for i in range(lo, n - 1):
            for j in range(i + 1, n):
                cand = np.r_[order[:i], order[i:j + 1][::-1], order[j + 1:]]
                length = tour_length(cand, d, closed)
                if length < best - 1e-12:
                    order, best, improved = cand, length, True
        # or-opt: move a run of k cities elsewhere, possibly reversed
        for k in (1, 2, 3):
            for i in range(lo, n - k + 1):
                run, rest = order[i:i + k], np.r_[order[:i], order[i + k:]]
                for j in range(lo, len(rest) + 1):
                    if j == i:
                        continue
                    for seg in (run, run[::-1]):
                        cand = np.r_[rest[:j], seg, rest[j:]]
                        length = tour_length(cand, d, closed)
                        if length < best - 1e-12:
                            order, best, improved = cand, length, True
                            break
                    else:
                        continue
                    break
        if not improved:
            break
    return order


def solve_tsp(dist: np.ndarray, closed: bool = False, start: int | None = None,
              method: str = "lkh", runs: int = 10) -> np.ndarray:
    """A short visiting order of every city.

    Parameters
    ----------
    dist : (n, n) float
        Symmetric non-negative distances.
    closed : bool
        A cycle (True) or an open path (False).
    start : int, optional
        The first city (the path's start; for a cycle only where the order is rotated).
    method : {"lkh", "local"}
        LKH-3 through ``elkai``, or 2-opt + or-opt from a nearest-neighbour start.
    runs : int
        LKH restarts.

    Returns
    -------
    (n,) int
        The order; ``order[0] == start`` when given.
    """
    d = _check(dist, start)
    n = len(d)
    if n <= 3 or (n <= 7 and method == "lkh"):
        return brute_force_tsp(d, closed, start)[0]  # exact and instant; LKH needs n >= 3
    if method == "lkh":
        try:
            return _lkh(d, closed, start, runs)
        except ImportError:
            log.warning("elkai (LKH-3) is not installed; ordering %d cities by 2-opt + or-opt "
                        "instead (pip install elkai)", n)
            method = "local"
    if method != "local":
        raise ConfigError(f"unknown TSP method '{method}'; use lkh or local")
    firsts = [start] if start is not None else ([0] if closed else range(n))
    best, best_len = None, np.inf
    for f in list(firsts)[:8]:  # a few nearest-neighbour starts for a free open path
        order = _local_search(d, _nearest_neighbour(d, int(f)), closed, start is not None)
        length = tour_length(order, d, closed)
        if length < best_len:
            best, best_len = order, length
    return best
