"""The flex model's reduced solve and its outline-table reads as compiled loops (numba).

:class:`~cpp_rl.contact.flex.solve.BatchedSponge` with a :attr:`basis` and
:attr:`rest_jacobian` set solves every press in ``m`` modal coordinates ``q`` (the free nodes'
displacement from rest is ``basis @ q``); in torch that is still a few hundred small batched
operations an iteration, whose fixed costs dominate at the env's batch sizes. This kernel runs
the same arithmetic press by press (in parallel over the presses): the hull grid's trilinear
distance and blended normal at the 105 vertices, the penalty contact, MuJoCo's corotational
elastic force in closed form and the Levenberg-Marquardt step on the ``m x m`` reduced
system (the pixel rule that follows is :func:`cpp_rl.contact.flex.backend.patch_pixels`).
Hand-written because no library fuses a tiny per-press nonlinear solve; the torch path stays
the reference (the tests check that both give the same presses).

The outline tables (:mod:`cpp_rl.contact.flex.tables`) are read here too: :func:`_table_q`
interpolates one pose's row of a table trilinearly over its lattice of poses, and
:func:`outline_all` turns the rows into the contact outline that the pixel rule takes.
"""

from __future__ import annotations

import numpy as np
import torch

from cpp_rl import kernels
from cpp_rl.contact.flex.solve import MAX_STEP

try:
    from numba import njit
except ImportError:  # pragma: no cover - numba is a dependency
    njit = None

prange = kernels.prange


def _jit(**kw):
    def wrap(fn):
        return njit(cache=True, error_model="numpy", **kw)(fn) if njit is not None else fn
    return wrap


@_jit(inline="always")
def _lookup(grid, shape, origin, h, reach, p, out):
    """Trilinear signed distance and blended unit normal of one grid at point ``p`` (3,):
    ``out`` = (sd, nx, ny, nz); :meth:`HullGrid.lookup`. ``grid`` (X Y Z, 4) holds the
    distance and its central-difference gradient side by side: a corner is one read."""
    ux = (p[0] - origin[0]) / h
    uy = (p[1] - origin[1]) / h
    uz = (p[2] - origin[2]) / h
    ix, iy, iz = np.floor(ux), np.floor(uy), np.floor(uz)
    if not (0 <= ix < shape[0] - 1 and 0 <= iy < shape[1] - 1 and 0 <= iz < shape[2] - 1):
        out[0], out[1], out[2], out[3] = reach, 0.0, 0.0, 1.0
        return
    tx = min(max(ux - ix, 0.0), 1.0)
    ty = min(max(uy - iy, 0.0), 1.0)
    tz = min(max(uz - iz, 0.0), 1.0)
    sy, sz = shape[1] * shape[2], shape[2]
    base = int(ix) * sy + int(iy) * sz + int(iz)
    sd = nx = ny = nz = 0.0
    for a in range(2):
        wa = tx if a else 1.0 - tx
        for b in range(2):
            wb = ty if b else 1.0 - ty
            for d in range(2):
                w = wa * wb * (tz if d else 1.0 - tz)
                j = base + a * sy + b * sz + d
                sd += w * grid[j, 0]
                nx += w * grid[j, 1]
                ny += w * grid[j, 2]
                nz += w * grid[j, 3]
    norm = max(np.sqrt(nx * nx + ny * ny + nz * nz), 1e-12)
    out[0], out[1], out[2], out[3] = sd, nx / norm, ny / norm, nz / norm


@_jit(inline="always")
def _vertex_position(vi, q, origin, rot, lift, A, V0, v, pw):
    """Vertex ``vi`` at modal coordinates ``q``: its handle-frame position ``v[vi]`` and its
    world position ``pw`` (the handle ``lift`` above its target ``origin``, axes ``rot``)."""
    for d in range(3):
        s = V0[vi, d]
        for j in range(q.shape[0]):
            s += A[vi, d, j] * q[j]
        v[vi, d] = s
    lz = v[vi, 2] - lift
    for d in range(3):
        pw[d] = origin[d] + rot[d, 0] * v[vi, 0] + rot[d, 1] * v[vi, 1] + rot[d, 2] * lz


