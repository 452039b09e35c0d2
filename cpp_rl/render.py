"""Render the sponge pressed on an object, or a video of the arm wiping a plan, offscreen.

    python -m cpp_rl.render object=NAME out=FILE.png
    python -m cpp_rl.render object=NAME path=DIR video=FILE.mp4   (or FILE.gif)

The still: builds the simulation of record, presses the sponge at the centre of the UV domain
(pose ``(0, 0, 0)``) and writes an image from the overview camera. A press that touches nothing
(0 contacts: the pose lies over a hole of the region, or off the surface) is an error, not a
blank image.

The video (:func:`render_video`): plays the plan in ``DIR`` (a ``cpp_rl.plan`` output: its
``episode.npz`` poses) through the simulation of record again, the sponge pressing as it did,
with dm_control's Kinova Jaco arm (a kinematic model drawn into the same scene, apart from
the physics, so the replay is the plan's own simulation) placed at the base of
``DIR/reach.json`` and following ``DIR/joints.csv`` (both from :mod:`cpp_rl.reach`, solved
here first when absent), a holder from its wrist to the sponge, and the covered pixels painted
green on the object; a still of the last frame is written beside it (``FILE.png``).

MuJoCo's EGL backend by default; set MUJOCO_GL=osmesa for software rendering.
"""

from __future__ import annotations

import logging
import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco is imported: no display here

import numpy as np  # noqa: E402
from omegaconf import DictConfig, OmegaConf  # noqa: E402

from cpp_rl.cli import hydra_entry  # noqa: E402
from cpp_rl.config import Config  # noqa: E402

log = logging.getLogger("cpp_rl.render")


def render_pressed(cfg: Config, pose=(0.0, 0.0, 0.0), width: int = 960, height: int = 720
                   ) -> tuple[np.ndarray, dict]:
    """Press the sponge at ``pose`` (u, v, heading) and render. Returns the RGB image and a
    summary of the press (contacts, force, touched area, sim_failure)."""
    from cpp_rl.sim.build import make_environment

    env = make_environment(cfg, start=pose)
    env.reset()
    env.step(np.asarray(pose, np.float32))
    task = env.task
    image = env.physics.render(height=height, width=width, camera_id="overview")
    info = {"contacts": task.contact_count, "normal_force_n": task.normal_force,
            "touched_area_m2": float(task.raster.area[task.touched].sum()),
            "sim_failure": task.failure or "none"}
    return image, info


def check_press(info: dict, geometry, sponge_size, pose) -> None:
    """Raise :class:`~cpp_rl.errors.CppRLError` when the press of ``info``
    (:func:`render_pressed`) touched nothing, saying whether the pose lies over a hole."""
    from cpp_rl.errors import CppRLError
    from cpp_rl.policies.holes import hole_fraction

    if info["contacts"] > 0:
        return
    over = float(hole_fraction(geometry, sponge_size, np.asarray(pose, np.float64))[0])
    why = (f"{100 * over:.0f} % of the sponge lies over a hole of the region"
           if over > 0.5 else "the pose is off the surface or the press does not reach it")
    raise CppRLError(f"the sponge pressed at UV ({pose[0]:g}, {pose[1]:g}) on "
                     f"'{geometry.name}' touched nothing (0 contacts): {why}; press where there "
                     f"is surface")


def arm_physics(base: np.ndarray, holder_length: float):
    """dm_control's Jaco arm on its own (a physics apart from the simulation, drawn into the
    same scene: it touches nothing and cannot disturb the sponge) with its base at ``base``
    (x, y, z, yaw_deg) and a holder of ``holder_length`` metres from its wrist flange along the
    approach axis. Returns the physics and the arm entity."""
    from dm_control import mjcf
    from dm_control.entities.manipulators.kinova import JacoArm

    arm = JacoArm()
    site = arm.wrist_site
    holder = site.parent.add("body", name="holder", quat=site.quat)
    holder.add("geom", type="capsule", fromto=[0, 0, 0, 0, 0, max(holder_length, 0.01)],
               size=[0.012], rgba=[0.3, 0.3, 0.35, 1])
    root = mjcf.RootElement(model="arm_scene")
    frame = root.attach(arm.mjcf_model)
    frame.pos = base[:3]
    half = np.radians(base[3]) / 2
    frame.quat = [np.cos(half), 0, 0, np.sin(half)]
    return mjcf.Physics.from_mjcf_model(root), arm


def _paint(scene, raster, covered: np.ndarray, stride: int = 2) -> None:
    """Add a green square per covered pixel (every ``stride``-th) to the MuJoCo scene."""
    import mujoco

    half = 0.5 * stride * float(np.sqrt(np.median(raster.area[raster.valid])))
    keep = np.zeros_like(covered)
    keep[::stride, ::stride] = covered[::stride, ::stride]
    rows, cols = np.nonzero(keep)
    room = scene.maxgeom - scene.ngeom
    for r, c in list(zip(rows, cols))[:room]:
        frame = raster.frame[r, c]  # rows: t_u, t_v, n
        mujoco.mjv_initGeom(scene.geoms[scene.ngeom], mujoco.mjtGeom.mjGEOM_BOX,
                            np.array([half, half, 0.0004]),
                            raster.position[r, c] + 0.0015 * frame[2], frame.T.flatten(),
                            np.array([0.15, 0.75, 0.25, 0.9], np.float32))
        scene.ngeom += 1


