"""Collision geometry for the simulator: thicken open surfaces, split them into convex hulls.

MuJoCo collides a mesh geom as its convex hull, which would fill a bowl. The target object is
therefore split into convex pieces with CoACD (approximate convex decomposition), cached on disk.
Open single-layer surfaces (procedural bowls, plates, a car door with a window) are first
thickened into a closed solid with :func:`solidify`; :func:`protrusion` measures how far the
union of the hulls sticks out above the true surface, i.e. where the sponge would touch air.

Units are metres; surface normals point to the wiped side (the "top").
"""

from __future__ import annotations

import importlib.metadata
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path

import igl
import numpy as np
import trimesh

from cpp_rl.errors import MeshError
from cpp_rl.geometry.mesh import face_areas, face_normals
from cpp_rl.io import cache_root, digest, save_npz_atomic

log = logging.getLogger(__name__)

_VERSION = "hulls-v1"
"""Bump to invalidate cached decompositions after a change of this module."""

Part = tuple[np.ndarray, np.ndarray]


@dataclass
class Hulls:
    """A convex decomposition.

    Attributes
    ----------
    parts : list of (V (k, 3) float64 metres, F (j, 3) int64)
        The convex pieces, each a closed triangle mesh.
    seconds : float
        Wall time of this call (the CoACD run, or reading the cache).
    cached : bool
        True if the parts were read from the on-disk cache.
    path : Path or None
        The cache file (None when the cache is not used).
    """

    parts: list[Part]
    seconds: float
    cached: bool
    path: Path | None = field(default=None)


