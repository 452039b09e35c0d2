"""The flex sponge solved for static equilibrium, many presses at once (torch).

The equilibrium of :class:`~cpp_rl.contact.flex.model.FlexModel` held at the task's handle
pose, solved for a batch of presses:

- **MuJoCo's elastic force in closed form.** MuJoCo's interpolated flex (``dof`` quadratic or
  trilinear) is corotational with one rotation for the whole flex: with ``x`` the nodes, ``c``
  their mean, ``R`` the polar rotation of the deformation gradient at the centre of the cell
  (``F = sum_i (x_i - c) grad N_i``, in metres) and ``K`` the compiled stiffness matrix
  (``mjModel.flex_stiffness``, 81 x 81 for the 27 quadratic nodes), the force is
  ``R K (R^T (x - c) + c0 - x0)`` (``x0`` the rest nodes, ``c0`` their mean). It equals
  MuJoCo's ``qfrc_passive`` to 1e-9 relative at large deformations (tested), with no MuJoCo
  call.
- **The hulls as a signed-distance grid** (:class:`HullGrid`): the union of the coacd hulls'
  plane distances (:class:`~cpp_rl.contact.flex.model.HullSurface`, exact inside, the face
  plane's distance outside) sampled once per object on a regular grid near the surface,
  looked up trilinearly; the contact normal is the grid's central-difference gradient,
  blended the same way (continuous, so the solve does not stall where hulls meet).
- **Batched damped Newton**: every press of the batch takes the same number of iterations of
  a Levenberg-Marquardt step on its own force balance (the elastic force's exact Jacobian, or
  in a reduced basis optionally the rest shape's; per-press damping that grows when a step
  does not lower the force, so a press that has converged just stays put). The approach
  follows the task's: ``steps`` increments down from ``approach_height``
  (:meth:`BatchedSponge.press`): in a bowl the sponge's ends meet the walls first and stay
  curled up, an equilibrium that a solve from the rest shape at the final pose misses. A
  moving tool warm-starts from the last state instead (:meth:`BatchedSponge.solve`).

The penalty contact and the contact points are the flex model's (vertices within the margin,
at the middle of the gap; :data:`~cpp_rl.contact.flex.model.STIFFNESS` and
:data:`~cpp_rl.contact.flex.model.MARGIN` by default). The flex backend
(:mod:`cpp_rl.contact.flex.backend`) sets its own constants, calibrated with it, and runs the
reduced solve compiled (:mod:`cpp_rl.contact.flex.kernel`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from cpp_rl.config import SpongeConfig
from cpp_rl.contact.flex.model import (
    INTERP_ORDER,
    MARGIN,
    REACH,
    STIFFNESS,
    FlexModel,
    contact_constants,
    HullSurface,
    lagrange,
)

SHIPPED_BASIS = Path(__file__).with_name("basis.npz")  # benchmarks/calibration/flex_basis.py
# The task's press, solved: the approach in APPROACH_STEPS increments of STEP_ITERATIONS
# Newton steps, FINAL_ITERATIONS at the pose; no node coordinate moves more than MAX_STEP (m)
# in one step.
APPROACH_STEPS, STEP_ITERATIONS, FINAL_ITERATIONS, MAX_STEP = 20, 10, 40, 2e-3


def lagrange_slope(s: np.ndarray, order: int) -> np.ndarray:
    """(len(s), order + 1) derivatives of :func:`~cpp_rl.contact.flex.model.lagrange`."""
    s = np.asarray(s, np.float64)
    if order == 1:
        return np.stack([-np.ones_like(s), np.ones_like(s)], -1)
    if order == 2:
        return np.stack([4 * s - 3, 8 - 8 * s - 4, 4 * s - 1], -1)
    raise ValueError(f"interpolation order {order}: expected 1 (trilinear) or 2 (quadratic)")


def centre_gradients(order: int, size) -> np.ndarray:
    """(g^3, 3) gradients (1/m) of the flex's node shape functions at the centre of its box of
    ``size`` (3,): ``F = sum_i x_i (x) grad N_i`` is the deformation gradient there."""
    half = np.array([0.5])
    b, d = lagrange(half, order)[0], lagrange_slope(half, order)[0]
    gx = np.einsum("a,b,c->abc", d, b, b).ravel()
    gy = np.einsum("a,b,c->abc", b, d, b).ravel()
    gz = np.einsum("a,b,c->abc", b, b, d).ravel()
    return np.stack([gx, gy, gz], 1) / np.asarray(size, np.float64)[None]


def polar_rotation(F: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) the rotation of the polar decomposition of ``F`` (the nearest proper
    rotation: ``U V^T`` of its SVD, a reflection folded into the smallest singular value)."""
    U, _, Vh = torch.linalg.svd(F)
    det = torch.linalg.det(U @ Vh)
    U = torch.cat([U[..., :2], U[..., 2:] * det[..., None, None]], -1)
    return U @ Vh