@_jit(inline="always")
def _vertex(vi, q, origin, rot, lift, A, V0, grid, shape, gorigin, h, reach, v, sd, nh, pw,
            out):
    """Vertex ``vi`` at modal coordinates ``q`` (:func:`_vertex_position`), the hull grid's
    distance ``sd[vi]`` and handle-frame normal ``nh[vi]`` there (``out``: the world-frame
    lookup)."""
    _vertex_position(vi, q, origin, rot, lift, A, V0, v, pw)
    _vertex_lookup(vi, rot, grid, shape, gorigin, h, reach, sd, nh, pw, out)


@_jit(inline="always")
def _vertex_lookup(vi, rot, grid, shape, gorigin, h, reach, sd, nh, pw, out):
    """The hull grid's distance ``sd[vi]`` and handle-frame normal ``nh[vi]`` at the world
    point ``pw`` of vertex ``vi``."""
    _lookup(grid, shape, gorigin, h, reach, pw, out)
    sd[vi] = out[0]
    for d in range(3):
        nh[vi, d] = rot[0, d] * out[1] + rot[1, d] * out[2] + rot[2, d] * out[3]


@_jit(inline="always")
def _inv3(X, out):
    """out = X^-1 (3 x 3, cofactors); returns det X."""
    c00 = X[1, 1] * X[2, 2] - X[1, 2] * X[2, 1]
    c01 = X[1, 2] * X[2, 0] - X[1, 0] * X[2, 2]
    c02 = X[1, 0] * X[2, 1] - X[1, 1] * X[2, 0]
    det = X[0, 0] * c00 + X[0, 1] * c01 + X[0, 2] * c02
    out[0, 0], out[1, 0], out[2, 0] = c00 / det, c01 / det, c02 / det
    out[0, 1] = (X[0, 2] * X[2, 1] - X[0, 1] * X[2, 2]) / det
    out[1, 1] = (X[0, 0] * X[2, 2] - X[0, 2] * X[2, 0]) / det
    out[2, 1] = (X[0, 1] * X[2, 0] - X[0, 0] * X[2, 1]) / det
    out[0, 2] = (X[0, 1] * X[1, 2] - X[0, 2] * X[1, 1]) / det
    out[1, 2] = (X[0, 2] * X[1, 0] - X[0, 0] * X[1, 2]) / det
    out[2, 2] = (X[0, 0] * X[1, 1] - X[0, 1] * X[1, 0]) / det
    return det


@_jit()
def _polar(F):
    """The rotation of the polar decomposition of ``F`` (3 x 3): Higham's scaled Newton
    iteration ``X <- (z X + X^-T / z) / 2`` (quadratic, a few iterations to round-off);
    the SVD (:func:`~cpp_rl.contact.flex.solve.polar_rotation`) where ``det F <= 0``."""
    X = F.copy()
    inv = np.empty((3, 3))
    for _ in range(30):
        det = _inv3(X, inv)
        if not det > 0:
            U, _, Vt = np.linalg.svd(F)
            R = U @ Vt
            if np.linalg.det(R) < 0:
                for a in range(3):
                    U[a, 2] = -U[a, 2]
                R = U @ Vt
            return R
        z = np.sqrt(np.sqrt(np.sum(inv * inv) / np.sum(X * X)))
        change = 0.0
        for a in range(3):
            for b in range(3):
                new = 0.5 * (z * X[a, b] + inv[b, a] / z)
                change = max(change, abs(new - X[a, b]))
                X[a, b] = new
        if change < 1e-15:
            break
    return X


