"""Harmonic UV maps with a fixed boundary (paper Sec. III-B, Eqs. 1-3).

The boundary loop of the region of interest is parameterised by chord length (Eq. 1) and placed on
the square ``[-1, 1]^2`` (Eq. 2) or the unit disk (Eq. 3); the interior follows from the harmonic
(cotangent-Laplacian) map. A map with any flipped triangle is recomputed with uniform (Tutte)
weights, which are bijective for a convex boundary.

UV convention: ``u`` is the first coordinate, ``v`` the second; the boundary runs
counter-clockwise in UV, and so does every triangle of a bijective map.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Hashable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import igl
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from cpp_rl.geometry.mesh import Disk, face_areas, view_frame

log = logging.getLogger(__name__)

BOUNDARY_SHAPES = ("square", "disk")


# --------------------------------------------------------------------------- boundary (Eqs. 1-3)


def chordal_parameter(points: np.ndarray) -> np.ndarray:
    """Chord-length parameter of a closed polygon (paper Eq. 1).

    Parameters
    ----------
    points : (K, 3) float
        Boundary vertices in loop order; the loop closes from the last back to the first.

    Returns
    -------
    t : (K,) float
        ``t[0] = 0`` and ``t[i]`` = length from vertex 0 to vertex i over the loop's length.
    """
    seg = np.linalg.norm(np.roll(points, -1, axis=0) - points, axis=1)
    return np.concatenate([[0.0], np.cumsum(seg[:-1])]) / seg.sum()


def square_boundary(t: np.ndarray) -> np.ndarray:
    """Place parameters ``t`` in [0, 1] on the boundary of ``[-1, 1]^2`` (paper Eq. 2). (K, 2)."""
    t = np.asarray(t, np.float64)
    x = np.select([t < 0.25, t < 0.5, t < 0.75], [8 * t - 1, 1.0, 5 - 8 * t], -1.0)
    y = np.select([t < 0.25, t < 0.5, t < 0.75], [-1.0, 8 * t - 3, 1.0], 7 - 8 * t)
    return np.stack([x, y], axis=1)


def disk_boundary(t: np.ndarray) -> np.ndarray:
    """Place parameters ``t`` on the unit circle at angle ``2 pi t`` (paper Eq. 3). (K, 2)."""
    a = 2 * np.pi * np.asarray(t, np.float64)
    return np.stack([np.cos(a), np.sin(a)], axis=1)


def snapped_square_boundary(points: np.ndarray, corners: np.ndarray) -> np.ndarray:
    """Square boundary with the given loop positions on the four UV corners, each side
    parameterised by chord length. ``corners`` (4,) ascending, ``corners[0] == 0``."""
    k = len(points)
    out = np.zeros((k, 2))
    square = np.array([[-1.0, -1.0], [1, -1], [1, 1], [-1, 1]])
    for side in range(4):
        i0 = corners[side]
        i1 = corners[side + 1] if side < 3 else k
        idx = np.arange(i0, i1 + 1) % k
        seg = np.linalg.norm(np.diff(points[idx], axis=0), axis=1)
        s = np.concatenate([[0.0], np.cumsum(seg)]) / seg.sum()
        out[idx[:-1]] = square[side] + s[:-1, None] * (square[(side + 1) % 4] - square[side])
    return out


def turning_angles(points: np.ndarray) -> np.ndarray:
    """Angle (radians) between consecutive boundary edges at each loop vertex. (K,)."""
    a = points - np.roll(points, 1, axis=0)
    b = np.roll(points, -1, axis=0) - points
    cos = np.sum(a * b, axis=1) / (np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1))
    return np.arccos(np.clip(cos, -1.0, 1.0))


def start_vertex(points: np.ndarray, view_dir=(0.0, 0.0, 1.0), shape: str = "square") -> int:
    """Deterministic start of the boundary loop (t = 0): the vertex seen from the loop's centroid
    in the view-plane direction of UV(t = 0), i.e. lower-left (-1, -1) for the square and +u
    (1, 0) for the disk, so that u and v roughly follow the view plane's axes (x, y from above).
    Independent of the vertex order."""
    return int(np.argmax(np.round(_direction_score(points, points, view_dir, shape), 12)))


def _direction_score(candidates: np.ndarray, points: np.ndarray, view_dir, shape: str
                     ) -> np.ndarray:
    """Cosine between (candidate - centroid of points) and the direction of UV(t = 0)."""
    frame = view_frame(view_dir)
    q = (candidates - points.mean(axis=0)) @ frame[:2].T
    q /= np.linalg.norm(q, axis=1, keepdims=True) + 1e-300
    target = disk_boundary([0.0])[0] if shape == "disk" else square_boundary([0.0])[0]
    return q @ (target / np.linalg.norm(target))


# --------------------------------------------------------------------------- harmonic solve


def laplacian(vertices: np.ndarray, faces: np.ndarray, weights: str) -> sp.csr_matrix:
    """Positive semi-definite Laplacian: ``cotangent`` (libigl) or ``uniform`` (graph)."""
    if weights == "cotangent":
        return (-igl.cotmatrix(vertices, faces)).tocsr()
    a = igl.adjacency_matrix(faces).astype(np.float64)
    return (sp.diags(np.asarray(a.sum(axis=1)).ravel()) - a).tocsr()


def solve_dirichlet(lap: sp.csr_matrix, fixed: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Solve ``lap x = 0`` on the free vertices with ``x[fixed] = values``. (n, d)."""
    n = lap.shape[0]
    free = np.setdiff1d(np.arange(n), fixed)
    out = np.zeros((n, values.shape[1]))
    out[fixed] = values
    if len(free):
        rhs = -lap[free][:, fixed] @ values
        out[free] = spla.splu(lap[free][:, free].tocsc()).solve(rhs)
    return out