class FlexElasticity:
    """MuJoCo's elastic force of an interpolated flex, batched, from its compiled model.

    ``stiffness`` (3n, 3n) is ``mjModel.flex_stiffness``; ``rest`` (n, 3) its ``flex_node0``;
    ``grads`` (n, 3) :func:`centre_gradients`. :meth:`force` is MuJoCo's ``qfrc_passive`` of the
    flex's nodes (no damping: a static solve)."""

    def __init__(self, stiffness: np.ndarray, rest: np.ndarray, grads: np.ndarray,
                 dtype: torch.dtype = torch.float64) -> None:
        n = len(rest)
        self.K = torch.as_tensor(np.asarray(stiffness).reshape(3 * n, 3 * n), dtype=dtype)
        self.K4 = self.K.reshape(n, 3, n, 3)
        self.rest = torch.as_tensor(rest, dtype=dtype)
        self.rest_centre = self.rest.mean(0)
        self.grads = torch.as_tensor(grads, dtype=dtype)

    @classmethod
    def of_model(cls, model, spec: SpongeConfig, flex: int = 0,
                 dtype: torch.dtype = torch.float64) -> FlexElasticity:
        """From a compiled MuJoCo model holding the sponge's flex (number ``flex``)."""
        n = int(model.flex_nodenum[flex])
        adr = int(model.flex_stiffnessadr[flex])
        k = np.asarray(model.flex_stiffness[adr:adr + 9 * n * n])
        node = int(model.flex_nodeadr[flex])
        rest = np.asarray(model.flex_node0[node:node + n])
        return cls(k, rest, centre_gradients(INTERP_ORDER[spec.dof], spec.size), dtype)

    def rotation(self, x: torch.Tensor) -> torch.Tensor:
        """(B, 3, 3) the flex's corotation at nodes ``x`` (B, n, 3)."""
        xc = x - x.mean(1, keepdim=True)
        return polar_rotation(torch.einsum("bni,nj->bij", xc, self.grads))

    def force(self, x: torch.Tensor, R: torch.Tensor | None = None) -> torch.Tensor:
        """(B, n, 3) elastic force on the nodes ``x`` (B, n, 3)."""
        R = self.rotation(x) if R is None else R
        xc = x - x.mean(1, keepdim=True)
        disp = xc @ R + (self.rest_centre - self.rest)
        f = (disp.reshape(len(x), -1) @ self.K.T).reshape(x.shape)
        return f @ R.transpose(1, 2)

    def jacobian(self, x: torch.Tensor, R: torch.Tensor, dofs: torch.Tensor) -> torch.Tensor:
        """(B, d, d) the force's exact derivative on the flat coordinates ``dofs`` (d,) at
        nodes ``x`` (B, n, 3) with corotation ``R``: ``R K R^T`` and the rotation's own turn.

        With ``y = R^T (x - c)``, ``f' = K (y + c0 - x0)`` and ``dR = R [w]x``, the force
        ``R f'`` changes by ``R ([w]x f'_i + sum_j K_ij (R^T dx_j - [w]x y_j))``; the polar
        rotation's turn solves ``(tr(S) I - S) w = axial(R^T dF - dF^T R)`` with ``S = R^T F``
        (``dF = sum_k dx_k (x) grad N_k``)."""
        B, n = x.shape[:2]
        xc = x - x.mean(1, keepdim=True)
        F = torch.einsum("bni,nj->bij", xc, self.grads)
        S = R.transpose(1, 2) @ F
        eye = torch.eye(3, dtype=x.dtype)
        M = torch.diagonal(S, dim1=1, dim2=2).sum(-1)[:, None, None] * eye - S
        y = xc @ R
        fp = ((y + (self.rest_centre - self.rest)).reshape(B, -1) @ self.K.T).reshape(B, n, 3)
        # w per unit dx_{k,d}: axial(R^T e_d g_k^T - g_k e_d^T R) = g_k x r_d, r_d = R[d, :]
        w = torch.cross(self.grads[None, :, None, :].expand(B, n, 3, 3),
                        R[:, None, :, :].expand(B, n, 3, 3), dim=-1)  # (B, k, d, 3)
        omega = torch.linalg.solve(M[:, None], w.reshape(B, n * 3, 3).transpose(1, 2)[:, None]
                                   )[:, 0].reshape(B, 3, n, 3)  # (B, 3, k, d)
        C = -skew(fp) + torch.einsum("iajb,zjbc->ziac", self.K4, skew(y))  # (B, n, 3, 3)
        J = torch.einsum("bij,mjnk,blk->bminl", R, self.K4, R)
        J = J + torch.einsum("bxa,biac,bckd->bixkd", R, C, omega)
        J = J.reshape(B, 3 * n, 3 * n)
        return J[:, dofs][:, :, dofs]


