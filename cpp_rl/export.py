"""End-effector paths from UV paths (paper Sec. III-D, Eqs. 5-6) and their CSV export.

Conventions (fixed project-wide)
--------------------------------
- Tool frame ``T = [x_tool y_tool z_tool]``: :mod:`cpp_rl.geometry.frames` (tool z into the
  surface, tool y along the UV heading's 3D direction, tool x the sponge's long edge; UV heading
  0 = +u, pi/2 = +v).
- Euler angles: intrinsic X-Y-Z, ``T = Rx(alpha) Ry(beta) Rz(gamma)`` (scipy ``"XYZ"``): gamma
  turns about the tool's own z axis; the tool z axis depends on alpha, beta only. alpha and gamma
  are unwrapped along the path (``np.unwrap``), so consecutive values never jump by 2 pi.
  Quaternions are scalar-first ``(w, x, y, z)``, signs chosen continuous along the path.
- Control point: ``p = S(u, v) + T (0, 0, delta)``: the sponge contact point, ``delta`` metres into
  the surface (the press offset).
- Units: metres, radians, seconds.

On a flat plate seen from above (normal +z, uv ~ xy) ``gamma = -pi/2 - h`` (mod 2 pi): a
counter-clockwise turn in UV is a rotation about world +z, i.e. about the tool's -z.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from cpp_rl.errors import CppRLError
from cpp_rl.geometry.frames import check_heading, check_uv, tool_frames
from cpp_rl.geometry.uv import UVMap

CSV_COLUMNS = ("x", "y", "z", "alpha", "beta", "gamma", "u", "v", "qw", "qx", "qy", "qz")


def heading_from_path(uv: np.ndarray) -> np.ndarray:
    """UV heading of each point, towards the next point.

    Parameters
    ----------
    uv : (N, 2) float

    Returns
    -------
    heading : (N,) float
        Radians, ``atan2(dv, du)`` of ``uv[i+1] - uv[i]``; the last point repeats the previous
        heading, a zero-length step keeps the heading before it (the first nonzero one at the
        start), and a single point (or a path that never moves) gets 0.
    """
    uv = check_uv(uv)
    if len(uv) == 1:
        return np.zeros(1)
    d = np.diff(uv, axis=0)
    moving = np.hypot(d[:, 0], d[:, 1]) > 0
    if not moving.any():
        return np.zeros(len(uv))
    h = np.arctan2(d[:, 1], d[:, 0])
    idx = np.where(moving, np.arange(len(d)), -1)
    idx = np.maximum.accumulate(idx)                     # last moving step at or before i
    idx[idx < 0] = np.flatnonzero(moving)[0]             # leading still steps: first move
    h = h[idx]
    return np.append(h, h[-1])


def s_dgamma(gamma: np.ndarray) -> float:
    """``S_|dgamma| = sum_i |gamma_{i+1} - gamma_i|``, each difference wrapped to (-pi, pi].
    gamma (N,) radians; returns radians."""
    d = np.diff(np.asarray(gamma, np.float64))
    wrapped = np.pi - np.mod(np.pi - d, 2 * np.pi)       # (-pi, pi]
    return float(np.abs(wrapped).sum())


def path_length(points: np.ndarray) -> float:
    """Sum of Euclidean distances between consecutive points (N, d); metres for 3D points."""
    p = np.asarray(points, np.float64)
    return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum()) if len(p) > 1 else 0.0


@dataclass(frozen=True, eq=False)
class EndEffectorPath:
    """An end-effector path: one pose per UV point and velocities between them.

    Attributes
    ----------
    uv : (N, 2) float
    heading : (N,) float, radians in UV.
    contact : (N, 3) float, S(u, v), metres.
    position : (N, 3) float, control point ``S + T (0, 0, delta)``, metres.
    rotation : (N, 3, 3) float, tool frames T.
    euler : (N, 3) float, (alpha, beta, gamma) intrinsic XYZ, radians (alpha, gamma unwrapped).
    quat : (N, 4) float, (w, x, y, z).
    linear_velocity : (N-1, 3) float, Eq. 5, ``(p_{t+1} - p_t) / dt``, m/s.
    angular_velocity : (N-1, 3) float, Eq. 6 in the world frame, rotation vector of
        ``T_{t+1} T_t^T`` over dt, rad/s.
    dt : float, seconds per step.
    delta : float, press offset, metres.
    """

    uv: np.ndarray
    heading: np.ndarray
    contact: np.ndarray
    position: np.ndarray
    rotation: np.ndarray
    euler: np.ndarray
    quat: np.ndarray
    linear_velocity: np.ndarray
    angular_velocity: np.ndarray
    dt: float
    delta: float

    @property
    def path_length(self) -> float:
        """Length of the contact path, metres."""
        return path_length(self.contact)

    @property
    def s_dgamma(self) -> float:
        """Total turning of the sponge about its own axis, radians."""
        return s_dgamma(self.euler[:, 2])


def end_effector_path(uvmap: UVMap, uv: np.ndarray, heading: np.ndarray | None = None,
                      delta: float = 0.005, dt: float = 0.1, normal_radius: float = 0.0
                      ) -> EndEffectorPath:
    """Poses and velocities (Eqs. 5-6) of the end effector along a UV path.

    Parameters
    ----------
    uvmap : UVMap
    uv : (N, 2) float
    heading : (N,) float or None
        UV heading, radians; None: :func:`heading_from_path`.
    delta : float
        Press offset along the tool z axis (into the surface), metres.
    dt : float
        Time per step, seconds (> 0).
    normal_radius : float
        Metres; the tool orientation of :func:`~cpp_rl.geometry.frames.tool_frames` (0: the
        paper's point normal; pass ``contact.normal_radius`` for the poses the simulation of
        record presses with).
    """
    uv = check_uv(uv)
    heading = heading_from_path(uv) if heading is None else check_heading(heading, len(uv))
    if not (np.isfinite(dt) and dt > 0):
        raise CppRLError(f"dt = {dt} is not a positive time step; pass dt > 0 seconds")
    if not np.isfinite(delta):
        raise CppRLError(f"delta = {delta} is not finite; pass the press offset in metres")
    T = tool_frames(uvmap, uv, heading, normal_radius)
    contact = uvmap.point(uv)
    position = contact + delta * T[:, :, 2]
    rot = Rotation.from_matrix(T)
    euler = rot.as_euler("XYZ")
    euler[:, [0, 2]] = np.unwrap(euler[:, [0, 2]], axis=0)
    quat = rot.as_quat(scalar_first=True)
    same = np.where(np.sum(quat[1:] * quat[:-1], axis=1) < 0, -1.0, 1.0)
    quat *= np.concatenate([[1.0], np.cumprod(same)])[:, None]   # no sign jumps along the path
    rel = Rotation.from_matrix(T[1:] @ np.swapaxes(T[:-1], 1, 2)) if len(T) > 1 else None
    omega = rel.as_rotvec() / dt if rel is not None else np.zeros((0, 3))
    return EndEffectorPath(uv=uv, heading=heading, contact=contact, position=position,
                           rotation=T, euler=euler, quat=quat,
                           linear_velocity=np.diff(position, axis=0) / dt,
                           angular_velocity=omega, dt=float(dt), delta=float(delta))


def write_path_csv(path: str | os.PathLike, ee: EndEffectorPath) -> None:
    """Write ``x,y,z,alpha,beta,gamma,u,v,qw,qx,qy,qz`` (position = control point), one row per
    point, atomically (a temporary file next to ``path``, then ``os.replace``)."""
    from cpp_rl.io import write_csv

    write_csv(path, np.hstack([ee.position, ee.euler, ee.uv, ee.quat]), CSV_COLUMNS)


def read_path_csv(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Read a file written by :func:`write_path_csv`: column name -> (N,) float array."""
    from cpp_rl.io import read_csv

    return read_csv(path, CSV_COLUMNS, "write it with write_path_csv first (python -m "
                    "cpp_rl.plan writes it)")
