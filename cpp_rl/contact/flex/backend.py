"""The flex backends: the quasi-static flex sponge behind the contact-backend interface.

Each pose is pressed the way the simulation of record presses it, without MuJoCo:

1. the handle goes to the task's target (:meth:`FlexContact.targets`: the seated tool frame
   sampled on the raster as the footprint model samples it, the hulls' lift at S, the press
   limit's back-off, batched; :func:`handle_targets` is the task's own
   :meth:`~cpp_rl.sim.wiping.WipingTask.mocap_target`, pose by pose, for the tests);
2. the flex sponge held there is solved for static equilibrium against the object's coacd
   hulls (:class:`~cpp_rl.contact.flex.solve.BatchedSponge` on a
   :class:`~cpp_rl.contact.flex.solve.HullGrid`, compiled in the reduced basis by
   :class:`~cpp_rl.contact.flex.kernel.ReducedKernel`): a reset presses along the task's
   approach, a step starts from the slot's last state (the sponge moves with the handle) and
   takes ``step_iterations`` Newton steps;
3. the vertices within the contact margin are the contacts (as MuJoCo reports its flex
   contacts), and the pixels they mark follow the task's own rule (:func:`patch_pixels`:
   inside their outline in the tool plane, within ``contact.contact_band`` of their depth, or
   within a pixel of one of them), batched in one compiled loop.

That is ``contact=flex_solve`` (:func:`make_flex_solve`): stateful like the MuJoCo backend
(``reset`` presses, ``touched`` moves on), held-out IoU 0.835 and area ratio 1.04 against
MuJoCo's still presses. ``contact=flex`` reads each still press from outline tables instead
(:meth:`FlexContact.use_tables`, :mod:`cpp_rl.contact.flex.tables`): the contacts' outline
interpolated at the pose, then the same pixel rule; no solve, no press limit, no state per
env, and a fused press into the coverage env's state (:meth:`FlexContact.press_into`):
held-out IoU 0.809, area ratio 0.99. :meth:`FlexContact.press` is the stateless still press
of a batch of poses that the calibration scores (``benchmarks/calibration/calibrate_flex.py``).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch

from cpp_rl import kernels
from cpp_rl.contact.flex.kernel import ReducedKernel, outline_all
from cpp_rl.contact.flex.model import INTERP_ORDER, HullSurface
from cpp_rl.contact.flex.solve import (
    APPROACH_STEPS,
    FINAL_ITERATIONS,
    SHIPPED_BASIS,
    STEP_ITERATIONS,
    BatchedSponge,
    HullGrid,
)
from cpp_rl.errors import ConfigError, CppRLError
from cpp_rl.geometry.raster import uv_to_pixel
from cpp_rl.kernels.base import hits_scratch, mark_scratch

if TYPE_CHECKING:
    from cpp_rl.contact import BlockState
    from cpp_rl.contact.flex.tables import OutlineTables

prange = range  # numba's prange where the kernels are compiled (below)

GRAVITY = np.array([0.0, 0.0, -9.81])  # the arena's (MuJoCo's default)
# The contact's penalty stiffness (N/m) and margin (m), chosen on the fit half of the
# calibration's presses with this backend as the environments build it
# (benchmarks/calibration/calibrate_flex.py: held-out IoU 0.835).
STIFFNESS, MARGIN = 200.0, 0.0045
GRID_VERSION = 1  # bump to rebuild the cached hull grids after a change of HullGrid


def handle_targets(task, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Handle positions (N, 3) and axes (N, 3, 3, columns) that ``task`` (a
    :class:`~cpp_rl.sim.wiping.WipingTask`) would press at the UV ``poses`` (N, 3): its
    :meth:`~cpp_rl.sim.wiping.WipingTask.mocap_target`, the frames and points batched."""
    from cpp_rl.geometry.frames import tool_frames

    poses = np.asarray(poses, np.float64).reshape(-1, 3)
    rot = tool_frames(task.uvmap, poses[:, :2], poses[:, 2], task.sim.normal_radius)
    contact = task.uvmap.point(poses[:, :2])
    ij = uv_to_pixel(poses[:, :2], task.raster.resolution)
    lift = task.hull_lift[ij[:, 0], ij[:, 1]]
    retreat = np.array([task.press_retreat(c, r, a) for c, r, a in zip(contact, rot, lift)])
    depth = task.sim.press_depth - lift - retreat
    return contact + rot[:, :, 2] * (depth - task.sponge_spec.thickness)[:, None], rot


def task_patch(task, points: np.ndarray, origin: np.ndarray, rot: np.ndarray) -> np.ndarray:
    """(R, R) bool: the pixels the simulation's task marks for contact ``points`` (k, 3, world)
    of a sponge held at ``origin`` (3,) with axes ``rot`` (3, 3): the task's own
    :meth:`~cpp_rl.sim.wiping.WipingTask.touched_pixels`, fed these points instead of MuJoCo's
    (the rule is not copied, so it cannot drift from the simulation's): what
    :func:`patch_pixels` batches, pose by pose, for the tests."""
    from types import SimpleNamespace

    held = SimpleNamespace(xmat=np.asarray(rot).ravel(), xpos=np.asarray(origin))
    physics = SimpleNamespace(bind=lambda _: held)
    saved = task.__dict__.get("sponge_contacts")
    task.sponge_contacts = lambda _: (np.asarray(points), np.zeros(len(points)), 0)
    try:
        return task.touched_pixels(physics) & task.raster.valid
    finally:
        if saved is None:
            del task.sponge_contacts
        else:
            task.sponge_contacts = saved


def _to_tool(dx, dy, dz, rot, e):
    """A world offset (dx, dy, dz) in pose e's tool frame (the columns of ``rot[e]``)."""
    return (dx * rot[e, 0, 0] + dy * rot[e, 1, 0] + dz * rot[e, 2, 0],
            dx * rot[e, 0, 1] + dy * rot[e, 1, 1] + dz * rot[e, 2, 1],
            dx * rot[e, 0, 2] + dy * rot[e, 1, 2] + dz * rot[e, 2, 2])


def _z_extent(plane, rad, rot, e):
    """How far (m) a block's pixels lie from its centre along pose e's tool z, at most: rho
    sin(angle between the block's plane and the tool plane) + their distance off that plane
    (``plane``: :func:`block_planes`), and never more than the block's radius ``rad``; 1e-9 m
    of slack covers rounding."""
    cz = plane[0] * rot[e, 0, 2] + plane[1] * rot[e, 1, 2] + plane[2] * rot[e, 2, 2]
    return min(rad, plane[3] * np.sqrt(max(1.0 - cz * cz, 0.0)) + plane[4]) + 1e-9


