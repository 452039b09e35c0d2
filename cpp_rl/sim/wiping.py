"""The simulation of record: a dm-control composer task pressing a flex sponge onto the target.

Each control step takes the next tool pose as an action ``(u, v, heading)`` in UV. The pose
follows the paper (Sec. III-D, Eq. 5): contact point S(u, v), tool z along the inward surface
normal, the sponge's long edge perpendicular to the heading; the tool z follows the mean normal
within ``contact.normal_radius`` of S (a compliant wrist seating the sponge on the patch it
covers; 0 gives the paper's point normal). How the sponge is pressed (``contact.press``):

- ``force`` (the default): as a wiping robot presses. The sponge hangs from a plunger on a
  slide joint along the tool z, pushed by a force actuator with ``contact.press_force``
  newtons; the mocap target rests the sponge's bottom on the hulls at S with the plunger at 0,
  and the plunger travels ``press_stroke`` either way until the surface carries the force. The
  sponge sinks into concave bottoms and creases as far as the force takes it, and a rising
  wall pushes it back instead of crushing it.
- ``position``: the paper's Eq. 5, the bottom ``press_depth`` (delta) into the surface, backing
  off where the surface under the sponge's footprint rises (``contact.max_compression``, a
  position-controlled stand-in for a force limit; 0 turns it off).

The mocap body moves smoothly (position lerp, orientation slerp) from the last pose to the new
one over the control step; the handle follows through a weld.

Every ``contact_every`` physics steps the contacts between the sponge and the target's hulls are
read; their outline in the sponge's own frame is filled (contact points are sparse, ~50 a press,
and marking only the hit triangles misses most of the wiped area) and every raster pixel whose
surface point lies inside that outline, within ``contact_band`` of the contact layer, is marked
touched. The coverage raster is the union over the episode, holes pre-covered.

A stability guard ends the episode with ``sim_failure`` set to the cause (``nan``,
``inverted_element``, ``penetration``, ``tracking``) instead of crashing or returning garbage.
Inverted elements are counted every step (``inverted_elements``); up to
``max_inverted_fraction`` of them, none turned beyond ``max_inversion`` of its rest volume, are
tolerated (set both to 0 for the strict guard).
"""

from __future__ import annotations

import logging

import numpy as np
from dm_control import composer, mjcf
from dm_control.composer.observation import observable
from scipy.spatial import ConvexHull, Delaunay, QhullError, cKDTree
from scipy.spatial.transform import Rotation, Slerp

from cpp_rl.config import ContactConfig, SpongeConfig
from cpp_rl.geometry.frames import tool_frames
from cpp_rl.geometry.objects import Geometry
from cpp_rl.geometry.raster import uv_to_pixel
from cpp_rl.sim.entities import Sponge, TargetObject
from cpp_rl.sim.hulls import protrusion

log = logging.getLogger(__name__)

FAILURES = ("nan", "inverted_element", "penetration", "tracking")


