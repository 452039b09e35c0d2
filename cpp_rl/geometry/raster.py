"""The UV raster: the pixel grid on which coverage is tracked.

Pixel convention (one place for it): the domain ``[-1, 1]^2`` is split into ``R x R`` pixels;
**row i follows v, column j follows u**, pixel (i, j) has its centre at
``u = -1 + (j + 0.5) * 2 / R``, ``v = -1 + (i + 0.5) * 2 / R``. Row 0 is v = -1 (draw with
``origin="lower"``).

Per pixel the raster stores the surface point under the pixel centre (face, barycentric
coordinates, 3D position, normal, tangent frame), its 3D area (super-sampled), whether it lies in
the UV domain (``valid``) and whether it lies in a filled hole (``hole``, pre-covered).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cpp_rl.geometry.uv import UVMap, barycentric


def pixel_centers(resolution: int) -> np.ndarray:
    """UV coordinates of the pixel centres, (R, R, 2): ``[..., 0] = u`` (columns),
    ``[..., 1] = v`` (rows)."""
    c = -1.0 + (np.arange(resolution) + 0.5) * 2.0 / resolution
    u, v = np.meshgrid(c, c)
    return np.stack([u, v], axis=-1)


def uv_to_pixel(uv: np.ndarray, resolution: int) -> np.ndarray:
    """(row, column) integer pixel of UV points (k, 2), clipped to the grid. (k, 2) int."""
    ij = np.floor((np.asarray(uv)[..., ::-1] + 1.0) * 0.5 * resolution).astype(np.int64)
    return np.clip(ij, 0, resolution - 1)


def rasterize_faces(uv: np.ndarray, faces: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Face index and barycentric coordinates at the centres of an ``n x n`` grid over
    ``[-1, 1]^2`` (same convention as the raster). Vectorised bounding-box rasteriser.

    Returns
    -------
    face : (n, n) int, -1 outside every triangle
    bary : (n, n, 3) float
    """
    tri = uv[faces]  # (m, 3, 2)
    to_grid = lambda x: (x + 1.0) * 0.5 * n - 0.5  # noqa: E731  uv -> continuous sample index
    lo = np.clip(np.ceil(to_grid(tri.min(axis=1)) - 1e-9), 0, n - 1).astype(np.int64)
    hi = np.clip(np.floor(to_grid(tri.max(axis=1)) + 1e-9), 0, n - 1).astype(np.int64)
    w = np.maximum(hi[:, 0] - lo[:, 0] + 1, 0)
    h = np.maximum(hi[:, 1] - lo[:, 1] + 1, 0)
    count = w * h
    fid = np.repeat(np.arange(len(faces)), count)
    local = np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count)
    col = lo[fid, 0] + local % w[fid]
    row = lo[fid, 1] + local // w[fid]
    p = np.stack([-1.0 + (col + 0.5) * 2.0 / n, -1.0 + (row + 0.5) * 2.0 / n], axis=1)
    bary = barycentric(p, tri[fid])
    score = bary.min(axis=1)
    inside = score >= -1e-9
    fid, row, col, bary, score = fid[inside], row[inside], col[inside], bary[inside], score[inside]
    # A sample on a shared edge belongs to the face that contains it most deeply.
    order = np.lexsort((-score, row * n + col))
    key = (row * n + col)[order]
    first = np.concatenate([[True], key[1:] != key[:-1]])
    sel = order[first]
    face = np.full((n, n), -1, np.int64)
    out_bary = np.zeros((n, n, 3))
    face[row[sel], col[sel]] = fid[sel]
    out_bary[row[sel], col[sel]] = bary[sel]
    return face, out_bary


