"""Outline tables: the flex backend's still presses tabulated over the poses of an object.

A still press of the flex model is a function of its pose (u, v, heading) alone. What the pixel
rule reads of it (:func:`outline_rows`) is its contacts' outline: the K support points (the
contacts farthest along K directions in the tool plane: the corners of the outline) and the
contacts' depth range along the tool z, relative to the contact point S. The table holds those
rows on a lattice of poses: every ``stride``-th pixel centre of the raster in u and v, and
``headings`` evenly spaced headings. A press of ``contact=flex`` then interpolates the rows
trilinearly at its pose (:func:`cpp_rl.contact.flex.kernel.outline_all`, averaging over the
entries with contacts) and hands them to the pixel rule as the press's contacts: no solve, no
press limit, no handle target, no hull lookups, so a step costs about what the footprint
model's does (about 20,000 env steps/s at N = 64 on 2 cores; held-out IoU 0.809, area ratio
0.99 against MuJoCo on the default lattice of 2 pixels x 64 headings x 16 points).

Building (:func:`build_table`): every entry is a still press along the task's approach, as
:meth:`~cpp_rl.contact.flex.backend.FlexContact.still_contacts` presses it. Lattice points off
the valid domain take the nearest valid point's rows (the env's poses lie on valid pixels, but
their interpolation cell may reach outside). The tables are cached on disk
(:func:`outline_tables`), keyed by everything a press reads (:func:`table_key`); the build
takes about 262,000 still presses per object at R = 128 (20-30 minutes on 2 cores). Partial
tables (``poses`` given) hold only the entries some poses read, exactly as the whole table
holds them, so that a lattice can be scored against MuJoCo's presses
(``benchmarks/calibration/calibrate_flex.py --outline``) without pressing all of it.

This module imports the backend, never the reverse: the backend reads the tables it is given
(:meth:`~cpp_rl.contact.flex.backend.FlexContact.use_tables`).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from cpp_rl.contact.flex.backend import FlexContact, load_basis
from cpp_rl.contact.flex.solve import APPROACH_STEPS, FINAL_ITERATIONS, MAX_STEP, STEP_ITERATIONS
from cpp_rl.errors import ConfigError, CppRLError

TABLE_VERSION = 1  # bump to rebuild cached tables after a change of the build
CHUNK = 4096  # presses solved together while building
APPROACH = (APPROACH_STEPS, STEP_ITERATIONS, FINAL_ITERATIONS, MAX_STEP)  # in the tables' keys

log = logging.getLogger(__name__)


def lattice(resolution: int, stride: int) -> tuple[np.ndarray, int]:
    """The lattice's UV coordinates along one axis (L,) (pixel centres 0, stride, 2 stride,
    ... of an R-pixel axis) and L."""
    if not (isinstance(stride, int) and stride >= 1):
        raise ConfigError(f"contact.flex.table_stride must be an integer >= 1 (pixels between "
                          f"table points), got {stride!r}")
    n = (resolution - 1) // stride + 1
    if n < 2:
        raise ConfigError(f"contact.flex.table_stride={stride} leaves fewer than 2 table "
                          f"points across the {resolution}-pixel raster; use a smaller stride")
    return (stride * np.arange(n) + 0.5) / resolution * 2.0 - 1.0, n


def headings_of(count: int) -> np.ndarray:
    """The table's headings (H,): -pi + 2 pi b / H."""
    if not (isinstance(count, int) and count >= 4):
        raise ConfigError(f"contact.flex.table_headings must be an integer >= 4, got "
                          f"{count!r}")
    return -np.pi + 2.0 * np.pi * np.arange(count) / count


def directions(count: int) -> np.ndarray:
    """The tables' support directions (K, 2) in the tool plane: angles 2 pi k / K."""
    if not (isinstance(count, int) and count >= 8):
        raise ConfigError(f"contact.flex.table_outline must be an integer >= 8 (support "
                          f"directions of the contact outline), got {count!r}")
    a = 2.0 * np.pi * np.arange(count) / count
    return np.c_[np.cos(a), np.sin(a)]