def plan_config(cfg: Config, planned: dict) -> Config:
    """``cfg`` with the groups that shape a plan's simulation (object, uv, sponge, contact)
    as the plan in ``planned`` (its metrics.json ``config``) ran them, so that a replay is
    the plan's own simulation; the rest (robot, data and cache folders) stays ``cfg``'s."""
    from dataclasses import replace

    from cpp_rl.config import ContactConfig, ObjectConfig, SpongeConfig, UVConfig

    groups = {"object": ObjectConfig, "uv": UVConfig, "sponge": SpongeConfig,
              "contact": ContactConfig}
    return replace(cfg, **{g: OmegaConf.to_object(OmegaConf.merge(OmegaConf.structured(kind),
                                                                  planned[g]))
                           for g, kind in groups.items()})


def _play(backend, poses: np.ndarray, every: int, frame) -> None:
    """Step the one-slot MuJoCo ``backend`` through ``poses`` as the evaluation loop does,
    calling ``frame(k)`` at the start, every ``every``-th step and the last."""
    import torch

    zero = torch.zeros(1, dtype=torch.long)
    backend.reset(zero, zero, torch.as_tensor(poses[:1], dtype=torch.float32))
    frame(0)
    task = backend.envs[0].task
    for k in range(1, len(poses)):
        backend.touched(zero, torch.as_tensor(poses[k:k + 1], dtype=torch.float32))
        if k % every == 0 or k == len(poses) - 1:
            frame(k)
        if task.failure is not None:
            log.warning("the replay's stability guard fired at step %d (%s)", k, task.failure)
            return