def _patch_env(e, pts, on, origin, rot, S, reach, bcentre, bradius, bplane, obj, pos, valid,
               band, pitch, skip, cand, hits):
    """:func:`patch_pixels` for env e: the contacts' convex outline in the tool plane
    (Andrew's monotone chain), then the valid pixels (of the 8 x 8 blocks that come within
    ``reach`` of S, less the ``skip`` ones) inside it or within ``pitch`` of a contact, and
    within ``band`` of the contacts' depth range. The touched blocks go, in increasing order,
    to ``cand[e, :j]`` (bi nb + bj) and their 64 pixels (row-major) to ``hits[e, :j]``;
    returns j. (Rows rather than a raster: a step touches a few blocks of the env's.)"""
    V = on.shape[1]
    R = valid.shape[1]
    nb = bradius.shape[1]
    k = obj[e]
    m = 0
    xs = np.empty(V)
    ys = np.empty(V)
    zlo, zhi = 1e300, -1e300
    for v in range(V):
        if on[e, v]:
            # rounded to 10 um as the task rounds them (np.round(local, 5))
            xs[m] = np.rint(pts[e, v, 0] * 1e5) / 1e5
            ys[m] = np.rint(pts[e, v, 1] * 1e5) / 1e5
            zlo, zhi = min(zlo, pts[e, v, 2]), max(zhi, pts[e, v, 2])
            m += 1
    if m == 0:
        return 0
    order = np.argsort(xs[:m] + 1e-9 * ys[:m])  # by x, then y (ties within 1e-9 m)
    hx, hy = np.empty(2 * m), np.empty(2 * m)
    h = 0
    for step in range(2):  # lower hull, then upper hull
        start = h
        for t in range(m):
            i = order[t] if step == 0 else order[m - 1 - t]
            while h >= start + 2 and ((hx[h - 1] - hx[h - 2]) * (ys[i] - hy[h - 2])
                                      - (hy[h - 1] - hy[h - 2]) * (xs[i] - hx[h - 2])) <= 0:
                h -= 1
            hx[h], hy[h] = xs[i], ys[i]
            h += 1
        h -= 1  # the last point starts the other chain
    area2 = 0.0
    for a in range(h):
        b = (a + 1) % h
        area2 += hx[a] * hy[b] - hx[b] * hy[a]
    solid = h >= 3 and area2 > 1e-14  # collinear contacts: no outline (Delaunay fails)
    hl = np.empty(max(h, 1))  # the outline's edge lengths
    px, py = np.empty(64), np.empty(64)  # scratch of _patch_block
    act = np.empty(max(h, 1), np.int64)
    ok, inside, far = (np.empty(64, np.bool_), np.empty(64, np.bool_),
                       np.empty(64, np.bool_))
    for a in range(h):
        b = (a + 1) % h
        hl[a] = np.sqrt((hx[b] - hx[a]) ** 2 + (hy[b] - hy[a]) ** 2)
    lo_x, hi_x = xs[:m].min() - pitch[k], xs[:m].max() + pitch[k]
    lo_y, hi_y = ys[:m].min() - pitch[k], ys[:m].max() + pitch[k]
    # the blocks that may lie within reach of S, in one pass without branches (squared
    # distances with a hair of slack: a superset), then the exact tests on those only
    near, dist2 = np.empty(nb * nb, np.int64), np.empty(nb * nb)
    nn, j = 0, 0
    for bi in range(nb):
        for bj in range(nb):
            g = 0.0
            for a in range(3):
                g += (bcentre[k, bi, bj, a] - S[e, a]) ** 2
            lim = reach + bradius[k, bi, bj]
            near[nn], dist2[nn] = bi * nb + bj, g
            nn += (g <= lim * lim * (1.0 + 1e-9)) & (not skip[e, bi, bj])
    for t in range(nn):
        bi, bj = near[t] // nb, near[t] % nb
        rad = bradius[k, bi, bj]
        if np.sqrt(dist2[t]) > reach + rad:
            continue
        # the block's centre in the tool frame: its sphere must meet the contacts' box
        bx, by, bz = _to_tool(bcentre[k, bi, bj, 0] - origin[e, 0],
                              bcentre[k, bi, bj, 1] - origin[e, 1],
                              bcentre[k, bi, bj, 2] - origin[e, 2], rot, e)
        zext = _z_extent(bplane[k, bi, bj], rad, rot, e)
        if (bx < lo_x - rad or bx > hi_x + rad or by < lo_y - rad or by > hi_y + rad
                or bz < zlo - band - zext or bz > zhi + band + zext):
            continue
        if solid and zlo - band < bz - zext and bz + zext < zhi + band:
            # the whole sphere inside the outline and the band: every valid pixel is
            inner = True  # touched without testing it
            for a in range(h):
                b = (a + 1) % h
                ex, ey = hx[b] - hx[a], hy[b] - hy[a]
                if (ex * (by - hy[a]) - ey * (bx - hx[a])) < (rad + 1e-9) * np.sqrt(
                        ex * ex + ey * ey):
                    inner = False
                    break
            if inner:
                row = hits[e, j]
                for p in range(64):
                    row[p] = False
                for r in range(8 * bi, min(8 * bi + 8, R)):
                    for c in range(8 * bj, min(8 * bj + 8, R)):
                        row[(r - 8 * bi) * 8 + c - 8 * bj] = valid[k, r, c]
                cand[e, j] = bi * nb + bj
                j += 1
                continue
        if _patch_block(e, k, bi, bj, R, xs, ys, m, hx, hy, hl, h, solid, zlo, zhi, lo_x,
                        hi_x, lo_y, hi_y, origin, rot, pos, valid, band, pitch, hits[e, j], bx,
                        by, rad, act, px, py, ok, inside, far):
            cand[e, j] = bi * nb + bj
            j += 1
    return j


def _patch_loop(pts, on, origin, rot, S, reach, bcentre, bradius, bplane, obj, pos, valid, band,
                pitch, skip, cand, hits, count):
    """:func:`_patch_env` for every env (its touched blocks' count to ``count[e]``)."""
    for e in prange(on.shape[0]):
        count[e] = _patch_env(e, pts, on, origin, rot, S, reach, bcentre, bradius, bplane, obj,
                              pos, valid, band, pitch, skip, cand, hits)


