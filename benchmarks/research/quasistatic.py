"""The flex sponge's single-press reference: one press at a time, MuJoCo's own elastic force.

The same flex sponge as the flex backends (:class:`cpp_rl.contact.flex.model.FlexModel`, the
simulation's MuJoCo flex), held at the task's handle pose, in static equilibrium between

- its elastic forces, taken from MuJoCo itself (``qfrc_passive`` of the sponge-only model: the
  corotational elasticity of the interpolated flex, exactly as the simulation computes it),
- gravity on its nodes, and
- a contact between its vertices (spheres of ``sponge.radius``) and the object's coacd hulls
  (the simulation's collision geometry): a vertex whose sphere comes ``p`` closer than the
  sponge's ``touch_margin`` to the union of the hulls (:class:`~cpp_rl.contact.flex.model.
  HullSurface`, the face planes' distances; MuJoCo's flex contacts push within their margin)
  is pushed out along the hull's face normal, by a penalty of about ``contact_stiffness * p``
  (:data:`~cpp_rl.contact.flex.model.STIFFNESS`) or by MuJoCo's own soft-contact law per
  vertex (``law="mujoco"``, which matches the MuJoCo patches worse). Frictionless.

The handle is taken at its target (the weld holds it within about 5 um in the simulation). The
press follows the task's: the sponge starts ``contact.approach_height`` above the pose and
moves down along the tool z in ``steps`` increments, each solved from the last (in a bowl the
sponge's ends meet the walls first and stay curled up, an equilibrium of MuJoCo's flex as
well). The contact points are the vertices within :data:`~cpp_rl.contact.flex.model.MARGIN`
of the hulls (``rule="vertices"``, as MuJoCo reports its flex contacts) or points of the
sampled bottom face (``rule="face"``); :func:`cpp_rl.contact.flex.backend.task_patch` turns them
into pixels by the task's own rule.

The solve is sequential (MuJoCo's passive force per iteration, hull planes per distance) and
slower than the MuJoCo press itself: a reference for the batched solve of the flex backends
(:mod:`cpp_rl.contact.flex.solve`, tested against it), scored by
``benchmarks/research/quasi_static_press.py`` (held-out IoU 0.840 on the calibration's
presses; the same contact rule on MuJoCo's own sponge state 0.923).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cpp_rl.config import SpongeConfig
from cpp_rl.contact.flex.model import (
    INTERP_ORDER,
    MARGIN,
    REACH,
    STIFFNESS,
    FlexModel,
    contact_constants,
    HullSurface,
    tensor_basis,
)

RULE = "vertices"  # the contact points: the flex's vertices within the margin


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


class QuasiStaticSponge(FlexModel):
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
        contacts push within the whole margin (of the 200 calibration presses' contacts,
        nearly all those 0-2 mm apart carry force, none farther apart; contacts are reported
        out to twice the margin).
    """

    def __init__(self, sponge: SpongeConfig | None = None, contact_stiffness: float = STIFFNESS,
                 onset: float = 5e-4, engage: float | None = None, law: str = "penalty",
                 multiplicity: float = 1.0) -> None:
        super().__init__(sponge)
        self.contact_stiffness, self.onset, self.engage = contact_constants(
            self.spec, contact_stiffness, onset, engage)
        if law not in ("penalty", "mujoco"):
            raise ValueError(f"law={law!r}: expected 'penalty' or 'mujoco'")
        if multiplicity <= 0:
            raise ValueError(f"multiplicity={multiplicity}: must be > 0")
        self.law, self.multiplicity = law, float(multiplicity)
        m = self.physics.model
        g = INTERP_ORDER[self.spec.dof] + 1
        # MuJoCo's soft-contact constants of the flex (law="mujoco"): solimp, the reference
        # stiffness of its solref, and each vertex's effective mass (pinned nodes: immovable).
        fid = 0
        self._solimp = np.asarray(m.flex_solimp[fid], np.float64)
        tau, zeta = (float(v) for v in m.flex_solref[fid])
        self._kref = 1.0 / (self._solimp[1] * tau * zeta) ** 2
        inv = np.full(g ** 3, 1.0 / self.spec.handle_mass)  # the pinned nodes move with it
        inv[self.free] = 1.0 / self.mass
        self._meff = 1.0 / (self.W ** 2 @ inv)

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
        r, idx = self.spec.radius, self.dofs
        force, fel, sd, n, v, dfc = self._residual(x, surface, fg)
        norm = float(np.linalg.norm(force.ravel()[idx]))
        jac, it, lam = None, 0, 1e-6
        for it in range(1, iterations + 1):
            if np.abs(force.ravel()[idx]).max() < force_tol:
                break
            if jac is None or it % refresh == 0:
                jac = self.elastic_jacobian(x, fel)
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


__all__ = ["RULE", "PressState", "QuasiStaticSponge"]
