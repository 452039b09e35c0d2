"""The footprint contact model's press in fused loops over the poses (numba).

The same float64 arithmetic as :class:`cpp_rl.contact.footprint.FootprintContact`'s torch
code, pose by pose, in the order of a press:

- :func:`tool_frames`: the contact points and tool frames (``FootprintContact._frames``);
- :func:`press_rise`: the press limit's search for the highest pixel under the sponge, a
  branch and bound over the raster's 8 x 8 blocks (``FootprintContact._retreat``);
- :func:`operators` and :func:`press_operators`: the per-pose operators, the latter with the
  press limit's back-off and the curl that follows from it (``FootprintContact._operators``,
  ``FootprintContact._pose_operators``);
- :func:`touched_blocks`: block culling and block evaluation
  (:meth:`cpp_rl.contact.footprint.FootprintContact.touched_blocks`);
- :func:`update_blocks`: the touched blocks pressed into the coverage environment's state
  (:meth:`cpp_rl.envs.coverage.CoverageEnv._update_blocks`);
- :func:`press_blocks`: all of the above per env in one parallel pass, straight into the env's
  state (:meth:`cpp_rl.contact.footprint.FootprintContact.press_into`), so that no tensors
  pass between the steps.

:func:`frame_one` and :func:`update_one` (one pose's frame, one env's update) are also the
per-env steps of other backends' fused presses (the flex backend's outline press).
"""

from __future__ import annotations

import math

import numpy as np
import torch

from cpp_rl.kernels.base import PARALLEL, hits_scratch, jit, mark_scratch, prange

__all__ = ["frame_one", "operators", "press_blocks", "press_operators", "press_rise",
           "tool_frames", "touched_blocks", "update_blocks", "update_one"]


@jit(inline="always")
def frame_one(e, p, obj, r, pos, nrm, jac, seat, s_out, T_out, work):
    """Pose e's contact point ``s_out[e]`` (3,) and tool frame ``T_out[e]`` (3, 3, columns
    x, y, z) float64, as :func:`tool_frames` computes them for every pose: the bilinear S,
    normal and seated normal at the pose's UV point, the heading's tangent, the frame. ``p``
    (N, 3) float64 poses, ``obj`` (N,) objects, ``r`` the raster side; ``pos``, ``nrm``
    (K R R, 3), ``jac`` (K R R, 3, 2) and ``seat`` (K R R, 3, or (0, 3): no seated tool)
    float64 per pixel; ``work`` (N, 6, 3) holds each pose's vectors (no allocation in the
    loop). Inlined into the calling kernel; import it as a module-level global there."""
    sp, n, m, t, y, ys = work[e, 0], work[e, 1], work[e, 2], work[e, 3], work[e, 4], \
        work[e, 5]
    base = obj[e] * r * r
    uv0 = (min(max(p[e, 0], -1.0), 1.0) + 1.0) * (0.5 * r)
    uv1 = (min(max(p[e, 1], -1.0), 1.0) + 1.0) * (0.5 * r)
    lo0 = min(max(math.floor(uv0 - 0.5), 0.0), r - 2.0)
    lo1 = min(max(math.floor(uv1 - 0.5), 0.0), r - 2.0)
    fu = min(max(uv0 - 0.5 - lo0, 0.0), 1.0)
    fv = min(max(uv1 - 0.5 - lo1, 0.0), 1.0)
    c00 = base + int(lo1) * r + int(lo0)
    idx = (c00, c00 + 1, c00 + r, c00 + r + 1)
    w = ((1 - fu) * (1 - fv), fu * (1 - fv), (1 - fu) * fv, fu * fv)
    for d in range(3):
        sp[d] = n[d] = m[d] = 0.0
    for c in range(4):
        for d in range(3):
            sp[d] += w[c] * pos[idx[c], d]
            n[d] += w[c] * nrm[idx[c], d]
            if seat.shape[0]:
                m[d] += w[c] * seat[idx[c], d]
    nn = math.sqrt(n[0] ** 2 + n[1] ** 2 + n[2] ** 2)
    for d in range(3):
        n[d] /= nn
    near = base + int(min(max(math.floor(uv1), 0.0), r - 1.0)) * r + \
        int(min(max(math.floor(uv0), 0.0), r - 1.0))
    ch, sh = math.cos(p[e, 2]), math.sin(p[e, 2])
    for d in range(3):
        t[d] = jac[near, d, 0] * ch + jac[near, d, 1] * sh
    tn = t[0] * n[0] + t[1] * n[1] + t[2] * n[2]
    for d in range(3):
        t[d] -= tn * n[d]
    tt = max(math.sqrt(t[0] ** 2 + t[1] ** 2 + t[2] ** 2), 1e-12)
    for d in range(3):
        y[d] = t[d] / tt
    seated = False
    if seat.shape[0]:  # the seated tool: y projected onto the seated plane
        mm = max(math.sqrt(m[0] ** 2 + m[1] ** 2 + m[2] ** 2), 1e-12)
        for d in range(3):
            m[d] /= mm
        ym = y[0] * m[0] + y[1] * m[1] + y[2] * m[2]
        for d in range(3):
            ys[d] = y[d] - ym * m[d]
        norm = math.sqrt(ys[0] ** 2 + ys[1] ** 2 + ys[2] ** 2)
        if norm > 1e-9:
            seated = True
            for d in range(3):
                y[d] = ys[d] / max(norm, 1e-300)
    nz = m if seated else n  # z = -(the normal)
    z0, z1, z2 = -nz[0], -nz[1], -nz[2]
    x0, x1, x2 = y[1] * z2 - y[2] * z1, y[2] * z0 - y[0] * z2, y[0] * z1 - y[1] * z0
    for d in range(3):
        s_out[e, d] = sp[d]
    T_out[e, 0, 0], T_out[e, 1, 0], T_out[e, 2, 0] = x0, x1, x2
    T_out[e, 0, 1], T_out[e, 1, 1], T_out[e, 2, 1] = y[0], y[1], y[2]
    T_out[e, 0, 2], T_out[e, 1, 2], T_out[e, 2, 2] = z0, z1, z2