def _rows_loop(cand, hits, count, out, flags):
    """The touched blocks' rows (:func:`_patch_loop`'s) into rasters ``out`` (N, R, R) and
    block flags ``flags`` (N, nb, nb), both all False before."""
    R, nb = out.shape[1], flags.shape[1]
    for e in prange(count.shape[0]):
        for j in range(count[e]):
            bi, bj = cand[e, j] // nb, cand[e, j] % nb
            flags[e, bi, bj] = True
            for r in range(8 * bi, min(8 * bi + 8, R)):
                for c in range(8 * bj, min(8 * bj + 8, R)):
                    out[e, r, c] = hits[e, j, (r - 8 * bi) * 8 + c - 8 * bj]


def _press_loop(p, obj, R, fpos, fnrm, fjac, fseat, work, S, T, tables, stride, K, pts, on,
                reach, bcentre, bradius, bplane, pos, valid, band, pitch, skip, cand, hits, cov,
                env_valid, done, tv_blk, tv_e, tv_b, area_b, new_area, new_count, mark):
    """:meth:`FlexContact.press_into` on the outline tables, env by env: the seated frame
    (:func:`cpp_rl.kernels.press.frame_one`), the contact outline (:func:`outline_all`), the
    pixel rule (:func:`_patch_env`) on the blocks not finished (``done`` < 64), its touched
    blocks pressed into the env's state (:func:`cpp_rl.kernels.press.update_one`)."""
    nb = bradius.shape[1]
    nb2 = nb * nb
    for e in prange(p.shape[0]):
        frame_one(e, p, obj, R, fpos, fnrm, fjac, fseat, S, T, work)
        outline_one(e, tables, stride, R, p, obj, K, pts, on)
        for bi in range(nb):
            for bj in range(nb):
                skip[e, bi, bj] = done[e * nb2 + bi * nb + bj] == 64
        m = _patch_env(e, pts, on, S, T, S, reach, bcentre, bradius, bplane, obj, pos, valid,
                       band, pitch, skip, cand, hits)
        update_one(e, cov, env_valid, obj, cand[e], hits[e], 0, m, done, tv_blk, tv_e, tv_b,
                   area_b, new_area, new_count, mark[e])