def corners(resolution: int, stride: int, headings: int, poses: np.ndarray) -> np.ndarray:
    """The lattice entries (N, 8, 3) int64, (a, b, heading bin), that the trilinear read
    (:func:`cpp_rl.contact.flex.kernel._table_q`) of each pose (N, 3) (u, v, heading)
    weighs: its cell's 8 corners, clamped at the lattice's edges as the read clamps them,
    periodic in the heading. (The read skips a corner of weight 0; it is listed anyway.)"""
    _, n = lattice(resolution, stride)
    poses = np.asarray(poses, np.float64).reshape(-1, 3)
    f = np.clip(((poses[:, :2] + 1.0) * 0.5 * resolution - 0.5) / stride, 0.0, n - 1.0)
    i = np.minimum(f.astype(np.int64), n - 2)  # (N, 2): the cell's low corner in u and v
    h0 = np.floor((poses[:, 2] + np.pi) / (2.0 * np.pi) * headings).astype(np.int64) % headings
    da, db, dh = np.meshgrid([0, 1], [0, 1], [0, 1], indexing="ij")
    return np.stack([i[:, :1] + da.ravel(), i[:, 1:] + db.ravel(),
                     (h0[:, None] + dh.ravel()) % headings], -1)


@dataclass(frozen=True, eq=False)  # arrays: compared by identity
class OutlineTables:
    """The outline tables of a backend's K objects, as the backend reads them.

    Attributes
    ----------
    values : (K, L, L, H, 2 outline + 3) float32
        Entry [k, a, b, h] of object k at u = lattice[a], v = lattice[b], heading h: the row
        of :func:`outline_rows`.
    stride : int
        Pixels between lattice points (:func:`lattice`).
    outline : int
        Support directions of a row (:func:`directions`).
    resolution : int
        The raster side R the lattice spans.
    partial : bool
        Only the entries some poses read were built (the others NaN): :meth:`check` refuses
        any other pose.
    """

    values: np.ndarray
    stride: int
    outline: int
    resolution: int
    partial: bool = False

    @property
    def headings(self) -> int:
        return int(self.values.shape[3])

    def check(self, obj: np.ndarray, poses: np.ndarray) -> None:
        """Raise unless the tables hold every entry that ``poses`` (N, 3) of objects ``obj``
        (N,) read (always true of whole tables)."""
        if not self.partial:
            return
        c = corners(self.resolution, self.stride, self.headings, poses)
        row = self.values[obj[:, None], c[..., 0], c[..., 1], c[..., 2], 0]
        if not np.isfinite(row).all():
            raise CppRLError("these poses read outline-table entries that were not built: the "
                             "tables were built for other poses only (outline_tables(poses="
                             "...)); build whole tables for any pose")


def table_key(contact: FlexContact, k: int, stride: int, headings: int, outline: int) -> str:
    """What the outline table of object ``k`` of ``contact`` depends on, hashed: the handle
    targets of its lattice at two headings (they read the raster, the seated frames, the hull
    lift and the press limit), the solve's constants and grid, the contacts' margin and
    radius, and the source of the code that solves the presses and makes the rows (not the
    code that reads the table, so that editing it keeps the caches)."""
    import inspect

    from cpp_rl.contact.flex import kernel as fk
    from cpp_rl.io import digest

    uv, n = lattice(contact.resolution, stride)
    U, V = np.meshgrid(uv, uv, indexing="ij")
    probe = np.c_[U.ravel(), V.ravel()]
    obj = np.full(len(probe), k, np.int64)
    targets = [contact.targets(obj, np.c_[probe, np.full(len(probe), h)])[:2]
               for h in (0.0, np.pi / 2)]
    kern = contact.kernel
    grid = kern.grid4[kern.offs[k]:kern.offs[k + 1]]
    code = [inspect.getsource(getattr(f, "py_func", f)) for f in (
        fk._lookup, fk._vertex_position, fk._vertex_lookup, fk._vertex, fk._inv3, fk._polar,
        fk._evaluate, fk._solve_one, fk._solve_all, fk.ReducedKernel.solve,
        FlexContact._approach, FlexContact._contacts, build_table, outline_rows)]
    return digest(TABLE_VERSION, int(stride), int(headings), APPROACH,
                  float(contact.contact.approach_height), *[a for t in targets for a in t],
                  *kern.c, kern.H0, grid, kern.shapes[k], kern.origins[k], float(kern.hs[k]),
                  contact.valid[k], *code, float(contact.margin), float(contact.spec.radius),
                  int(outline))


