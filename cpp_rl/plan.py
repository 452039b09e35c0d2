"""The main job: plan a coverage path on an object and evaluate it.

    python -m cpp_rl.plan object=NAME policy=NAME contact=mujoco|footprint out=DIR
    python -m cpp_rl.plan policy=sac policy.checkpoint=PATH object=bowl3

Builds the object's geometry (``conf/plan.yaml``: everything of ``config.yaml``; default object
the procedural bowl, policy ``zigzag``, the MuJoCo simulation of record), runs the policy through
the one evaluation loop (:func:`cpp_rl.evaluate.evaluate`), and writes, all or nothing:

- ``DIR/metrics.json``: ``path_length_m``, ``coverage`` (fraction), ``s_dgamma_rad``,
  ``n_steps``, ``length_to_90_m``, ``length_to_95_m`` (null when not reached),
  ``coverage_efficiency``, the stop reason and any ``sim_failure``, timing, the config;
- ``DIR/path.csv``: the end-effector path, ``x,y,z,alpha,beta,gamma,u,v,qw,qx,qy,qz`` per point
  (control point S + T (0, 0, delta), intrinsic XYZ Euler angles; :mod:`cpp_rl.export`);
- ``DIR/path.png``: the path on the 3D object coloured by step (the paper's Fig. 4);
- ``DIR/coverage.png``: the UV coverage map (covered green, missed red, holes black) and path;
- ``DIR/episode.npz``: poses, contact points, per-step coverage, the final coverage raster (and
  with MuJoCo the handle's actual pose after each step, ``tool_pose``);
- with ``reach=true``, ``DIR/reach.json`` and ``DIR/joints.csv``: the path solved for the Kinova
  arm (:mod:`cpp_rl.reach`, ``robot.*``).

A sim failure is not an error: the episode ends there and ``metrics.json`` records it. ``DIR``
(a folder that exists or can be made, writable; a mount point too) and the cache folder are
checked before the work.
"""

from __future__ import annotations

import logging

import numpy as np
from omegaconf import DictConfig, OmegaConf

from cpp_rl.cli import hydra_entry
from cpp_rl.config import Config, to_container
from cpp_rl.errors import ConfigError

log = logging.getLogger("cpp_rl.plan")


def run_plan(c: Config):
    """Build the geometry and policy of ``c``, evaluate one episode. Returns
    ``(geometry, episode, metrics)``."""
    from cpp_rl.evaluate import evaluate
    from cpp_rl.geometry.objects import build_geometry
    from cpp_rl.policies import make_policy

    policy = make_policy(c)  # an unknown policy fails before the geometry is built
    needs = getattr(policy, "boundary", None)  # planners tied to one UV domain say which
    if needs is not None and needs != c.uv.boundary.value:
        raise ConfigError(f"policy {c.policy.name} plans on the UV {needs} but uv.boundary is "
                          f"{c.uv.boundary.value}; use uv={needs}")
    log.info("building the geometry of '%s' (%s boundary, R = %d)", c.object.name,
             c.uv.boundary.value, c.uv.resolution)
    geometry = build_geometry(c.object, c.uv, c.data_dir, c.cache_dir, c.use_cache)
    log.info("running %s on %s with the %s backend", c.policy.name, c.object.name,
             c.contact.backend)
    episode = evaluate(policy, geometry, c, seed=c.seed)
    metrics = episode.metrics(geometry, c)
    if "reach_mask" in geometry.info:  # object.reach_mask: how much of the ROI it removed
        metrics["reach_mask"] = geometry.info["reach_mask"]
    return geometry, episode, metrics


def write_outputs(out_dir, geometry, episode, metrics: dict, c: Config,
                  figures: bool = True) -> None:
    """Write metrics.json, path.csv, episode.npz and (``figures``) path.png and coverage.png
    into ``out_dir``."""
    from cpp_rl.export import end_effector_path, write_path_csv
    from cpp_rl.io import write_json
    from cpp_rl.viz import plot_coverage, plot_path

    ee = end_effector_path(geometry.uvmap, episode.poses[:, :2], episode.poses[:, 2],
                           delta=c.contact.press_depth, dt=c.contact.control_step,
                           normal_radius=c.contact.normal_radius)
    write_path_csv(out_dir / "path.csv", ee)
    write_json(out_dir / "metrics.json", {**metrics, "config": to_container(c)})
    flag = f", sim_failure: {episode.failure_cause}" if episode.sim_failure else ""
    title = (f"{c.policy.name} on {geometry.name} ({c.contact.backend}): "
             f"{metrics['path_length_m']:.2f} m, {100 * metrics['coverage']:.1f} %{flag}")
    if figures:
        plot_path(geometry, episode.points, out_dir / "path.png", title)
        plot_coverage(geometry, episode.coverage, out_dir / "coverage.png", episode.poses,
                      title)
    extra = {} if episode.tool_pose is None else {"tool_pose": episode.tool_pose}
    np.savez_compressed(out_dir / "episode.npz", poses=episode.poses, points=episode.points,
                        coverage_ratio=episode.coverage_ratio, coverage=episode.coverage,
                        valid=geometry.raster.valid, hole=geometry.raster.hole, **extra)


@hydra_entry("plan")
def main(cfg: DictConfig) -> None:
    from cpp_rl.io import atomic_dir, check_cache_dir

    c: Config = OmegaConf.to_object(cfg)
    if c.use_cache:
        check_cache_dir(c.cache_dir)
    with atomic_dir(c.out) as tmp:  # checks `out` before the work
        geometry, episode, m = run_plan(c)
        write_outputs(tmp, geometry, episode, m, c)
        if c.reach:  # the arm's joint trajectory beside the path (cpp_rl.reach)
            from dataclasses import replace

            from cpp_rl.config import robot_base
            from cpp_rl.reach import reach_path, summary_line

            robot = c.robot
            if "reach_mask" in m and robot_base(robot.base) is None:  # the mask's base
                robot = replace(robot, base=m["reach_mask"]["base"])
            arm = reach_path(tmp, robot, c.contact.control_step)
    reach = lambda v: "not reached" if v is None else f"{v:.3f} m"  # noqa: E731
    log.info("%s on %s (%s): %d steps, %.3f m, coverage %.1f %%, S|dgamma| %.2f rad, 90 %%: "
             "%s, 95 %%: %s, %s%s, %.1f s", c.policy.name, c.object.name, c.contact.backend,
             m["n_steps"], m["path_length_m"], 100 * m["coverage"], m["s_dgamma_rad"],
             reach(m["length_to_90_m"]), reach(m["length_to_95_m"]), m["stop_reason"],
             f" ({m['failure_cause']}: {m['failure_detail']})" if m["sim_failure"] else "",
             m["wall_time_s"])
    if c.reach:
        log.info("reach: %s", summary_line(arm))
    log.info("wrote %s/{metrics.json, path.csv, path.png, coverage.png, episode.npz%s}", c.out,
             ", reach.json, joints.csv" if c.reach else "")


if __name__ == "__main__":
    main()
