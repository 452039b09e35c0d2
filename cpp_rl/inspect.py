"""Inspect an object's region of interest and UV map.

    python -m cpp_rl.inspect object=NAME [object.path=FILE] uv.boundary=square|disk out=DIR

writes ``DIR/uv.png`` (3D mesh with the ROI, UV map coloured by area distortion, holes) and
``DIR/uv.json`` (mesh, ROI and distortion figures), both or neither; ``DIR`` (a folder that
exists or can be made, writable) and the cache folder are checked before the work.
"""

from __future__ import annotations

import logging

from omegaconf import DictConfig, OmegaConf

from cpp_rl.cli import hydra_entry
from cpp_rl.config import Config
from cpp_rl.geometry.objects import build_geometry
from cpp_rl.io import atomic_dir, check_cache_dir, write_json

log = logging.getLogger("cpp_rl.inspect")


@hydra_entry("config")
def main(cfg: DictConfig) -> None:
    c: Config = OmegaConf.to_object(cfg)  # typed view: enums, lists
    if c.use_cache:
        check_cache_dir(c.cache_dir)
    with atomic_dir(c.out) as tmp:  # checks `out` before the work
        log.info("building the geometry of '%s' (%s boundary, R = %d)", c.object.name,
                 c.uv.boundary.value, c.uv.resolution)
        geometry = build_geometry(c.object, c.uv, c.data_dir, c.cache_dir, c.use_cache)
        info = geometry.info
        from cpp_rl.viz import plot_uv

        plot_uv(geometry, tmp / "uv.png")
        write_json(tmp / "uv.json", info)
    log.info("%s: %d faces, ROI %.1f cm^2 (%s), %d hole(s), %d flipped, %s weights, "
             "area ratio %.2f / %.2f / %.2f (min / median / max), %.2f s%s", c.object.name,
             info["n_faces"], info["roi_area_m2"] * 1e4, info["roi_method"], info["n_holes"],
             info["n_flipped"], info["weights"], info["area_ratio_min"],
             info["area_ratio_median"], info["area_ratio_max"], info["build_seconds"],
             " (cached)" if info["cached"] else "")
    log.info("wrote %s/uv.png and %s/uv.json", c.out, c.out)


if __name__ == "__main__":
    main()