def _patch_block(e, k, bi, bj, R, xs, ys, m, hx, hy, hl, h, solid, zlo, zhi, lo_x, hi_x, lo_y,
                 hi_y, origin, rot, pos, valid, band, pitch, row, bx, by, rad, act, px, py, ok,
                 inside, far):
    """The pixels of block (bi, bj) for :func:`_patch_env`, to ``row`` (64, row-major);
    whether any is touched. The
    block's pixels are taken together, in passes without branches (which vectorise): their
    tool-frame coordinates ``px``, ``py`` and whether they lie in the band and the contacts'
    box (``ok``), then edge by edge whether they lie inside the outline and whether they lie
    farther than a pitch outside it (``far``: then no contact is within a pitch, since the
    contacts lie in the outline); the pitch test runs only for the pixels left (scratch
    arrays of 64). Only the outline's edges that pass within the block's sphere are tested
    pixel by pixel (``act``: scratch for their indices)."""
    # edges the block's sphere (centre bx, by in the tool plane, radius rad) lies wholly
    # inside of hold every pixel in; wholly farther than a pitch outside one: none is touched
    na = 0
    if solid:
        for a in range(h):
            b = (a + 1) % h
            dist = ((hx[b] - hx[a]) * (by - hy[a]) - (hy[b] - hy[a]) * (bx - hx[a])) / hl[a]
            if dist < -(rad + pitch[k]) - 1e-9:
                return False
            if dist <= rad + 1e-9:
                act[na] = a
                na += 1
    for p in range(64):
        row[p] = False
    r0, c0 = 8 * bi, 8 * bj
    nc = min(8, R - c0)
    n = min(8, R - r0) * nc
    ox, oy, oz = origin[e, 0], origin[e, 1], origin[e, 2]
    for rr in range(n // nc):  # row by row: no integer division in the loop (it vectorises)
        r = r0 + rr
        for cc in range(nc):
            c, p = c0 + cc, rr * nc + cc
            x, y, pz = _to_tool(pos[k, r, c, 0] - ox, pos[k, r, c, 1] - oy,
                                pos[k, r, c, 2] - oz, rot, e)
            px[p], py[p] = x, y
            ok[p] = (valid[k, r, c] & (zlo - band < pz) & (pz < zhi + band) & (lo_x <= x)
                     & (x <= hi_x) & (lo_y <= y) & (y <= hi_y))
            inside[p] = solid
            far[p] = False
    if solid:
        for t in range(na):
            a = act[t]
            b = (a + 1) % h
            ex, ey, lim = hx[b] - hx[a], hy[b] - hy[a], -pitch[k] * hl[a]
            for p in range(n):
                cross = ex * (py[p] - hy[a]) - ey * (px[p] - hx[a])
                inside[p] &= cross >= -1e-12
                far[p] |= (cross < -1e-12) & (cross < lim)
    any_hit = False
    p2 = pitch[k] * pitch[k]
    for p in range(n):
        if not ok[p]:
            continue
        hit = inside[p]
        if not hit and not far[p]:
            for v in range(m):
                if (xs[v] - px[p]) ** 2 + (ys[v] - py[p]) ** 2 <= p2:
                    hit = True
                    break
        if hit:
            row[(p // nc) * 8 + p % nc] = True
            any_hit = True
    return any_hit


def _retreat_loop(contact, rot, lift, bcentre, bradius, bplane, obj, pos, hull, lmax, valid,
                  half, ball, press_depth, limit, out):
    """:meth:`~cpp_rl.sim.wiping.WipingTask.press_retreat`, pose by pose: the pixels within
    ``ball`` of S (their mesh points, as the task's pixel tree; only the 8 x 8 blocks that
    come that close) inside the sponge's rectangle (their hull-surface points in the tool
    frame; they stand at most ``lmax[k, bi, bj]`` off the mesh points of their block); the
    highest rise above the hulls at S pressed at most ``limit``, never backing off more than
    the rise."""
    R = valid.shape[1]
    nb = bradius.shape[1]
    for e in prange(contact.shape[0]):
        k = obj[e]
        best, found = -1e300, False
        cand = np.empty(nb * nb, np.int64)  # the blocks that can hold a pixel under the
        bound = np.empty(nb * nb)  # rectangle, and the highest rise a pixel of each can have
        nc = 0
        for bi in range(nb):
            for bj in range(nb):
                g = 0.0
                for a in range(3):
                    g += (bcentre[k, bi, bj, a] - contact[e, a]) ** 2
                rad = bradius[k, bi, bj]
                if np.sqrt(g) > ball + rad:
                    continue
                bx = by = bz = 0.0  # the block's centre in the tool frame
                for a in range(3):
                    d = bcentre[k, bi, bj, a] - contact[e, a]
                    bx += d * rot[e, a, 0]
                    by += d * rot[e, a, 1]
                    bz += d * rot[e, a, 2]
                slack = rad + lmax[k, bi, bj]
                if abs(bx) > half[0] + slack or abs(by) > half[1] + slack:
                    continue  # no pixel of the block under the rectangle
                # a pixel's hull point rises at most its offset along z and its lift above -bz
                cand[nc] = bi * nb + bj
                bound[nc] = -bz + _z_extent(bplane[k, bi, bj], rad, rot, e) + lmax[k, bi, bj]
                nc += 1
        # the highest bound first: once a block's bound is reached, no later block can rise
        # higher (the same maximum as scanning every candidate)
        order = np.argsort(-bound[:nc])
        for t in range(nc):
            if found and bound[order[t]] <= best:
                break
            bi, bj = cand[order[t]] // nb, cand[order[t]] % nb
            for r in range(8 * bi, min(8 * bi + 8, R)):
                for c in range(8 * bj, min(8 * bj + 8, R)):
                    if not valid[k, r, c]:
                        continue
                    d2 = 0.0
                    for a in range(3):
                        d2 += (pos[k, r, c, a] - contact[e, a]) ** 2
                    if d2 > ball * ball:
                        continue
                    lx = ly = lz = 0.0
                    for a in range(3):
                        d = hull[k, r, c, a] - contact[e, a]
                        lx += d * rot[e, a, 0]
                        ly += d * rot[e, a, 1]
                        lz += d * rot[e, a, 2]
                    if abs(lx) <= half[0] and abs(ly) <= half[1]:
                        found = True
                        best = max(best, -lz)
        if limit <= 0 or not found:
            out[e] = 0.0
        else:
            rise = max(0.0, best - lift[e])
            out[e] = min(max(rise + press_depth - limit, 0.0), rise)


def block_spheres(pos: np.ndarray, valid: np.ndarray, size: int = 8
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Bounding spheres of the valid pixels of each ``size`` x ``size`` block of rasters
    ``pos`` (K, R, R, 3), ``valid`` (K, R, R): centres (K, nb, nb, 3) and radii (K, nb, nb)
    (-inf where a block holds no valid pixel: never reached)."""
    K, R = valid.shape[:2]
    nb = -(-R // size)
    centre = np.zeros((K, nb, nb, 3))
    radius = np.full((K, nb, nb), -np.inf)
    for bi in range(nb):
        for bj in range(nb):
            p = pos[:, size * bi:size * bi + size, size * bj:size * bj + size].reshape(K, -1, 3)
            w = valid[:, size * bi:size * bi + size, size * bj:size * bj + size].reshape(K, -1)
            for k in np.flatnonzero(w.any(1)):
                c = p[k, w[k]].mean(0)
                centre[k, bi, bj] = c
                radius[k, bi, bj] = np.linalg.norm(p[k, w[k]] - c, axis=1).max()
    return centre, radius


def block_planes(pos: np.ndarray, valid: np.ndarray, centre: np.ndarray, size: int = 8
                 ) -> np.ndarray:
    """Per ``size`` x ``size`` block of rasters ``pos`` (K, R, R, 3), ``valid`` (K, R, R)
    with centres ``centre`` (:func:`block_spheres`): (K, nb, nb, 5), the unit normal of the
    plane that fits its valid pixels best (least squares), the largest distance of a pixel
    from the centre within that plane and the largest distance off it. A pixel's offset from
    the centre along any unit z is then at most rho sin(angle between normal and z) + off."""
    K, R = valid.shape[:2]
    nb = -(-R // size)
    out = np.zeros((K, nb, nb, 5))
    out[..., 2] = 1.0
    for k, bi, bj in np.ndindex(K, nb, nb):
        sl = (k, slice(size * bi, size * bi + size), slice(size * bj, size * bj + size))
        d = pos[sl][valid[sl]] - centre[k, bi, bj]
        if len(d) == 0:
            continue
        n = np.linalg.svd(d, full_matrices=False)[2][-1] if len(d) >= 3 else np.array(
            [0.0, 0.0, 1.0])
        off = d @ n
        out[k, bi, bj] = (*n, np.linalg.norm(d - off[:, None] * n, axis=1).max(),
                          np.abs(off).max())
    return out


try:
    from numba import njit

    prange = kernels.prange  # noqa: F811  (the loops read it when they are compiled)
    if kernels.ENABLED:
        _par = dict(cache=True, error_model="numpy", parallel=kernels.PARALLEL)
        _to_tool = njit(cache=True, inline="always")(_to_tool)  # noqa: F811
        _z_extent = njit(cache=True, inline="always")(_z_extent)  # noqa: F811
        _patch_block = njit(cache=True, error_model="numpy")(_patch_block)  # called jitted
        _patch_env = njit(cache=True, inline="always", error_model="numpy")(_patch_env)
        _patch_kernel = njit(**_par)(_patch_loop)
        _retreat_kernel = njit(**_par)(_retreat_loop)
        _rows_kernel = njit(**_par)(_rows_loop)
        from cpp_rl.contact.flex.kernel import outline_one
        from cpp_rl.kernels.press import frame_one, update_one

        _press_kernel = njit(**_par)(_press_loop)
    else:
        _patch_kernel, _retreat_kernel, _rows_kernel = _patch_loop, _retreat_loop, _rows_loop
        _press_kernel = None  # press_into needs the kernels
except ImportError:  # pragma: no cover - numba is a dependency
    _patch_kernel, _retreat_kernel, _rows_kernel = _patch_loop, _retreat_loop, _rows_loop
    _press_kernel = None


def _patch_into(points, on, origin, rot, S, reach, blocks, obj, pos, valid, band, pitch,
                skip) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Run the pixel rule's kernel for :func:`patch_pixels` / :func:`patch_blocks`: per env
    its touched blocks (cand (N, nb^2) int64 and hits (N, nb^2, 64) bool, the first count (N,)
    rows of each env filled; the rows are a scratch kept between calls)."""
    n, nb = len(points), blocks[1].shape[1]
    cand, count = np.empty((n, nb * nb), np.int64), np.zeros(n, np.int64)
    hits = hits_scratch(n, nb * nb)
    if n:
        if skip is None:
            skip = np.zeros((n, nb, nb), bool)
        f64 = lambda a: np.ascontiguousarray(a, np.float64)  # noqa: E731
        _patch_kernel(f64(points), np.ascontiguousarray(on), f64(origin), f64(rot), f64(S),
                      float(reach), *blocks, np.ascontiguousarray(obj, np.int64),
                      pos, valid, float(band), f64(pitch), np.ascontiguousarray(skip), cand,
                      hits, count)
    return cand, hits, count


def patch_pixels(points: np.ndarray, on: np.ndarray, origin: np.ndarray, rot: np.ndarray,
                 S: np.ndarray, reach: float, blocks: tuple[np.ndarray, ...],
                 obj: np.ndarray, pos: np.ndarray, valid: np.ndarray, band: float,
                 pitch: np.ndarray, skip: np.ndarray | None = None
                 ) -> tuple[np.ndarray, np.ndarray]:
    """(N, R, R) bool: the pixels the task marks for contact ``points`` (N, V, 3, each press's
    handle frame) where ``on`` (N, V), handles at ``origin`` (N, 3) with axes ``rot``
    (N, 3, 3): :meth:`~cpp_rl.sim.wiping.WipingTask.touched_pixels`, batched; and (N, nb, nb)
    bool, the 8 x 8 blocks that hold a touched pixel. Only the pixel blocks (``blocks``: the
    spheres of :func:`block_spheres` and the planes of :func:`block_planes`) within ``reach``
    of the contact points ``S`` (N, 3) are searched (the task searches a ball around the
    contacts' mean that holds them), less those that ``skip`` (N, nb, nb) marks; ``pos``
    (K, R, R, 3), ``valid`` (K, R, R) and ``pitch`` (K,) are the objects' pixel points,
    domains and pixel sizes."""
    n, R = len(points), valid.shape[1]
    nb = blocks[1].shape[1]
    out = np.zeros((n, R, R), bool)
    flags = np.zeros((n, nb, nb), bool)
    _rows_kernel(*_patch_into(points, on, origin, rot, S, reach, blocks, obj, pos, valid, band,
                              pitch, skip), out, flags)
    return out, flags


def patch_blocks(points: np.ndarray, on: np.ndarray, origin: np.ndarray, rot: np.ndarray,
                 S: np.ndarray, reach: float, blocks: tuple[np.ndarray, ...],
                 obj: np.ndarray, pos: np.ndarray, valid: np.ndarray, band: float,
                 pitch: np.ndarray, skip: np.ndarray | None = None
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`patch_pixels` as the 8 x 8 blocks that hold a touched pixel (R a multiple of
    8): env (P,), block (P,) int64 (bi nb + bj), in increasing order, and hit (P, 64) bool
    (the kernel writes each env's touched blocks as rows: no (N, R, R) raster per call)."""
    n, R = len(points), valid.shape[1]
    if R % 8:
        raise CppRLError(f"patch_blocks needs a raster side that is a multiple of 8, got {R}; "
                         f"use patch_pixels")
    cand, hits, count = _patch_into(points, on, origin, rot, S, reach, blocks, obj, pos, valid,
                                    band, pitch, skip)
    filled = np.arange(cand.shape[1]) < count[:, None]  # (N, nb^2): env by env, in order
    env = np.repeat(np.arange(n, dtype=np.int64), count)
    return env, cand[filled], hits[filled]


def hull_grid(cfg, parts, h: float) -> HullGrid:
    """The :class:`HullGrid` of the hulls ``parts`` of ``cfg.object`` at spacing ``h``, cached
    on disk (a few seconds to half a minute per object to build)."""
    from cpp_rl.io import cache_root, digest, save_npz_atomic

    key = digest(GRID_VERSION, float(h), *[np.asarray(v, np.float64) for v, _ in parts])
    path = cache_root(cfg.cache_dir) / "hullgrid" / f"grid-{key}.npz"
    if cfg.use_cache and path.is_file():
        z = np.load(path)
        return HullGrid(torch.as_tensor(z["values"]), torch.as_tensor(z["origin"]),
                        float(z["h"]), float(z["reach"]))
    grid = HullGrid.from_surface(HullSurface.from_hulls(parts), h)
    if cfg.use_cache:
        save_npz_atomic(path, values=grid.values.numpy(), origin=grid.origin.numpy(),
                        h=grid.h, reach=grid.reach)
    return grid


def load_basis(choice: str | None) -> torch.Tensor | None:
    """The reduced basis (3 n_free, m) of ``contact.flex.basis``: ``shipped``
    (``cpp_rl/contact/flex/basis.npz``, the file ``benchmarks/calibration/flex_basis.py``
    writes), a path, or None (the full solve)."""
    if not choice:
        return None
    path = SHIPPED_BASIS if choice == "shipped" else Path(choice)
    if not path.is_file():
        raise ConfigError(f"contact.flex.basis: no basis file {path}; build one with "
                          f"`python -m benchmarks.calibration.flex_basis --out {path}` or use "
                          f"'shipped'")
    return torch.as_tensor(np.load(path)["basis"], dtype=torch.float64)


class FlexContact:
    """Contact backend: the batched quasi-static flex sponge (module docstring).

    Solves each press (``contact=flex_solve``) until :meth:`use_tables` gives it outline
    tables to read instead (``contact=flex``).

    Args:
        cfgs: one config per object (its ``object``, ``sponge`` and ``contact`` groups).
        geometries: the objects' geometry, same order.
        object_index: the object of each env slot.
        basis: the reduced basis (:func:`load_basis`); None solves all 72 node coordinates
            in torch (slow: the reference), else the compiled reduced solve.
        step_iterations: Newton steps per env step, from the slot's last state.
        grid_spacing: the hull grid's spacing (m).
        margin: vertices this close (m) to the hulls are contacts.
        stiffness: the contact's penalty stiffness (N/m).
    """

    def __init__(self, cfgs: Sequence, geometries: Sequence, object_index: Sequence[int],
                 basis: torch.Tensor | None = None, step_iterations: int = 3,
                 grid_spacing: float = 0.002, margin: float = MARGIN,
                 stiffness: float = STIFFNESS) -> None:
        from cpp_rl.contact.footprint import FootprintContact
        from cpp_rl.sim.build import object_hulls
        from cpp_rl.sim.wiping import WipingTask

        if len(cfgs) != len(geometries) or not cfgs:
            raise ConfigError("FlexContact needs one config per geometry (and at least one)")
        if step_iterations < 1:
            raise ConfigError(f"contact.flex.iterations={step_iterations}: at least one "
                              f"Newton step a control step")
        spec, contact = cfgs[0].sponge, cfgs[0].contact
        if contact.press != "position":
            raise ConfigError(f"contact.press={contact.press}: the flex backends solve the "
                              f"position press (the paper's Eq. 5) only; set "
                              f"contact.press=position, or use contact=footprint, whose "
                              f"parameters are calibrated for the force press")
        if spec.dof not in INTERP_ORDER:
            raise ConfigError(f"sponge.dof={spec.dof!r}: the flex backends solve MuJoCo's "
                              f"interpolated flex; use sponge.dof=quadratic or trilinear")
        if any(c.sponge != spec or c.contact != contact for c in cfgs):
            raise ConfigError("the flex backends press one sponge the same way on every "
                              "object: give the objects the same sponge and contact configs")
        self.resolution = geometries[0].raster.resolution
        if any(g.raster.resolution != self.resolution for g in geometries):
            raise ConfigError("all objects of a batch need the same raster resolution")
        self.object_index = torch.as_tensor(list(object_index), dtype=torch.long)
        self.step_iterations, self.margin = int(step_iterations), float(margin)
        self.spec, self.contact = spec, contact
        self.tasks, self.grids = [], []
        for cfg, geometry in zip(cfgs, geometries):
            parts = object_hulls(cfg)[0].parts
            self.tasks.append(WipingTask(geometry, parts, cfg.sponge, cfg.contact))
            self.grids.append(hull_grid(cfg, parts, grid_spacing))
        self.model = BatchedSponge(spec, contact_stiffness=stiffness)
        if basis is not None and (basis.ndim != 2 or basis.shape[0] != len(self.model.dofs)):
            raise ConfigError(f"contact.flex.basis: a basis of shape {tuple(basis.shape)} does "
                              f"not fit this sponge ({len(self.model.dofs)} free node "
                              f"coordinates); rebuild it with benchmarks/calibration/"
                              f"flex_basis.py")
        self.model.basis = basis
        self.model.rest_jacobian = basis is not None
        self.kernel = ReducedKernel(self.model, self.grids) if basis is not None else None
        # the seated tool frames, sampled on the raster as the footprint model samples them
        self.frames = FootprintContact.from_config(cfgs[0], geometries)
        self._press_work: dict[int, tuple] = {}  # press_into's kernel arguments per batch size
        self.pos = np.stack([np.asarray(g.raster.position, np.float64) for g in geometries])
        self.valid = np.stack([np.asarray(g.raster.valid) for g in geometries])
        self.hull = np.stack([t.raster.position + t.raster.normal * t.hull_lift[..., None]
                              for t in self.tasks]).astype(np.float64)
        self.lift = np.stack([t.hull_lift for t in self.tasks]).astype(np.float64)
        self.pitch = np.array([t.pitch for t in self.tasks])
        self.half = np.asarray(spec.size[:2], np.float64) / 2
        self.ball = float(np.linalg.norm(self.half)) + 1e-3  # the task's press-limit ball
        # every pixel the patch can reach lies within the sponge's half diagonal (grown by its
        # deformation, a vertex radius and the depth band) of the contact point S
        self.reach = 0.5 * float(np.linalg.norm(spec.size)) + 0.01 + float(contact.contact_band)
        centre, radius = block_spheres(self.pos, self.valid)
        self.blocks = (centre, radius, block_planes(self.pos, self.valid, centre))
        # per 8 x 8 block, how far its pixels' hull points stand off their mesh points
        nb = self.blocks[1].shape[1]
        lift = np.zeros((len(self.lift), 8 * nb, 8 * nb))
        lift[:, :self.resolution, :self.resolution] = np.linalg.norm(self.hull - self.pos,
                                                                     axis=-1) * self.valid
        self.lmax = np.ascontiguousarray(lift.reshape(len(lift), nb, 8, nb, 8).max((2, 4)))
        n = len(self.object_index)
        # each slot's state: its modal coordinates and damping (compiled solve) or its nodes
        if self.kernel is not None:
            self.q, self.lam = np.zeros((n, self.kernel.m)), np.full(n, 1e-6)
        else:
            self.nodes = self.model.rest.expand(n, -1, -1).clone()
        self.tables: OutlineTables | None = None

    def use_tables(self, tables: OutlineTables | None) -> None:
        """Read every press from ``tables``, the outline tables of this backend's objects
        (:func:`cpp_rl.contact.flex.tables.outline_tables`): the contacts' outline interpolated
        at each pose and the pixel rule on it; a press then needs neither the press limit nor
        the sponge's state, so the slots keep none. None: solve each press again."""
        if tables is not None and len(tables.values) != len(self.tasks):
            raise ConfigError(f"outline tables of {len(tables.values)} objects for a backend of "
                              f"{len(self.tasks)}; build them for this backend")
        if tables is not None and tables.resolution != self.resolution:
            raise ConfigError(f"outline tables of a {tables.resolution}-pixel raster for a "
                              f"backend of {self.resolution}; build them for this backend")
        self.tables = tables
        self._press_work.clear()  # press_into's arguments name the tables

    # ------------------------------------------------------------------ poses
    def targets(self, obj: np.ndarray, poses: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Handle positions (N, 3), axes (N, 3, 3) and contact points S (N, 3): the task's
        :meth:`~cpp_rl.sim.wiping.WipingTask.mocap_target` with the frames sampled on the
        raster (:func:`handle_targets` is the task's own, pose by pose)."""
        S, T = (t.numpy() for t in self.frames.tool_frames(torch.as_tensor(obj),
                                                           torch.as_tensor(poses)))
        ij = uv_to_pixel(poses[:, :2], self.resolution)
        lift = self.lift[obj, ij[:, 0], ij[:, 1]]
        retreat = self.retreat(obj, S, T, lift)
        depth = self.contact.press_depth - lift - retreat
        return S + T[:, :, 2] * (depth - self.spec.thickness)[:, None], T, S

    def retreat(self, obj: np.ndarray, S: np.ndarray, T: np.ndarray, lift: np.ndarray
                ) -> np.ndarray:
        """The press limit's back-off (N,) at contact points ``S`` (N, 3) with tool frames
        ``T`` (N, 3, 3) and hull lifts ``lift`` (N,) there: the task's
        :meth:`~cpp_rl.sim.wiping.WipingTask.press_retreat`, batched."""
        out = np.zeros(len(obj))
        _retreat_kernel(np.ascontiguousarray(S, np.float64), np.ascontiguousarray(T, np.float64),
                        np.ascontiguousarray(lift, np.float64), *self.blocks,
                        np.ascontiguousarray(obj, np.int64), self.pos, self.hull, self.lmax,
                        self.valid, self.half, self.ball, float(self.contact.press_depth),
                        float(self.contact.max_compression), out)
        return out

    # ------------------------------------------------------------------ solve
    def _solve(self, obj, origin, rot, slots: np.ndarray | None, warm: bool):
        """Contact points (N, V, 3, handle frame) and which count (N, V): pressed along the
        approach, or (``warm``) moved on from the last states of the slots ``slots`` (N,),
        which then keep their new states (``slots`` None: a still press, nothing kept)."""
        grav = np.einsum("bji,j->bi", rot, GRAVITY)
        if self.kernel is None:
            return self._solve_torch(obj, origin, rot, grav, slots, warm)
        n, k = len(obj), self.kernel
        if warm:
            q, lam = self.q[slots], self.lam[slots]
            out = k.solve(q, lam, origin, rot, grav, np.zeros(n), self.step_iterations, obj)
        else:
            q, lam, out = self._approach(obj, origin, rot, grav)
        if slots is not None:
            self.q[slots], self.lam[slots] = q, lam
        return self._contacts(*out[2:])

    def _approach(self, obj, origin, rot, grav):
        """The compiled still press along the task's approach: modal coordinates (N, m),
        damping (N,) and the last solve's output (:meth:`ReducedKernel.solve`)."""
        n, k = len(obj), self.kernel
        q, lam = np.zeros((n, k.m)), np.full(n, 1e-6)
        for i in range(APPROACH_STEPS + 1):
            lift = np.full(n, self.contact.approach_height * (1 - i / APPROACH_STEPS))
            out = k.solve(q, lam, origin, rot, grav, lift,
                          FINAL_ITERATIONS if i == APPROACH_STEPS else STEP_ITERATIONS, obj)
        return q, lam, out

    def still_contacts(self, obj: np.ndarray, origin: np.ndarray, rot: np.ndarray
                       ) -> tuple[np.ndarray, np.ndarray]:
        """The still presses of handles at ``origin`` (N, 3) with axes ``rot`` (N, 3, 3) on
        objects ``obj`` (N,), solved along the task's approach, no slot's state touched: their
        contact points (N, V, 3, handle frame) and which of them count (N, V)."""
        return self._solve(np.asarray(obj, np.int64), origin, rot, None, warm=False)

    def _contacts(self, v, sd, nh):
        """Contact points (N, V, 3) and which count (N, V) of vertices ``v`` (handle frame)
        at hull distances ``sd`` with handle-frame normals ``nh``."""
        gap = sd - self.spec.radius  # as BatchedSponge.contacts, in numpy
        unit = nh / np.maximum(np.linalg.norm(nh, axis=-1, keepdims=True), 1e-12)
        return v - unit * (self.spec.radius + gap[..., None] / 2), gap < self.margin

    def _solve_torch(self, obj, origin, rot, grav, slots, warm):
        pts = torch.empty(len(obj), len(self.model.W), 3, dtype=self.model.dtype)
        on = torch.empty(len(obj), len(self.model.W), dtype=torch.bool)
        o, rt, g = torch.as_tensor(origin), torch.as_tensor(rot), torch.as_tensor(grav)
        for k in np.unique(obj):
            sel = obj == k
            t = torch.as_tensor(sel)
            if warm:
                st, _ = self.model.solve(self.grids[k], o[t], rt[t], g[t],
                                         self.nodes[slots[sel]],
                                         iterations=self.step_iterations)
            else:
                st = self.model.press(self.grids[k], o[t], rt[t], g[t],
                                      approach=self.contact.approach_height)
            if slots is not None:
                self.nodes[slots[sel]] = st.nodes
            pts[t], on[t] = self.model.contacts(st, self.margin)
        return pts.numpy(), on.numpy()

    def _press(self, object_index, poses, slots: np.ndarray | None, warm: bool):
        """Targets, solve and contacts of ``poses`` (:meth:`_solve`), or the contacts' outline
        read from the tables: (obj, S, origin, rot, pts, on), everything :meth:`_patches`
        needs."""
        obj, p = self._check(object_index, poses)
        if self.tables is not None:  # the outline, relative to S: no handle target needed
            tables = self.tables
            if tables.partial:
                tables.check(obj, p)
            S, T = (t.numpy() for t in self.frames.tool_frames(torch.as_tensor(obj),
                                                               torch.as_tensor(p)))
            n, K = len(obj), tables.outline
            pts, on = np.empty((n, K, 3)), np.empty((n, K), bool)
            outline_all(tables.values, tables.stride, self.resolution,
                         np.ascontiguousarray(p), obj, K, pts, on)
            return obj, S, S, np.ascontiguousarray(T, np.float64), pts, on
        origin, rot, S = self.targets(obj, p)
        pts, on = self._solve(obj, origin, rot, slots, warm)
        return obj, S, origin, rot, pts, on

    def _patches(self, obj, S, origin, rot, pts, on, skip=None, blocks=False) -> tuple:
        """The pixel rule on pressed contacts (:meth:`_press`'s output): (N, R, R) masks and
        (N, nb, nb) block flags (:func:`patch_pixels`), or with ``blocks`` the touched blocks
        env, block, hit (:func:`patch_blocks`), ``skip`` (N, nb, nb) left out."""
        rule = patch_blocks if blocks else patch_pixels
        got = rule(pts, on, origin, rot, S, self.reach, self.blocks, obj, self.pos, self.valid,
                   float(self.contact.contact_band), self.pitch, skip)
        return tuple(torch.from_numpy(a) for a in got)

    def _check(self, object_index, poses) -> tuple[np.ndarray, np.ndarray]:
        obj = torch.as_tensor(object_index).long().cpu().numpy().reshape(-1)
        p = torch.as_tensor(poses).detach().cpu().to(torch.float64).numpy().reshape(-1, 3)
        if len(obj) != len(p):
            raise CppRLError(f"{len(obj)} object indices for {len(p)} poses")
        if not np.isfinite(p).all():
            raise CppRLError("poses contain NaN or inf; pass finite (u, v, heading) poses")
        if len(obj) and (obj.min() < 0 or obj.max() >= len(self.tasks)):
            raise CppRLError(f"object index out of range 0..{len(self.tasks) - 1}")
        return obj, p

    def _slots(self, poses) -> np.ndarray:
        """The slots a step of ``poses`` (N, 3) moves: the first N."""
        n = len(torch.as_tensor(poses).reshape(-1, 3))
        if n > len(self.object_index):
            raise CppRLError(f"{n} poses for {len(self.object_index)} env slots")
        return np.arange(n)

    # ------------------------------------------------------------------ backend interface
    def press(self, object_index: torch.Tensor, poses: torch.Tensor) -> torch.Tensor:
        """Still presses of a batch of poses, no slot's state touched: (N, R, R) bool."""
        return self._patches(*self._press(object_index, poses, None, warm=False))[0]

    def reset(self, env_ids: torch.Tensor, object_index: torch.Tensor, poses: torch.Tensor
              ) -> torch.Tensor:
        """Press the sponge of slots ``env_ids`` (M,) at ``poses`` (M, 3). (M, R, R) bool."""
        slots = torch.as_tensor(env_ids).long().cpu().numpy().reshape(-1)
        return self._patches(*self._press(object_index, poses, slots, warm=False))[0]

    def touched(self, object_index: torch.Tensor, poses: torch.Tensor) -> torch.Tensor:
        """Move every slot's sponge to its pose (N, 3) from its last state. (N, R, R) bool."""
        return self._patches(*self._press(object_index, poses, self._slots(poses), warm=True))[0]

    @property
    def has_blocks(self) -> bool:
        """Whether :meth:`touched_blocks` serves the coverage env (R a multiple of 8)."""
        return self.resolution % 8 == 0

    def touched_blocks(self, object_index: torch.Tensor, poses: torch.Tensor,
                       skip: torch.Tensor | None = None
                       ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """:meth:`touched` as 8 x 8 blocks, as
        :meth:`~cpp_rl.contact.footprint.FootprintContact.touched_blocks` returns them (env
        (P,), block (P,), hit (P, 64) bool), ``skip`` (N, NB) bool blocks left out (the
        coverage env's finished ones). The sponge moves on as in :meth:`touched`."""
        nb = self.resolution // 8
        sk = None if skip is None else torch.as_tensor(skip).cpu().numpy().reshape(-1, nb, nb)
        pressed = self._press(object_index, poses, self._slots(poses), warm=True)
        return self._patches(*pressed, skip=sk, blocks=True)

    def _press_args(self, n: int) -> tuple:
        """:meth:`press_into`'s kernel arguments for ``n`` envs other than the poses and the
        env's state, kept per backend and batch size (built once: a step's call then costs a
        lookup, not some 20 array views and allocations): the frames' arrays, the outline
        tables, the pixel rule's and the block update's. Their scratch arrays are written
        before they are read in each call, except the update's marks, which the kernel leaves
        clear."""
        args = self._press_work.get(n)
        if args is None:
            tables = self.tables
            K = tables.outline
            nb = self.blocks[1].shape[1]
            R, pos, nrm, jac, seat = self.frames.frame_terms
            seat = np.zeros((0, 3)) if seat is None else seat.numpy()
            head = (R, pos.numpy(), nrm.numpy(), jac.numpy(), seat)
            work = (np.empty((n, 6, 3)), np.empty((n, 3)), np.empty((n, 3, 3)), tables.values,
                    tables.stride, K, np.empty((n, K, 3)), np.empty((n, K), bool))
            rule = (float(self.reach), *self.blocks, self.pos, self.valid,
                    float(self.contact.contact_band), self.pitch)
            blockwork = (np.empty((n, nb, nb), bool), np.empty((n, nb * nb), np.int64),
                         hits_scratch(n, nb * nb))
            if len(self._press_work) > 4:
                self._press_work.clear()
            args = self._press_work[n] = (head, work, rule, blockwork,
                                          mark_scratch(n, nb * nb))
        return args

    def press_into(self, object_index: torch.Tensor, poses: torch.Tensor,
                   state: BlockState) -> tuple[torch.Tensor, torch.Tensor] | None:
        """Press every pose straight into a coverage env's block state, as
        :meth:`~cpp_rl.contact.footprint.FootprintContact.press_into` does, on outline tables
        (:meth:`use_tables`; None otherwise, or without the numba kernels: the env then takes
        :meth:`touched_blocks`). One parallel pass over the envs runs what
        :meth:`touched_blocks` runs (frame, outline, pixel rule; the env's finished blocks
        skipped) and the env's update, with the same results bit for bit. The poses are the
        env's own (finite, indices in range): only partial tables are checked."""
        n = len(object_index)
        if not (self.tables is not None and _press_kernel is not None and self.has_blocks and n
                and kernels.available(poses)):
            return None
        obj = object_index.long().contiguous().numpy()
        p = poses.to(torch.float64).contiguous().numpy()
        if self.tables.partial:
            self.tables.check(obj, p)
        cov, valid, done, tv_blk, tv_e, tv_b, area_b = (t.numpy() for t in state)
        new_area, new_count = np.zeros(n, np.float32), np.zeros(n, np.float32)
        head, work, rule, blockwork, mark = self._press_args(n)
        _press_kernel(p, obj, *head, *work, *rule, *blockwork, cov, valid, done, tv_blk, tv_e,
                      tv_b, area_b, new_area, new_count, mark)
        return torch.from_numpy(new_area), torch.from_numpy(new_count)


def make_flex_solve(cfg, geometries: Sequence, object_index: Sequence[int],
                    device: str = "cpu") -> FlexContact:
    """The backend of ``contact=flex_solve`` (the registry's factory) for ``geometries`` (one
    config for all): the solve in ``contact.flex.basis`` with ``contact.flex.iterations``
    Newton steps a control step. It runs on the CPU (``device`` is not used)."""
    flex = cfg.contact.flex
    return FlexContact([cfg] * len(geometries), geometries, object_index,
                       basis=load_basis(flex.basis), step_iterations=int(flex.iterations))


__all__ = ["FlexContact", "block_planes", "block_spheres", "handle_targets", "hull_grid",
           "load_basis", "make_flex_solve", "patch_blocks", "patch_pixels", "task_patch"]