def _vertex_normals(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Area-weighted unit vertex normals (n, 3); zero for unreferenced vertices."""
    weighted = face_normals(V, F) * face_areas(V, F)[:, None]
    N = np.zeros_like(V)
    for k in range(3):
        np.add.at(N, F[:, k], weighted)
    norm = np.linalg.norm(N, axis=1, keepdims=True)
    return np.divide(N, norm, out=np.zeros_like(N), where=norm > 0)


def solidify(vertices: np.ndarray, faces: np.ndarray, thickness: float) -> tuple[np.ndarray, np.ndarray]:
    """Thicken an open surface into a closed, outward-oriented solid.

    Parameters
    ----------
    vertices : (n, 3) float, metres
    faces : (m, 3) int
        Wound so that the normals point to the wiped side (the top).
    thickness : float, metres
        Offset of the bottom copy along minus the area-weighted vertex normals.

    Returns
    -------
    V : (2n, 3) float64
        The original vertices, then their offset copies (``V[n + i]`` lies below ``V[i]``).
    F : (2m + 2b, 3) int64
        The top faces (winding kept), the bottom faces (reversed), then side walls along every
        boundary loop (outer and holes), ``b`` boundary edges in all. A watertight input is
        returned unchanged.

    Raises
    ------
    MeshError
        For ``thickness <= 0``, or if the result is not a watertight, consistently wound solid of
        positive volume (a non-manifold input, or a thickness above the surface's curvature radius).
    """
    if not thickness > 0:
        raise MeshError(f"solidify: thickness must be > 0 metres, got {thickness!r}")
    V = np.asarray(vertices, dtype=np.float64)
    F = np.asarray(faces, dtype=np.int64)
    if trimesh.Trimesh(V, F, process=False).is_watertight:
        return V, F
    n = len(V)
    bottom = V - thickness * _vertex_normals(V, F)
    # Directed half-edges of the faces; a boundary edge (a, b) runs a -> b in its face's winding.
    half = {(int(a), int(b)) for a, b in F[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)}
    walls = []
    for loop in igl.boundary_loop_all(F):
        loop = np.asarray(loop, dtype=np.int64)
        if (int(loop[0]), int(loop[1 % len(loop)])) not in half:
            loop = loop[::-1]  # follow the winding of the faces along the loop
        a, b = loop, np.roll(loop, -1)
        walls += [np.stack([b, a, a + n], axis=1), np.stack([b, a + n, b + n], axis=1)]
    V_out = np.vstack([V, bottom])
    F_out = np.vstack([F, F[:, ::-1] + n, *walls]).astype(np.int64)
    solid = trimesh.Trimesh(V_out, F_out, process=False)
    if not (solid.is_watertight and solid.is_winding_consistent and solid.volume > 0):
        raise MeshError(f"solidify: thickening by {thickness:g} m did not give a closed solid "
                        f"(watertight={solid.is_watertight}, consistent={solid.is_winding_consistent}, "
                        f"volume={solid.volume:.3g}); repair the mesh or use a smaller thickness")
    return V_out, F_out


def decompose(vertices: np.ndarray, faces: np.ndarray, threshold: float = 0.05,
              max_convex_hull: int = -1, preprocess_resolution: int = 50, resolution: int = 2000,
              seed: int = 0, cache_dir: str | Path | None = None, use_cache: bool = True) -> Hulls:
    """Split a closed mesh into convex hulls with CoACD, cached on disk.

    Parameters
    ----------
    vertices : (n, 3) float, metres
    faces : (m, 3) int
        A closed solid (use :func:`solidify` first for an open surface).
    threshold : float
        CoACD concavity threshold (smaller: more, tighter hulls).
    max_convex_hull : int
        Upper bound on the number of hulls, -1 for none.
    preprocess_resolution, resolution : int
        CoACD manifold-preprocessing and sampling resolutions.
    seed : int
        CoACD random seed.
    cache_dir : path, optional
        Cache root (see :func:`cpp_rl.io.cache_root`); files go to ``<root>/hulls/``.
    use_cache : bool
        Read and write the cache.

    Returns
    -------
    Hulls
        ``parts``: list of (V (k, 3) float64, F (j, 3) int64); ``seconds``; ``cached``.
    """
    import coacd

    V = np.ascontiguousarray(vertices, dtype=np.float64)
    F = np.ascontiguousarray(faces, dtype=np.int64)
    params = dict(threshold=float(threshold), max_convex_hull=int(max_convex_hull),
                  preprocess_resolution=int(preprocess_resolution), resolution=int(resolution),
                  seed=int(seed))
    key = digest(_VERSION, V, F, params, importlib.metadata.version("coacd"))
    path = cache_root(cache_dir) / "hulls" / f"hulls-{key}.npz"
    start = time.perf_counter()
    if use_cache and path.is_file():
        with np.load(path) as z:
            v_split = np.split(z["vertices"].astype(np.float64), z["v_offsets"][1:-1])
            f_split = np.split(z["faces"].astype(np.int64), z["f_offsets"][1:-1])
        parts = list(zip(v_split, f_split))
        hulls = Hulls(parts, time.perf_counter() - start, True, path)
        log.info("%d convex hulls read from %s in %.3f s", len(parts), path, hulls.seconds)
        return hulls
    if not trimesh.Trimesh(V, F, process=False).is_watertight:
        log.warning("decompose: the mesh is not watertight; solidify() it first for reliable hulls")
    if hasattr(coacd, "set_log_level"):
        coacd.set_log_level("error")
    result = coacd.run_coacd(coacd.Mesh(V, F), **params)
    parts = [(np.asarray(v, dtype=np.float64), np.asarray(f, dtype=np.int64))
             for v, f in result if len(v) and len(f)]
    if not parts:
        raise MeshError(f"coacd returned no convex hulls for a mesh of {len(F)} faces; "
                        f"check that it is a closed solid with positive volume")
    if use_cache:
        save_npz_atomic(path, vertices=np.vstack([v for v, _ in parts]),
                        faces=np.vstack([f for _, f in parts]),
                        v_offsets=np.cumsum([0] + [len(v) for v, _ in parts]),
                        f_offsets=np.cumsum([0] + [len(f) for _, f in parts]))
    hulls = Hulls(parts, time.perf_counter() - start, False, path if use_cache else None)
    log.info("coacd: %d convex hulls (threshold %g) in %.2f s", len(parts), threshold, hulls.seconds)
    return hulls


def protrusion(parts: list[Part], points: np.ndarray, normals: np.ndarray,
               max_distance: float = 0.05) -> np.ndarray:
    """How far the union of the hulls sticks out above the true surface, along the normal.

    A ray is cast from ``points + normals * max_distance`` along ``-normals``; its first hit on
    any hull triangle at distance ``t`` gives ``max_distance - t``.

    Parameters
    ----------
    parts : list of (V (k, 3), F (j, 3))
        Convex hulls, e.g. ``decompose(...).parts``.
    points : (p, 3) float, metres
        Points on the true surface.
    normals : (p, 3) float
        Unit normals at ``points``, towards the wiped side.
    max_distance : float, metres
        Search range; protrusions above ``max_distance`` are not seen (the ray starts inside).

    Returns
    -------
    (p,) float64, metres
        Positive: the hull surface lies above the real surface (the sponge touches air);
        negative: below, clipped at ``-max_distance``; 0 where the ray misses every hull.
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    dirs = -np.asarray(normals, dtype=np.float64).reshape(-1, 3)
    out = np.zeros(len(points))
    if not parts or not len(points):
        return out
    offsets = np.cumsum([0] + [len(v) for v, _ in parts])
    V = np.ascontiguousarray(np.vstack([v for v, _ in parts]), dtype=np.float64)
    F = np.vstack([np.asarray(f, dtype=np.int64) + o for (_, f), o in zip(parts, offsets)])
    tree = igl.AABB()
    tree.init(V, F)
    origins = np.ascontiguousarray(points - dirs * max_distance)
    hit, t, _ = tree.intersect_ray_first(V, F, origins, np.ascontiguousarray(dirs))
    ok = hit >= 0
    # igl's ray test is single precision (~1e-9 m error); recompute t on the hit triangle's plane.
    tri = V[F[hit[ok]]]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    with np.errstate(divide="ignore", invalid="ignore"):
        t_ok = np.einsum("ij,ij->i", n, tri[:, 0] - origins[ok]) / np.einsum("ij,ij->i", n, dirs[ok])
    out[ok] = np.maximum(max_distance - np.where(np.isfinite(t_ok), t_ok, t[ok]), -max_distance)
    return out
