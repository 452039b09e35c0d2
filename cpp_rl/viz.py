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



def _frame_mesh(ax, mesh, elev: float) -> None:
    """Equal-aspect 3D axes around ``mesh``, seen from ``elev`` degrees, labelled in metres."""
    lo, hi = mesh.vertices.min(axis=0), mesh.vertices.max(axis=0)
    centre, half = (lo + hi) / 2, (hi - lo).max() / 2
    for setter, c in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), centre):
        setter(c - half, c + half)
    ax.set_box_aspect((1, 1, 1))
    ax.view_init(elev=elev, azim=-60)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")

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
    _frame_mesh(ax3, mesh, 55)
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


def _draw_object(ax, geometry: Geometry, roi: bool = True) -> None:
    """The object's mesh in light grey (the ROI a little darker) on a 3D axis, equal aspect."""
    mesh, uvmap = geometry.mesh, geometry.uvmap
    light_dir = np.array([0.3, -0.4, 0.87])
    other = _thin(np.flatnonzero(~geometry.roi_mask), MAX_DRAWN_FACES // 3)
    real = _thin(np.flatnonzero(~uvmap.virtual), MAX_DRAWN_FACES * 2 // 3)
    layers = [(mesh.vertices[mesh.faces[other]], mesh.face_normals[other], 0.85, 0.25)]
    if roi:
        layers.append((uvmap.vertices[uvmap.faces[real]],
                       face_normals(uvmap.vertices, uvmap.faces[real]), 0.72, 0.55))
    for tris, normals, grey, alpha in layers:
        shade = np.clip(0.45 + 0.55 * np.abs(normals @ light_dir), 0, 1)[:, None] * grey
        ax.add_collection3d(Poly3DCollection(tris, facecolors=np.hstack(
            [np.repeat(shade, 3, axis=1), np.full((len(tris), 1), alpha)]), linewidths=0))
    _frame_mesh(ax, mesh, 60)


def draw_path_3d(ax, geometry: Geometry, points: np.ndarray, normal_lift: float = 0.002,
                 colorbar: bool = True):
    """Draw the object and a path on a 3D axis (the paper's Fig. 4), coloured by time.

    points : (T, 3) float, contact points S(u, v) (metres); drawn ``normal_lift`` above the
    surface along +z so the mesh does not hide them. Returns the line collection.
    """
    from mpl_toolkits.mplot3d.art3d import Line3DCollection

    ax.computed_zorder = False  # draw in zorder: the path over the mesh, not depth-sorted
    _draw_object(ax, geometry)
    p = np.asarray(points, np.float64) + np.array([0.0, 0.0, normal_lift])
    if len(p) > 1:
        seg = np.stack([p[:-1], p[1:]], axis=1)
        lc = Line3DCollection(seg, cmap="plasma", linewidths=1.8, zorder=10)
        lc.set_array(np.arange(len(seg)))
        ax.add_collection3d(lc)
        ax.scatter(*p[0], color="lime", edgecolor="k", s=30, depthshade=False, label="start",
                   zorder=11)
        ax.scatter(*p[-1], color="red", edgecolor="k", s=30, depthshade=False, label="end",
                   zorder=11)
        if colorbar:
            ax.figure.colorbar(lc, ax=ax, shrink=0.6, pad=0.08, label="step")
        return lc
    return None


def plot_path(geometry: Geometry, points: np.ndarray, path: str | Path, title: str = "") -> None:
    """Save the path drawn on the 3D object (mesh light grey, ROI darker, path coloured by
    step; start green, end red). points : (T, 3) float, metres."""
    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(1, 1, 1, projection="3d")
    draw_path_3d(ax, geometry, points)
    ax.legend(loc="upper left", fontsize=8)
    ax.set_title(title or geometry.name)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def draw_coverage(ax, geometry: Geometry, coverage: np.ndarray,
                  poses: np.ndarray | None = None) -> None:
    """UV coverage map on a 2D axis (origin lower: row = v, column = u): covered valid pixels
    green, uncovered red, holes black, outside the domain white; the UV path on top."""
    r = geometry.raster
    cov = np.asarray(coverage, bool)
    img = np.ones(r.valid.shape + (3,))
    img[r.valid & cov] = (0.30, 0.70, 0.35)
    img[r.valid & ~cov] = (0.90, 0.30, 0.25)
    img[r.hole] = (0.0, 0.0, 0.0)
    ax.imshow(img, origin="lower", extent=(-1, 1, -1, 1), interpolation="nearest")
    if poses is not None and len(poses):
        p = np.asarray(poses)
        ax.plot(p[:, 0], p[:, 1], "-", color="navy", lw=0.8, alpha=0.8)
        ax.plot(*p[0, :2], "o", color="lime", mec="k", ms=5)
        ax.plot(*p[-1, :2], "o", color="red", mec="k", ms=5)
    ax.set_aspect("equal")
    ax.set_xlim(-1.02, 1.02)
    ax.set_ylim(-1.02, 1.02)
    ax.set_xlabel("u")
    ax.set_ylabel("v")


def plot_coverage(geometry: Geometry, coverage: np.ndarray, path: str | Path,
                  poses: np.ndarray | None = None, title: str = "") -> None:
    """Save the UV coverage map (see :func:`draw_coverage`). coverage : (R, R) bool."""
    fig, ax = plt.subplots(figsize=(6, 6))
    draw_coverage(ax, geometry, coverage, poses)
    ax.set_title(title or f"{geometry.name}: covered green, missed red, holes black")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_paths_grid(panels: list[tuple[Geometry, np.ndarray, str]], path: str | Path) -> None:
    """Save one figure with a 3D path panel per ``(geometry, points (T, 3), title)``, side by
    side (the paper's Fig. 4 layout: one object, one panel per method)."""
    n = max(1, len(panels))
    fig = plt.figure(figsize=(4.6 * n, 4.8))
    for i, (geometry, points, title) in enumerate(panels):
        ax = fig.add_subplot(1, n, i + 1, projection="3d")
        draw_path_3d(ax, geometry, points, colorbar=False)
        ax.set_title(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
