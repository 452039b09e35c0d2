"""Composer entities of the wiping scene: the deformable sponge and the target object.

Tool frame (the convention of :mod:`cpp_rl.geometry.frames`): z points into the surface (the
pressing direction), x along the sponge's long edge, y along the motion. The sponge entity is
built in that frame: its top face, pinned to the handle, lies at z = 0 and its bottom at
z = +height.
"""

from __future__ import annotations

import numpy as np
from dm_control import composer, mjcf

from cpp_rl.config import SpongeConfig


class Sponge(composer.Entity):
    """A ``flexcomp`` grid (dim 3) whose top layer is pinned to the handle.

    Attach it with ``arena.add_free_entity``: the attachment frame then is the free handle body,
    which the task welds to a mocap body (a flex cannot be pinned to a mocap body directly).

    With ``press_stroke`` > 0 the sponge hangs from a plunger instead: a body on a slide joint
    along the tool z (range +-``press_stroke``, viscous ``press_damping`` N s/m, gravity
    compensated) driven by a force actuator (:attr:`press_actuator`, control in newtons), the
    force-controlled press of a wiping robot's compliant wrist. Slide position 0 puts the
    sponge where it hangs without a plunger.
    """

    def _build(self, spec: SpongeConfig, press_stroke: float = 0.0,
               press_damping: float = 0.0, max_force: float = 100.0) -> None:
        self.spec = spec
        self._mjcf_root = mjcf.RootElement(model="sponge")
        nx, ny, nz = (int(c) for c in spec.count)
        lx, ly, lz = (float(s) for s in spec.size)
        body = self._mjcf_root.worldbody
        self.press_actuator = self.press_joint = None
        if press_stroke > 0:
            # The carriage (the free body the task welds to its mocap) keeps a small mass of
            # its own; the handle's mass moves with the plunger, whose weight the arm carries.
            body.add("geom", name="carriage", type="sphere", size=[0.005], mass=0.05,
                     contype=0, conaffinity=0, group=3)
            body = body.add("body", name="plunger", gravcomp=1.0)
            self.press_joint = body.add(
                "joint", name="press", type="slide", axis=[0, 0, 1],
                range=[-press_stroke, press_stroke], limited=True, damping=press_damping)
            self.press_actuator = self._mjcf_root.actuator.add(
                "motor", name="press", joint=self.press_joint, gear=[1.0],
                ctrllimited=True, ctrlrange=[0.0, max_force])
        self.tool_body = body  # the body the sponge's top is pinned to
        # The plunger carries the handle's mass itself (a jointed body needs a mass of its own).
        handle = body if press_stroke > 0 else body.add("body", name="handle_mass")
        # The handle's mass and a visual block above the sponge (no collisions).
        handle.add("geom", name="handle", type="box", size=[lx / 4, ly / 4, 0.01],
                   pos=[0, 0, -0.01], mass=spec.handle_mass, contype=0, conaffinity=0,
                   rgba=[0.3, 0.3, 0.35, 1], group=1)
        fc = body.add(
            "flexcomp", name="sponge", type="grid", dim=3, count=[nx, ny, nz],
            spacing=[lx / (nx - 1), ly / (ny - 1), lz / (nz - 1)], pos=[0, 0, lz / 2],
            mass=spec.mass, radius=spec.radius, rgba=[0.95, 0.85, 0.3, 1], dof=spec.dof)
        fc.elasticity.young = spec.young
        fc.elasticity.poisson = spec.poisson
        fc.elasticity.damping = spec.damping
        fc.contact.friction = [spec.friction, 0.005, 0.0001]
        fc.contact.selfcollide = "none"
        fc.contact.condim = 3
        # Contacts within ``touch_margin`` are reported but exert no force (gap = margin): a
        # sponge face resting on the surface touches it even where it is not pressed.
        fc.contact.margin = spec.touch_margin
        fc.contact.gap = spec.touch_margin
        # Contact stiffness: the default (time constant 20 ms) lets the light flex vertices sink
        # centimetres into the hulls under a press.
        fc.contact.solref = [spec.contact_timeconst, 1.0]
        fc.contact.solimp = [0.95, 0.99, 0.001, 0.5, 2]
        # The handle holds the middle ``pinned_length`` x ``pinned_width`` of the top (z = 0,
        # the handle side) down to ``pinned_depth`` of the height, so the ends can bend into a
        # curved surface. Pins index the grid's vertices (dof full) or its interpolation nodes
        # (3 x 3 x 3 for quadratic, 2 x 2 x 2 for trilinear); either way point (ix, iy, iz) has
        # id (ix * ny + iy) * nz + iz. A single held column of the top layer is a hinge: the
        # sponge seesaws about it at no elastic cost (``pinned_depth`` > 0 holds a second layer).
        gx, gy, gz = {"full": (nx, ny, nz), "quadratic": (3, 3, 3),
                      "trilinear": (2, 2, 2)}[spec.dof]
        x, y = np.linspace(-0.5, 0.5, gx), np.linspace(-0.5, 0.5, gy)
        z = np.linspace(0.0, 1.0, gz)
        held_x = np.flatnonzero(np.abs(x) <= spec.pinned_length / 2 + 1e-9)
        held_y = np.flatnonzero(np.abs(y) <= spec.pinned_width / 2 + 1e-9)
        held_z = np.flatnonzero(z <= spec.pinned_depth + 1e-9)
        fc.add("pin", id=[(int(ix) * gy + int(iy)) * gz + int(iz)
                          for ix in held_x for iy in held_y for iz in held_z])
        self._flexcomp = fc

    @property
    def mjcf_model(self) -> mjcf.RootElement:
        return self._mjcf_root

    @property
    def flex_name(self) -> str:
        return self._flexcomp.full_identifier


class TargetObject(composer.Entity):
    """The object to wipe: a visual mesh plus convex collision hulls (coacd).

    Parameters
    ----------
    vertices, faces : the object's visual mesh (metres, world frame).
    hulls : list of (V, F) convex pieces.
    friction : sliding friction of the hulls.
    """

    def _build(self, vertices: np.ndarray, faces: np.ndarray,
               hulls: list[tuple[np.ndarray, np.ndarray]], friction: float = 0.5) -> None:
        self._mjcf_root = mjcf.RootElement(model="target")
        asset, body = self._mjcf_root.asset, self._mjcf_root.worldbody
        # inertia="shell": an open surface has no volume (the body is static anyway).
        asset.add("mesh", name="visual", vertex=np.asarray(vertices).ravel(),
                  face=np.asarray(faces).ravel(), inertia="shell")
        body.add("geom", name="visual", type="mesh", mesh="visual", contype=0, conaffinity=0,
                 group=1, rgba=[0.7, 0.72, 0.78, 1])
        self.hull_geoms = []
        for i, (v, f) in enumerate(hulls):
            asset.add("mesh", name=f"hull{i}", vertex=np.asarray(v).ravel(),
                      face=np.asarray(f).ravel())
            self.hull_geoms.append(body.add(
                "geom", name=f"hull{i}", type="mesh", mesh=f"hull{i}", group=3,
                friction=[friction, 0.005, 0.0001], rgba=[0.2, 0.6, 0.9, 0.3]))

    @property
    def mjcf_model(self) -> mjcf.RootElement:
        return self._mjcf_root
