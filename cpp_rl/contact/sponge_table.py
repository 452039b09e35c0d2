"""Press tables: the sponge backend's equilibria tabulated over the poses of an object.

A press of the sponge backend is a function of its pose (u, v, heading) alone: the handle's
target, and the sponge's static equilibrium there in the reduced basis, ``m`` modal
coordinates ``q``. The table holds ``q`` on a lattice of poses: every ``stride``-th pixel
centre of the raster in u and v, and ``headings`` evenly spaced headings. A step of the env
then reads ``q`` at its pose by trilinear interpolation
(:func:`cpp_rl.contact.sponge_kernel._table_q`), places the sponge's vertices at the pose's own
handle target, looks up their distances to the hulls and applies the pixel rule: the
Newton steps of a control step become one interpolation (``contact.sponge_table: true``).

Building (:func:`build_table`): every entry is a still press along the task's approach, as
:meth:`~cpp_rl.contact.sponge.SpongeContact.press` presses it (turning one press on to the
next heading with a few Newton steps would be 30 times cheaper, but it follows another
equilibrium: 0.94 IoU with the still presses on the procedural bowl). Lattice points off the
valid domain take the nearest valid point's presses (the env's poses lie on valid pixels, but
their interpolation cell may reach outside). The
tables are cached on disk, keyed by everything a press reads (:func:`table_key`).

Outline tables (``contact.sponge_table_outline``: K > 0) hold, instead of the sponge's state,
what the pixel rule reads of each still press (:func:`outline_rows`): its K support points
(the contacts farthest along K directions in the tool plane: the corners of the contacts'
outline) and the contacts' depth range, relative to the contact point S. A read
(:func:`cpp_rl.contact.sponge_kernel._outline_all`) interpolates them over the entries with
contacts and hands them to the pixel rule as the press's contacts: no press limit, no handle
target, no vertices and no hull lookups, so a step costs about what the footprint model's
does. Partial tables (:func:`build_table` with ``poses``) hold only the entries given poses
read, exactly as the whole table holds them, so that a lattice can be scored against MuJoCo's
presses (``benchmarks/calibrate_sponge.py --table``) without pressing all of it.
"""

from __future__ import annotations

import logging

import numpy as np

from cpp_rl.contact.sponge_solve import APPROACH_STEPS, FINAL_ITERATIONS, MAX_STEP, STEP_ITERATIONS
from cpp_rl.errors import ConfigError

TABLE_VERSION = 1  # bump to rebuild cached tables after a change of the build
CHUNK = 4096  # presses solved together while building
APPROACH = (APPROACH_STEPS, STEP_ITERATIONS, FINAL_ITERATIONS, MAX_STEP)  # in the tables' keys

log = logging.getLogger(__name__)


def lattice(resolution: int, stride: int) -> tuple[np.ndarray, int]:
    """The lattice's UV coordinates along one axis (L,) (pixel centres 0, stride, 2 stride,
    ... of an R-pixel axis) and L."""
    if not (isinstance(stride, int) and stride >= 1):
        raise ConfigError(f"contact.sponge_table_stride must be an integer >= 1 (pixels between "
                          f"table points), got {stride!r}")
    n = (resolution - 1) // stride + 1
    if n < 2:
        raise ConfigError(f"contact.sponge_table_stride={stride} leaves fewer than 2 table "
                          f"points across the {resolution}-pixel raster; use a smaller stride")
    return (stride * np.arange(n) + 0.5) / resolution * 2.0 - 1.0, n


def headings_of(count: int) -> np.ndarray:
    """The table's headings (H,): -pi + 2 pi b / H."""
    if not (isinstance(count, int) and count >= 4):
        raise ConfigError(f"contact.sponge_table_headings must be an integer >= 4, got "
                          f"{count!r}")
    return -np.pi + 2.0 * np.pi * np.arange(count) / count


def table_key(contact, k: int, stride: int, headings: int, outline: int = 0) -> str:
    """What a table of object ``k`` of ``contact`` (a
    :class:`~cpp_rl.contact.sponge.SpongeContact`) depends on, hashed: the handle targets of
    its lattice at two headings (they read the raster, the seated frames, the hull lift and
    the press limit), the solve's constants and grid, and the source of the code that solves
    the presses (not the code that reads the table, so that editing it keeps the caches)."""
    import inspect

    from cpp_rl.contact import sponge_kernel as sk
    from cpp_rl.contact.sponge import SpongeContact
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
        sk._lookup, sk._vertex_position, sk._vertex_lookup, sk._vertex, sk._inv3, sk._polar,
        sk._evaluate, sk._solve_one, sk._solve_all,
        sk.ReducedKernel.solve, SpongeContact._approach, build_table)]
    if outline:  # the outline's rows read the contacts and the margin
        code += [inspect.getsource(f) for f in (outline_rows, SpongeContact._contacts)]
        code += [float(contact.margin), float(contact.spec.radius), int(outline)]
    return digest(TABLE_VERSION, int(stride), int(headings), APPROACH,
                  float(contact.contact.approach_height), *[a for t in targets for a in t],
                  *kern.c, kern.H0, grid, kern.shapes[k], kern.origins[k], float(kern.hs[k]),
                  contact.valid[k], *code)