def render_video(cfg: Config, path_dir, video, width: int = 480, height: int = 360,
                 seconds: float = 8.0, fps: int = 15) -> dict:
    """Play the plan in ``path_dir`` with the arm (see the module docstring) into ``video``
    (.mp4 or .gif), at most ``seconds`` long (every k-th control step a frame). Returns a
    summary (frames, steps, file size, the base, the reach figures)."""
    import json
    from pathlib import Path

    import mujoco

    from cpp_rl.contact.mujoco import MujocoContact
    from cpp_rl.errors import ConfigError, CppRLError
    from cpp_rl.geometry.objects import build_geometry
    from cpp_rl.io import atomic_file
    from cpp_rl.reach import read_joints_csv, reach_path

    path_dir, video = Path(path_dir), Path(video)
    if video.suffix.lower() not in (".mp4", ".gif"):
        raise ConfigError(f"video={video}: give a .mp4 or .gif file name")
    metrics_file = path_dir / "metrics.json"
    if not (path_dir / "episode.npz").is_file() or not metrics_file.is_file():
        raise CppRLError(f"path={path_dir} holds no plan (episode.npz, metrics.json); give the "
                         f"out= folder of a python -m cpp_rl.plan run")
    planned = json.loads(metrics_file.read_text())["config"]
    for key, value in (("object.name", cfg.object.name),
                       ("uv.boundary", str(cfg.uv.boundary.value))):
        group, name = key.split(".")
        if str(planned[group][name]) != value:
            raise ConfigError(f"path={path_dir} was planned with {key}={planned[group][name]}; "
                              f"render it with {key}={planned[group][name]}")
    cfg = plan_config(cfg, planned)
    if not ((path_dir / "joints.csv").is_file() and (path_dir / "reach.json").is_file()):
        log.info("no joints.csv in %s: solving the arm's joints first", path_dir)
        reach_path(path_dir, cfg.robot, cfg.contact.control_step)
    report = json.loads((path_dir / "reach.json").read_text())
    joints = read_joints_csv(path_dir / "joints.csv")
    q = np.stack([joints[f"q{i}"] for i in range(1, 7)], axis=1)
    poses = np.load(path_dir / "episode.npz")["poses"]
    if len(poses) != len(q):
        raise CppRLError(f"{path_dir}: joints.csv has {len(q)} rows, the plan {len(poses)} "
                         f"poses; run python -m cpp_rl.reach path={path_dir} again")
    b = report["base"]
    base = np.array([b["x"], b["y"], b["z"], b["yaw_deg"]])
    geometry = build_geometry(cfg.object, cfg.uv, cfg.data_dir, cfg.cache_dir, cfg.use_cache)
    # the flange to the sponge's top (the control point lies flange_offset from the flange)
    holder = (report["robot"]["flange_offset"] - float(cfg.sponge.size[2])
              - float(cfg.contact.press_depth))
    arm_phys, arm = arm_physics(base, holder)
    arm_joints = arm_phys.bind(arm.joints)
    backend = MujocoContact([cfg], [geometry], [0])  # the plan's backend, stepped as it was
    env = backend.envs[0]
    every = max(1, int(np.ceil(len(poses) / (seconds * fps))))
    centre = geometry.mesh.vertices.mean(axis=0)
    cam = mujoco.MjvCamera()
    cam.lookat[:] = (0.7 * centre + 0.3 * np.r_[base[:2], 0.3])
    cam.distance = 0.45 + 1.1 * float(np.linalg.norm(base[:2] - centre[:2]))
    cam.azimuth = float(np.degrees(np.arctan2(*(base[:2] - centre[:2])[::-1]))) - 65.0
    cam.elevation = -30.0
    frames: list[np.ndarray] = []
    for model in (env.physics.model, arm_phys.model):  # light: the models' own is dim
        model.vis.headlight.ambient[:] = 0.35
        model.vis.headlight.diffuse[:] = 0.6
    sim_view = mujoco.Renderer(env.physics.model.ptr, height, width, max_geom=12000)
    arm_view = mujoco.Renderer(arm_phys.model.ptr, height, width)

    def frame(k: int) -> None:
        """The simulation's scene (coverage painted) and the arm's, each with its depth, merged
        pixel by pixel: the nearer wins; neither: a light background."""
        sim_view.update_scene(env.physics.data.ptr, camera=cam)
        task = env.task
        _paint(sim_view.scene, task.raster, task.coverage & task.raster.valid
               & ~task.raster.hole)
        arm_joints.qpos = q[k]
        arm_phys.forward()
        arm_view.update_scene(arm_phys.data.ptr, camera=cam)
        images = []
        for view in (sim_view, arm_view):
            rgb = view.render().copy()
            view.enable_depth_rendering()
            depth = view.render().copy()
            view.disable_depth_rendering()
            images.append((rgb, depth))
        (rgb, depth), (arm_rgb, arm_depth) = images
        far = 0.999 * min(depth.max(), arm_depth.max())
        out = np.where((arm_depth < depth)[..., None], arm_rgb, rgb)
        out[(depth >= far) & (arm_depth >= far)] = (235, 235, 240)
        frames.append(out)

    try:
        _play(backend, poses, every, frame)
    finally:
        sim_view.close()
        arm_view.close()

    with atomic_file(video) as tmp:
        if video.suffix.lower() == ".gif":
            from PIL import Image

            images = [Image.fromarray(f).convert("P", palette=Image.ADAPTIVE) for f in frames]
            images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:],
                           duration=int(1000 / fps), loop=0)
        else:
            import imageio.v2 as imageio

            with imageio.get_writer(tmp, format="FFMPEG", fps=fps, codec="libx264",
                                    quality=6, macro_block_size=8) as writer:
                for f in frames:
                    writer.append_data(f)
    still = video.with_suffix(".png")
    import matplotlib.image

    with atomic_file(still) as tmp:
        matplotlib.image.imsave(tmp, frames[-1], format="png")
    return {"frames": len(frames), "steps": len(poses), "every": every,
            "bytes": video.stat().st_size, "still": str(still),
            "reachable_fraction": report["reachable_fraction"], "base": base.tolist()}


@hydra_entry("config")
def main(cfg: DictConfig) -> None:
    from cpp_rl.io import atomic_file, check_cache_dir, check_output_file

    c: Config = OmegaConf.to_object(cfg)
    if c.video or c.path:
        from cpp_rl.errors import ConfigError

        if not (c.video and c.path):
            raise ConfigError("a video needs both path=DIR (a plan's out= folder) and "
                              "video=FILE.mp4 (or .gif)")
        check_output_file(c.video, key="video")
        info = render_video(c, c.path, c.video)
        log.info("wrote %s (%d frames of %d steps, %.0f kB) and %s; the arm reaches %.1f %% "
                 "of the poses", c.video, info["frames"], info["steps"], info["bytes"] / 1e3,
                 info["still"], 100 * info["reachable_fraction"])
        return
    out = c.out if c.out.endswith(".png") else os.path.join(c.out, "render.png")
    check_output_file(out)  # before the work: a file name in a folder that can be written
    if c.use_cache:
        check_cache_dir(c.cache_dir)
    from cpp_rl.geometry.objects import build_geometry

    pose = (0.0, 0.0, 0.0)
    image, info = render_pressed(c, pose)
    check_press(info, build_geometry(c.object, c.uv, c.data_dir, c.cache_dir, c.use_cache),
                c.sponge.size, pose)
    import matplotlib.image

    with atomic_file(out) as tmp:
        matplotlib.image.imsave(tmp, image, format="png")
    log.info("%s: %d contacts, %.1f N, touched %.1f cm^2, sim_failure %s", c.object.name,
             info["contacts"], info["normal_force_n"], info["touched_area_m2"] * 1e4,
             info["sim_failure"])
    log.info("wrote %s", out)


if __name__ == "__main__":
    main()