def signed_areas(uv: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Signed areas of the UV triangles (positive = counter-clockwise). (m,)."""
    p = uv[faces]
    e1, e2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    return 0.5 * (e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])


# --------------------------------------------------------------------------- the map


@dataclass
class UVMap:
    """A bijective piecewise-linear map between the ROI disk and the UV domain.

    Attributes
    ----------
    vertices : (n, 3) float
        3D positions (metres) of the disk's vertices.
    faces : (m, 3) int
    uv : (n, 2) float
        UV coordinates in ``[-1, 1]^2``.
    virtual : (m,) bool
        Faces that fill a hole (pre-covered).
    boundary : (K,) int
        Outer loop, starting at the start vertex, counter-clockwise in UV.
    shape : str
        ``square`` or ``disk``.
    weights : str
        ``cotangent`` or ``uniform`` (the weights of the map that was kept).
    n_flipped : int
        Triangles with non-positive UV area in the kept map (0 for a bijective map).
    """

    vertices: np.ndarray
    faces: np.ndarray
    uv: np.ndarray
    virtual: np.ndarray
    boundary: np.ndarray
    shape: str
    weights: str
    n_flipped: int
    cotangent_flips: int = 0
    _cache: dict = field(default_factory=dict, repr=False, compare=False)

    def cached(self, key: Hashable, build: Callable[[], Any]) -> Any:
        """The map's own cache of derived data: the value stored under ``key``, built once by
        ``build()`` (no arguments) on the first call. Keys are any hashable; the geometry
        modules use short strings or tuples starting with one (``"jac"``, ``("seat", ...)``).
        The cache lives as long as the map and is not part of its equality or repr."""
        if key not in self._cache:
            self._cache[key] = build()
        return self._cache[key]

    # ---- per-face quantities
    @property
    def area_3d(self) -> np.ndarray:
        """(m,) 3D face areas, m^2."""
        return face_areas(self.vertices, self.faces)

    @property
    def area_uv(self) -> np.ndarray:
        """(m,) signed UV face areas."""
        return signed_areas(self.uv, self.faces)

    @property
    def roi_area(self) -> float:
        """Area of the real (non-hole) faces, m^2."""
        return float(self.area_3d[~self.virtual].sum())

    def area_ratio(self) -> np.ndarray:
        """Normalised area distortion of the real faces: (A3D / total) / (A_UV / total). (k,)."""
        real = ~self.virtual
        a3, auv = self.area_3d[real], self.area_uv[real]
        return (a3 / a3.sum()) / (auv / auv.sum())

    @property
    def face_jacobians(self) -> np.ndarray:
        """(m, 3, 2) dS/d(u, v) of each face (constant per face)."""
        def build() -> np.ndarray:
            p, q = self.vertices[self.faces], self.uv[self.faces]
            dp = np.stack([p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]], axis=2)  # (m, 3, 2)
            dq = np.stack([q[:, 1] - q[:, 0], q[:, 2] - q[:, 0]], axis=2)  # (m, 2, 2)
            return dp @ np.linalg.inv(dq)

        return self.cached("jac", build)

    @property
    def vertex_normals(self) -> np.ndarray:
        """(n, 3) unit vertex normals (area-weighted), towards the viewer."""
        return self.cached("vn", lambda: igl.per_vertex_normals(
            self.vertices, self.faces, igl.PER_VERTEX_NORMALS_WEIGHTING_TYPE_AREA))

    # ---- queries
    def _tree(self, key: str, points: np.ndarray) -> igl.AABB:
        def build() -> igl.AABB:
            tree = igl.AABB()
            tree.init(points, self.faces)
            return tree

        return self.cached(key, build)

    @property
    def _uv3(self) -> np.ndarray:
        return self.cached("uv3", lambda: np.hstack([self.uv, np.zeros((len(self.uv), 1))]))

    def locate(self, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Face and barycentric coordinates of UV points (clamped to the domain).

        Parameters
        ----------
        uv : (k, 2) float

        Returns
        -------
        face : (k,) int
        bary : (k, 3) float
        dist : (k,) float
            UV distance to the domain (0 inside).
        """
        # libigl's AABB crashed on 2D vertices: pad UV to 3D with z = 0.
        q = np.hstack([np.asarray(uv, np.float64).reshape(-1, 2), np.zeros((len(uv), 1))])
        d2, face, closest = self._tree("uv", self._uv3).squared_distance(self._uv3, self.faces, q)
        bary = barycentric(closest[:, :2], self.uv[self.faces[face]])
        return face, bary, np.sqrt(d2)

    def interpolate(self, values: np.ndarray, face: np.ndarray, bary: np.ndarray) -> np.ndarray:
        """Interpolate per-vertex ``values`` (n, d) at (face, bary). (k, d)."""
        return np.einsum("kj,kjd->kd", bary, values[self.faces[face]])

    def point(self, uv: np.ndarray) -> np.ndarray:
        """S(u, v): the 3D surface point of each UV point. (k, 3)."""
        face, bary, _ = self.locate(uv)
        return self.interpolate(self.vertices, face, bary)

    def normal(self, uv: np.ndarray) -> np.ndarray:
        """Unit surface normal (towards the viewer) at each UV point, interpolated. (k, 3)."""
        face, bary, _ = self.locate(uv)
        n = self.interpolate(self.vertex_normals, face, bary)
        return n / np.linalg.norm(n, axis=1, keepdims=True)

    def jacobian(self, uv: np.ndarray) -> np.ndarray:
        """dS/d(u, v) at each UV point. (k, 3, 2), metres per UV unit."""
        face, _, _ = self.locate(uv)
        return self.face_jacobians[face]

    def scale(self, uv: np.ndarray) -> np.ndarray:
        """Local linear scale det(J^T J)^(1/4): metres of surface per UV unit (the geometric mean
        of the two stretches) at each point. (k,)."""
        j = self.jacobian(uv)
        return np.abs(np.linalg.det(np.swapaxes(j, 1, 2) @ j)) ** 0.25

    def inverse(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(u, v) of the surface point nearest to each 3D point.

        Returns
        -------
        uv : (k, 2) float
        face : (k,) int
            Face of the nearest point (check ``virtual[face]`` for hole fillings).
        dist : (k,) float
            Distance (metres) from the point to the surface.
        """
        p = np.asarray(points, np.float64).reshape(-1, 3)
        d2, face, closest = self._tree("xyz", self.vertices).squared_distance(
            self.vertices, self.faces, p)
        bary = barycentric_3d(closest, self.vertices[self.faces[face]])
        return self.interpolate(self.uv, face, bary), face, np.sqrt(d2)

    # ---- persistence
    def arrays(self) -> dict[str, np.ndarray]:
        """The map as named arrays (for ``np.savez``; :meth:`load` reads them back)."""
        meta = [self.shape, self.weights, str(self.n_flipped), str(self.cotangent_flips)]
        return dict(vertices=self.vertices, faces=self.faces, uv=self.uv, virtual=self.virtual,
                    boundary=self.boundary, meta=np.array(meta))

    def save(self, path: str | Path) -> None:
        np.savez(path, **self.arrays())

    @classmethod
    def load(cls, path: str | Path) -> "UVMap":
        z = np.load(path)
        shape, weights, n_flipped, cot = (str(x) for x in z["meta"])
        return cls(z["vertices"], z["faces"], z["uv"], z["virtual"], z["boundary"], shape,
                   weights, int(n_flipped), int(cot))


def barycentric(p: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Barycentric coordinates of 2D points ``p`` (k, 2) in triangles ``tri`` (k, 3, 2)."""
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    v0, v1, v2 = b - a, c - a, p - a
    den = v0[:, 0] * v1[:, 1] - v1[:, 0] * v0[:, 1]
    l1 = (v2[:, 0] * v1[:, 1] - v1[:, 0] * v2[:, 1]) / den
    l2 = (v0[:, 0] * v2[:, 1] - v2[:, 0] * v0[:, 1]) / den
    return np.stack([1 - l1 - l2, l1, l2], axis=1)


def barycentric_3d(p: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Barycentric coordinates of 3D points ``p`` (k, 3) (on or near) triangles (k, 3, 3)."""
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    v0, v1, v2 = b - a, c - a, p - a
    d00, d01, d11 = (v0 * v0).sum(1), (v0 * v1).sum(1), (v1 * v1).sum(1)
    d20, d21 = (v2 * v0).sum(1), (v2 * v1).sum(1)
    den = d00 * d11 - d01 * d01
    l1 = (d11 * d20 - d01 * d21) / den
    l2 = (d00 * d21 - d01 * d20) / den
    return np.stack([1 - l1 - l2, l1, l2], axis=1)


def boundary_uv(points: np.ndarray, shape: str, snap_corners: bool = False) -> np.ndarray:
    """UV positions of the boundary loop ``points`` (K, 3) (already starting at the start
    vertex): Eq. 2 (square) or Eq. 3 (disk), or the corner-snapped square."""
    if shape == "disk":
        return disk_boundary(chordal_parameter(points))
    if snap_corners:
        sharp = np.sort(np.argsort(-turning_angles(points), kind="stable")[:4])
        return snapped_square_boundary(points, sharp - sharp[0])
    return square_boundary(chordal_parameter(points))


def harmonic_map(disk: Disk, shape: str = "square", weights: str = "cotangent",
                 snap_corners: bool = False, view_dir=(0.0, 0.0, 1.0)) -> UVMap:
    """Map the disk to the square or the unit disk with a fixed boundary.

    Parameters
    ----------
    disk : Disk
        The region of interest, holes filled.
    shape : {"square", "disk"}
    weights : {"cotangent", "uniform"}
        Weights to try first; a map with flipped triangles falls back to ``uniform``.
    snap_corners : bool
        Square only: put the four sharpest boundary corners on the UV corners (for rectangular
        regions; off by default, as in the paper).
    """
    if shape not in BOUNDARY_SHAPES:
        raise ValueError(f"unknown boundary shape '{shape}'; use one of {BOUNDARY_SHAPES}")
    V, F = disk.vertices, disk.faces
    loop = disk.boundary
    pts = V[loop]
    if snap_corners and shape == "square":
        sharp = np.argsort(-turning_angles(pts), kind="stable")[:4]
        start = int(sharp[np.argmax(_direction_score(pts[sharp], pts, view_dir, shape))])
    else:
        start = start_vertex(pts, view_dir, shape)
    loop = np.roll(loop, -start)

    def solve(loop: np.ndarray, w: str) -> np.ndarray:
        bc = boundary_uv(V[loop], shape, snap_corners)
        return solve_dirichlet(laplacian(V, F, w), loop, bc)

    uv = solve(loop, weights)
    if signed_areas(uv, F).sum() < 0:  # loop ran clockwise in UV: reverse it, same start
        loop = np.concatenate([loop[:1], loop[1:][::-1]])
        uv = solve(loop, weights)
    flips = int((signed_areas(uv, F) <= 0).sum())
    used, cot_flips = weights, flips if weights == "cotangent" else 0
    if flips and weights == "cotangent":
        log.info("cotangent map has %d flipped triangles: falling back to uniform weights", flips)
        uv, used = solve(loop, "uniform"), "uniform"
        flips = int((signed_areas(uv, F) <= 0).sum())
    if flips:
        log.warning("the UV map still has %d flipped triangles", flips)
    return UVMap(V, F, uv, disk.virtual.copy(), loop, shape, used, flips, cot_flips)
