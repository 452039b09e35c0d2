"""The flex sponge and the hulls it presses: the model under both flex backends.

The sponge is the simulation's own (:class:`cpp_rl.sim.entities.Sponge`, MuJoCo's
interpolated-dof flex: 3 x 3 x 3 nodes for ``dof: quadratic``, the middle column of the top
layer pinned to the handle). :class:`FlexModel` holds what a quasi-static solve needs of it:
the node layout and masses of its compiled model, the interpolation of its vertices from the
nodes (:func:`tensor_basis`) and MuJoCo's own elastic force on the nodes (``qfrc_passive`` of a
sponge-only model), which the batched solve (:mod:`cpp_rl.contact.flex.solve`) reproduces in
closed form. The object's collision geometry, its coacd hulls, is :class:`HullSurface`: the
union of convex hulls as signed-distance planes, from which the solve's distance grid is
sampled.

A vertex whose sphere (``sponge.radius``) comes closer than the sponge's ``touch_margin`` to
the hulls is pushed out by a penalty (stiffness :data:`STIFFNESS`, rising over ``onset``); the
vertices within :data:`MARGIN` of the hulls are the contacts, as MuJoCo reports its flex
contacts. These defaults are the single-press model's fit on the calibration's presses
(``benchmarks/research/quasi_static_press.py``: held-out IoU 0.840 against MuJoCo); the flex
backend sets its own (:mod:`cpp_rl.contact.flex.backend`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cpp_rl.config import SpongeConfig

# Interpolation nodes per axis of MuJoCo's interpolated flex dofs.
INTERP_ORDER = {"trilinear": 1, "quadratic": 2}
# The penalty stiffness (N/m) and the contact points' margin (m) of the single-press fit.
STIFFNESS, MARGIN = 300.0, 0.0045
REACH = 0.01  # HullSurface.distance searches this far (m): margins and engagement stay inside


def lagrange(s: np.ndarray, order: int) -> np.ndarray:
    """(len(s), order + 1) Lagrange basis on equispaced nodes of [0, 1] (order 1 or 2)."""
    s = np.asarray(s, np.float64)
    if order == 1:
        return np.stack([1 - s, s], -1)
    if order == 2:
        return np.stack([2 * (s - 0.5) * (s - 1), -4 * s * (s - 1), 2 * s * (s - 0.5)], -1)
    raise ValueError(f"interpolation order {order}: expected 1 (trilinear) or 2 (quadratic)")


def tensor_basis(sx, sy, sz, order: int) -> np.ndarray:
    """(len(sx) * len(sy) * len(sz), (order + 1)^3) weights of the grid nodes at the points
    (sx_i, sy_j, sz_k) of the unit cube, point (i, j, k) at row (i * len(sy) + j) * len(sz) + k
    and node (a, b, c) at column (a * g + b) * g + c: the flex's interpolation."""
    bx, by, bz = (lagrange(c, order) for c in (sx, sy, sz))
    return np.einsum("ia,jb,kc->ijkabc", bx, by, bz).reshape(len(bx) * len(by) * len(bz), -1)