@_jit()
def _evaluate(q, origin, rot, grav, lift, k, c, grid4, shapes, origins, hs, offs,
              x, v, sd, nh, fc, dfc, r):
    """Reduced force ``r`` (m,) at modal coordinates ``q`` and what the step needs: nodes
    ``x`` (n, 3), vertices ``v`` (V, 3), distances ``sd``, handle-frame normals ``nh``,
    contact forces ``fc`` and slopes ``dfc`` (V,). ``c``: the packed constants (see
    :class:`ReducedKernel`)."""
    rest, phin, A, V0, K, G, c0, Mg, params, free = c
    radius, engage, stiff, onset, reach = params[0], params[1], params[2], params[3], params[4]
    n, m = rest.shape[0], q.shape[0]
    nf = phin.shape[0]
    for i in range(n):
        x[i, 0], x[i, 1], x[i, 2] = rest[i, 0], rest[i, 1], rest[i, 2]
    for f in range(nf):
        i = free[f]
        for d in range(3):
            s = 0.0
            for j in range(m):
                s += phin[f, d, j] * q[j]
            x[i, d] += s
    for j in range(m):
        r[j] = Mg[j, 0] * grav[0] + Mg[j, 1] * grav[1] + Mg[j, 2] * grav[2]
    # contacts
    pw = np.empty(3)
    out = np.empty(4)
    grid = grid4[offs[k]:offs[k + 1]]
    for vi in range(V0.shape[0]):
        _vertex(vi, q, origin, rot, lift, A, V0, grid, shapes[k], origins[k], hs[k], reach,
                v, sd, nh, pw, out)
        sunk = radius + engage - out[0]
        if sunk > 0:
            if sunk < onset:
                fc[vi], dfc[vi] = stiff * sunk * sunk / (2 * onset), stiff * sunk / onset
            else:
                fc[vi], dfc[vi] = stiff * (sunk - onset / 2), stiff
            for j in range(m):
                r[j] += fc[vi] * (A[vi, 0, j] * nh[vi, 0] + A[vi, 1, j] * nh[vi, 1]
                                  + A[vi, 2, j] * nh[vi, 2])
        else:
            fc[vi], dfc[vi] = 0.0, 0.0
    # elasticity: R K (R^T (x - c) + c0 - x0), the polar rotation R of F at the centre
    cm = np.zeros(3)
    for i in range(n):
        for d in range(3):
            cm[d] += x[i, d] / n
    F = np.zeros((3, 3))
    for i in range(n):
        for a in range(3):
            for b in range(3):
                F[a, b] += (x[i, a] - cm[a]) * G[i, b]
    R = _polar(F)
    e = np.empty(3 * n)
    for i in range(n):
        for d in range(3):
            s = 0.0
            for a in range(3):
                s += R[a, d] * (x[i, a] - cm[a])
            e[3 * i + d] = s + c0[d] - rest[i, d]
    fp = K @ e
    for f in range(nf):
        i = free[f]
        for a in range(3):
            fa = R[a, 0] * fp[3 * i] + R[a, 1] * fp[3 * i + 1] + R[a, 2] * fp[3 * i + 2]
            for j in range(m):
                r[j] += phin[f, a, j] * fa


@_jit()
def _solve_one(q, lam, origin, rot, grav, lift, iters, k, c, grid4, shapes, origins,
               hs, offs, H0, max_step, x, v, sd, nh, fc, dfc):
    """``iters`` Levenberg-Marquardt steps of one press from ``q``; returns (lam, |r|_inf)."""
    m = q.shape[0]
    phin, A = c[1], c[2]
    nf = phin.shape[0]
    r = np.empty(m)
    _evaluate(q, origin, rot, grav, lift, k, c, grid4, shapes, origins, hs, offs,
              x, v, sd, nh, fc, dfc, r)
    norm = np.sqrt(np.sum(r * r))
    qt, rt = np.empty(m), np.empty(m)
    xt, vt = np.empty_like(x), np.empty_like(v)
    sdt, nht = np.empty_like(sd), np.empty_like(nh)
    fct, dfct = np.empty_like(fc), np.empty_like(dfc)
    Bv = np.empty(m)
    for _ in range(iters):
        H = H0.copy()
        for j in range(m):
            H[j, j] += 1e-3
        for vi in range(v.shape[0]):
            if dfc[vi] > 0:
                for j in range(m):
                    Bv[j] = (A[vi, 0, j] * nh[vi, 0] + A[vi, 1, j] * nh[vi, 1]
                             + A[vi, 2, j] * nh[vi, 2])
                for a in range(m):
                    for b in range(m):
                        H[a, b] += dfc[vi] * Bv[a] * Bv[b]
        for j in range(m):
            H[j, j] += lam * abs(H[j, j])
        dq = np.linalg.solve(H, r)
        big = 0.0
        for f in range(nf):
            for d in range(3):
                s = 0.0
                for j in range(m):
                    s += phin[f, d, j] * dq[j]
                big = max(big, abs(s))
        scale = max_step / big if big > max_step else 1.0
        for j in range(m):
            qt[j] = q[j] + dq[j] * scale
        _evaluate(qt, origin, rot, grav, lift, k, c, grid4, shapes, origins, hs, offs,
                  xt, vt, sdt, nht, fct, dfct, rt)
        nt = np.sqrt(np.sum(rt * rt))
        if nt < norm:
            lam = max(lam / 3, 1e-9)
            q[:] = qt
            r[:] = rt
            x[:] = xt
            v[:] = vt
            sd[:] = sdt
            nh[:] = nht
            fc[:] = fct
            dfc[:] = dfct
            norm = nt
        else:
            lam = min(lam * 4, 1e6)
    return lam, np.max(np.abs(r))


