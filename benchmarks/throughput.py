"""Throughput of the batched coverage environment against the MuJoCo simulation of record.

    python benchmarks/throughput.py [--object bowl_procedural] [--threads 1] [--json FILE]

Measures, in one process: env steps/s (N environments x steps / wall time) of the footprint
environment with full observations (egocentric maps, 4 scales of 32 x 32, factor 4, R = 128)
at N = 1, 16, 64, 256; the footprint contact model alone (poses/s); and the MuJoCo backend's
control steps/s on the same object (one env, a straight stroke). Prints the ratios.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time

import torch
from _common import compose_config
from torchrl.envs import TransformedEnv

from cpp_rl.contact.footprint import FootprintContact
from cpp_rl.envs.coverage import CoverageEnv
from cpp_rl.geometry.objects import build_geometry
from cpp_rl.transforms import EgocentricMaps


def timed(fn, repeats: int) -> float:
    fn()  # warm-up
    t0 = time.perf_counter()
    for _ in range(repeats):
        fn()
    return (time.perf_counter() - t0) / repeats


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--object", default="bowl_procedural")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--sizes", type=int, nargs="*", default=[1, 16, 64, 256])
    p.add_argument("--steps", type=int, default=30)
    p.add_argument("--mujoco-steps", type=int, default=40)
    p.add_argument("--json", default=None)
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    torch.set_num_threads(args.threads)
    cfg = compose_config([f"object={args.object}"])
    g = build_geometry(cfg.object, cfg.uv, cfg.data_dir, cfg.cache_dir, cfg.use_cache)
    backend = FootprintContact([g.raster], [g.uvmap], cfg.sponge.size)
    maps = dict(n_scales=4, factor=4.0, size=32)
    env_rate, contact_rate = {}, {}
    for n in args.sizes:
        cfg.env.num_envs = n
        env = TransformedEnv(CoverageEnv([g.raster], backend, cfg.env, cfg.reward),
                             EgocentricMaps(**maps))
        td = env.reset()
        action = torch.zeros(n, 1)

        def step():
            nonlocal td
            td = env.step(td.set("action", action.uniform_(-0.3, 0.3)))["next"]
            if bool(td["done"].any()):
                td = env.reset()

        env_rate[n] = n / timed(step, args.steps)
        poses = torch.cat([torch.rand(n, 2) * 1.2 - 0.6, torch.rand(n, 1) * 6.28 - 3.14], 1)
        obj = torch.zeros(n, dtype=torch.long)
        contact_rate[n] = n / timed(lambda: backend.touched(obj, poses), args.steps)
        print(f"N = {n:4d}: env {env_rate[n]:9.0f} steps/s, contact model "
              f"{contact_rate[n]:9.0f} poses/s", file=sys.stderr)
    from cpp_rl.sim.build import make_environment
    from cpp_rl.sim.paths import stroke

    path = stroke((-0.5, 0.0), (0.5, 0.0))
    menv = make_environment(cfg, g, start=path[0])
    menv.reset()
    t0 = time.perf_counter()
    k = 0
    for pose in path[: args.mujoco_steps]:
        menv.step(pose)
        k += 1
    mujoco_rate = k / (time.perf_counter() - t0)
    result = {"object": args.object, "threads": args.threads, "resolution": g.raster.resolution,
              "maps": maps, "env_steps_per_s": env_rate, "contact_steps_per_s": contact_rate,
              "mujoco_control_steps_per_s": mujoco_rate,
              "ratio_env64_to_mujoco": env_rate.get(64, float("nan")) / mujoco_rate}
    print(f"MuJoCo backend: {mujoco_rate:.1f} control steps/s; N = 64 env / MuJoCo = "
          f"{result['ratio_env64_to_mujoco']:.0f}x")
    print(json.dumps(result, indent=2))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(result, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
