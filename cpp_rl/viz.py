"""Figures a person looks at instead of reading numbers."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # no display here or in CI

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from mpl_toolkits.mplot3d.art3d import Poly3DCollection  # noqa: E402

from cpp_rl.geometry.mesh import face_normals  # noqa: E402
from cpp_rl.geometry.objects import Geometry  # noqa: E402

MAX_DRAWN_FACES = 30_000


def _thin(idx: np.ndarray, limit: int) -> np.ndarray:
    """Every k-th index so that at most ``limit`` remain (drawing 90k polygons takes minutes)."""
    return idx[:: max(1, int(np.ceil(len(idx) / limit)))]


def plot_uv(geometry: Geometry, path: str | Path) -> None:
    """Save the object's 3D mesh with the ROI highlighted next to its UV map coloured by area
    distortion (log2 of the normalised 3D/UV area ratio), holes in black."""
    mesh, uvmap, info = geometry.mesh, geometry.uvmap, geometry.info
    fig = plt.figure(figsize=(13, 5.6))
    ax3 = fig.add_subplot(1, 2, 1, projection="3d")
    # The object in grey, the ROI disk (its own triangles: resampled ROIs differ from the
    # mesh's) in orange, hole fillings in black.
    other = _thin(np.flatnonzero(~geometry.roi_mask), MAX_DRAWN_FACES // 2)
    real = _thin(np.flatnonzero(~uvmap.virtual), MAX_DRAWN_FACES // 2)
    hole_faces = uvmap.faces[uvmap.virtual]
    light_dir = np.array([0.3, -0.4, 0.87])
    for tris, normals, rgb, alpha in (
            (mesh.vertices[mesh.faces[other]], mesh.face_normals[other], (0.75, 0.75, 0.78), 0.3),
            (uvmap.vertices[uvmap.faces[real]], face_normals(uvmap.vertices, uvmap.faces[real]),
             (0.95, 0.55, 0.15), 1.0)):
        shade = np.clip(0.35 + 0.65 * np.abs(normals @ light_dir), 0, 1)[:, None]
        ax3.add_collection3d(Poly3DCollection(tris, facecolors=np.hstack(
            [shade * np.array(rgb), np.full((len(tris), 1), alpha)]), linewidths=0))
    if len(hole_faces):
        ax3.add_collection3d(Poly3DCollection(uvmap.vertices[hole_faces], facecolors="k",
                                              alpha=0.6, linewidths=0))
    lo, hi = mesh.vertices.min(axis=0), mesh.vertices.max(axis=0)
    centre, half = (lo + hi) / 2, (hi - lo).max() / 2
    for setter, c in zip((ax3.set_xlim, ax3.set_ylim, ax3.set_zlim), centre):
        setter(c - half, c + half)
    ax3.set_box_aspect((1, 1, 1))
    ax3.view_init(elev=55, azim=-60)
    ax3.set_xlabel("x [m]")
    ax3.set_ylabel("y [m]")
    ax3.set_zlabel("z [m]")
    ax3.set_title(f"{geometry.name}: ROI (orange) {info['roi_area_m2'] * 1e4:.0f} cm$^2$, "
                  f"{info['n_holes']} hole(s)")

    ax = fig.add_subplot(1, 2, 2)
    real = ~uvmap.virtual
    ratio = np.zeros(len(uvmap.faces))
    ratio[real] = np.log2(uvmap.area_ratio())
    lim = max(1.0, float(np.percentile(np.abs(ratio[real]), 99)))
    tpc = ax.tripcolor(uvmap.uv[:, 0], uvmap.uv[:, 1], uvmap.faces[real], facecolors=ratio[real],
                       cmap="coolwarm", vmin=-lim, vmax=lim, shading="flat")
    if len(hole_faces):
        ax.tripcolor(uvmap.uv[:, 0], uvmap.uv[:, 1], hole_faces,
                     facecolors=np.zeros(len(hole_faces)), cmap="gray", vmin=0, vmax=1)
    loop = np.append(uvmap.boundary, uvmap.boundary[0])
    ax.plot(uvmap.uv[loop, 0], uvmap.uv[loop, 1], "k-", lw=0.8)
    ax.plot(*uvmap.uv[uvmap.boundary[0]], "ko", ms=5, label="start vertex (t = 0)")
    ax.set_aspect("equal")
    ax.set_xlim(-1.05, 1.05)
    ax.set_ylim(-1.05, 1.05)
    ax.set_xlabel("u")
    ax.set_ylabel("v")
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title(f"UV map ({uvmap.shape}, {uvmap.weights} weights, {uvmap.n_flipped} flipped); "
                 f"holes black")
    fig.colorbar(tpc, ax=ax, label="log$_2$ area ratio (3D / UV, normalised)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