@dataclass
class HullSurface:
    """The union of convex hulls as signed-distance planes.

    ``planes`` (P, 4): every hull's face planes ``n . x + d`` (n the outward unit normal), hull
    after hull; ``starts`` (H,): where each hull's planes begin; ``centres`` (H, 3) and
    ``radii`` (H,): bounding spheres of the hulls. A point lies inside a hull when all its
    planes are <= 0; its signed distance to the union is, about, the minimum over the hulls
    of the maximum over the hull's planes (exact inside, a lower bound outside).
    """

    planes: np.ndarray
    starts: np.ndarray
    centres: np.ndarray
    radii: np.ndarray

    def __post_init__(self) -> None:
        self._hull_of = np.repeat(np.arange(len(self.starts)),
                                  np.diff(np.r_[self.starts, len(self.planes)]))

    @classmethod
    def from_hulls(cls, parts: list[tuple[np.ndarray, np.ndarray]]) -> HullSurface:
        """From convex pieces ``(V, F)`` (:func:`cpp_rl.sim.hulls.decompose`), as the task
        reads them (``scipy.spatial.ConvexHull`` equations)."""
        from scipy.spatial import ConvexHull

        if not parts:
            raise ValueError("HullSurface needs at least one hull")
        eqs = [ConvexHull(np.asarray(v, np.float64)).equations for v, _ in parts]
        centres = np.array([np.asarray(v, np.float64).mean(0) for v, _ in parts])
        radii = np.array([np.linalg.norm(np.asarray(v) - c, axis=1).max()
                          for (v, _), c in zip(parts, centres)])
        sizes = [len(e) for e in eqs]
        return cls(np.concatenate(eqs), np.cumsum([0, *sizes[:-1]]), centres, radii)

    def subset(self, hulls: np.ndarray) -> HullSurface:
        """The surface of the listed hulls only."""
        hulls = np.asarray(hulls, np.int64)
        keep = np.isin(self._hull_of, hulls)
        sizes = np.bincount(self._hull_of[keep], minlength=len(self.starts))[hulls]
        return HullSurface(self.planes[keep], np.cumsum([0, *sizes[:-1]]), self.centres[hulls],
                           self.radii[hulls])

    def near(self, centre: np.ndarray, radius: float) -> HullSurface:
        """The hulls whose bounding spheres come within ``radius`` of ``centre`` (the others
        cannot touch a sponge held there; at least the nearest one)."""
        gap = np.linalg.norm(self.centres - centre, axis=1) - self.radii
        keep = np.flatnonzero(gap <= radius)
        return self.subset(keep if len(keep) else [int(gap.argmin())])

    def transformed(self, origin: np.ndarray, rot: np.ndarray) -> HullSurface:
        """The surface in the frame with ``origin`` (3,) and axes ``rot`` (3, 3, columns)."""
        n = self.planes[:, :3] @ rot
        d = self.planes[:, :3] @ origin + self.planes[:, 3]
        return HullSurface(np.c_[n, d], self.starts, (self.centres - origin) @ rot, self.radii)

    def shifted(self, dz: float) -> HullSurface:
        """The surface moved by ``dz`` along the frame's z."""
        p = self.planes.copy()
        p[:, 3] -= p[:, 2] * dz
        return HullSurface(p, self.starts, self.centres + [0.0, 0.0, dz], self.radii)

    def distance(self, points: np.ndarray, reach: float = REACH
                 ) -> tuple[np.ndarray, np.ndarray]:
        """Signed distance (k,) of ``points`` (k, 3) to the union and the outward normal (k, 3)
        of the plane that gives it: the max over each hull's planes, the min over the hulls.
        Only hulls whose bounding sphere lies within ``reach`` of some point are searched: a
        point farther than that from every hull gets ``reach``."""
        gap = np.linalg.norm(points[:, None] - self.centres[None], axis=2) - self.radii
        hulls = np.flatnonzero((gap < reach).any(0))
        k = np.arange(len(points))
        if len(hulls) == 0:
            return np.full(len(points), reach), np.tile([0.0, 0.0, -1.0], (len(points), 1))
        surf = self.subset(hulls) if len(hulls) < len(self.starts) else self
        far = ~(gap < reach).any(1)
        d = points @ surf.planes[:, :3].T + surf.planes[:, 3]  # (k, P)
        per_hull = np.maximum.reduceat(d, surf.starts, axis=1)  # (k, H)
        h = per_hull.argmin(1)
        # the plane that gives each point's distance: the largest of its hull's planes
        lo, hi = surf.starts[h], np.r_[surf.starts[1:], len(surf.planes)][h]
        cols = np.arange(d.shape[1])
        plane = np.where((cols >= lo[:, None]) & (cols < hi[:, None]), d, -np.inf).argmax(1)
        sd = np.minimum(per_hull[k, h], np.where(far, reach, np.inf))
        return sd, surf.planes[plane, :3]


def contact_constants(spec: SpongeConfig, contact_stiffness: float, onset: float,
                      engage: float | None) -> tuple[float, float, float]:
    """The penalty contact's checked constants ``(stiffness N/m, onset m, engage m)``;
    ``engage`` defaults to the sponge's touch margin and must stay inside the hull distances'
    search (:data:`REACH`)."""
    if contact_stiffness <= 0:
        raise ValueError(f"contact_stiffness={contact_stiffness}: must be > 0 (N/m)")
    if onset <= 0:
        raise ValueError(f"onset={onset}: must be > 0 (m)")
    engage = float(spec.touch_margin if engage is None else engage)
    if not 0 <= engage < REACH - spec.radius:
        raise ValueError(f"engage={engage}: must lie in [0, {REACH - spec.radius}) m (the hull "
                         f"distances are searched {REACH} m out)")
    return float(contact_stiffness), float(onset), engage