def outline_rows(contact: FlexContact, obj: np.ndarray, poses: np.ndarray, count: int
                 ) -> np.ndarray:
    """Still presses of ``poses`` (N, 3) on objects ``obj`` (N,) as outline-table rows
    (N, 2 K + 3): ``has * (x_1 .. x_K, y_1 .. y_K, z_lo, z_hi)`` and ``has``, where ``has``
    is 1 when the press has contacts, (x_k, y_k) its support point in direction k
    (:func:`directions`): the contact point farthest along it in the tool plane, a corner of
    the contacts' outline, and ``z_lo``, ``z_hi`` the contacts' depth range along the tool
    z, all relative to the contact point S (so that a read needs no press limit and no
    handle target). The contacts are the backend's own
    (:meth:`~cpp_rl.contact.flex.backend.FlexContact.still_contacts`)."""
    origin, rot, S = contact.targets(obj, poses)
    pts, on = contact.still_contacts(obj, origin, rot)
    rel = pts - np.einsum("bi,bij->bj", S - origin, rot)[:, None]  # tool frame, from S
    along = np.where(on[..., None], rel[..., :2] @ directions(count).T, -np.inf)  # (N, V, K)
    best = np.take_along_axis(rel[..., :2], along.argmax(1)[..., None], 1)  # (N, K, 2)
    inf = np.where(on, 0.0, np.inf)
    zlo, zhi = (rel[..., 2] + inf).min(1), (rel[..., 2] - inf).max(1)
    rows = np.c_[best[..., 0], best[..., 1], zlo, zhi, np.ones(len(obj))]
    rows[~on.any(1)] = 0.0
    return rows


def build_table(contact: FlexContact, k: int, stride: int, headings: int, outline: int,
                progress: bool = False, poses: np.ndarray | None = None) -> np.ndarray:
    """The outline table (L, L, H, 2 outline + 3) float32 of object ``k`` of ``contact``
    (module docstring): entry [a, b, h] holds the rows (:func:`outline_rows`) of the still
    press at u = lattice[a], v = lattice[b], heading h.

    ``poses`` (N, 3): build only the entries that these poses read (:func:`corners`), each
    exactly as the whole table holds it, and leave the rest NaN: a partial table, for scoring
    a lattice on a few poses (``benchmarks/calibration/calibrate_flex.py``) without pressing
    all of it.
    """
    from scipy.ndimage import distance_transform_edt
    from tqdm import tqdm

    if contact.kernel is None:
        raise ConfigError("contact=flex builds its tables with the reduced solve: set "
                          "contact.flex.basis (e.g. 'shipped')")
    directions(outline)  # a clear error for a bad count
    R = contact.resolution
    uv, n = lattice(R, stride)
    hs = headings_of(headings)
    pix = stride * np.arange(n)
    valid = contact.valid[k][np.ix_(pix, pix)].T  # [a (u, column), b (v, row)]
    if not valid.any():
        raise ConfigError(f"contact.flex.table_stride={stride}: no table point falls on a "
                          f"valid pixel of object {k}; use a smaller stride")
    # off the domain: the nearest valid table point's presses
    near = distance_transform_edt(~valid, return_distances=False, return_indices=True)
    if poses is None:
        a, b = np.nonzero(valid)
        entries = np.c_[np.repeat(np.c_[a, b], headings, 0), np.tile(np.arange(headings),
                                                                       len(a))]
    else:
        c = corners(R, stride, headings, poses).reshape(-1, 3)
        entries = np.unique(np.c_[near[0][c[:, 0], c[:, 1]], near[1][c[:, 0], c[:, 1]],
                                  c[:, 2]], axis=0)
    lat = np.c_[uv[entries[:, 0]], uv[entries[:, 1]], hs[entries[:, 2]]]
    rows = np.empty((len(lat), 2 * outline + 3))
    for i in tqdm(range(0, len(lat), CHUNK), desc=f"flex outline table (object {k})",
                  unit="chunk", disable=not progress):
        p = lat[i:i + CHUNK]
        rows[i:i + CHUNK] = outline_rows(contact, np.full(len(p), k, np.int64), p, outline)
    table = np.full((n, n, headings, rows.shape[1]), np.nan, np.float32)
    table[entries[:, 0], entries[:, 1], entries[:, 2]] = rows
    return np.ascontiguousarray(table[near[0], near[1]])


