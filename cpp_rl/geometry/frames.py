"""The tool-frame convention: how the sponge is oriented on the surface at a UV point.

One place for it; the simulation (``cpp_rl.sim.wiping``), the contact backends, the metrics and
the end-effector export (``cpp_rl.export``) all take their frames from here.

Convention
----------
- UV heading ``h``: radians in the UV plane, ``h = 0`` along ``+u``, ``h = pi/2`` along ``+v``
  (``atan2(dv, du)``). On the raster, row ``i`` follows ``v`` and column ``j`` follows ``u``
  (:mod:`cpp_rl.geometry.raster`), so heading 0 points along increasing column.
- Tool z: ``z_tool = -n``, the inward surface normal (into the surface, the pressing direction);
  ``n`` is the unit normal at ``S(u, v)`` towards the wiped side (``UVMap.normal``), or the
  seated normal of :func:`seated_normals` when a seating radius is given.
- Tool y: the direction of motion, the 3D image ``t = J (cos h, sin h)`` of the heading
  (``J = dS/d(u, v)``) projected onto the tangent plane (``t - (t.n) n``) and normalised.
- Tool x: ``x_tool = y_tool x z_tool`` (right-handed), the sponge's long edge, perpendicular to
  the motion.
- ``T = [x_tool y_tool z_tool]``: columns are the tool axes in world coordinates, a proper
  rotation.

Units: metres (positions, radii), radians (headings). On a flat plate seen from above (normal
``+z``, ``uv ~ xy``) the frame is ``x_tool = (-sin h, cos h, 0)``, ``y_tool = (cos h, sin h, 0)``,
``z_tool = (0, 0, -1)``.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from cpp_rl.errors import CppRLError
from cpp_rl.geometry.uv import UVMap


def check_uv(uv: np.ndarray) -> np.ndarray:
    """``uv`` as a float64 (N, 2) array with N > 0 and finite entries; CppRLError otherwise."""
    uv = np.asarray(uv, np.float64)
    if uv.ndim != 2 or uv.shape[1] != 2 or len(uv) == 0:
        raise CppRLError(f"uv has shape {uv.shape}; pass a non-empty (N, 2) array of UV points")
    if not np.isfinite(uv).all():
        raise CppRLError("uv contains NaN or inf; remove the non-finite points from the path")
    return uv


def check_heading(heading: np.ndarray, n: int) -> np.ndarray:
    """``heading`` as a finite float64 (n,) array of radians; CppRLError otherwise."""
    heading = np.asarray(heading, np.float64)
    if heading.shape != (n,):
        raise CppRLError(f"heading has shape {heading.shape} but uv has {n} points; "
                         f"pass one heading (radians) per UV point")
    if not np.isfinite(heading).all():
        raise CppRLError("heading contains NaN or inf; pass finite headings in radians")
    return heading


def seated_normals(uvmap: UVMap, uv: np.ndarray, radius: float) -> np.ndarray:
    """The surface normal a compliant wrist seats the sponge on: the area-weighted mean normal
    of the ROI faces whose centroid lies within ``radius`` of S(u, v).

    Parameters
    ----------
    uvmap : UVMap
    uv : (N, 2) float
    radius : float
        Metres; 0 (or less) gives the point normal ``uvmap.normal(uv)`` (the paper's pose).

    Returns
    -------
    normals : (N, 3) float
        Unit normals towards the wiped side. Faces that fill holes (``uvmap.virtual``) are left
        out; where fewer than 3 real faces are that close, the point normal.
    """
    uv = check_uv(uv)
    out = uvmap.normal(uv)
    if not radius > 0:
        return out

    def build() -> tuple[cKDTree, np.ndarray]:
        tri = uvmap.vertices[uvmap.faces[~np.asarray(uvmap.virtual, bool)]]
        # Face normal times area (winding towards the viewer, like uvmap.normal).
        weighted = 0.5 * np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        return cKDTree(tri.mean(axis=1)), weighted

    tree, weighted = uvmap.cached("seat", build)
    for k, idx in enumerate(tree.query_ball_point(uvmap.point(uv), float(radius))):
        if len(idx) >= 3:
            n = weighted[idx].sum(axis=0)
            if (norm := np.linalg.norm(n)) > 1e-12:
                out[k] = n / norm
    return out


def tool_frames(uvmap: UVMap, uv: np.ndarray, heading: np.ndarray,
                normal_radius: float = 0.0) -> np.ndarray:
    """Tool rotation matrices ``T = [x_tool y_tool z_tool]`` (see the module convention).

    Parameters
    ----------
    uvmap : UVMap
    uv : (N, 2) float
    heading : (N,) float
        UV heading, radians (0 = +u, pi/2 = +v).
    normal_radius : float
        Metres. 0: the tool z is minus the point normal at S(u, v) (the paper's pose). > 0: minus
        the :func:`seated_normals` within that radius (the simulation's compliant wrist,
        ``contact.normal_radius``), with y the point-normal heading direction projected onto
        the seated plane (the point-normal frame where the heading is along the seated normal).

    Returns
    -------
    T : (N, 3, 3) float
        Proper rotations; columns are the tool axes in world coordinates.
    """
    uv = check_uv(uv)
    heading = check_heading(heading, len(uv))
    n = uvmap.normal(uv)
    t = np.einsum("kij,kj->ki", uvmap.jacobian(uv),
                  np.stack([np.cos(heading), np.sin(heading)], axis=1))
    t -= np.sum(t * n, axis=1, keepdims=True) * n
    norm = np.linalg.norm(t, axis=1)
    if (bad := norm < 1e-12).any():
        raise CppRLError(f"the heading has no tangent direction at UV {uv[bad][0].tolist()}; "
                         f"check the UV map (degenerate face) or the path")
    y = t / norm[:, None]
    if normal_radius > 0:
        m = seated_normals(uvmap, uv, normal_radius)
        y_seat = y - np.sum(y * m, axis=1, keepdims=True) * m
        ok = np.linalg.norm(y_seat, axis=1) > 1e-9
        n = np.where(ok[:, None], m, n)
        y = np.where(ok[:, None], y_seat / np.maximum(np.linalg.norm(y_seat, axis=1), 1e-300)[
            :, None], y)
    z = -n
    x = np.cross(y, z)
    return np.stack([x, y, z], axis=2)
