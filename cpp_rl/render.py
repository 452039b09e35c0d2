"""Render the sponge pressed on an object, offscreen.

    python -m cpp_rl.render object=NAME out=FILE.png

Builds the simulation of record, presses the sponge at the centre of the UV domain (pose
``(0, 0, 0)``) and writes an image from the overview camera (MuJoCo's EGL backend by default;
set MUJOCO_GL=osmesa for software rendering). A press that touches nothing (0 contacts: the
pose lies over a hole of the region, or off the surface) is an error, not a blank image.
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


@hydra_entry("config")
def main(cfg: DictConfig) -> None:
    from cpp_rl.io import atomic_file, check_cache_dir, check_output_file

    c: Config = OmegaConf.to_object(cfg)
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