def outline_tables(cfg, contact: FlexContact, stride: int, headings: int, outline: int,
                   poses: Sequence[np.ndarray] | None = None) -> OutlineTables:
    """The outline tables of every object of ``contact``, for
    :meth:`~cpp_rl.contact.flex.backend.FlexContact.use_tables`: each loaded from the cache
    of ``cfg`` (``cache_dir``, ``use_cache``) or built (:func:`build_table`) and stored there.

    ``poses``: per object, the only poses (N_k, 3) to be pressed: partial tables of just the
    entries these read, not cached; pressing any other pose is then an error."""
    from cpp_rl.io import cache_root, save_npz_atomic

    K = len(contact.tasks)
    if contact.kernel is None:
        raise ConfigError("contact=flex builds its tables with the reduced solve: set "
                          "contact.flex.basis (e.g. 'shipped')")
    if poses is not None and len(poses) != K:
        raise ConfigError(f"outline_tables: {len(poses)} pose sets for {K} objects")
    directions(outline)  # a clear error for a bad count
    values = []
    for k in range(K):
        if poses is not None:
            values.append(build_table(contact, k, stride, headings, outline, poses=poses[k]))
            continue
        key = table_key(contact, k, stride, headings, outline)
        path = cache_root(cfg.cache_dir) / "flex_table" / f"table-{key}.npz"
        if cfg.use_cache and path.is_file():
            values.append(np.load(path)["table"])
            continue
        log.info("building the flex outline table of object %d (%d headings, stride %d; "
                 "cached in %s)", k, headings, stride, path.parent)
        table = build_table(contact, k, stride, headings, outline, progress=True)
        if cfg.use_cache:
            save_npz_atomic(path, table=table)
        values.append(table)
    return OutlineTables(np.ascontiguousarray(np.stack(values)), int(stride), int(outline),
                         contact.resolution, partial=poses is not None)


def make_flex(cfg, geometries: Sequence, object_index: Sequence[int],
              device: str = "cpu") -> FlexContact:
    """The backend of ``contact=flex`` (the registry's factory) for ``geometries`` (one config
    for all): the flex model in ``contact.flex.basis`` reading the outline tables of
    ``contact.flex.table_stride``, ``table_headings`` and ``table_outline`` (built on first
    use, then cached). It runs on the CPU (``device`` is not used)."""
    flex = cfg.contact.flex
    backend = FlexContact([cfg] * len(geometries), geometries, object_index,
                          basis=load_basis(flex.basis), step_iterations=int(flex.iterations))
    backend.use_tables(outline_tables(cfg, backend, int(flex.table_stride),
                                      int(flex.table_headings), int(flex.table_outline)))
    return backend


__all__ = ["OutlineTables", "build_table", "corners", "directions", "headings_of", "lattice",
           "make_flex", "outline_rows", "outline_tables", "table_key"]
