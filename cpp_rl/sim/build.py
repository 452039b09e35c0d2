"""Assemble the simulation of record from a config: hulls, task, composer environment."""

from __future__ import annotations

import logging

import numpy as np
from dm_control import composer

from cpp_rl.config import Config
from cpp_rl.geometry.objects import Geometry, build_geometry
from cpp_rl.sim.hulls import Hulls, decompose, solidify
from cpp_rl.sim.wiping import WipingTask

log = logging.getLogger(__name__)


def object_hulls(geometry: Geometry, cfg: Config) -> Hulls:
    """coacd hulls of the object (thickened first if it is a single-layer surface), cached."""
    solid_v, solid_f = solidify(geometry.mesh.vertices, geometry.mesh.faces,
                                cfg.contact.solid_thickness)
    hulls = decompose(solid_v, solid_f, threshold=cfg.contact.coacd_threshold,
                      seed=cfg.seed, cache_dir=cfg.cache_dir, use_cache=cfg.use_cache)
    log.info("%s: %d convex hulls (%s, %.1f s)", geometry.name, len(hulls.parts),
             "cached" if hulls.cached else "coacd", hulls.seconds)
    return hulls


def make_task(cfg: Config, geometry: Geometry | None = None, start=(0.0, 0.0, 0.0)
              ) -> WipingTask:
    """The composer wiping task of ``cfg.object`` with ``cfg.sponge`` and ``cfg.contact``."""
    if geometry is None:
        geometry = build_geometry(cfg.object, cfg.uv, cfg.data_dir, cfg.cache_dir, cfg.use_cache)
    hulls = object_hulls(geometry, cfg)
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