@dataclass
class UVRaster:
    """Per-pixel surface data of a :class:`~cpp_rl.geometry.uv.UVMap` at resolution R.

    Attributes
    ----------
    face : (R, R) int
        Face under the pixel centre (clamped into the domain), -1 for invalid pixels.
    bary : (R, R, 3) float
    position : (R, R, 3) float
        S(u, v) at the pixel centre, metres.
    normal : (R, R, 3) float
        Unit surface normal, towards the viewer.
    frame : (R, R, 3, 3) float
        Rows: tangent along +u, tangent along +v (orthogonalised), normal.
    area : (R, R) float
        3D area (m^2) of the real surface inside the pixel (super-sampled; holes weigh 0).
    valid : (R, R) bool
        The pixel overlaps the UV domain.
    hole : (R, R) bool
        Most of the pixel lies in a filled hole: pre-covered.
    roi_area : float
        Area of the region of interest (real faces), m^2.
    """

    face: np.ndarray
    bary: np.ndarray
    position: np.ndarray
    normal: np.ndarray
    frame: np.ndarray
    area: np.ndarray
    valid: np.ndarray
    hole: np.ndarray
    roi_area: float

    @property
    def resolution(self) -> int:
        return int(self.face.shape[0])

    def coverage(self, mask: np.ndarray) -> float:
        """Covered fraction of the ROI area: area of the pixels in ``mask`` over the ROI area."""
        return float(self.area[np.asarray(mask, bool) & self.valid].sum() / self.roi_area)

    def initial_coverage(self) -> np.ndarray:
        """The coverage map at the start of an episode: holes pre-covered. (R, R) bool."""
        return self.hole.copy()

    @classmethod
    def build(cls, uvmap: UVMap, resolution: int = 128, supersample: int = 4) -> "UVRaster":
        """Rasterise ``uvmap`` at ``resolution`` with ``supersample``^2 area samples a pixel."""
        R, s = int(resolution), int(supersample)
        # Area: each sub-sample carries its UV cell's area times its face's 3D/UV area ratio
        # (hole faces weigh nothing); a face too small to catch any sub-sample gives its area to
        # the pixel under its UV centroid, so that no area is lost.
        sub_face, _ = rasterize_faces(uvmap.uv, uvmap.faces, R * s)
        inside = sub_face >= 0
        f_in = np.maximum(sub_face, 0)
        real_area = np.where(uvmap.virtual, 0.0, uvmap.area_3d)
        ratio = real_area / np.abs(uvmap.area_uv)
        hits = np.bincount(sub_face[inside], minlength=len(uvmap.faces))
        sub_area = np.where(inside, ratio[f_in] * (2.0 / (R * s)) ** 2, 0.0)
        sub_hole = inside & uvmap.virtual[f_in]
        blocks = lambda x: x.reshape(R, s, R, s).sum(axis=(1, 3))  # noqa: E731
        area = blocks(sub_area)
        missed = np.flatnonzero((hits == 0) & (real_area > 0))
        if len(missed):
            ij = uv_to_pixel(uvmap.uv[uvmap.faces[missed]].mean(axis=1), R)
            np.add.at(area, (ij[:, 0], ij[:, 1]), real_area[missed])
        n_in = blocks(inside.astype(np.int64))
        valid = n_in > 0
        hole = valid & (2 * blocks(sub_hole.astype(np.int64)) > n_in)
        # Surface data at the pixel centre, clamped into the domain for partial pixels.
        face, bary, _ = uvmap.locate(pixel_centers(R).reshape(-1, 2))
        position = uvmap.interpolate(uvmap.vertices, face, bary)
        normal = uvmap.interpolate(uvmap.vertex_normals, face, bary)
        normal /= np.linalg.norm(normal, axis=1, keepdims=True)
        t_u = uvmap.face_jacobians[face][:, :, 0]
        t_u = t_u - np.sum(t_u * normal, axis=1, keepdims=True) * normal
        t_u /= np.linalg.norm(t_u, axis=1, keepdims=True)
        t_v = np.cross(normal, t_u)
        frame = np.stack([t_u, t_v, normal], axis=1)
        face = np.where(valid.ravel(), face, -1)
        shape = (R, R)
        return cls(face.reshape(shape), bary.reshape(shape + (3,)), position.reshape(shape + (3,)),
                   normal.reshape(shape + (3,)), frame.reshape(shape + (3, 3)), area, valid, hole,
                   uvmap.roi_area)

    def arrays(self) -> dict[str, np.ndarray]:
        """The raster as named arrays (for ``np.savez``; :meth:`load` reads them back)."""
        return {k: np.asarray(getattr(self, k)) for k in self.__dataclass_fields__}

    def save(self, path: str | Path) -> None:
        np.savez(path, **self.arrays())

    @classmethod
    def load(cls, path: str | Path) -> "UVRaster":
        z = np.load(path)
        return cls(**{k: (float(z[k]) if k == "roi_area" else z[k])
                      for k in cls.__dataclass_fields__})
