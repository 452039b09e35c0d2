"""Render the sponge pressed on an object, offscreen.

    python -m cpp_rl.render object=NAME [render.u=0 render.v=0 render.heading_deg=0] out=FILE.png

Builds the simulation of record, presses the sponge at the UV pose and writes an image from the
overview camera (MuJoCo's EGL backend by default; set MUJOCO_GL=osmesa for software rendering).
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


@hydra_entry("config")
def main(cfg: DictConfig) -> None:
    from cpp_rl.io import atomic_file, check_cache_dir, check_output_file

    c: Config = OmegaConf.to_object(cfg)
    out = c.out if c.out.endswith(".png") else os.path.join(c.out, "render.png")
    check_output_file(out)  # before the work: a file name in a folder that can be written
    if c.use_cache:
        check_cache_dir(c.cache_dir)
    image, info = render_pressed(c)
    import matplotlib.image

    with atomic_file(out) as tmp:
        matplotlib.image.imsave(tmp, image, format="png")
    log.info("%s: %d contacts, %.1f N, touched %.1f cm^2, sim_failure %s", c.object.name,
             info["contacts"], info["normal_force_n"], info["touched_area_m2"] * 1e4,
             info["sim_failure"])
    log.info("wrote %s", out)


if __name__ == "__main__":
    main()