@jit(parallel=PARALLEL)
def _frames_kernel(p, obj, r, pos, nrm, jac, seat, s_out, T_out, work):
    """:func:`frame_one` for every pose."""
    for e in prange(p.shape[0]):
        frame_one(e, p, obj, r, pos, nrm, jac, seat, s_out, T_out, work)


def tool_frames(poses: torch.Tensor, obj: torch.Tensor, r: int, pos: torch.Tensor,
                nrm: torch.Tensor, jac: torch.Tensor, seat: torch.Tensor | None
                ) -> tuple[torch.Tensor, torch.Tensor]:
    """The footprint's contact points S (N, 3) and tool frames T (N, 3, 3) float64
    (:meth:`cpp_rl.contact.footprint.FootprintContact._frames`, the same float64 arithmetic
    per pose): poses (N, 3) float64, obj (N,) long, the K objects' per-pixel positions and
    normals (K R R, 3), Jacobians (K R R, 3, 2) and seated normals (or None) float64."""
    n = len(poses)
    s, T = np.empty((n, 3)), np.empty((n, 3, 3))
    seat_np = np.zeros((0, 3)) if seat is None else seat.numpy()
    _frames_kernel(poses.contiguous().numpy(), obj.contiguous().numpy(), int(r), pos.numpy(),
                   nrm.numpy(), jac.numpy(), seat_np, s, T, np.empty((n, 6, 3)))
    return torch.from_numpy(s), torch.from_numpy(T)


@jit(inline="always")
def _tool_xyz(dx, dy, dz, T, e):
    """A world offset (dx, dy, dz) in pose e's tool frame (the columns of T[e])."""
    return (dx * T[e, 0, 0] + dy * T[e, 1, 0] + dz * T[e, 2, 0],
            dx * T[e, 0, 1] + dy * T[e, 1, 1] + dz * T[e, 2, 1],
            dx * T[e, 0, 2] + dy * T[e, 1, 2] + dz * T[e, 2, 2])


@jit(fastmath=True)
def _block_rise(f, s, T, e, hx, hy, b2):
    """The highest rise (-z in the tool frame) of the block's pixels ``f`` (6, 64) under
    the rectangle (half sides hx, hy) and in the ball (squared radius b2), else 0;
    branch-free, so that it vectorises."""
    top = 0.0
    for p in range(f.shape[1]):
        x, y, z = _tool_xyz(f[0, p] - s[e, 0], f[1, p] - s[e, 1], f[2, p] - s[e, 2], T, e)
        inside = (abs(x) <= hx) & (abs(y) <= hy) & (x * x + y * y + z * z <= b2)
        top = max(top, -z if inside else 0.0)
    return top


