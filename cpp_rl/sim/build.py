"""Assemble the simulation of record from a config: hulls, task, composer environment."""

from __future__ import annotations

import logging

import numpy as np
import trimesh
from dm_control import composer

from cpp_rl.config import Config
from cpp_rl.errors import MeshError
from cpp_rl.geometry.mesh import Mesh, clean_mesh, orient_towards, visible_faces
from cpp_rl.geometry.objects import Geometry, build_geometry, load_object_mesh
from cpp_rl.sim.hulls import Hulls, decompose, solidify
from cpp_rl.sim.wiping import WipingTask

log = logging.getLogger(__name__)


def collision_mesh(cfg: Config) -> tuple[Mesh, str]:
    """The object as a solid for collision: the cleaned (unrefined) mesh, wound towards the
    viewer; closed meshes as they are, open surfaces thickened by ``contact.solid_thickness``
    below the wiped side, and meshes that cannot be thickened (non-manifold, cracked, several
    layers) left to coacd's own manifold remeshing. Returns the mesh and which of the three was done."""
    V, F = load_object_mesh(cfg.object, cfg.data_dir)
    mesh = clean_mesh(V, F, None)
    view = list(cfg.object.roi.view_dir)
    visible = visible_faces(mesh, view)
    mesh = orient_towards(mesh, view, visible)
    if trimesh.Trimesh(mesh.vertices, mesh.faces, process=False).is_watertight:
        return mesh, "closed"
    areas = mesh.face_areas
    if areas[visible].sum() < 0.7 * areas.sum():
        # Not a single layer seen from above (an open double-walled shell): thickening each
        # layer would fill the space between them. coacd closes thin shells itself.
        return mesh, "remeshed by coacd"
    try:
        v, f = solidify(mesh.vertices, mesh.faces, cfg.contact.solid_thickness)
        return Mesh(v, f, np.zeros(len(f), np.int64)), "thickened"
    except MeshError as err:
        log.info("%s: %s; leaving it to coacd's manifold remeshing", cfg.object.name, err)
        return mesh, "remeshed by coacd"


def object_hulls(cfg: Config) -> tuple[Hulls, Mesh, str]:
    """coacd hulls of the object's collision solid (cached), the solid and how it was made."""
    solid, how = collision_mesh(cfg)
    hulls = decompose(solid.vertices, solid.faces, threshold=cfg.contact.coacd_threshold,
                      seed=cfg.seed, cache_dir=cfg.cache_dir, use_cache=cfg.use_cache)
    log.info("%s: %d convex hulls of the %s mesh (%s, %.1f s)", cfg.object.name,
             len(hulls.parts), how, "cached" if hulls.cached else "coacd", hulls.seconds)
    return hulls, solid, how


def make_task(cfg: Config, geometry: Geometry | None = None, start=(0.0, 0.0, 0.0)
              ) -> WipingTask:
    """The composer wiping task of ``cfg.object`` with ``cfg.sponge`` and ``cfg.contact``."""
    if geometry is None:
        geometry = build_geometry(cfg.object, cfg.uv, cfg.data_dir, cfg.cache_dir, cfg.use_cache)
    hulls, _, _ = object_hulls(cfg)
    return WipingTask(geometry, hulls.parts, cfg.sponge, cfg.contact, start=start)


def make_environment(cfg: Config, geometry: Geometry | None = None, start=(0.0, 0.0, 0.0),
                     time_limit: float = float("inf")) -> composer.Environment:
    """A ``composer.Environment`` over :func:`make_task`; actions are UV poses
    ``(u, v, heading)``, one a control step."""
    task = make_task(cfg, geometry, start)
    return composer.Environment(task, time_limit=time_limit,
                                random_state=np.random.RandomState(cfg.seed),
                                strip_singleton_obs_buffer_dim=True,
                                raise_exception_on_physics_error=False)


def still_press(env, pose: np.ndarray) -> tuple[np.ndarray, str]:
    """Press the sponge of ``env`` (from :func:`make_environment`) still at the UV ``pose``
    (3,): reset there, settle, one control step in place. Returns the touched pixels (R, R)
    bool (valid pixels only) and the stability guard's cause (``""`` if none)."""
    pose = np.asarray(pose, np.float64)
    env.task.start = pose.copy()
    env.reset()
    env.step(pose.astype(np.float32))
    return env.task.touched & env.task.raster.valid, env.task.failure or ""
