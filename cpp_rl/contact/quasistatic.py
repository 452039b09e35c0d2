"""The pressed sponge's state per pose: a quasi-static solve of the simulation's own flex.

The footprint model (:mod:`cpp_rl.contact.footprint`) guesses where the pressed sponge's bottom
rests from the surface under it; sessions 4-8 found that no rule on that surface pins the
deepest contact down to the half millimetre the calibration bound needs (the learned depth head
stops near 1.2 mm). This module computes the sponge's state instead: the same flex as the
simulation of record (:class:`cpp_rl.sim.entities.Sponge`, MuJoCo's interpolated-dof flex:
3 x 3 x 3 nodes for ``dof: quadratic``, the middle of the top layer pinned to the handle), held
at the task's handle pose, in static equilibrium between

- its elastic forces, taken from MuJoCo itself (``qfrc_passive`` of a sponge-only model: the
  corotational elasticity of the interpolated flex, exactly as the simulation computes it),
- gravity on its nodes, and
- a penalty contact between its vertices (spheres of ``sponge.radius``) and the object's coacd
  hulls (the simulation's collision geometry): a vertex whose sphere comes ``p`` closer than
  the sponge's ``touch_margin`` to the union of the hulls (MuJoCo's flex contacts push within
  their margin) is pushed out along the hull's face normal with about ``contact_stiffness *
  p``. Its stiffness and the contact points' margin (:data:`STIFFNESS`, :data:`MARGIN`) are the
  model's fitted constants; MuJoCo's own soft-contact law per vertex is an option that matched
  the MuJoCo patches worse (frictionless: Coulomb friction along the approach matched worse
  too, and was dropped).

The handle is taken at its target (the weld holds it within about 5 um in the simulation). The
press follows the task's: the sponge starts ``contact.approach_height`` above the pose and
moves down along the tool z in ``steps`` increments, each solved from the last. That path
matters: in a bowl the sponge's ends meet the walls first and stay curled up (an equilibrium
of MuJoCo's flex as well), which a solve from the sponge's rest shape at the final pose misses
(6-7 mm off on the bowls in the throwaway check that found it).

The contact points are the vertices within :data:`MARGIN` of the hulls (as MuJoCo reports its
flex contacts), and :func:`task_patch` turns them into pixels by the task's own rule. The
solve is sequential (MuJoCo's passive force per iteration, hull planes per distance) and
slower than the MuJoCo press itself, so this is a reference model
(``benchmarks/quasi_static_press.py`` scores it against the MuJoCo presses: held-out IoU 0.840
on the calibration's presses), not a training backend.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cpp_rl.config import SpongeConfig

# Interpolation nodes per axis of MuJoCo's interpolated flex dofs.
INTERP_ORDER = {"trilinear": 1, "quadratic": 2}
# The penalty stiffness (N/m) and the contact points' margin (m) chosen on the fit half of the
# calibration's presses (benchmarks/quasi_static_press.py, benchmarks/quasi_static_press.json).
STIFFNESS, MARGIN, RULE = 300.0, 0.0045, "vertices"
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


@dataclass
class PressState:
    """A solved press, in the handle frame (z into the surface, top of the sponge at z = 0).

    ``nodes`` (n, 3), ``vertices`` (V, 3), ``gap`` (V,) each vertex sphere's distance to the
    hulls (negative: sunk in), ``normal`` (V, 3) the hull normal there, ``iterations`` the
    Newton iterations used, ``residual`` the largest force left on a free node (N).
    """

    nodes: np.ndarray
    vertices: np.ndarray
    gap: np.ndarray
    normal: np.ndarray
    iterations: int
    residual: float


class QuasiStaticSponge:
    """The simulation's flex sponge solved for static equilibrium at a held handle pose.

    Parameters
    ----------
    sponge : SpongeConfig
        The sponge of the simulation (``dof`` quadratic or trilinear).
    contact_stiffness : float
        Penalty stiffness (N/m) of a vertex closer than ``engage`` to the hulls.
    onset : float
        Depth (m) over which the penalty's stiffness rises from 0 (:meth:`contact_force`).
    law : str
        ``penalty`` (``contact_stiffness``, ``onset``) or ``mujoco`` (MuJoCo's soft-contact
        steady state per vertex, scaled by ``multiplicity``): :meth:`contact_force`.
    multiplicity : float
        Contacts per vertex of the ``mujoco`` law.
    engage : float, optional
        Gap (m) between a vertex's sphere and the hulls below which the contact pushes
        (default the sponge's ``touch_margin``). The simulation sets its contacts' ``gap`` to
        the margin so that they would push only once the spheres touch, but MuJoCo's flex
        contacts push within the whole margin (in a throwaway check of the 200 calibration
        presses' contacts, nearly all those 0-2 mm apart carried force, none farther apart;
        contacts are reported out to twice the margin).
    """

    def __init__(self, sponge: SpongeConfig | None = None, contact_stiffness: float = STIFFNESS,
                 onset: float = 5e-4, engage: float | None = None, law: str = "penalty",
                 multiplicity: float = 1.0) -> None:
        import mujoco
        from dm_control import mjcf

        from cpp_rl.sim.entities import Sponge

        self.spec = sponge or SpongeConfig()
        if self.spec.dof not in INTERP_ORDER:
            raise ValueError(f"sponge.dof={self.spec.dof!r}: the quasi-static model supports "
                             f"{sorted(INTERP_ORDER)} (interpolated flex dofs)")
        if contact_stiffness <= 0:
            raise ValueError(f"contact_stiffness={contact_stiffness}: must be > 0 (N/m)")
        if onset <= 0:
            raise ValueError(f"onset={onset}: must be > 0 (m)")
        self.contact_stiffness, self.onset = float(contact_stiffness), float(onset)
        self.engage = float(self.spec.touch_margin if engage is None else engage)
        if not 0 <= self.engage < REACH - self.spec.radius:
            raise ValueError(f"engage={self.engage}: must lie in [0, {REACH - self.spec.radius}) "
                             f"m (the hull distances are searched {REACH} m out)")
        if law not in ("penalty", "mujoco"):
            raise ValueError(f"law={law!r}: expected 'penalty' or 'mujoco'")
        if multiplicity <= 0:
            raise ValueError(f"multiplicity={multiplicity}: must be > 0")
        self.law, self.multiplicity = law, float(multiplicity)
        self._mujoco = mujoco
        entity = Sponge(self.spec)
        arena = mjcf.RootElement(model="sponge_only")
        arena.option.gravity = [0, 0, 0]  # gravity is added per pose, in the handle frame
        arena.worldbody.add("site", name="handle").attach(entity.mjcf_model)
        self._physics = mjcf.Physics.from_xml_string(arena.to_xml_string(),
                                                     assets=arena.get_assets())
        m = self._physics.model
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
        # MuJoCo's soft-contact constants of the flex (law="mujoco"): solimp, the reference
        # stiffness of its solref, and each vertex's effective mass (pinned nodes: immovable).
        fid = 0
        self._solimp = np.asarray(m.flex_solimp[fid], np.float64)
        tau, zeta = (float(v) for v in m.flex_solref[fid])
        self._kref = 1.0 / (self._solimp[1] * tau * zeta) ** 2
        inv = np.full(g ** 3, 1.0 / self.spec.handle_mass)  # the pinned nodes move with it
        inv[self.free] = 1.0 / self.mass
        self._meff = 1.0 / (self.W ** 2 @ inv)
        self._dofs = np.stack([3 * self.free, 3 * self.free + 1, 3 * self.free + 2], 1).ravel()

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

    def state_of(self, physics, origin: np.ndarray, rot: np.ndarray, surface: HullSurface
                 ) -> PressState:
        """The simulation's own sponge (a ``physics`` holding the same flex) as a
        :class:`PressState` in the handle frame (``origin``, ``rot``; ``surface`` in that
        frame): to score the contact rule on MuJoCo's state instead of the solved one."""
        g = INTERP_ORDER[self.spec.dof] + 1
        ids = self.node_bodies(physics.model, g)
        x = self.rest.copy()
        x[self.free] = (np.asarray(physics.data.xpos)[[ids[i] for i in self.free]] - origin) @ rot
        v = self.W @ x
        sd, n = surface.distance(v)
        return PressState(x, v, sd - self.spec.radius, n, 0, float("nan"))

    def bottom(self, nodes: np.ndarray, samples: tuple[int, int] = (25, 17)) -> np.ndarray:
        """(sx * sy, 3) points of the sponge's bottom face (z = height at rest) on a regular
        ``samples`` grid of its rest rectangle, through the flex's interpolation."""
        sx, sy = (np.linspace(0, 1, c) for c in samples)
        return tensor_basis(sx, sy, np.ones(1), INTERP_ORDER[self.spec.dof]) @ nodes

    def contacts(self, state: PressState, surface: HullSurface, margin: float = MARGIN,
                 rule: str = RULE, samples: tuple[int, int] = (25, 17)) -> np.ndarray:
        """(k, 3) contact points (handle frame) as the simulation reports them, each at the
        middle of the gap between a sphere of ``sponge.radius`` and the hulls, for the points
        within ``margin`` of the hulls: ``rule="vertices"``, the flex's vertices (MuJoCo
        collides the flex's elements and reports a contact at their nearest vertex, out to
        twice the sponge's ``touch_margin``: with MuJoCo's own sponge state, the vertices within
        4 mm give IoU 0.92 on the calibration's presses); ``rule="face"``, the bottom face
        sampled on a ``samples`` grid (:meth:`bottom`; 0.86 there at 3 mm)."""
        if not 0 < margin < REACH - self.spec.radius:
            raise ValueError(f"margin={margin}: must lie in (0, {REACH - self.spec.radius}) m "
                             f"(the hull distances are searched {REACH} m out)")
        if rule == "vertices":
            pts, gap, n = state.vertices, state.gap, state.normal
        elif rule == "face":
            pts = self.bottom(state.nodes, samples)
            sd, n = surface.distance(pts)
            gap = sd - self.spec.radius
        else:
            raise ValueError(f"rule={rule!r}: expected 'vertices' or 'face'")
        near = gap < margin
        return pts[near] - n[near] * (self.spec.radius + gap[near, None] / 2)

    # ------------------------------------------------------------------ forces
    def elastic(self, nodes: np.ndarray) -> np.ndarray:
        """Elastic force (n, 3) on every node (0 on the pinned ones) from MuJoCo's flex."""
        d = self._physics.data
        d.qpos[:] = (nodes[self.free] - self.rest[self.free]).ravel()
        d.qvel[:] = 0.0
        self._mujoco.mj_forward(self._physics.model.ptr, d.ptr)
        f = np.zeros_like(nodes)
        f[self.free] = np.asarray(d.qfrc_passive).reshape(-1, 3)
        return f

    def _jacobian(self, nodes: np.ndarray, f0: np.ndarray, eps: float = 1e-6) -> np.ndarray:
        """d(elastic force)/d(free node coordinates) (3 n_free, 3 n_free), by forward
        differences of MuJoCo's force (72 evaluations of the 24-node flex: about 3 ms)."""
        idx = self._dofs
        jac = np.empty((len(idx), len(idx)))
        x = nodes.copy()
        for c, i in enumerate(idx):
            x.ravel()[i] += eps
            jac[:, c] = (self.elastic(x).ravel()[idx] - f0.ravel()[idx]) / eps
            x.ravel()[i] -= eps
        return jac

    def contact_force(self, sunk: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Contact force (V,) of the vertices sunk ``sunk`` (V,, m) past the engagement gap
        and its derivative; 0 outside.

        ``law="penalty"``: quadratic over the first :attr:`onset`, then linear with slope
        ``contact_stiffness``. ``law="mujoco"``: the steady state of MuJoCo's soft contact,
        ``f = c k_ref m_i imp^2 / (1 - imp) * sunk`` with the sponge's ``solref`` (k_ref =
        1 / (d_max tau zeta)^2), the impedance ``imp`` rising over its ``solimp`` width, the
        vertex's effective mass ``m_i = 1 / sum_j W_ij^2 / m_j`` (light corner nodes give
        soft contacts) and ``c = multiplicity`` (MuJoCo reports a contact per touching
        element, several per vertex)."""
        p = np.maximum(sunk, 0.0)
        if self.law == "penalty":
            w, k = self.onset, self.contact_stiffness
            f = np.where(p < w, k * p * p / (2 * w), k * (p - w / 2))
            df = np.where(p < w, k * p / w, k)
            return np.where(sunk > 0, f, 0.0), np.where(sunk > 0, df, 0.0)
        d0, dmax, width, mid, power = self._solimp
        x = np.clip(p / width, 0.0, 1.0)
        low = x <= mid
        y = np.where(low, x ** power / mid ** (power - 1),
                     1 - (1 - x) ** power / (1 - mid) ** (power - 1))
        dy = np.where(low, power * x ** (power - 1) / mid ** (power - 1),
                      power * (1 - x) ** (power - 1) / (1 - mid) ** (power - 1))
        dy = np.where(p / width < 1.0, dy, 0.0) / width
        imp = d0 + y * (dmax - d0)
        dimp = dy * (dmax - d0)
        scale = self.multiplicity * self._kref * self._meff
        h = imp * imp / (1 - imp)
        f = scale * h * p
        df = scale * (h + p * dimp * imp * (2 - imp) / (1 - imp) ** 2)
        return np.where(sunk > 0, f, 0.0), np.where(sunk > 0, df, 0.0)

    def _residual(self, x: np.ndarray, surface: HullSurface, fg: np.ndarray):
        """Force on every node (n, 3), the elastic part, the vertex distances and normals and
        the contact force's slope per vertex."""
        v = self.W @ x
        sd, n = surface.distance(v)
        fc, dfc = self.contact_force(self.spec.radius + self.engage - sd)
        fel = self.elastic(x)
        fv = fc[:, None] * n
        force = fel + fg + self.W.T @ fv
        return force, fel, sd, n, v, dfc

    # ------------------------------------------------------------------ solve
    def equilibrium(self, surface: HullSurface, gravity: np.ndarray, nodes: np.ndarray | None
                    = None, iterations: int = 40, force_tol: float = 1e-4,
                    max_step: float = 2e-3, refresh: int = 5) -> PressState:
        """Static equilibrium from ``nodes`` (default: the rest shape) against ``surface`` (in
        the handle frame) under ``gravity`` (3,, the handle frame).

        Newton's method on the free nodes' force balance: the elastic Jacobian by differences
        of MuJoCo's force (every ``refresh`` iterations), the contact's from the active
        vertices' normals (every iteration); each step clipped to ``max_step`` (m) per
        coordinate and damped (Levenberg-Marquardt) until the force's norm shrinks (a contact
        switching on or off makes the balance non-smooth). Stops when no free node carries
        more than ``force_tol`` (N), when no damping helps, or after ``iterations``."""
        x = (self.rest if nodes is None else nodes).copy()
        fg = np.zeros_like(x)
        fg[self.free] = self.mass[:, None] * np.asarray(gravity, np.float64)[None]
        r, idx = self.spec.radius, self._dofs
        force, fel, sd, n, v, dfc = self._residual(x, surface, fg)
        norm = float(np.linalg.norm(force.ravel()[idx]))
        jac, it, lam = None, 0, 1e-6
        for it in range(1, iterations + 1):
            if np.abs(force.ravel()[idx]).max() < force_tol:
                break
            if jac is None or it % refresh == 0:
                jac = self._jacobian(x, fel)
            act = dfc > 0
            b = (self.W[act, :, None] * n[act, None, :]).reshape(int(act.sum()), 3 * len(x))[:, idx]
            hess = -jac + (b * dfc[act, None]).T @ b + 1e-3 * np.eye(len(idx))
            rhs = force.ravel()[idx]
            scale = np.abs(np.diag(hess))
            for _ in range(12):  # Levenberg-Marquardt: damp until the force shrinks
                dx = np.linalg.solve(hess + lam * np.diag(scale), rhs)
                step = float(np.abs(dx).max())
                if step > max_step:
                    dx *= max_step / step
                trial = x.copy()
                trial.ravel()[idx] += dx
                got = self._residual(trial, surface, fg)
                got_norm = float(np.linalg.norm(got[0].ravel()[idx]))
                if got_norm < norm:
                    lam = max(lam / 3, 1e-9)
                    break
                lam *= 4
            else:
                break  # no damping reduces the force: as close as this solve gets
            x, (force, fel, sd, n, v, dfc), norm = trial, got, got_norm
        return PressState(x, v, sd - r, n, it, float(np.abs(force[self.free]).max()))

    def press(self, surface: HullSurface, gravity: np.ndarray, approach: float = 0.02,
              steps: int = 20, iterations: int = 10) -> PressState:
        """The task's press: from ``approach`` (m) above, down to the pose in ``steps``
        increments, each solved from the last, then solved to convergence at the pose."""
        if steps < 1:
            raise ValueError(f"steps={steps}: the approach needs at least one increment")
        state = None
        for i in range(steps + 1):
            final = i == steps
            state = self.equilibrium(surface.shifted(approach * (1 - i / steps)), gravity,
                                     None if state is None else state.nodes,
                                     4 * iterations if final else iterations)
        return state


def task_patch(task, points: np.ndarray, origin: np.ndarray, rot: np.ndarray) -> np.ndarray:
    """(R, R) bool: the pixels the simulation's task marks for contact ``points`` (k, 3, world)
    of a sponge held at ``origin`` (3,) with axes ``rot`` (3, 3): the task's own
    :meth:`~cpp_rl.sim.wiping.WipingTask.touched_pixels`, fed these points instead of MuJoCo's
    (the rule is not copied, so it cannot drift from the simulation's)."""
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