class WipingTask(composer.Task):
    """Press the sponge along a sequence of UV poses and track the UV coverage.

    Parameters
    ----------
    geometry : Geometry
        The object's mesh, UV map and raster.
    hulls : list of (V, F)
        Convex collision pieces of the object (:func:`cpp_rl.sim.hulls.decompose`).
    sponge : SpongeConfig
    sim : ContactConfig
        The ``contact`` config (physics and control steps, press depth, guard bounds).
    start : (3,) float
        Initial ``(u, v, heading)``; ``initialize_episode`` presses the sponge there.
    """

    def __init__(self, geometry: Geometry, hulls: list[tuple[np.ndarray, np.ndarray]],
                 sponge: SpongeConfig | None = None, sim: ContactConfig | None = None,
                 start=(0.0, 0.0, 0.0)) -> None:
        self.geometry, self.uvmap, self.raster = geometry, geometry.uvmap, geometry.raster
        self.sponge_spec, self.sim = sponge or SpongeConfig(), sim or ContactConfig()
        self.start = np.asarray(start, np.float64)
        self._arena = composer.Arena()
        model = self._arena.mjcf_model
        model.option.timestep = self.sim.physics_step
        model.option.integrator = "discrete"  # flex elasticity needs it (FACTS)
        model.option.solver = "Newton"
        model.option.iterations = self.sim.solver_iterations
        model.option.noslip_iterations = 0  # the discrete integrator rejects noslip with flexes
        model.visual.__getattr__("global").offwidth = 1280
        model.visual.__getattr__("global").offheight = 960
        self.target = TargetObject(geometry.mesh.vertices, geometry.mesh.faces, hulls,
                                   friction=self.sponge_spec.friction)
        self._arena.attach(self.target)
        self.force_press = self.sim.press == "force"
        self.sponge = Sponge(self.sponge_spec,
                             press_stroke=self.sim.press_stroke if self.force_press else 0.0,
                             press_damping=self.sim.press_damping,
                             max_force=max(100.0, self.sim.press_force))
        self._handle = self._arena.add_free_entity(self.sponge)
        # The body the sponge's top is pinned to: the plunger of the force press, else the
        # handle itself.
        self._tool = self.sponge.tool_body if self.force_press else self._handle
        self._mocap = model.worldbody.add("body", name="tool_mocap", mocap=True)
        # A stiff weld (time constant 2 physics steps): the arm holding the sponge is stiff, and
        # a soft weld lets friction twist the pressed sponge away from its heading.
        model.equality.add("weld", name="tool_weld", body1=self._handle, body2=self._mocap,
                           relpose=[0, 0, 0, 1, 0, 0, 0],
                           solref=[2 * self.sim.physics_step, 1.0],
                           solimp=[0.95, 0.99, 0.001, 0.5, 2])
        lo, hi = geometry.mesh.vertices.min(axis=0), geometry.mesh.vertices.max(axis=0)
        centre, extent = (lo + hi) / 2, float(np.max(hi - lo))
        model.worldbody.add("light", pos=[centre[0], centre[1], hi[2] + 2 * extent],
                            dir=[0, 0, -1], directional=True)
        model.worldbody.add("camera", name="overview",
                            pos=[centre[0], centre[1] - 1.3 * extent, hi[2] + 1.1 * extent],
                            xyaxes=[1, 0, 0, 0, 0.65, 0.76])
        self.set_timesteps(control_timestep=self.sim.control_step,
                           physics_timestep=self.sim.physics_step)
        self._hull_planes = [ConvexHull(v).equations for v, _ in hulls]
        # coacd hulls stand 1-5 mm proud of the true surface; the press depth is measured from
        # the hulls (what the sponge actually meets), so each pixel knows how far they stick out.
        r = self.raster
        lift = np.zeros(r.valid.shape)
        lift[r.valid] = protrusion(hulls, r.position[r.valid], r.normal[r.valid])
        self.hull_lift = np.clip(lift, 0.0, None)
        # The collision surface (hulls) at each valid pixel, for the press limit.
        self._hull_surface = (r.position[r.valid]
                              + r.normal[r.valid] * self.hull_lift[r.valid][:, None])
        # Pixel lookup for the contact patches: a k-d tree over the valid pixels' 3D points.
        self._valid_idx = np.flatnonzero(self.raster.valid.ravel())
        self._pixel_tree = cKDTree(self.raster.position.reshape(-1, 3)[self._valid_idx])
        self._pitch = float(np.sqrt(np.median(self.raster.area[self.raster.valid])))
        # the tool frame the next control step holds instead of its pose's own (set by
        # cpp_rl.contact.mujoco to turn the tool in place across a jump of the frame)
        self.rotation_override: np.ndarray | None = None
        self._build_observables()
        self._reset_state()

    # ------------------------------------------------------------------ composer interface
    @property
    def root_entity(self) -> composer.Entity:
        return self._arena

    @property
    def task_observables(self):
        return self._observables

    @property
    def pitch(self) -> float:
        """The raster's typical pixel size (m): the square root of the median valid pixel's
        area. :meth:`touched_pixels` also marks the pixels within this of a contact."""
        return self._pitch

    def _build_observables(self) -> None:
        obs = {
            "coverage": observable.Generic(lambda p: self.coverage.astype(np.uint8)),
            "new_area": observable.Generic(lambda p: np.array([self.new_area], np.float32)),
            "coverage_ratio": observable.Generic(
                lambda p: np.array([self.raster.coverage(self.coverage)], np.float32)),
            "tool_pose": observable.Generic(lambda p: self.tool_pose(p).astype(np.float32)),
            "contact_count": observable.Generic(
                lambda p: np.array([self.contact_count], np.int32)),
            "normal_force": observable.Generic(
                lambda p: np.array([self.normal_force], np.float32)),
            "inverted_elements": observable.Generic(
                lambda p: np.array([self.inverted_elements], np.int32)),
            "sim_failure": observable.Generic(
                lambda p: np.array([self.failure is not None], np.uint8)),
        }
        for o in obs.values():
            o.enabled = True
        self._observables = obs

    def _reset_state(self) -> None:
        self.coverage = self.raster.initial_coverage()
        self.touched = np.zeros_like(self.coverage)
        self.new_area = 0.0
        self.contact_count = 0
        self.normal_force = 0.0
        self.failure: str | None = None
        self.failure_detail = ""
        self.other_contacts = 0  # contacts not between the sponge and the hulls (should be 0)
        self.inverted_elements = 0
        self.max_inverted_elements = 0
        self._substep = 0
        self._last_action = self.start

    def initialize_episode(self, physics: mjcf.Physics, random_state: np.random.RandomState
                           ) -> None:
        self._reset_state()
        pos, quat = self.mocap_target(self.start, lift=self.sim.approach_height)
        self._set_handle(physics, pos, quat)
        if self.force_press:
            physics.bind(self.sponge.press_joint).qpos = 0.0
            physics.bind(self.sponge.press_actuator).ctrl = self.sim.press_force
        self._rest_volume = self._tet_volumes(physics)  # signed: MuJoCo may wind tets either way
        self._from, self._to = (pos, quat), self.mocap_target(self.start)
        # Press: move down over settle_time, then hold, without counting coverage.
        n = max(1, round(self.sim.settle_time / self.sim.physics_step))
        for i in range(n):
            self._interpolate(physics, min(1.0, 2.0 * (i + 1) / n))
            physics.step()
        self._from = self._to
        self.check_stability(physics)
        self.touched[:] = False
        self.new_area = 0.0

    def before_step(self, physics: mjcf.Physics, action: np.ndarray,
                    random_state: np.random.RandomState) -> None:
        action = np.asarray(action, np.float64)
        if not np.isfinite(action).all():
            self._fail("nan", f"non-finite action {action}")
            action = self._last_action
        self._last_action = action
        self._to = self.mocap_target(action, rot=self.rotation_override)
        self.rotation_override = None
        self._substep = 0
        self.touched = np.zeros_like(self.coverage)

    def before_substep(self, physics: mjcf.Physics, action, random_state) -> None:
        self._substep += 1
        self._interpolate(physics, self._substep / self.sim.substeps)

    def after_substep(self, physics: mjcf.Physics, random_state) -> None:
        if self._substep % self.sim.contact_every == 0 or self._substep == self.sim.substeps:
            self.touched |= self.touched_pixels(physics)

    def after_step(self, physics: mjcf.Physics, random_state) -> None:
        self._from = self._to
        new = self.touched & ~self.coverage
        self.new_area = float(self.raster.area[new].sum())
        self.coverage |= self.touched
        self.check_stability(physics)

    def action_spec(self, physics: mjcf.Physics):
        """The next tool pose in UV: ``(u, v, heading)``, heading in radians (0 = +u)."""
        from dm_env import specs

        return specs.BoundedArray((3,), np.float32, minimum=[-1.0, -1.0, -np.pi],
                                  maximum=[1.0, 1.0, np.pi], name="uv_pose")

    def get_reward(self, physics: mjcf.Physics) -> float:
        """Newly covered fraction of the ROI area (the training reward lives in envs/)."""
        return self.new_area / self.raster.roi_area

    def should_terminate_episode(self, physics: mjcf.Physics) -> bool:
        return self.failure is not None

    def get_discount(self, physics: mjcf.Physics) -> float:
        return 0.0 if self.failure is not None else 1.0

    # ------------------------------------------------------------------ poses
    def tool_rotation(self, pose: np.ndarray) -> np.ndarray:
        """(3, 3) tool frame (columns x, y, z) for a UV pose ``(u, v, heading)``.

        With ``contact.normal_radius`` > 0 the tool z follows the area-weighted mean normal of
        the surface within that radius of S(u, v) instead of the point normal (the paper's
        pose): a compliant wrist that seats the sponge on the patch it covers. The same
        function (:func:`cpp_rl.geometry.frames.tool_frames`) gives the exported end-effector poses.
        """
        return self.tool_rotations(pose)[0]

    def tool_rotations(self, poses: np.ndarray) -> np.ndarray:
        """(N, 3, 3) :meth:`tool_rotation` of each pose of ``poses`` (N, 3)."""
        poses = np.asarray(poses, np.float64).reshape(-1, 3)
        return tool_frames(self.uvmap, poses[:, :2], poses[:, 2], self.sim.normal_radius)

    def mocap_target(self, pose: np.ndarray, lift: float = 0.0, rot: np.ndarray | None = None
                     ) -> tuple[np.ndarray, np.ndarray]:
        """Handle position (3,) and quaternion (4, wxyz) that press the sponge's bottom
        ``press_depth`` into the collision surface (the hulls) at ``pose`` (the force press: that
        rest it on the surface with the plunger at 0); ``lift`` raises it along the normal;
        ``rot`` (3, 3): hold this tool frame instead of the pose's own."""
        pose = np.asarray(pose, np.float64)
        rot = self.tool_rotation(pose) if rot is None else np.asarray(rot, np.float64)
        contact = self.uvmap.point(pose[None, :2])[0]
        i, j = uv_to_pixel(pose[None, :2], self.raster.resolution)[0]
        if self.force_press:  # the plunger at 0 rests the sponge on the hulls; the force presses
            depth = -lift - self.hull_lift[i, j]
        else:
            depth = self.sim.press_depth - lift - self.hull_lift[i, j]
            depth -= self.press_retreat(contact, rot, self.hull_lift[i, j])
        pos = contact + rot[:, 2] * (depth - self.sponge_spec.thickness)
        q = Rotation.from_matrix(rot).as_quat()  # xyzw
        return pos, np.array([q[3], q[0], q[1], q[2]])

    def footprint_heights(self, contact: np.ndarray, rot: np.ndarray) -> np.ndarray:
        """Heights (k,) of the collision surface (the hulls) under the sponge's bottom face,
        towards the handle along the tool's -z, relative to ``contact`` (3,): the hull-surface
        points of the valid pixels inside the sponge's rectangle in the tool frame ``rot``
        (3, 3). Positive: the surface stands above the contact point (a concave region)."""
        half = np.asarray(self.sponge_spec.size[:2], np.float64) / 2
        idx = self._pixel_tree.query_ball_point(contact, float(np.linalg.norm(half)) + 1e-3)
        if len(idx) == 0:
            return np.zeros(0)
        local = (self._hull_surface[np.asarray(idx)] - contact) @ rot
        inside = (np.abs(local[:, 0]) <= half[0]) & (np.abs(local[:, 1]) <= half[1])
        return -local[inside, 2]

    def press_retreat(self, contact: np.ndarray, rot: np.ndarray, lift: float) -> float:
        """How far (m) the press backs off along the tool z so that no point of the sponge's
        bottom is pressed deeper than ``contact.max_compression`` into the hulls, but never so
        far that the highest point under the footprint is pressed less than ``press_depth``
        (the commanded press is kept somewhere: an absurd ``press_depth`` is not hidden). 0 if
        the limit is off, or the surface under the footprint is flat or convex.

        The paper's press (Eq. 5) puts the bottom ``press_depth`` below S; where the surface
        under the 10.5 cm footprint rises by about the sponge's 2 cm thickness (the floor-to-wall
        crease of the small, deep SPONGE bowls) that crushes the sponge's ends flat and MuJoCo's
        StVK elements turn inside out. A real press is force-limited (SPONGE: 1-15 N) and stops
        on the highest points; this limit is its position-controlled equivalent.
        """
        limit = self.sim.max_compression
        if limit <= 0:
            return 0.0
        h = self.footprint_heights(contact, rot)
        if len(h) == 0:
            return 0.0
        rise = max(0.0, float(h.max()) - lift)  # the highest point above the hulls at S
        return float(np.clip(rise + self.sim.press_depth - limit, 0.0, rise))

    def _interpolate(self, physics: mjcf.Physics, s: float) -> None:
        (p0, q0), (p1, q1) = self._from, self._to
        rots = Rotation.from_quat([[*q0[1:], q0[0]], [*q1[1:], q1[0]]])
        q = Slerp([0.0, 1.0], rots)([s]).as_quat()[0]
        mocap = physics.bind(self._mocap)
        mocap.mocap_pos = (1 - s) * p0 + s * p1
        mocap.mocap_quat = [q[3], q[0], q[1], q[2]]

    def _set_handle(self, physics: mjcf.Physics, pos: np.ndarray, quat: np.ndarray) -> None:
        self.sponge.set_pose(physics, position=pos, quaternion=quat)
        mocap = physics.bind(self._mocap)
        mocap.mocap_pos, mocap.mocap_quat = pos, quat
        physics.forward()

    def tool_pose(self, physics: mjcf.Physics) -> np.ndarray:
        """The pose of the body holding the sponge (the plunger, or the handle):
        position (3) and quaternion (4, wxyz)."""
        b = physics.bind(self._tool)
        return np.concatenate([b.xpos, b.xquat])

    # ------------------------------------------------------------------ contacts
    def sponge_contacts(self, physics: mjcf.Physics) -> tuple[np.ndarray, np.ndarray, int]:
        """Contacts between the sponge and the target's hulls: points (k, 3), normal forces (k,),
        and the number of contacts with anything else (should be 0)."""
        d, m = physics.data, physics.model
        n = d.ncon
        if n == 0:
            return np.zeros((0, 3)), np.zeros(0), 0
        con = d.contact
        hull_ids = self._hull_ids(physics)
        flex = np.asarray(con.flex[:n])
        geom = np.asarray(con.geom[:n])
        sponge_side = (flex == self._flex_id(physics)).any(axis=1)
        hull_side = np.isin(geom, hull_ids).any(axis=1)
        ok = sponge_side & hull_side
        active = np.asarray(con.efc_address[:n]) >= 0  # contacts in the constraint solve
        forces = np.zeros(n)
        import mujoco

        f6 = np.zeros(6)
        for i in np.flatnonzero(ok & active):
            mujoco.mj_contactForce(m.ptr, d.ptr, int(i), f6)
            # The contact frame's normal may point either way. MuJoCo 4.0.1 leaves NaN in
            # efc_force for some frictionless (mu = 0) flex contacts inside the margin while
            # qacc stays finite: such a row exerts no force, so it counts as 0 N.
            forces[i] = abs(f6[0]) if np.isfinite(f6[0]) else 0.0
        return np.asarray(con.pos[:n])[ok], forces[ok], int((~ok).sum())

    def _hull_ids(self, physics: mjcf.Physics) -> np.ndarray:
        if not hasattr(self, "_hull_id_cache"):
            self._hull_id_cache = np.asarray(physics.bind(self.target.hull_geoms).element_id)
        return self._hull_id_cache

    def _flex_id(self, physics: mjcf.Physics) -> int:
        if not hasattr(self, "_flex_id_cache"):
            self._flex_id_cache = int(physics.model.name2id(self.sponge.flex_name, "flex"))
        return self._flex_id_cache

    def touched_pixels(self, physics: mjcf.Physics) -> np.ndarray:
        """(R, R) bool: raster pixels inside the outline of the current contact patch."""
        pts, forces, others = self.sponge_contacts(physics)
        self.contact_count, self.normal_force = len(pts), float(forces.sum())
        self.other_contacts = max(self.other_contacts, others)
        out = np.zeros(self.raster.face.shape, bool)
        if len(pts) == 0:
            return out
        b = physics.bind(self._tool)
        rot, origin = np.asarray(b.xmat).reshape(3, 3), np.asarray(b.xpos)
        local = (pts - origin) @ rot  # contact points in the tool frame
        reach = float(np.linalg.norm(self.sponge_spec.size[:2])) + 0.02
        idx = np.asarray(self._pixel_tree.query_ball_point(pts.mean(axis=0), reach), np.int64)
        if len(idx) == 0:
            return out
        idx = self._valid_idx[idx]
        p = (self.raster.position.reshape(-1, 3)[idx] - origin) @ rot
        band = self.sim.contact_band
        near = (p[:, 2] > local[:, 2].min() - band) & (p[:, 2] < local[:, 2].max() + band)
        uniq = np.unique(np.round(local[:, :2], 5), axis=0)
        inside = np.zeros(len(idx), bool)
        if len(uniq) >= 3:
            try:
                inside = Delaunay(uniq).find_simplex(p[:, :2]) >= 0
            except QhullError:  # collinear contact points: only the nearest pixels below
                log.debug("degenerate contact outline of %d points", len(uniq))
        # Always mark the pixels right under contact points (thin patches, edge contacts).
        gap, _ = cKDTree(uniq).query(p[:, :2])
        inside |= gap <= self._pitch
        out.ravel()[idx[inside & near]] = True
        return out

    # ------------------------------------------------------------------ stability guard
    def _fail(self, cause: str, detail: str) -> None:
        if self.failure is None:
            self.failure, self.failure_detail = cause, detail
            log.warning("sim_failure: %s (%s)", cause, detail)

    def check_stability(self, physics: mjcf.Physics) -> str | None:
        """Check the state; on a problem set :attr:`failure` and return its cause."""
        d = physics.data
        if not (np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all()):
            self._fail("nan", "NaN or inf in the state")
            return self.failure
        verts = np.asarray(d.flexvert_xpos)
        # Inverted elements: a tetrahedron whose signed volume changed sign. A few small folds
        # (MuJoCo's quadratic sponge buckles a little beside the handle under strong compression)
        # are tolerated and counted; many, or one turned far inside out, end the episode.
        ratio = self._tet_volumes(physics) / self._rest_volume
        flipped = ratio < 0
        self.inverted_elements = int(flipped.sum())
        self.max_inverted_elements = max(self.max_inverted_elements, self.inverted_elements)
        if (flipped.mean() > self.sim.max_inverted_fraction
                or ratio.min() < -self.sim.max_inversion):
            self._fail("inverted_element", f"{int(flipped.sum())} of {len(flipped)} tetrahedra "
                       f"inverted (worst at {ratio.min():.2f} of its rest volume)")
            return self.failure
        # Penetration: how deep a sponge vertex sits inside the collision geometry (the union of
        # the convex hulls: inside a hull means behind all of its face planes; MuJoCo's contact
        # distance of flex elements overstates it), or the handle (the top of the sponge) gone
        # through the surface: beneath the ROI point nearest to it, away from the border.
        handle = np.asarray(physics.bind(self._tool).xpos)[None]
        uv, face, gap = self.uvmap.inverse(handle)
        side = float(np.dot(handle[0] - self.uvmap.point(uv)[0], self.uvmap.normal(uv)[0]))
        inner = not self.uvmap.virtual[face[0]] and self._border_distance(uv)[0] > 0.1
        through = float(gap[0]) if (inner and side < 0) else 0.0
        depth = float(max(self.hull_depth(verts).max(), through))
        if depth > self.sim.max_penetration:
            self._fail("penetration", f"a sponge vertex is {depth * 1e3:.1f} mm into the "
                       f"target")
            return self.failure
        b, mc = physics.bind(self._handle), physics.bind(self._mocap)
        err = float(np.linalg.norm(b.xpos - mc.mocap_pos))
        q_err = Rotation.from_quat([*b.xquat[1:], b.xquat[0]]).inv() * Rotation.from_quat(
            [*mc.mocap_quat[1:], mc.mocap_quat[0]])
        ang = float(np.degrees(q_err.magnitude()))
        if err > self.sim.max_tracking_error or ang > self.sim.max_tracking_angle_deg:
            self._fail("tracking", f"handle {err * 1e3:.1f} mm / {ang:.0f} deg from its target")
        return self.failure

    def _border_distance(self, uv: np.ndarray) -> np.ndarray:
        """UV distance to the border of the domain (square or disk). (k,)."""
        if self.uvmap.shape == "disk":
            return 1.0 - np.linalg.norm(uv, axis=1)
        return 1.0 - np.abs(uv).max(axis=1)

    def hull_depth(self, points: np.ndarray) -> np.ndarray:
        """How deep each point (k, 3) lies inside the union of the hulls (0 outside). (k,)."""
        # equations: (n_planes, 4) outward unit normal and offset per hull, n.p + d <= 0 inside
        signed = np.stack([(points @ eq[:, :3].T + eq[:, 3]).max(axis=1)
                           for eq in self._hull_planes], axis=1)  # (k, hulls) max plane dist
        return np.maximum(-signed.min(axis=1), 0.0)

    def _tet_volumes(self, physics: mjcf.Physics) -> np.ndarray:
        """Signed volumes (m^3) of the sponge's tetrahedra. (n_elem,)."""
        m = physics.model
        fid = self._flex_id(physics)
        adr, num = int(m.flex_elemdataadr[fid]), int(m.flex_elemnum[fid])
        tets = np.asarray(m.flex_elem[adr:adr + 4 * num]).reshape(-1, 4) + int(m.flex_vertadr[fid])
        t = np.asarray(physics.data.flexvert_xpos)[tets]
        return np.einsum("ij,ij->i", np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]),
                         t[:, 3] - t[:, 0]) / 6.0
