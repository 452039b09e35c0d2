"""Simulation-of-record benchmark: per object, coacd hulls and the speed of the MuJoCo sponge.

    python -m benchmarks.speed.sim [--objects bowl1 ...] [--set contact.KEY=VALUE ...]
        [--json FILE] [--markdown FILE]

For each object: coacd hull count and decomposition time (from scratch unless --use-cache),
the hulls' protrusion above the true surface at the raster's pixel centres (max and 95th
percentile), then a zigzag-like sweep over the UV square (5 lanes, |u|, |v| <= 0.8, ``--step``
UV units a control step, default 0.02) pressed with the default sponge and press (``--set``
overrides the config, e.g. ``contact.max_compression=0`` for the paper's unlimited press):
physics steps/s and control steps/s on one core (MuJoCo runs single-threaded), the coverage it
reached, contacts and the summed normal contact force (median over the control steps: single
steps spike to kN when a vertex crosses a seam between hulls), how far the press limit backed
the handle off (median and max over the poses, mm), the most inverted tetrahedra seen at once,
and whether the stability guard fired (sim_failure).
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from tqdm import tqdm  # noqa: E402

from benchmarks.common import markdown, write_outputs  # noqa: E402
from cpp_rl.config import compose, known_objects  # noqa: E402
from cpp_rl.geometry.objects import build_geometry  # noqa: E402
from cpp_rl.geometry.raster import uv_to_pixel  # noqa: E402
from cpp_rl.sim.build import object_hulls  # noqa: E402
from cpp_rl.sim.hulls import protrusion  # noqa: E402
from cpp_rl.sim.paths import random_walk, zigzag_sweep  # noqa: E402
from cpp_rl.sim.wiping import WipingTask  # noqa: E402

COLUMNS = [("object", "{}"), ("solid", "{}"), ("hulls", "{}"), ("coacd_s", "{:.1f}"),
           ("protrusion_max_mm", "{:.1f}"), ("protrusion_p95_mm", "{:.1f}"),
           ("physics_steps_per_s", "{:.0f}"), ("control_steps_per_s", "{:.1f}"),
           ("steps", "{}"), ("coverage", "{:.3f}"), ("mean_contacts", "{:.0f}"),
           ("median_force_n", "{:.1f}"), ("retreat_median_mm", "{:.1f}"),
           ("retreat_max_mm", "{:.1f}"), ("max_inverted", "{}"), ("sim_failure", "{}")]


def run(name: str, use_cache: bool, data_dir: str | None, sweep: bool = True,
        step: float = 0.02, overrides: tuple[str, ...] = (), walk: int | None = None) -> dict:
    from dm_control import composer

    cfg = compose([f"object={name}", *overrides])
    cfg.use_cache = use_cache
    geometry = build_geometry(cfg.object, cfg.uv, data_dir or cfg.data_dir)
    hulls, _, how = object_hulls(cfg)
    r = geometry.raster
    prot = protrusion(hulls.parts, r.position[r.valid], r.normal[r.valid])
    row = {"object": name, "hulls": len(hulls.parts), "coacd_s": hulls.seconds, "solid": how,
           "hull_cached": hulls.cached, "protrusion_max_mm": float(prot.max() * 1e3),
           "protrusion_p95_mm": float(np.percentile(prot, 95) * 1e3)}
    if not sweep:
        return row
    path = zigzag_sweep(step=step) if walk is None else random_walk(walk, step=step)
    task = WipingTask(geometry, hulls.parts, cfg.sponge, cfg.contact, start=path[0])
    retreat = []
    for pose in path:  # the press limit's back-off along each pose's tool z
        rot = task.tool_rotation(pose)
        i, j = uv_to_pixel(pose[None, :2], r.resolution)[0]
        retreat.append(task.press_retreat(geometry.uvmap.point(pose[None, :2])[0], rot,
                                          task.hull_lift[i, j]))
    env = composer.Environment(task, random_state=np.random.RandomState(cfg.seed),
                               strip_singleton_obs_buffer_dim=True,
                               raise_exception_on_physics_error=False)
    env.reset()
    contacts, forces = [], []
    t0 = time.perf_counter()
    steps = 0
    for pose in path:
        ts = env.step(pose)
        steps += 1
        contacts.append(task.contact_count)
        forces.append(task.normal_force)
        if ts.last():
            break
    wall = time.perf_counter() - t0
    # Physics alone, same state: raw mj_step rate.
    physics = env.physics
    t1 = time.perf_counter()
    for _ in range(500):
        physics.step()
    phys_rate = 500 / (time.perf_counter() - t1)
    return row | {"path": "zigzag" if walk is None else f"walk{walk}",
                  "physics_steps_per_s": phys_rate, "control_steps_per_s": steps / wall,
                  "steps": steps, "path_poses": len(path), "coverage": r.coverage(task.coverage),
                  "mean_contacts": float(np.mean(contacts)),
                  "median_force_n": float(np.median(forces)),
                  "p95_force_n": float(np.percentile(forces, 95)),
                  "retreat_median_mm": float(np.median(retreat) * 1e3),
                  "retreat_max_mm": float(np.max(retreat) * 1e3),
                  "max_inverted": task.max_inverted_elements,
                  "sim_failure": task.failure or "none", "failure_detail": task.failure_detail}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--objects", nargs="*", default=[o for o in known_objects() if o != "mesh"])
    p.add_argument("--use-cache", action="store_true", help="reuse cached coacd hulls")
    p.add_argument("--data-dir", default=None)
    p.add_argument("--step", type=float, default=0.02,
                   help="sweep speed: UV units per 20 ms control step")
    p.add_argument("--walk", type=int, default=None, metavar="SEED",
                   help="a 300-pose random walk (cpp_rl.sim.paths.random_walk) instead of the "
                        "zigzag")
    p.add_argument("--hulls-only", action="store_true",
                   help="only the decomposition figures (no sweep)")
    p.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE",
                   help="config overrides, e.g. contact.max_compression=0")
    p.add_argument("--json", default=None)
    p.add_argument("--markdown", default=None)
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    rows = []
    for name in tqdm(args.objects, desc="sim", unit="object", file=sys.stderr):
        rows.append(run(name, args.use_cache, args.data_dir, sweep=not args.hulls_only,
                        step=args.step, overrides=tuple(args.set), walk=args.walk))
        tqdm.write(json.dumps(rows[-1]), file=sys.stderr)
    table = markdown(rows, COLUMNS[:6] if args.hulls_only else COLUMNS)
    print(table)
    fails = [r["object"] for r in rows if r.get("sim_failure", "none") != "none"]
    print(f"\n{len(rows)} objects, sim_failure on: {', '.join(fails) or 'none'}")
    write_outputs(rows, table, args.json, args.markdown)
    return 0


if __name__ == "__main__":
    sys.exit(main())
