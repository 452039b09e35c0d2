"""Procedural target surfaces built in code: bowl, plates, saddle, wavy patch, car door, window, back.

Every generator returns ``(V, F)``: ``V`` (n, 3) float64 vertex positions in metres and ``F``
(m, 3) int64 triangle indices. All surfaces share one convention:

* +Z is up and the wiping side faces +Z: faces are wound counter-clockwise seen from above, so
  every face normal has a positive z component (for the bowl: into the bowl's opening).
* The surface is a height field z(x, y) whose face normals stay within 70 degrees of +Z.
* A single connected, manifold, open surface: a topological disk, except ``car_door`` (a disk
  with one hole, the window). The lowest vertex is at z = 0; planar extents are centred on the
  origin (the bowl and disk on their axis).
* Well shaped triangles with edges of about ``resolution`` metres; deterministic.

Use :func:`build_procedural` to build a shape by name with validated parameters.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from cpp_rl.errors import ConfigError

MAX_SLOPE_DEG = 70.0
"""Largest angle (degrees) allowed between a face normal and +Z."""

BOWL_PROFILES = ("spherical", "parabolic", "cosine")

# Car door layout as fractions of (length, height): the default window x range (front, rear) and
# y range (bottom = belt line, top), and the slant of the front edge (x shift at the top, as a
# fraction of length) starting at the belt line.
_DOOR_WINDOW_X = (0.10, 0.90)
_DOOR_WINDOW_Y = (0.52, 0.91)
_DOOR_SLANT = 0.25


# --------------------------------------------------------------------------- validation helpers
def _check(shape: str, **values: tuple[Any, float, float]) -> None:
    """Raise ConfigError unless every ``name=(value, lo, hi)`` is a finite number in (lo, hi]."""
    for name, (value, lo, hi) in values.items():
        number = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)
        if number and np.isfinite(value) and lo < value <= hi:
            continue
        valid = "" if lo == -np.inf else f" > {lo:g}" if hi == np.inf else f" in ({lo:g}, {hi:g}]"
        raise ConfigError(f"procedural shape {shape!r}: parameter {name}={value!r} is invalid; "
                          f"use a finite number{valid}")


def _finish(shape: str, V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Shift the lowest vertex to z = 0, enforce the slope bound and the output dtypes."""
    V = np.ascontiguousarray(V, dtype=np.float64)
    F = np.ascontiguousarray(F, dtype=np.int64)
    V[:, 2] -= V[:, 2].min()
    n = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    worst = np.degrees(np.arccos(np.min(n[:, 2] / np.linalg.norm(n, axis=1))))
    if worst >= MAX_SLOPE_DEG:
        raise ConfigError(f"procedural shape {shape!r}: the parameters make a face {worst:.1f} deg steep "
                          f"(limit {MAX_SLOPE_DEG:g} deg); use a smaller height/curvature parameter")
    return V, F