def skew(v: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) the cross-product matrices ``[v]x`` of ``v`` (..., 3)."""
    z = torch.zeros_like(v[..., 0])
    return torch.stack([torch.stack([z, -v[..., 2], v[..., 1]], -1),
                        torch.stack([v[..., 2], z, -v[..., 0]], -1),
                        torch.stack([-v[..., 1], v[..., 0], z], -1)], -2)


@dataclass
class HullGrid:
    """Signed distance (m) to the union of the hulls on a regular grid (world frame).

    ``values`` (X, Y, Z) at ``origin + h * (i, j, k)``; points farther than about ``reach``
    from every hull carry ``reach``. Looked up trilinearly (:meth:`lookup`)."""

    values: torch.Tensor
    origin: torch.Tensor
    h: float
    reach: float = REACH

    def __post_init__(self) -> None:
        # the central-difference gradient, flat, one tensor per axis (the normals' source)
        self.gradients = [c.reshape(-1) for c in torch.gradient(self.values, spacing=self.h)]

    @staticmethod
    def _offsets(sy: int, sz: int) -> list[int]:
        return [a * sy + b * sz + d for a in (0, 1) for b in (0, 1) for d in (0, 1)]

    @staticmethod
    def _weights(tx, ty, tz) -> list:
        return [(tx if a else 1 - tx) * (ty if b else 1 - ty) * (tz if d else 1 - tz)
                for a in (0, 1) for b in (0, 1) for d in (0, 1)]

    @classmethod
    def from_surface(cls, surface: HullSurface, h: float = 0.002, reach: float = REACH,
                     block: int = 8, dtype: torch.dtype = torch.float64) -> HullGrid:
        """Sample ``surface`` (world frame) every ``h`` metres over the hulls' bounding box
        grown by ``reach``; blocks of ``block``^3 samples that no hull comes within ``reach``
        of keep ``reach`` without being evaluated."""
        if not 0 < h <= reach / 2:
            raise ValueError(f"h={h}: the grid spacing must lie in (0, {reach / 2}] m")
        lo = (surface.centres - surface.radii[:, None]).min(0) - reach - h
        hi = (surface.centres + surface.radii[:, None]).max(0) + reach + h
        shape = np.ceil((hi - lo) / h).astype(int) + 1
        values = np.full(shape, reach, np.float64)
        nb = -(-shape // block)
        offs = np.stack(np.meshgrid(*[np.arange(block)] * 3, indexing="ij"), -1).reshape(-1, 3)
        half_diag = h * block * math.sqrt(3) / 2
        for bi in np.ndindex(*nb):
            idx = np.asarray(bi) * block + offs
            idx = idx[(idx < shape).all(1)]
            pts = lo + h * idx
            centre = pts.mean(0)
            gap = np.linalg.norm(surface.centres - centre, axis=1) - surface.radii
            if gap.min() > half_diag + reach:
                continue
            sd, _ = surface.distance(pts, reach)
            values[tuple(idx.T)] = np.minimum(sd, reach)
        return cls(torch.as_tensor(values, dtype=dtype), torch.as_tensor(lo, dtype=dtype), h,
                   reach)

    def lookup(self, points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Signed distance (...) and the unit normal (..., 3, the direction of its gradient) at
        ``points`` (..., 3): trilinear in the cell around each point; outside the grid
        ``reach`` and (0, 0, 1)."""
        shape = torch.tensor(self.values.shape)
        u = (points - self.origin) / self.h
        i0 = torch.floor(u)
        inside = ((i0 >= 0) & (i0 < shape - 1)).all(-1)
        i0 = torch.where(inside[..., None], i0, torch.zeros_like(i0)).long()
        t = (u - i0).clamp(0, 1)
        flat = self.values.reshape(-1)
        sy, sz = int(shape[1] * shape[2]), int(shape[2])
        base = i0[..., 0] * sy + i0[..., 1] * sz + i0[..., 2]
        w = self._weights(t[..., 0], t[..., 1], t[..., 2])
        offs = self._offsets(sy, sz)
        sd = sum(wk * flat[base + o] for wk, o in zip(w, offs))
        # The normal: the grid's central-difference gradient, blended the same way, so that
        # it is continuous (the trilinear value's own gradient jumps between cells and, where
        # hulls meet, turns over within a cell: the solve then stalls, 0.81 against 0.83
        # held-out IoU on the calibration's presses).
        grad = torch.stack([sum(wk * g[base + o] for wk, o in zip(w, offs))
                            for g in self.gradients], -1)
        grad = grad / grad.norm(dim=-1, keepdim=True).clamp(min=1e-12)
        sd = torch.where(inside, sd, torch.full_like(sd, self.reach))
        up = torch.zeros_like(grad)
        up[..., 2] = 1.0
        grad = torch.where(inside[..., None], grad, up)
        return sd, grad