@_jit(parallel=kernels.PARALLEL)
def _solve_all(q, lam, res, origin, rot, grav, lift, iters, obj, c, grid4, shapes,
               origins, hs, offs, H0, max_step, X, Vv, SD, NH):
    n = q.shape[0]
    for e in prange(n):
        fc = np.empty(Vv.shape[1])
        dfc = np.empty(Vv.shape[1])
        lam[e], res[e] = _solve_one(q[e], lam[e], origin[e], rot[e], grav[e], lift[e], iters,
                                    obj[e], c, grid4, shapes, origins, hs, offs, H0,
                                    max_step, X[e], Vv[e], SD[e], NH[e], fc, dfc)


@_jit(inline="always")
def _table_q(table, stride, R, pose, q):
    """``q`` (m,): the row of ``pose`` (u, v, heading) interpolated in one object's table
    ``table`` (L, L, H, m) (:mod:`cpp_rl.contact.flex.tables`): trilinear over the lattice
    (every ``stride``-th pixel centre of an R x R raster, clamped at its edges) and the H
    headings (periodic)."""
    L, H, m = table.shape[0], table.shape[2], table.shape[3]
    a0, b0 = 0, 0
    ta, tb = 0.0, 0.0
    for axis in range(2):
        f = ((pose[axis] + 1.0) * 0.5 * R - 0.5) / stride
        f = min(max(f, 0.0), L - 1.0)
        i = min(int(f), L - 2)
        if axis == 0:
            a0, ta = i, f - i
        else:
            b0, tb = i, f - i
    fh = (pose[2] + np.pi) / (2.0 * np.pi) * H
    hf = np.floor(fh)
    th = fh - hf
    h0 = ((int(hf) % H) + H) % H
    h1 = (h0 + 1) % H
    for j in range(m):
        q[j] = 0.0
    for a in range(2):
        wa = ta if a else 1.0 - ta
        for b in range(2):
            wb = tb if b else 1.0 - tb
            for c in range(2):
                w = wa * wb * (th if c else 1.0 - th)
                if w == 0.0:
                    continue
                row = table[a0 + a, b0 + b, h1 if c else h0]
                for j in range(m):
                    q[j] += w * row[j]


@_jit(inline="always")
def outline_one(e, tables, stride, R, poses, obj, K, pts, on):
    """Press e's contact outline (:func:`outline_all`)."""
    row = np.empty(tables.shape[-1])
    _table_q(tables[obj[e]], stride, R, poses[e], row)
    w = row[2 * K + 2]
    for j in range(K):
        on[e, j] = w >= 0.5
        if w >= 0.5:  # else no contacts (and w may be 0): the points are not read
            pts[e, j, 0] = row[j] / w
            pts[e, j, 1] = row[K + j] / w
            pts[e, j, 2] = row[2 * K + (j > 0)] / w