# --------------------------------------------------------------------------- mesh builders
def _grid(X: np.ndarray, Y: np.ndarray, Z: np.ndarray,
          keep: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Triangulate a structured (rows, cols) grid of points, each cell along its shorter diagonal.

    ``X, Y, Z`` are (ny+1, nx+1) arrays, x growing with the column and y with the row (so the
    triangles are counter-clockwise from above); ``keep`` is an optional (ny, nx) mask of cells to
    mesh. Vertices no kept cell uses are dropped.
    """
    P = np.stack([X, Y, Z], axis=-1).reshape(-1, 3)
    idx = np.arange(X.size).reshape(X.shape)
    a, b, c, d = idx[:-1, :-1], idx[:-1, 1:], idx[1:, 1:], idx[1:, :-1]  # corners 00, 10, 11, 01
    ac = np.linalg.norm(P[c] - P[a], axis=-1)
    bd = np.linalg.norm(P[d] - P[b], axis=-1)
    along_ac = (ac <= bd * (1 + 1e-9))[..., None]  # ties (flat squares) split consistently
    t1 = np.where(along_ac, np.stack([a, b, c], -1), np.stack([a, b, d], -1))
    t2 = np.where(along_ac, np.stack([a, c, d], -1), np.stack([b, c, d], -1))
    if keep is not None:
        t1, t2 = t1[keep], t2[keep]
    F = np.concatenate([t1.reshape(-1, 3), t2.reshape(-1, 3)])
    used, F = np.unique(F, return_inverse=True)
    return P[used], F.reshape(-1, 3)


def _breaks(knots: list[float], step: float) -> np.ndarray:
    """Grid coordinates spaced about ``step`` apart with every knot on a grid line."""
    parts = [np.linspace(a, b, max(1, round((b - a) / step)) + 1)[1:] for a, b in zip(knots[:-1], knots[1:])]
    return np.concatenate([[knots[0]], *parts])


def _zip_rings(i0: int, n1: int, j0: int, n2: int) -> np.ndarray:
    """Triangulate the band between two concentric rings (vertex 0 of both at angle 0).

    Hand-written (no library stitches rings): walk both rings in angular order of their edge
    midpoints; each inner edge gets its current outer vertex and vice versa.
    """
    inner = np.r_[np.ones(n1, bool), np.zeros(n2, bool)]
    inner = inner[np.argsort(np.r_[(np.arange(n1) + 0.5) / n1, (np.arange(n2) + 0.5) / n2], kind="stable")]
    i = np.cumsum(inner) - inner  # inner vertex reached before each event
    j = np.cumsum(~inner) - ~inner
    a, b = i0 + i % n1, j0 + j % n2
    third = np.where(inner, i0 + (i + 1) % n1, j0 + (j + 1) % n2)
    return np.c_[a, b, third]  # (inner i, outer j, next inner or next outer): counter-clockwise


def _revolve(rho: np.ndarray, z: np.ndarray, ds: float) -> tuple[np.ndarray, np.ndarray]:
    """Concentric-ring disk: a centre vertex (``rho[0] == 0``) and rings at radii ``rho[1:]``.

    Ring k has about ``6 rho_k / ds`` equally spaced vertices, so with rings ``ds`` apart along
    the surface the triangles stay close to equilateral.
    """
    counts = np.r_[1, np.maximum(6, np.rint(6 * rho[1:] / ds)).astype(np.int64)]
    starts = np.r_[0, np.cumsum(counts)]
    ring = np.repeat(np.arange(len(counts)), counts)
    theta = 2 * np.pi * (np.arange(starts[-1]) - starts[ring]) / counts[ring]
    V = np.c_[rho[ring] * np.cos(theta), rho[ring] * np.sin(theta), z[ring]]
    j = np.arange(counts[1])
    faces = [np.c_[np.zeros_like(j), 1 + j, 1 + (j + 1) % counts[1]]]
    faces += [_zip_rings(starts[k], counts[k], starts[k + 1], counts[k + 1]) for k in range(1, len(counts) - 1)]
    return V, np.concatenate(faces)


# --------------------------------------------------------------------------- shapes
def _spherical(r: np.ndarray, radius: float, depth: float) -> np.ndarray:
    sphere = (radius**2 + depth**2) / (2 * depth)  # radius of the sphere through rim and bottom
    return sphere - np.sqrt(np.maximum(sphere**2 - r**2, 0.0))


_PROFILE_FUNCS: dict[str, Callable[[np.ndarray, float, float], np.ndarray]] = {
    "spherical": _spherical,
    "parabolic": lambda r, radius, depth: depth * (r / radius) ** 2,
    "cosine": lambda r, radius, depth: depth * (1 - np.cos(np.pi * r / (2 * radius))),
}
# Largest depth/radius keeping the rim slope (the steepest point) below MAX_SLOPE_DEG.
_TAN = np.tan(np.radians(MAX_SLOPE_DEG))
_MAX_DEPTH_RATIO = {"spherical": np.tan(np.radians(MAX_SLOPE_DEG / 2)), "parabolic": _TAN / 2, "cosine": 2 * _TAN / np.pi}


def bowl(radius: float = 0.09, depth: float = 0.06, profile: str = "spherical",
         resolution: float = 0.005) -> tuple[np.ndarray, np.ndarray]:
    """Inside of a bowl: the surface of revolution z = f(r), r in [0, radius], bottom at z = 0.

    Parameters
    ----------
    radius : float, metres
      Rim radius.
    depth : float, metres
      Rim height above the bottom.
    profile : str
      ``"spherical"`` (a spherical cap), ``"parabolic"`` (z = depth (r/radius)^2) or ``"cosine"``
      (z = depth (1 - cos(pi r / (2 radius)))). The rim slope must stay below 70 deg: that is
      depth/radius < tan(35 deg) ~ 0.70 for spherical, < 1.37 parabolic, < 1.75 cosine.
    resolution : float, metres
      Ring spacing along the surface (about the edge length).

    Returns
    -------
    V : (n, 3) float64, metres
      Centre vertex first, then rings of growing radius; the last ring is the rim (r = radius,
      z = depth).
    F : (m, 3) int64
      Faces with normals pointing into the bowl's opening.
    """
    _check("bowl", radius=(radius, 0, np.inf), depth=(depth, 0, np.inf))
    _check("bowl", resolution=(resolution, 0, radius / 2))
    if not isinstance(profile, str) or profile not in _PROFILE_FUNCS:
        raise ConfigError(f"procedural shape 'bowl': unknown profile {profile!r}; use one of {', '.join(BOWL_PROFILES)}")
    if depth >= _MAX_DEPTH_RATIO[profile] * radius:
        raise ConfigError(f"procedural shape 'bowl': depth={depth:g} makes a {profile} bowl of radius={radius:g} "
                          f"steeper than {MAX_SLOPE_DEG:g} deg at the rim; use depth < "
                          f"{_MAX_DEPTH_RATIO[profile]:.3f} * radius = {_MAX_DEPTH_RATIO[profile] * radius:.4g}")
    f = _PROFILE_FUNCS[profile]
    r = np.linspace(0.0, radius, 4097)
    z = f(r, radius, depth)
    s = np.r_[0.0, np.cumsum(np.hypot(np.diff(r), np.diff(z)))]  # arc length along the profile
    rings = max(2, round(s[-1] / resolution))
    rho = np.interp(np.linspace(0.0, s[-1], rings + 1), s, r)
    rho[-1] = radius
    return _finish("bowl", *_revolve(rho, f(rho, radius, depth), s[-1] / rings))


def disk_plate(radius: float = 0.10, resolution: float = 0.005) -> tuple[np.ndarray, np.ndarray]:
    """Flat disk on z = 0 centred at the origin, meshed with concentric rings (ring k: 6k vertices).

    Parameters
    ----------
    radius : float, metres
    resolution : float, metres
      Ring spacing (about the edge length).

    Returns
    -------
    V : (n, 3) float64, metres
      Centre vertex first; the last ring (equally spaced, on the circle) is the boundary.
    F : (m, 3) int64
    """
    _check("disk_plate", radius=(radius, 0, np.inf))
    _check("disk_plate", resolution=(resolution, 0, radius / 2))
    rings = max(2, round(radius / resolution))
    rho = np.linspace(0.0, radius, rings + 1)
    return _finish("disk_plate", *_revolve(rho, np.zeros_like(rho), radius / rings))


def plate(size: float = 0.20, resolution: float = 0.005) -> tuple[np.ndarray, np.ndarray]:
    """Flat square plate on z = 0 centred at the origin: a regular (n+1) x (n+1) vertex grid.

    Parameters
    ----------
    size : float, metres
      Side length; the corners are the vertices (+-size/2, +-size/2, 0).
    resolution : float, metres
      Target grid spacing; the spacing used is exactly size / n, n = round(size / resolution).

    Returns
    -------
    V : ((n+1)^2, 3) float64, metres
      Row-major grid: vertex ``j (n+1) + i`` is at x = -size/2 + i size/n, y = -size/2 + j size/n.
    F : (2 n^2, 3) int64
      Two triangles per square cell.
    """
    _check("plate", size=(size, 0, np.inf))
    _check("plate", resolution=(resolution, 0, size / 2))
    X, Y = _rect(size, size, resolution)
    return _finish("plate", *_grid(X, Y, np.zeros_like(X)))


def _rect(sx: float, sy: float, resolution: float) -> tuple[np.ndarray, np.ndarray]:
    """(ny+1, nx+1) grid coordinates of the rectangle [-sx/2, sx/2] x [-sy/2, sy/2], spacing ~resolution."""
    return np.meshgrid(*(np.linspace(-s / 2, s / 2, max(2, round(s / resolution)) + 1) for s in (sx, sy)))


def saddle(size: float = 0.25, curvature: float = 1.0, resolution: float = 0.005) -> tuple[np.ndarray, np.ndarray]:
    """Saddle z = curvature (x^2 - y^2) over a square patch centred at the origin, shifted to min z = 0.

    Parameters
    ----------
    size : float, metres
      Side length.
    curvature : float, 1/metres
      The height range is curvature size^2 / 2 (3.1 cm by default).
    resolution : float, metres
      Grid spacing.

    Returns
    -------
    V, F : (n, 3) float64 metres, (m, 3) int64
    """
    _check("saddle", size=(size, 0, np.inf), curvature=(curvature, -np.inf, np.inf))
    _check("saddle", resolution=(resolution, 0, size / 2))
    X, Y = _rect(size, size, resolution)
    return _finish("saddle", *_grid(X, Y, curvature * (X**2 - Y**2)))


def wavy(size: float = 0.25, amplitude: float = 0.01, wavelength: float = 0.15,
         resolution: float = 0.005) -> tuple[np.ndarray, np.ndarray]:
    """Egg-crate patch z = amplitude sin(2 pi x / wavelength) cos(2 pi y / wavelength), min z = 0.

    Parameters
    ----------
    size : float, metres
      Side of the square patch centred at the origin.
    amplitude : float, metres
    wavelength : float, metres
      Must be at least 4 resolution so that each wave is resolved.
    resolution : float, metres
      Grid spacing.

    Returns
    -------
    V, F : (n, 3) float64 metres, (m, 3) int64
    """
    _check("wavy", size=(size, 0, np.inf), amplitude=(amplitude, -np.inf, np.inf), wavelength=(wavelength, 0, np.inf))
    _check("wavy", resolution=(resolution, 0, min(size / 2, wavelength / 4)))
    X, Y = _rect(size, size, resolution)
    k = 2 * np.pi / wavelength
    return _finish("wavy", *_grid(X, Y, amplitude * np.sin(k * X) * np.cos(k * Y)))


def _door_window(length: float, height: float, resolution: float, front: float, rear: float,
                 bottom: float, top: float) -> tuple[tuple[float, float], tuple[float, float]]:
    """Check the window's fractions and return its (u0, u1), (y0, y1) in metres.

    The window and the panel on each of its four sides are at least ``resolution`` wide (one
    grid cell), and the rear edge lies behind ``2 * _DOOR_SLANT`` of the length, so that the
    slanted front part of the panel keeps at least half its width and cannot fold over.
    """
    cell_x, cell_y = resolution / length, resolution / height
    for name, value in (("window_front", front), ("window_rear", rear),
                        ("window_bottom", bottom), ("window_top", top)):
        _check("car_door", **{name: (value, -np.inf, np.inf)})
    keep = f"leaves at least resolution={resolution:g} m of window and of panel"
    ranges = {  # name: (value, lo, hi, what the bounds keep), bounds inclusive
        "window_front": (front, cell_x, rear - cell_x, f"{keep} in front of the window"),
        "window_rear": (rear, max(front + cell_x, 2 * _DOOR_SLANT), 1.0 - cell_x,
                        f"{keep} behind the window, and a rear edge at >= {2 * _DOOR_SLANT:g} of "
                        f"the length so that the slanted front cannot fold"),
        "window_bottom": (bottom, cell_y, top - cell_y, f"{keep} below the window"),
        "window_top": (top, bottom + cell_y, 1.0 - cell_y, f"{keep} above the window"),
    }
    for name, (value, lo, hi, what) in ranges.items():
        if not lo - 1e-12 <= value <= hi + 1e-12:
            raise ConfigError(f"procedural shape 'car_door': parameter {name}={value!r} is invalid; "
                              f"use a fraction of the door in [{lo:.4g}, {hi:.4g}] ({what})")
    return (front * length, rear * length), (bottom * height, top * height)


def _door_map(u: np.ndarray, y: np.ndarray, length: float, height: float, belt: float,
              rear: float) -> np.ndarray:
    """Shear the door's parameter rectangle [0, length] x [0, height] into the door outline (x).

    Above the belt line ``belt`` (the window's bottom, metres) the front part leans back
    linearly with y; the shear fades out towards the window's rear edge ``rear`` (metres),
    which stays vertical.
    """
    shift = _DOOR_SLANT * length * np.clip((y - belt) / (height - belt), 0.0, 1.0)
    return u + shift * np.clip(1.0 - u / rear, 0.0, 1.0)


def car_door_window(length: float = 1.0, height: float = 0.9, resolution: float = 0.015,
                    window_front: float = _DOOR_WINDOW_X[0], window_rear: float = _DOOR_WINDOW_X[1],
                    window_bottom: float = _DOOR_WINDOW_Y[0], window_top: float = _DOOR_WINDOW_Y[1]
                    ) -> np.ndarray:
    """Outline of the window opening of :func:`car_door` with the same parameters.

    Returns
    -------
    polygon : (4, 2) float64, metres
      Counter-clockwise (x, y) corners: bottom front, bottom rear, top rear, top front.

    Raises
    ------
    ConfigError
      For window fractions :func:`car_door` rejects.
    """
    _check("car_door", length=(length, 0, np.inf), height=(height, 0, np.inf))
    _check("car_door", resolution=(resolution, 0, 0.05 * min(length, height)))
    (u0, u1), (y0, y1) = _door_window(length, height, resolution, window_front, window_rear,
                                      window_bottom, window_top)
    u, y = np.array([u0, u1, u1, u0]), np.array([y0, y0, y1, y1])
    return np.c_[_door_map(u, y, length, height, y0, u1) - length / 2, y - height / 2]


def car_door(length: float = 1.0, height: float = 0.9, bulge: float = 0.04,
             resolution: float = 0.015, window_front: float = _DOOR_WINDOW_X[0],
             window_rear: float = _DOOR_WINDOW_X[1], window_bottom: float = _DOOR_WINDOW_Y[0],
             window_top: float = _DOOR_WINDOW_Y[1]) -> tuple[np.ndarray, np.ndarray]:
    """Outer panel of a car door lying on its back (outer skin up), with the window as a hole.

    The outline has a straight bottom and rear edge and a front edge that leans back above the
    belt line (the window's bottom); the window (0.8 x 0.351 m by default, see
    :func:`car_door_window`) has a slanted front edge parallel to it. The panel is a cylinder
    bulging ``bulge`` along y.

    Parameters
    ----------
    length : float, metres
      Extent along x (front to rear).
    height : float, metres
      Extent along y (sill to window frame top, i.e. the door's height when mounted).
    bulge : float, metres
      Height of the cylindrical bulge: z = bulge (1 - (2 y / height - 1)^2) before centring.
    resolution : float, metres
      Grid spacing in the door's parameter rectangle (window edges lie on grid lines).
    window_front, window_rear : float, fractions of ``length``
      The window's front and rear edges in the door's parameter rectangle (before the front
      edge's slant), measured from the front; default 0.10 and 0.90.
    window_bottom, window_top : float, fractions of ``height``
      The window's bottom (the belt line) and top edges, measured from the sill; default 0.52
      and 0.91. The window and the panel on each side of it are at least ``resolution`` wide,
      and ``window_rear`` is at least 0.5 (so that the slanted front part cannot fold).

    Returns
    -------
    V : (n, 3) float64, metres
      Centred so that the outline's bounding box is centred at the origin in x and y.
    F : (m, 3) int64
      A disk with one hole: two boundary loops (outline and window).

    Raises
    ------
    ConfigError
      For a bad value, naming the parameter and its valid range.
    """
    _check("car_door", length=(length, 0, np.inf), height=(height, 0, np.inf), bulge=(bulge, -np.inf, np.inf))
    _check("car_door", resolution=(resolution, 0, 0.05 * min(length, height)))
    (u0, u1), (y0, y1) = _door_window(length, height, resolution, window_front, window_rear,
                                      window_bottom, window_top)
    xs = _breaks([0.0, u0, u1, length], resolution)
    ys = _breaks([0.0, y0, y1, height], resolution)
    U, Y = np.meshgrid(xs, ys)
    cu, cy = (xs[:-1] + xs[1:]) / 2, (ys[:-1] + ys[1:]) / 2
    in_window = np.outer((cy > y0) & (cy < y1), (cu > u0) & (cu < u1))
    Z = bulge * (1 - (2 * Y / height - 1) ** 2)
    X = _door_map(U, Y, length, height, y0, u1) - length / 2
    return _finish("car_door", *_grid(X, Y - height / 2, Z, keep=~in_window))


def window(width: float = 0.6, height: float = 0.45, sag: float = 0.03,
           resolution: float = 0.01) -> tuple[np.ndarray, np.ndarray]:
    """Window pane curved like a windscreen: a rectangle centred at the origin, convex upwards.

    Parameters
    ----------
    width : float, metres
      Extent along x.
    height : float, metres
      Extent along y.
    sag : float, metres
      Rise across the width; the rise along y is sag / 3 (height range 4/3 sag).
    resolution : float, metres
      Grid spacing.

    Returns
    -------
    V, F : (n, 3) float64 metres, (m, 3) int64
    """
    _check("window", width=(width, 0, np.inf), height=(height, 0, np.inf), sag=(sag, -np.inf, np.inf))
    _check("window", resolution=(resolution, 0, min(width, height) / 2))
    X, Y = _rect(width, height, resolution)
    Z = sag * (1 - (2 * X / width) ** 2) + sag / 3 * (1 - (2 * Y / height) ** 2)
    return _finish("window", *_grid(X, Y, Z))


def torso_back(width: float = 0.40, length: float = 0.50, bulge: float = 0.06,
               resolution: float = 0.008) -> tuple[np.ndarray, np.ndarray]:
    """Human back lying prone: neck at +y, waist at -y, shoulders along x.

    The outline tapers smoothly from ``width`` at the shoulders to 0.8 ``width`` at the waist.
    The height field is a broad convex bulge of height ``bulge`` falling off to the sides, minus a
    Gaussian spine groove along x = 0 (0.2 ``bulge`` deep), plus two shoulder-blade bumps in the
    upper part (0.24 ``bulge`` high); the default height range is 5.9 cm.

    Parameters
    ----------
    width : float, metres
      Shoulder-to-shoulder extent along x.
    length : float, metres
      Neck-to-waist extent along y.
    bulge : float, metres
      Height of the convex bulge (groove and blades scale with it).
    resolution : float, metres
      Grid spacing.

    Returns
    -------
    V, F : (n, 3) float64 metres, (m, 3) int64
    """
    _check("torso_back", width=(width, 0, np.inf), length=(length, 0, np.inf), bulge=(bulge, -np.inf, np.inf))
    _check("torso_back", resolution=(resolution, 0, min(width, length) / 8))
    X, Y = _rect(width, length, resolution)
    t = Y / length + 0.5  # 0 at the waist, 1 at the neck
    X = X * (0.8 + 0.2 * t**2 * (3 - 2 * t))  # smoothstep taper
    a, b = X / (width / 2), Y / (length / 2)
    spine = 0.2 * np.exp(-((X / (0.06 * width)) ** 2))
    blades = 0.24 * np.exp(-((np.abs(X) - 0.22 * width) ** 2 / (2 * (0.09 * width) ** 2)
                             + (Y - 0.24 * length) ** 2 / (2 * (0.1 * length) ** 2)))
    Z = bulge * ((1 - 0.9 * a**2) * (1 - 0.2 * b**2) - spine + blades)
    return _finish("torso_back", *_grid(X, Y, Z))


# --------------------------------------------------------------------------- registry
PROCEDURAL_SHAPES: dict[str, Callable[..., tuple[np.ndarray, np.ndarray]]] = {
    "bowl": bowl, "plate": plate, "disk_plate": disk_plate, "saddle": saddle, "wavy": wavy,
    "car_door": car_door, "window": window, "torso_back": torso_back,
}


def shape_parameters(shape: str) -> dict[str, Any]:
    """Parameter names of a procedural shape mapped to their defaults.

    Raises
    ------
    ConfigError
      If ``shape`` is not in :data:`PROCEDURAL_SHAPES`.
    """
    if not isinstance(shape, str) or shape not in PROCEDURAL_SHAPES:
        raise ConfigError(f"unknown procedural shape {shape!r}; use one of: {', '.join(PROCEDURAL_SHAPES)}")
    return {k: p.default for k, p in inspect.signature(PROCEDURAL_SHAPES[shape]).parameters.items()}


def build_procedural(shape: str, params: Mapping[str, Any] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Build a procedural surface by name, with validated keyword parameters.

    Parameters
    ----------
    shape : str
      A key of :data:`PROCEDURAL_SHAPES`.
    params : mapping of str to value, optional
      Overrides of the shape's defaults (see :func:`shape_parameters`); lengths in metres.

    Returns
    -------
    V : (n, 3) float64, metres
    F : (m, 3) int64

    Raises
    ------
    ConfigError
      (one-line message) for an unknown shape, an unknown parameter, or a non-finite or
      out-of-range value.
    """
    defaults = shape_parameters(shape)
    params = dict(params or {})
    unknown = [k for k in params if k not in defaults]
    if unknown:
        valid = ", ".join(f"{k}={v!r}" for k, v in defaults.items())
        raise ConfigError(f"procedural shape {shape!r} has no parameter {', '.join(map(repr, unknown))}; "
                          f"valid parameters (defaults): {valid}")
    return PROCEDURAL_SHAPES[shape](**params)
