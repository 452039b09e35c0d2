"""The paper's path metrics (Sec. IV-B, Tables I-II) and a few more, for any evaluated path.

- total path length: the sum of Euclidean distances between consecutive 3D path points (the
  contact points S(u, v)), metres (:func:`cpp_rl.export.path_length`);
- coverage area: the covered fraction of the region of interest's 3D area, area-weighted over the
  UV raster's pixels, hole fillings excluded (they weigh 0 and are pre-covered); the denominator
  is the raster's own quadrature of the ROI area (the sum of its valid pixels' areas, within
  0.3 % of the mesh's ROI area), so a fully covered raster is exactly 100 %;
- S_|dgamma| = sum_i |gamma_{i+1} - gamma_i|: the summed change of the tool's yaw gamma, the
  third intrinsic XYZ Euler angle of the tool frame (:mod:`cpp_rl.geometry.frames`, Euler
  angles as :mod:`cpp_rl.export` writes them), radians;
- path length to reach 90 % and 95 % coverage (None when never reached);
- coverage efficiency = covered area / (path length x swept width): 1 for a sponge that never
  wipes a point twice and never hangs over the border; the swept width is the sponge's long edge
  (it lies across the motion).
"""

from __future__ import annotations

from typing import Any, Optional, Sequence

import numpy as np

from cpp_rl.errors import CppRLError
from cpp_rl.export import end_effector_path, path_length, s_dgamma
from cpp_rl.geometry.raster import UVRaster
from cpp_rl.geometry.uv import UVMap

__all__ = ["path_length", "s_dgamma", "coverage_ratio", "cumulative_length", "length_to",
           "coverage_efficiency", "yaw", "path_metrics"]


def coverage_ratio(covered: np.ndarray, raster: UVRaster) -> float:
    """Covered fraction of the ROI area.

    Parameters
    ----------
    covered : (R, R) bool
        Covered pixels (row = v, column = u); hole pixels may be set (they weigh 0).
    raster : UVRaster

    Returns
    -------
    float in [0, 1]: the 3D area of the covered valid pixels over that of all valid pixels
    (:attr:`UVRaster.roi_area` up to the raster's quadrature error, at most ~0.3 %).
    """
    covered = np.asarray(covered, bool)
    if covered.shape != raster.valid.shape:
        raise CppRLError(f"coverage map has shape {covered.shape} but the raster is "
                         f"{raster.valid.shape}; pass a map at the raster's resolution")
    area = raster.area * raster.valid
    return float(area[covered].sum() / area.sum())


def cumulative_length(points: np.ndarray) -> np.ndarray:
    """Path length travelled up to each point.

    points : (N, 3) float, metres. Returns (N,) float, starting at 0.
    """
    p = np.asarray(points, np.float64)
    if len(p) == 0:
        return np.zeros(0)
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])


def length_to(points: np.ndarray, ratio: np.ndarray, target: float) -> Optional[float]:
    """Path length travelled when the coverage first reaches ``target``.

    Parameters
    ----------
    points : (N, 3) float
        Path points, metres.
    ratio : (N,) float
        Coverage after each point's press.
    target : float
        Coverage fraction, e.g. 0.9.

    Returns
    -------
    float (metres), or None when the coverage never reaches ``target``.
    """
    ratio = np.asarray(ratio, np.float64)
    if len(ratio) != len(points):
        raise CppRLError(f"{len(points)} points but {len(ratio)} coverage values; pass one "
                         f"coverage ratio per path point")
    hit = np.flatnonzero(ratio >= target - 1e-12)
    return float(cumulative_length(points)[hit[0]]) if len(hit) else None


def coverage_efficiency(covered_area: float, length: float, swept_width: float
                        ) -> Optional[float]:
    """Covered area (m^2) / (path length (m) x swept width (m)); None for a path of length 0."""
    if length <= 0 or swept_width <= 0:
        return None
    return float(covered_area / (length * swept_width))


def yaw(uvmap: UVMap, poses: np.ndarray, normal_radius: float = 0.0) -> np.ndarray:
    """The tool's yaw gamma (intrinsic XYZ Euler, about its own z; unwrapped) at each pose.

    poses : (N, 3) float, ``(u, v, heading)``; normal_radius : the tool z is the mean surface
    normal within this radius (``contact.normal_radius``, as the simulation seats the tool; 0:
    the point normal). Returns (N,) float, radians.
    """
    poses = np.asarray(poses, np.float64)
    return end_effector_path(uvmap, poses[:, :2], poses[:, 2],
                             normal_radius=normal_radius).euler[:, 2]


def path_metrics(points: np.ndarray, gamma: np.ndarray, ratio: np.ndarray, roi_area: float,
                 swept_width: float, targets: Sequence[float] = (0.9, 0.95)) -> dict[str, Any]:
    """All metrics of one path.

    Parameters
    ----------
    points : (N, 3) float
        Contact points S(u, v) along the path, metres.
    gamma : (N,) float
        Tool yaw at each point, radians.
    ratio : (N,) float
        Coverage after each point's press (the last one is the final coverage).
    roi_area : float
        ROI area, m^2.
    swept_width : float
        Width the sponge sweeps (its long edge), metres.
    targets : coverage fractions for ``length_to_<pct>_m``.

    Returns
    -------
    dict with ``path_length_m``, ``coverage`` (fraction), ``coverage_pct``, ``s_dgamma_rad``,
    ``n_steps`` (N - 1 moves), ``covered_area_m2``, ``roi_area_m2``, ``coverage_efficiency``
    and ``length_to_<pct>_m`` per target (None when not reached).
    """
    points = np.asarray(points, np.float64)
    if points.ndim != 2 or points.shape[1] != 3 or len(points) == 0:
        raise CppRLError(f"points has shape {points.shape}; pass a non-empty (N, 3) path")
    if len(gamma) != len(points):
        raise CppRLError(f"{len(points)} points but {len(gamma)} yaw angles; pass one each")
    length = path_length(points)
    cov = float(ratio[-1])
    out: dict[str, Any] = {
        "path_length_m": length,
        "coverage": cov,
        "coverage_pct": 100.0 * cov,
        "s_dgamma_rad": s_dgamma(gamma),
        "n_steps": int(len(points) - 1),
        "covered_area_m2": cov * roi_area,
        "roi_area_m2": float(roi_area),
        "coverage_efficiency": coverage_efficiency(cov * roi_area, length, swept_width),
    }
    for t in targets:
        out[f"length_to_{round(100 * t)}_m"] = length_to(points, ratio, t)
    return out