@_jit(parallel=kernels.PARALLEL)
def outline_all(tables, stride, R, poses, obj, K, pts, on):
    """Every press's contact outline read from its object's outline table
    (:func:`cpp_rl.contact.flex.tables.outline_rows`: rows ``has * (x (K), y (K), z low,
    z high)`` and ``has``), as the points the pixel rule takes (tool frame, relative to S):
    ``pts`` (N, K, 3) the K support points, the first at the depth range's low end and the
    others at its high end (the rule reads only the range of the points' depths), ``on``
    (N, K) all True where the weighted entries with contacts make up at least half the
    weight, else all False. Interpolating the rows trilinearly and dividing by the weight of
    ``has`` averages each support point over the entries with contacts."""
    for e in prange(poses.shape[0]):
        outline_one(e, tables, stride, R, poses, obj, K, pts, on)


class ReducedKernel:
    """The packed constants of a reduced :class:`BatchedSponge` and its hull grids, and the
    compiled solve over a batch (:meth:`solve`; the same steps as ``BatchedSponge.solve``
    with ``basis`` and ``rest_jacobian``)."""

    def __init__(self, model, grids) -> None:
        if model.basis is None:
            raise ValueError("ReducedKernel needs a BatchedSponge with a basis")
        P = model.basis.to(torch.float64).numpy()
        free = model.free.numpy()
        nf, m = len(free), P.shape[1]
        phin = np.ascontiguousarray(P.reshape(nf, 3, m))
        W = model.W.numpy()
        A = np.ascontiguousarray(np.einsum("vf,fdj->vdj", W[:, free], phin))
        rest = model.rest.numpy().astype(np.float64)
        el = model.elastic
        Mg = np.einsum("f,fdj->jd", model.mass.numpy(), phin)
        params = np.array([model.spec.radius, model.engage, model.contact_stiffness,
                           model.onset, grids[0].reach])
        self.c = (rest, phin, A, W @ rest, el.K.numpy().astype(np.float64),
                  el.grads.numpy().astype(np.float64), el.rest_centre.numpy().astype(np.float64),
                  np.ascontiguousarray(Mg), params, free.astype(np.int64))
        self.H0 = np.ascontiguousarray(model.rest_stiffness().to(torch.float64).numpy())
        sizes = [g.values.numel() for g in grids]
        self.offs = np.cumsum([0, *sizes]).astype(np.int64)
        self.grid4 = np.ascontiguousarray(np.concatenate(
            [np.stack([g.values.reshape(-1).numpy(), *[c.numpy() for c in g.gradients]], 1)
             for g in grids]), np.float64)
        self.shapes = np.array([g.values.shape for g in grids], np.int64)
        self.origins = np.stack([g.origin.numpy() for g in grids]).astype(np.float64)
        self.hs = np.array([g.h for g in grids], np.float64)
        self.m, self.basis = m, P
        self.V = W.shape[0]
        self.n = rest.shape[0]

    def solve(self, q, lam, origin, rot, grav, lift, iters, obj, max_step=MAX_STEP):
        """``iters`` steps of every press in place on ``q`` (B, m) and ``lam`` (B,); returns
        the residuals (B,), nodes (B, n, 3), vertices (B, V, 3), distances (B, V) and
        handle-frame normals (B, V, 3)."""
        B = len(q)
        res = np.empty(B)
        X = np.empty((B, self.n, 3))
        Vv = np.empty((B, self.V, 3))
        SD = np.empty((B, self.V))
        NH = np.empty((B, self.V, 3))
        _solve_all(q, lam, res, np.ascontiguousarray(origin, np.float64),
                   np.ascontiguousarray(rot, np.float64), np.ascontiguousarray(grav, np.float64),
                   np.ascontiguousarray(lift, np.float64), int(iters),
                   np.ascontiguousarray(obj, np.int64), self.c, self.grid4, self.shapes,
                   self.origins, self.hs, self.offs, self.H0, float(max_step), X, Vv, SD, NH)
        return res, X, Vv, SD, NH