def corners(resolution: int, stride: int, headings: int, poses: np.ndarray) -> np.ndarray:
    """The lattice entries (N, 8, 3) int64, (a, b, heading bin), that the trilinear read
    (:func:`cpp_rl.contact.sponge_kernel._table_q`) of each pose (N, 3) (u, v, heading)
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


def directions(count: int) -> np.ndarray:
    """The outline tables' support directions (K, 2) in the tool plane: angles 2 pi k / K."""
    if not (isinstance(count, int) and count >= 8):
        raise ConfigError(f"contact.sponge_table_outline must be 0 (tabulate the sponge's "
                          f"state) or an integer >= 8 (support directions of the contact "
                          f"outline), got {count!r}")
    a = 2.0 * np.pi * np.arange(count) / count
    return np.c_[np.cos(a), np.sin(a)]


def outline_rows(contact, obj: np.ndarray, poses: np.ndarray, count: int) -> np.ndarray:
    """Still presses of ``poses`` (N, 3) on objects ``obj`` (N,) as outline-table rows
    (N, 2 K + 3): ``has * (x_1 .. x_K, y_1 .. y_K, z_lo, z_hi)`` and ``has``, where ``has``
    is 1 when the press has contacts, (x_k, y_k) its support point in direction k
    (:func:`directions`): the contact point farthest along it in the tool plane, a corner of
    the contacts' outline, and ``z_lo``, ``z_hi`` the contacts' depth range along the tool
    z, all relative to the contact point S (so that a read needs no press limit and no
    handle target). The contacts are the backend's own (:meth:`SpongeContact._contacts` of
    the still press)."""
    from cpp_rl.contact.sponge import GRAVITY

    origin, rot, S = contact.targets(obj, poses)
    out = contact._approach(obj, origin, rot, np.einsum("bji,j->bi", rot, GRAVITY))[2]
    pts, on = contact._contacts(*out[2:])
    rel = pts - np.einsum("bi,bij->bj", S - origin, rot)[:, None]  # tool frame, from S
    along = np.where(on[..., None], rel[..., :2] @ directions(count).T, -np.inf)  # (N, V, K)
    best = np.take_along_axis(rel[..., :2], along.argmax(1)[..., None], 1)  # (N, K, 2)
    inf = np.where(on, 0.0, np.inf)
    zlo, zhi = (rel[..., 2] + inf).min(1), (rel[..., 2] - inf).max(1)
    rows = np.c_[best[..., 0], best[..., 1], zlo, zhi, np.ones(len(obj))]
    rows[~on.any(1)] = 0.0
    return rows


def build_table(contact, k: int, stride: int, headings: int, progress: bool = False,
                poses: np.ndarray | None = None, outline: int = 0) -> np.ndarray:
    """The press table (L, L, H, m) float32 of object ``k`` of ``contact`` (module
    docstring): entry [a, b, h] is the equilibrium at u = lattice[a], v = lattice[b],
    heading h; ``outline`` K > 0: the outline table (L, L, H, 2 K + 3) of the contacts there
    (:func:`outline_rows`) instead.

    ``poses`` (N, 3): build only the entries that these poses read (:func:`corners`), each
    exactly as the whole table holds it, and leave the rest NaN: a partial table, for scoring
    a lattice on a few poses (``benchmarks/calibrate_sponge.py``) without pressing all of it.
    """
    from scipy.ndimage import distance_transform_edt
    from tqdm import tqdm

    if contact.kernel is None:
        raise ConfigError("contact.sponge_table needs the reduced solve: set "
                          "contact.sponge_basis (e.g. 'shipped')")
    R, kern = contact.resolution, contact.kernel
    uv, n = lattice(R, stride)
    hs = headings_of(headings)
    pix = stride * np.arange(n)
    valid = contact.valid[k][np.ix_(pix, pix)].T  # [a (u, column), b (v, row)]
    if not valid.any():
        raise ConfigError(f"contact.sponge_table_stride={stride}: no table point falls on a "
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
    q = np.empty((len(lat), 2 * outline + 3 if outline else kern.m))
    for i in tqdm(range(0, len(lat), CHUNK), desc=f"sponge press table (object {k})",
                  unit="chunk", disable=not progress):
        p = lat[i:i + CHUNK]
        obj = np.full(len(p), k, np.int64)
        if outline:
            q[i:i + CHUNK] = outline_rows(contact, obj, p, outline)
            continue
        origin, rot, _ = contact.targets(obj, p)
        q[i:i + CHUNK] = contact.approach(obj, origin, rot)[0]
    table = np.full((n, n, headings, q.shape[1]), np.nan, np.float32)
    table[entries[:, 0], entries[:, 1], entries[:, 2]] = q
    return np.ascontiguousarray(table[near[0], near[1]])


def press_table(cfg, contact, k: int, stride: int, headings: int, outline: int = 0
                ) -> np.ndarray:
    """:func:`build_table`, cached on disk (``cfg.cache_dir``, ``cfg.use_cache``)."""
    from cpp_rl.io import cache_root, save_npz_atomic

    key = table_key(contact, k, stride, headings, outline)
    path = cache_root(cfg.cache_dir) / "sponge_table" / f"table-{key}.npz"
    if cfg.use_cache and path.is_file():
        return np.load(path)["table"]
    log.info("building the sponge %s table of object %d (%d headings, stride %d; cached "
             "in %s)", "outline" if outline else "press", k, headings, stride, path.parent)
    table = build_table(contact, k, stride, headings, progress=True, outline=outline)
    if cfg.use_cache:
        save_npz_atomic(path, table=table)
    return table


__all__ = ["build_table", "corners", "directions", "headings_of", "lattice", "outline_rows",
           "press_table", "table_key"]