@dataclass
class BatchState:
    """Solved presses, in each press's handle frame (z into the surface).

    ``nodes`` (B, n, 3), ``vertices`` (B, V, 3), ``gap`` (B, V) each vertex sphere's distance
    to the hulls, ``normal`` (B, V, 3) the hulls' unit normal there (handle frame), ``residual``
    (B,) the largest force (N) left on a free node."""

    nodes: torch.Tensor
    vertices: torch.Tensor
    gap: torch.Tensor
    normal: torch.Tensor
    residual: torch.Tensor


class BatchedSponge:
    """The simulation's flex sponge solved for static equilibrium, a batch of presses at once.

    Parameters
    ----------
    sponge : SpongeConfig, optional
        The sponge (``dof`` quadratic or trilinear; default the default sponge).
    contact_stiffness : float
        Penalty stiffness (N/m) of a vertex closer than ``engage`` to the hulls.
    onset : float
        Depth (m) over which the penalty's stiffness rises from 0 (:meth:`contact_force`).
    engage : float, optional
        Gap (m) between a vertex's sphere and the hulls below which the contact pushes
        (default the sponge's ``touch_margin``: MuJoCo's flex contacts push within their whole
        margin).
    """

    def __init__(self, sponge: SpongeConfig | None = None, contact_stiffness: float = STIFFNESS,
                 onset: float = 5e-4, engage: float | None = None,
                 dtype: torch.dtype = torch.float64) -> None:
        flex = FlexModel(sponge)
        self.spec, self.dtype = flex.spec, dtype
        self.contact_stiffness, self.onset, self.engage = contact_constants(
            self.spec, contact_stiffness, onset, engage)
        self.elastic = FlexElasticity.of_model(flex.physics.model, self.spec, dtype=dtype)
        as_t = lambda a: torch.as_tensor(np.asarray(a), dtype=dtype)  # noqa: E731
        self.rest = as_t(flex.rest)
        if not torch.allclose(self.rest, self.elastic.rest, atol=1e-12):
            raise RuntimeError("the flex's compiled rest nodes differ from the model's layout")
        self.free = torch.as_tensor(flex.free)
        self.dofs = torch.as_tensor(flex.dofs)
        self.mass = as_t(flex.mass)
        self.W = as_t(flex.W)
        self.basis: torch.Tensor | None = None  # (3 n_free, m) orthonormal: a reduced solve
        self.rest_jacobian = False  # reduced solve: the elastic Jacobian of the rest shape

    def contact_force(self, sunk: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The penalty law (quadratic over ``onset``, then linear with slope
        ``contact_stiffness``) and its slope, per vertex; 0 where ``sunk`` <= 0."""
        p = sunk.clamp(min=0.0)
        w, k = self.onset, self.contact_stiffness
        f = torch.where(p < w, k * p * p / (2 * w), k * (p - w / 2))
        df = torch.where(p < w, k * p / w, torch.full_like(p, k))
        on = sunk > 0
        return torch.where(on, f, 0.0), torch.where(on, df, 0.0)

    def _forces(self, x, grid, origin, rot, gravity, lift):
        """Net force on the nodes (B, n, 3) and what the Jacobian needs."""
        v = torch.einsum("vn,bnd->bvd", self.W, x)
        down = v.clone()
        down[..., 2] -= lift[:, None]
        world = origin[:, None] + down @ rot.transpose(1, 2)
        sd, grad = grid.lookup(world)
        nrm = grad @ rot  # the gradient in the handle frame
        fc, dfc = self.contact_force(self.spec.radius + self.engage - sd)
        R = self.elastic.rotation(x)
        force = self.elastic.force(x, R)
        force = force + torch.einsum("vn,bvd->bnd", self.W, fc[..., None] * nrm)
        force[:, self.free] += self.mass[None, :, None] * gravity[:, None]
        return force, R, sd, nrm, dfc, v

    def solve(self, grid: HullGrid, origin: torch.Tensor, rot: torch.Tensor,
              gravity: torch.Tensor, nodes: torch.Tensor | None = None,
              lift: torch.Tensor | float = 0.0, iterations: int = STEP_ITERATIONS,
              max_step: float = MAX_STEP, lam: torch.Tensor | None = None
              ) -> tuple[BatchState, torch.Tensor]:
        """``iterations`` damped Newton steps of every press from ``nodes`` (B, n, 3; default
        the rest shape), the handles at ``origin`` (B, 3) with axes ``rot`` (B, 3, 3, columns),
        ``gravity`` (B, 3, handle frame), the surface raised ``lift`` (m, along the tool z:
        the approach). With a :attr:`basis` the free nodes move only within it (their
        displacement from rest ``basis @ q``; ``nodes`` are projected onto it). Returns the
        state and the per-press damping to carry on with."""
        B = len(origin)
        dt = self.dtype
        free, dofs = self.free, self.dofs
        nd = len(dofs)
        P = self.basis
        x = (self.rest.expand(B, -1, -1) if nodes is None else nodes).clone()
        if P is not None:  # onto the basis: the displacement's least-squares coordinates
            q = (x[:, free] - self.rest[free]).reshape(B, nd) @ P
            x[:, free] = self.rest[free] + (q @ P.T).reshape(B, -1, 3)
        lift = torch.as_tensor(lift, dtype=dt).expand(B)
        lam = torch.full((B,), 1e-6, dtype=dt) if lam is None else lam.clone()
        m = nd if P is None else P.shape[1]
        eye = torch.eye(m, dtype=dt)
        Wf = self.W[:, free]  # (V, n_free)
        force, R, sd, nrm, dfc, v = self._forces(x, grid, origin, rot, gravity, lift)
        rhs = force[:, free].reshape(B, nd)
        if P is not None:
            rhs = rhs @ P
        norm = rhs.norm(dim=1)
        for _ in range(iterations):
            Bm = (Wf[None, :, :, None] * nrm[:, :, None, :]).reshape(B, -1, nd)
            if P is not None and self.rest_jacobian:
                Bm, Jel = Bm @ P, -self.rest_stiffness()
            else:
                Jel = self.elastic.jacobian(x, R, dofs)
                if P is not None:
                    Bm, Jel = Bm @ P, P.T @ Jel @ P
            hess = -Jel + Bm.transpose(1, 2) @ (dfc[..., None] * Bm) + 1e-3 * eye
            scale = torch.diagonal(hess, dim1=1, dim2=2).abs()
            dq = torch.linalg.solve(hess + torch.diag_embed(lam[:, None] * scale), rhs)
            dx = dq if P is None else dq @ P.T
            big = dx.abs().amax(1)
            dx = dx * torch.where(big > max_step, max_step / big, 1.0)[:, None]
            trial = x.clone()
            trial[:, free] += dx.reshape(B, -1, 3)
            got = self._forces(trial, grid, origin, rot, gravity, lift)
            rhs_t = got[0][:, free].reshape(B, nd)
            if P is not None:
                rhs_t = rhs_t @ P
            norm_t = rhs_t.norm(dim=1)
            ok = norm_t < norm
            lam = torch.where(ok, (lam / 3).clamp(min=1e-9), (lam * 4).clamp(max=1e6))
            pick = ok[:, None, None]
            x = torch.where(pick, trial, x)
            force, R, sd, nrm, v = (torch.where(pick, got[0], force),
                                    torch.where(pick, got[1], R),
                                    torch.where(ok[:, None], got[2], sd),
                                    torch.where(pick, got[3], nrm),
                                    torch.where(pick, got[5], v))
            dfc = torch.where(ok[:, None], got[4], dfc)
            rhs = torch.where(ok[:, None], rhs_t, rhs)
            norm = torch.where(ok, norm_t, norm)
        residual = (force[:, free].reshape(B, nd) if P is None else rhs).abs().amax(1)
        return BatchState(x, v, sd - self.spec.radius, nrm, residual), lam

    def rest_stiffness(self) -> torch.Tensor:
        """(m, m) the elastic stiffness of the rest shape in the :attr:`basis`, ``-P^T J P``
        (the reduced solve's Jacobian with :attr:`rest_jacobian`), cached per basis."""
        P = self.basis
        if getattr(self, "_H0_of", None) is not P:
            R0 = torch.eye(3, dtype=self.dtype)[None]
            self._H0 = -P.T @ self.elastic.jacobian(self.rest[None], R0, self.dofs)[0] @ P
            self._H0_of = P
        return self._H0

    def press(self, grid: HullGrid, origin: torch.Tensor, rot: torch.Tensor,
              gravity: torch.Tensor, approach: float = 0.02, steps: int = APPROACH_STEPS,
              iterations: int = STEP_ITERATIONS, final_iterations: int = FINAL_ITERATIONS,
              trace: list | None = None) -> BatchState:
        """The task's press for every pose: from ``approach`` (m) above down to the pose in
        ``steps`` increments of ``iterations`` steps each, then ``final_iterations`` at it.
        ``trace``, a list, receives the nodes (B, n, 3) after every increment."""
        if steps < 1:
            raise ValueError(f"steps={steps}: the approach needs at least one increment")
        state, lam = None, None
        for i in range(steps + 1):
            state, lam = self.solve(grid, origin, rot, gravity,
                                    None if state is None else state.nodes,
                                    approach * (1 - i / steps),
                                    final_iterations if i == steps else iterations, lam=lam)
            if trace is not None:
                trace.append(state.nodes)
        return state

    def contacts(self, state: BatchState, margin: float = MARGIN
                 ) -> tuple[torch.Tensor, torch.Tensor]:
        """Contact points (B, V, 3, handle frame) of every vertex, at the middle of its gap,
        and which of them count (B, V): the vertices within ``margin`` of the hulls (as MuJoCo
        reports its flex contacts)."""
        n = state.normal / state.normal.norm(dim=-1, keepdim=True).clamp(min=1e-12)
        pts = state.vertices - n * (self.spec.radius + state.gap[..., None] / 2)
        return pts, state.gap < margin


__all__ = ["BatchState", "BatchedSponge", "FlexElasticity", "HullGrid", "centre_gradients",
           "polar_rotation"]