@jit(fastmath={"nnan", "ninf", "nsz", "contract"})
def _block_bounds(e, k, s, T, centre, radius, bvalid, plane, hx, hy, ball, up):
    """Per block of object k, ``up`` (NB,): how far its pixels can rise above pose e's
    contact point along the tool z (-inf when the block cannot reach the rectangle within
    the ball), branch-free so that it vectorises. A pixel's offset from the block centre
    along z is at most the lesser of the block's radius and rho sin(angle between its
    plane normal and z) + its distance off the plane; 1e-4 m of slack covers rounding."""
    for blk in range(centre.shape[2]):
        q0, q1, q2 = _tool_xyz(centre[k, 0, blk] - s[e, 0], centre[k, 1, blk] - s[e, 1],
                               centre[k, 2, blk] - s[e, 2], T, e)  # the block centre
        slack = radius[k, blk] + 1e-4
        c = (plane[k, 0, blk] * T[e, 0, 2] + plane[k, 1, blk] * T[e, 1, 2]
             + plane[k, 2, blk] * T[e, 2, 2])
        extent = plane[k, 3, blk] * math.sqrt(max(1.0 - c * c, 0.0)) + plane[k, 4, blk] \
            + 1e-4
        reach = ((q0 * q0 + q1 * q1 + q2 * q2 <= (ball + slack) ** 2)
                 & (abs(q0) <= hx + slack) & (abs(q1) <= hy + slack) & bvalid[k, blk])
        up[blk] = min(slack, extent) - q2 if reach else -np.inf


@jit(inline="always")
def _rise_one(e, s, T, obj, centre, radius, bvalid, feat, hx, hy, ball, plane, floor):
    """Pose e's rise (:func:`press_rise`)."""
    nb = centre.shape[2]
    k = obj[e]
    up = np.empty(nb)
    _block_bounds(e, k, s, T, centre, radius, bvalid, plane, hx, hy, ball, up)
    order = np.empty(nb, np.int64)
    bound = np.empty(nb)
    m = 0
    for blk in range(nb):  # the blocks that may rise above the floor
        if up[blk] > floor:
            order[m], bound[m] = blk, up[blk]
            m += 1
    # branch and bound: the blocks in decreasing bound, until none can beat the top
    top = floor
    while True:
        best, cut = -1, top
        for t in range(m):
            if bound[t] > cut:
                best, cut = t, bound[t]
        if best < 0:
            break
        bound[best] = -np.inf  # evaluated
        top = max(top, _block_rise(feat[k * nb + order[best]], s, T, e, hx, hy,
                                   ball * ball))
    return top


@jit(parallel=PARALLEL)
def _rise_kernel(s, T, obj, centre, radius, bvalid, feat, hx, hy, ball, plane, floor,
                 rise):
    for e in prange(s.shape[0]):
        rise[e] = _rise_one(e, s, T, obj, centre, radius, bvalid, feat, hx, hy, ball,
                            plane, floor)


def press_rise(s: torch.Tensor, T: torch.Tensor, obj: torch.Tensor, centre: torch.Tensor,
               radius: torch.Tensor, bvalid: torch.Tensor, feat: torch.Tensor, hx: float,
               hy: float, ball: float, plane: torch.Tensor | None = None,
               floor: float = 0.0) -> torch.Tensor:
    """The rise (N,) float64, >= ``floor`` >= 0, of the highest pixel under the sponge's
    nominal rectangle (half sides hx, hy) and within ``ball`` of the contact point, per pose
    (the press limit's input, :func:`cpp_rl.contact.footprint.press_retreat`), or ``floor``
    where none rises above it. A branch and bound over the 8 x 8 blocks whose bounding sphere
    can reach the rectangle: highest bound first, stopping when no block can rise above the
    highest pixel found. Exact: a block's pixels rise at most its centre's rise plus the lesser
    of its radius and its extent along the tool z (from its plane, ``plane``).

    Args:
        s: (N, 3) float64 contact points; T: (N, 3, 3) float64 tool frames (columns x, y, z).
        obj: (N,) long object of each pose.
        centre: (K, 3, NB) float32 block centres; radius, bvalid: (K, NB) block radii, blocks
            holding a valid pixel; feat: (K * NB, 6, 64) float32 block features (positions in
            rows 0-2, far away for invalid pixels).
        plane: (K, 5, NB) float64 per block its plane's unit normal, the largest in-plane and
            off-plane distance of its pixels to the centre; None: radii only.
        floor: rises up to this are not told apart (the back-off is 0 below it).
    """
    n = len(s)
    rise = np.zeros(n, np.float64)
    if plane is None:  # an extent that never beats the radius
        plane = torch.zeros(centre.shape[0], 5, centre.shape[2], dtype=torch.float64)
        plane[:, 4] = np.inf
    _rise_kernel(s.contiguous().numpy(), T.contiguous().numpy(), obj.contiguous().numpy(),
                 centre.numpy(), radius.numpy(), bvalid.numpy(), feat.numpy(), float(hx),
                 float(hy), float(ball), plane.numpy(), float(floor), rise)
    return torch.from_numpy(rise)