class FlexModel:
    """The simulation's flex sponge as a compiled MuJoCo model of the sponge alone.

    Attributes
    ----------
    spec : SpongeConfig
        The sponge (``dof`` quadratic or trilinear).
    physics : dm_control.mjcf.Physics
        The sponge-only model (no gravity: a solve adds it per pose, in the handle frame);
        its ``model.flex_stiffness`` is the elasticity's compiled stiffness matrix.
    rest : (n, 3)
        The nodes at rest in the handle frame (z into the surface, the top at z = 0), node
        ``(ix * g + iy) * g + iz`` on the box ``[-x/2, x/2] x [-y/2, y/2] x [0, z]``.
    free, pinned : (n_free,), (n_pinned,) int64
        The nodes that move and those held by the handle.
    dofs : (3 n_free,) int64
        The free nodes' flat coordinates in ``nodes.ravel()``.
    mass : (n_free,)
        The free nodes' masses (kg).
    grid : (3,) int
        Vertices per axis (``sponge.count``).
    W : (V, n)
        The vertices from the nodes: ``vertices = W @ nodes`` (MuJoCo's interpolation).
    """

    def __init__(self, sponge: SpongeConfig | None = None) -> None:
        from dm_control import mjcf

        from cpp_rl.sim.entities import Sponge

        self.spec = sponge or SpongeConfig()
        if self.spec.dof not in INTERP_ORDER:
            raise ValueError(f"sponge.dof={self.spec.dof!r}: the quasi-static model supports "
                             f"{sorted(INTERP_ORDER)} (interpolated flex dofs)")
        entity = Sponge(self.spec)
        arena = mjcf.RootElement(model="sponge_only")
        arena.option.gravity = [0, 0, 0]  # gravity is added per pose, in the handle frame
        arena.worldbody.add("site", name="handle").attach(entity.mjcf_model)
        self.physics = mjcf.Physics.from_xml_string(arena.to_xml_string(),
                                                    assets=arena.get_assets())
        m = self.physics.model
        order = INTERP_ORDER[self.spec.dof]
        g = order + 1
        size = np.asarray(self.spec.size, np.float64)
        axes = [np.linspace(0.0, 1.0, g)] * 3
        # Nodes (ix * g + iy) * g + iz on the box [-x/2, x/2] x [-y/2, y/2] x [0, z], as the
        # flexcomp lays them out (checked against the model below).
        s = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
        self.rest = (s - [0.5, 0.5, 0.0]) * size
        node_body = self.node_bodies(m, g)
        self.free = np.array(sorted(node_body), np.int64)
        self.pinned = np.setdiff1d(np.arange(g ** 3), self.free)
        got = np.array([m.body_pos[node_body[i]] for i in self.free])
        if not np.allclose(got, self.rest[self.free], atol=1e-9):
            raise RuntimeError("the flexcomp's node layout differs from the quasi-static model's")
        self.mass = np.array([m.body_mass[node_body[i]] for i in self.free])
        # Vertices from nodes: the tensor-product Lagrange basis of the grid's vertices.
        self.grid = tuple(int(c) for c in self.spec.count)
        self.W = tensor_basis(*(np.linspace(0, 1, c) for c in self.grid), order)
        self.dofs = np.stack([3 * self.free, 3 * self.free + 1, 3 * self.free + 2], 1).ravel()

    @staticmethod
    def node_bodies(model, g: int) -> dict[int, int]:
        """The flexcomp's free node bodies (named ``..sponge_ix_iy_iz``) of a MuJoCo model:
        node id ``(ix * g + iy) * g + iz`` -> body id."""
        out = {}
        for b in range(model.nbody):
            tail = model.body(b).name.rsplit("_", 3)
            if len(tail) == 4 and tail[0].endswith("sponge") and all(t.isdigit() for t in tail[1:]):
                ix, iy, iz = map(int, tail[1:])
                out[(ix * g + iy) * g + iz] = b
        return out

    def elastic(self, nodes: np.ndarray) -> np.ndarray:
        """Elastic force (n, 3) on every node (0 on the pinned ones) from MuJoCo's flex."""
        import mujoco

        d = self.physics.data
        d.qpos[:] = (nodes[self.free] - self.rest[self.free]).ravel()
        d.qvel[:] = 0.0
        mujoco.mj_forward(self.physics.model.ptr, d.ptr)
        f = np.zeros_like(nodes)
        f[self.free] = np.asarray(d.qfrc_passive).reshape(-1, 3)
        return f

    def elastic_jacobian(self, nodes: np.ndarray, f0: np.ndarray, eps: float = 1e-6
                         ) -> np.ndarray:
        """d(elastic force)/d(free node coordinates) (3 n_free, 3 n_free) at ``nodes``, whose
        force is ``f0`` (:meth:`elastic`), by forward differences of MuJoCo's force (72
        evaluations of the 24-node flex: about 3 ms)."""
        idx = self.dofs
        jac = np.empty((len(idx), len(idx)))
        x = nodes.copy()
        for c, i in enumerate(idx):
            x.ravel()[i] += eps
            jac[:, c] = (self.elastic(x).ravel()[idx] - f0.ravel()[idx]) / eps
            x.ravel()[i] -= eps
        return jac


__all__ = ["INTERP_ORDER", "MARGIN", "REACH", "STIFFNESS", "FlexModel", "HullSurface",
           "lagrange", "tensor_basis"]