@jit(inline="always")
def _operator_one(e, s, T, retreat, scale, sag, z_mid, c_mid, c_half, A, b):
    for i in range(3):
        for d in range(3):
            A[e, i, d] = T[e, d, i] * scale[i]
        A[e, i, 3] = A[e, i, 4] = A[e, i, 5] = 0.0
        A[e, 3, i] = 0.0
        A[e, 3, 3 + i] = -T[e, i, 2] / c_half
        b[e, i, 0] = (s[e, 0] * T[e, 0, i] + s[e, 1] * T[e, 1, i]
                      + s[e, 2] * T[e, 2, i]) * scale[i]
    b[e, 0, 0] += sag * -T[e, 2, 0] * scale[0]
    b[e, 2, 0] += z_mid * scale[2] - retreat * scale[2]
    b[e, 3, 0] = c_mid / c_half


@jit()
def _operators_kernel(s, T, retreat, scale, sag, z_mid, c_mid, c_half, A, b):
    for e in range(s.shape[0]):
        _operator_one(e, s, T, retreat[e], scale, sag, z_mid, c_mid, c_half, A, b)


def operators(s: torch.Tensor, T: torch.Tensor, retreat: torch.Tensor | None,
              scale: tuple[float, float, float], sag: float, z_mid: float, c_mid: float,
              c_half: float) -> tuple[torch.Tensor, torch.Tensor]:
    """The footprint's per-pose operators A (N, 4, 6), b (N, 4, 1) float32
    (:meth:`cpp_rl.contact.footprint.FootprintContact._operators`: float64, then rounded)."""
    n = len(s)
    A, b = np.empty((n, 4, 6)), np.empty((n, 4, 1))
    ret = np.zeros(n) if retreat is None else retreat.double().contiguous().numpy()
    _operators_kernel(s.contiguous().numpy(), T.contiguous().numpy(), ret,
                      np.asarray(scale, np.float64), float(sag), float(z_mid), float(c_mid),
                      float(c_half), A, b)
    return torch.from_numpy(A.astype(np.float32)), torch.from_numpy(b.astype(np.float32))


@jit(inline="always")
def _press_one(e, s, T, rise, pd, mc, curl, free_curl, span, curl_scale, scale, sag,
               z_mid, c_mid, c_half, retreat, A, b, ck):
    """Pose e's back-off (footprint._back_off) from its rise, its curl
    (FootprintParams.curl_at, in float32 as the torch code computes it from the float32
    back-off) and its operators."""
    f32 = np.float32
    ret = min(max(rise + pd - mc, 0.0), rise)
    retreat[e] = ret
    fade = min(max(f32(1.0) - f32(ret) / f32(span), f32(0.0)), f32(1.0))
    ck[e] = (f32(curl) + f32(free_curl) * fade) * f32(curl_scale)
    _operator_one(e, s, T, ret, scale, sag, z_mid, c_mid, c_half, A, b)


@jit()
def _press_operators_kernel(s, T, rise, pd, mc, curl, free_curl, span, curl_scale, scale,
                            sag, z_mid, c_mid, c_half, retreat, A, b, ck):
    for e in range(s.shape[0]):
        _press_one(e, s, T, rise[e], pd, mc, curl, free_curl, span, curl_scale, scale, sag,
                   z_mid, c_mid, c_half, retreat, A, b, ck)


def press_operators(s: torch.Tensor, T: torch.Tensor, rise: torch.Tensor, press_depth: float,
                    max_compression: float, curl: float, free_curl: float, span: float,
                    curl_scale: float, scale: tuple[float, float, float], sag: float,
                    z_mid: float, c_mid: float, c_half: float
                    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """:func:`press_rise`'s rises (N,) to the press limit's back-off (N,) float64, then the
    curl coefficients (N,) float32 and the operators A, b (:func:`operators`) in one loop: what
    :meth:`cpp_rl.contact.footprint.FootprintContact._pose_operators` computes with torch ops
    (``_back_off``, ``FootprintParams.curl_at``, ``_curl_coeffs``, ``_operators``)."""
    n = len(s)
    retreat, ck = np.empty(n), np.empty(n, np.float32)
    A, b = np.empty((n, 4, 6)), np.empty((n, 4, 1))
    _press_operators_kernel(s.contiguous().numpy(), T.contiguous().numpy(),
                            rise.contiguous().numpy(), float(press_depth),
                            float(max_compression), float(curl), float(free_curl), float(span),
                            float(curl_scale), np.asarray(scale, np.float64), float(sag),
                            float(z_mid), float(c_mid), float(c_half), retreat, A, b, ck)
    return (torch.from_numpy(retreat), torch.from_numpy(A.astype(np.float32)),
            torch.from_numpy(b.astype(np.float32)), torch.from_numpy(ck))


@jit(inline="always")
def _blocks_one(e, A, b, ck, obj, centre, radius, bvalid, feat, skip, lim, cand, hits):
    """Pose e's block culling and evaluation (:func:`touched_blocks`): its candidate blocks
    (not ``skip`` (NB,)) to ``cand`` (NB,), their pixels to ``hits`` (NB, 64); returns
    how many."""
    nb, k = centre.shape[2], obj[e]
    sc0 = math.sqrt(A[e, 0, 0] ** 2 + A[e, 0, 1] ** 2 + A[e, 0, 2] ** 2)
    sc1 = math.sqrt(A[e, 1, 0] ** 2 + A[e, 1, 1] ** 2 + A[e, 1, 2] ** 2)
    sc2 = math.sqrt(A[e, 2, 0] ** 2 + A[e, 2, 1] ** 2 + A[e, 2, 2] ** 2)
    c = ck[e]
    up, down = max(c, 0.0), min(c, 0.0)
    m = 0
    for blk in range(nb):
        if not bvalid[k, blk] or skip[blk]:
            continue
        cx, cy, cz = centre[k, 0, blk], centre[k, 1, blk], centre[k, 2, blk]
        q0 = A[e, 0, 0] * cx + A[e, 0, 1] * cy + A[e, 0, 2] * cz - b[e, 0, 0]
        q1 = A[e, 1, 0] * cx + A[e, 1, 1] * cy + A[e, 1, 2] * cz - b[e, 1, 0]
        q2 = A[e, 2, 0] * cx + A[e, 2, 1] * cy + A[e, 2, 2] * cz - b[e, 2, 0]
        rb = radius[k, blk]
        a0 = abs(q0)
        if a0 - rb * sc0 > lim or abs(q1) - rb * sc1 > lim:
            continue
        m0 = max(a0 - rb * sc0, 0.0) ** 2  # the block's smallest and largest q0^2
        big = (a0 + rb * sc0) ** 2
        lo = q2 - rb * sc2 + up * m0 + down * big
        hi = q2 + rb * sc2 + up * big + down * m0
        if lo > lim or hi < -lim:
            continue
        f = feat[k * nb + blk]
        for p in range(64):
            x = (A[e, 0, 0] * f[0, p] + A[e, 0, 1] * f[1, p] + A[e, 0, 2] * f[2, p]
                 - b[e, 0, 0])
            y = (A[e, 1, 0] * f[0, p] + A[e, 1, 1] * f[1, p] + A[e, 1, 2] * f[2, p]
                 - b[e, 1, 0])
            z = (A[e, 2, 0] * f[0, p] + A[e, 2, 1] * f[1, p] + A[e, 2, 2] * f[2, p]
                 - b[e, 2, 0]) + c * x * x
            w = (A[e, 3, 3] * f[3, p] + A[e, 3, 4] * f[4, p] + A[e, 3, 5] * f[5, p]
                 - b[e, 3, 0])
            hits[m, p] = (abs(x) <= 1.0) & (abs(y) <= 1.0) & (abs(z) <= 1.0) \
                & (abs(w) <= 1.0)
        cand[m] = blk
        m += 1
    return m


@jit(parallel=PARALLEL)
def _blocks_kernel(A, b, ck, obj, centre, radius, bvalid, feat, skip, lim, count, cand,
                   hits):
    for e in prange(A.shape[0]):
        count[e] = _blocks_one(e, A, b, ck, obj, centre, radius, bvalid, feat, skip[e], lim,
                               cand[e], hits[e])


@jit()
def _compact(count, cand, hits, env, block, hit):
    j = 0
    for e in range(count.shape[0]):
        for m in range(count[e]):
            env[j], block[j] = e, cand[e, m]
            for p in range(hits.shape[2]):  # element-wise: no array views in the loop
                hit[j, p] = hits[e, m, p]
            j += 1


def touched_blocks(A: torch.Tensor, b: torch.Tensor, ck: torch.Tensor | None, obj: torch.Tensor,
                   centre: torch.Tensor, radius: torch.Tensor, bvalid: torch.Tensor,
                   feat: torch.Tensor, skip: torch.Tensor | None, slack: float
                   ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The footprint's block culling and block evaluation in one loop
    (:meth:`cpp_rl.contact.footprint.FootprintContact.touched_blocks`: the same tests, the
    pixels in float64 from the float32 operators).

    Args:
        A: (N, 4, 6), b: (N, 4, 1) float32 per-pose operators; ck: (N,) float32 normalised curl
            or None; obj: (N,) long; centre (K, 3, NB), radius and bvalid (K, NB), feat
            (K * NB, 6, 64): the blocks; skip: (N, NB) bool or None; slack: of the culling.

    Returns:
        env (P,), block (P,) long, in increasing order, and hit (P, 64) bool.
    """
    n, nb = A.shape[0], centre.shape[2]
    count = np.zeros(n, np.int64)
    cand = np.empty((n, nb), np.int64)
    hits = hits_scratch(n, nb)
    skip_np = (np.zeros((n, nb), np.bool_) if skip is None
               else skip.contiguous().numpy())
    ck_np = np.zeros(n, np.float32) if ck is None else ck.contiguous().numpy()
    _blocks_kernel(A.contiguous().numpy(), b.contiguous().numpy(), ck_np,
                   obj.contiguous().numpy(), centre.numpy(), radius.numpy(), bvalid.numpy(),
                   feat.numpy(), skip_np, 1.0 + slack, count, cand, hits)
    total = int(count.sum())
    env, block = np.empty(total, np.int64), np.empty(total, np.int64)
    hit = np.empty((total, 64), np.bool_)
    _compact(count, cand, hits, env, block, hit)
    return torch.from_numpy(env), torch.from_numpy(block), torch.from_numpy(hit)


@jit(inline="always")
def update_one(e, cov, valid, obj, block, hit, t0, t1, done, tv_blk, tv_e, tv_b, area_b,
               new_area, new_count, mk):
    """Press env e's touched blocks ``block[t0:t1]`` (their pixels ``hit[t0:t1]`` (., 64)
    bool) into its state, in place, as :func:`update_blocks` does for every env: coverage
    ``cov`` (n, R, R) bool, finished-pixel counts ``done`` (n NB,), TV term counts ``tv_blk``
    (n NB, 2) and ``tv_e``, ``tv_b`` (n,), the new area and pixel count ``new_area``,
    ``new_count`` (n,) float32 (added to); ``valid`` (K, R, R) bool and ``area_b`` (K NB, 64)
    float32 of the objects ``obj`` (n,). ``mk`` (NB,) bool: env e's block marks, all False
    before and after (:func:`cpp_rl.kernels.base.mark_scratch`). Inlined into the calling
    kernel; import it as a module-level global there."""
    r = cov.shape[1]
    nb = r // 8
    nb2 = nb * nb
    k = obj[e]
    marked = 0
    for t in range(t0, t1):  # press the touched blocks
        b = block[t]
        bi, bj = b // nb, b % nb
        cnt = 0
        area = np.float32(0.0)
        for p in range(64):
            i, j = 8 * bi + p // 8, 8 * bj + p % 8
            if hit[t, p] and valid[k, i, j] and not cov[e, i, j]:
                cov[e, i, j] = True
                cnt += 1
                area += area_b[k * nb2 + b, p]
        done[e * nb2 + b] += cnt
        new_count[e] += cnt
        new_area[e] += area
        if cnt:  # its TV terms and those of the blocks above and left of it change
            for c in (b, b - nb if bi > 0 else b, b - 1 if bj > 0 else b):
                if not mk[c]:
                    mk[c] = True
                    marked += 1
    if marked:
        for b in range(nb2):
            if not mk[b]:
                continue
            mk[b] = False
            bi, bj = b // nb, b % nb
            either = both = 0
            for i in range(8 * bi, min(8 * bi + 8, r - 1)):
                for j in range(8 * bj, min(8 * bj + 8, r - 1)):
                    base = cov[e, i, j]
                    di, dj = cov[e, i + 1, j] != base, cov[e, i, j + 1] != base
                    either += di or dj
                    both += di and dj
            q = e * nb2 + b
            tv_e[e] += either - tv_blk[q, 0]
            tv_b[e] += both - tv_blk[q, 1]
            tv_blk[q, 0], tv_blk[q, 1] = either, both


@jit(parallel=PARALLEL)
def _update_kernel(cov, valid, obj, env, block, hit, done, tv_blk, tv_e, tv_b, area_b,
                   new_area, new_count, starts, mark):
    for e in prange(cov.shape[0]):  # env e's touched blocks: starts[e] .. starts[e + 1]
        update_one(e, cov, valid, obj, block, hit, starts[e], starts[e + 1], done, tv_blk,
                   tv_e, tv_b, area_b, new_area, new_count, mark[e])


def update_blocks(coverage: torch.Tensor, valid: torch.Tensor, obj: torch.Tensor,
                  env: torch.Tensor, block: torch.Tensor, hit: torch.Tensor, done: torch.Tensor,
                  tv_blk: torch.Tensor, tv_e: torch.Tensor, tv_b: torch.Tensor,
                  area_b: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Press the touched blocks into the coverage environment's state, in place
    (:meth:`cpp_rl.envs.coverage.CoverageEnv._update_blocks`): coverage (n, R, R) bool,
    per-block finished-pixel counts ``done`` (n NB,) and TV term counts ``tv_blk`` (n NB, 2),
    per-env TV counts ``tv_e``, ``tv_b`` (n,) long. ``env`` (P,) must be sorted; ``hit``
    (P, 64) bool; valid (K, R, R) bool; area_b (K NB, 64) float32.

    Returns the new area (n,) and new pixel count (n,) float32."""
    n, nb2 = coverage.shape[0], (coverage.shape[-1] // 8) ** 2
    new_area, new_count = np.zeros(n, np.float32), np.zeros(n, np.float32)
    env_np = env.contiguous().numpy()
    starts = np.searchsorted(env_np, np.arange(n + 1))  # env sorted: each env's run
    _update_kernel(coverage.numpy(), valid.numpy(), obj.contiguous().numpy(), env_np,
                   block.contiguous().numpy(), hit.contiguous().numpy(), done.numpy(),
                   tv_blk.numpy(), tv_e.numpy(), tv_b.numpy(), area_b.numpy(), new_area,
                   new_count, starts, mark_scratch(n, nb2))
    return torch.from_numpy(new_area), torch.from_numpy(new_count)


@jit(parallel=PARALLEL)
def _press_kernel(p, obj, r, pos, nrm, jac, seat, work, s, T, centre, radius, bvalid,
                  feat, hx, hy, ball, plane, floor, pd, mc, curl, free_curl, span,
                  curl_scale, scale, sag, z_mid, c_mid, c_half, retreat, A64, b64, A, b, ck,
                  limit, lim, skip, cand, hits, cov, valid, done, tv_blk, tv_e, tv_b,
                  area_b, new_area, new_count, mark):
    nb2 = centre.shape[2]  # blocks a raster
    for e in prange(p.shape[0]):  # each env's whole press in one pass, env by env
        frame_one(e, p, obj, r, pos, nrm, jac, seat, s, T, work)
        if limit:  # the press limit's back-off, and the curl that follows from it
            rise = _rise_one(e, s, T, obj, centre, radius, bvalid, feat, hx, hy, ball,
                             plane, floor)
            _press_one(e, s, T, rise, pd, mc, curl, free_curl, span, curl_scale, scale,
                       sag, z_mid, c_mid, c_half, retreat, A64, b64, ck)
        else:  # no back-off; ck holds the curl
            retreat[e] = 0.0
            _operator_one(e, s, T, 0.0, scale, sag, z_mid, c_mid, c_half, A64, b64)
        for i in range(4):  # the float32 operators, as press_operators rounds them
            b[e, i, 0] = np.float32(b64[e, i, 0])
            for j in range(6):
                A[e, i, j] = np.float32(A64[e, i, j])
        sk = skip[e]
        for blk in range(nb2):  # finished blocks (nothing left to touch) are skipped
            sk[blk] = done[e * nb2 + blk] == 64
        m = _blocks_one(e, A, b, ck, obj, centre, radius, bvalid, feat, sk, lim, cand[e],
                        hits[e])
        update_one(e, cov, valid, obj, cand[e], hits[e], 0, m, done, tv_blk, tv_e, tv_b,
                   area_b, new_area, new_count, mark[e])


def press_blocks(poses: torch.Tensor, obj: torch.Tensor, frames: tuple, blocks: tuple,
                 operator_terms: tuple, limit: tuple | None, curl: torch.Tensor | None,
                 slack: float, coverage: torch.Tensor, valid: torch.Tensor,
                 done: torch.Tensor, tv_blk: torch.Tensor, tv_e: torch.Tensor,
                 tv_b: torch.Tensor, area_b: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The footprint's press of every env straight into the coverage environment's state, in
    one parallel pass over the envs: per env, :func:`tool_frames`, :func:`press_rise` and
    :func:`press_operators` (or :func:`operators` without the press limit),
    :func:`touched_blocks` (finished blocks, ``done`` = 64, skipped) and
    :func:`update_blocks`: the same functions in the same order (so the same results, bit for
    bit), without tensors between the steps.

    Args:
        poses: (n, 3) float64 finite poses; obj: (n,) long.
        frames: (r, pos, nrm, jac, seat or None) of :func:`tool_frames`.
        blocks: (centre, radius, bvalid, feat, hx, hy, ball, plane, floor) of
            :func:`press_rise` (plane not None).
        operator_terms: (scale, sag, z_mid, c_mid, c_half) of :func:`operators`.
        limit: (press_depth, max_compression, curl, free_curl, span, curl_scale) of
            :func:`press_operators`, or None: no press limit (no back-off).
        curl: without the press limit, the (n,) float32 curl of :func:`touched_blocks`
            (None: 0); with it, ignored (the back-off sets the curl).
        slack: of the block culling (:func:`touched_blocks`).
        coverage ... area_b: the env's state, as :func:`update_blocks` takes it.

    Returns the new area (n,) and new pixel count (n,) float32."""
    n = len(poses)
    r, pos, nrm, jac, seat = frames
    centre, radius, bvalid, feat, hx, hy, ball, plane, floor = blocks
    scale, sag, z_mid, c_mid, c_half = operator_terms
    pd, mc, c0, free_curl, span, curl_scale = (0.0,) * 5 + (1.0,) if limit is None else limit
    ck = (np.zeros(n, np.float32) if limit is not None or curl is None
          else curl.to(torch.float32).contiguous().numpy())  # read only (no limit)
    nb2 = centre.shape[2]
    new_area, new_count = np.zeros(n, np.float32), np.zeros(n, np.float32)
    _press_kernel(poses.contiguous().numpy(), obj.contiguous().numpy(), int(r), pos.numpy(),
                  nrm.numpy(), jac.numpy(), np.zeros((0, 3)) if seat is None else seat.numpy(),
                  np.empty((n, 6, 3)), np.empty((n, 3)), np.empty((n, 3, 3)), centre.numpy(),
                  radius.numpy(), bvalid.numpy(), feat.numpy(), float(hx), float(hy),
                  float(ball), plane.numpy(), float(floor), float(pd), float(mc), float(c0),
                  float(free_curl), float(span), float(curl_scale),
                  np.asarray(scale, np.float64), float(sag), float(z_mid), float(c_mid),
                  float(c_half), np.empty(n), np.empty((n, 4, 6)), np.empty((n, 4, 1)),
                  np.empty((n, 4, 6), np.float32), np.empty((n, 4, 1), np.float32), ck,
                  limit is not None, 1.0 + slack, np.empty((n, nb2), np.bool_),
                  np.empty((n, nb2), np.int64), hits_scratch(n, nb2), coverage.numpy(),
                  valid.numpy(), done.numpy(), tv_blk.numpy(), tv_e.numpy(), tv_b.numpy(),
                  area_b.numpy(), new_area, new_count, mark_scratch(n, nb2))
    return torch.from_numpy(new_area), torch.from_numpy(new_count)
