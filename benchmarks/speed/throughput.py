"""Throughput of the batched coverage environment against the MuJoCo simulation of record.

    python -m benchmarks.speed.throughput [--object bowl_procedural] [--threads 1]
        [--kernel-threads 0] [--json FILE]

Measures, in one process: env steps/s (N environments x steps / wall time) of the footprint
environment with full observations (egocentric maps, 4 scales of 32 x 32, factor 4, R = 128)
at N = 1, 16, 64, 256; the footprint contact model alone (poses/s); the per-phase time of one
batched step (contact model, environment step without maps, egocentric maps); and the MuJoCo
backend's control steps/s on the same object (one env, a straight stroke). Prints the ratios,
and what the press limit costs the contact model (the same random poses with and without it).
``--compare`` (default N = 64) also times, in the same run, the torch implementations with the
fused numba kernels off (:mod:`cpp_rl.kernels`; ``torch_env_steps_per_s``, and ``kernel_rounds``:
``--rounds`` alternating rounds of kernels on and off, with the median speed-up) and the plain
full-raster ones (dense footprint, full-raster coverage / TV updates, float-layer maps): the
speed-ups hold on a shared machine where absolute figures swing with the other load. The
kernels' loops over envs run on ``--kernel-threads`` threads (0: every core; numba's TBB layer,
:data:`cpp_rl.kernels.PARALLEL`); the rounds also time them on one thread
(``kernels_serial_steps_per_s``), and torch uses ``--threads`` intra-op threads.

Each figure is the median of ``--repeats`` timed blocks of ``--steps`` steps (the machine may be
shared: the median of blocks resists bursts of other load better than one long block); the
phases also record the env's fastest block (``best_block_steps_per_s``: what the code does when
nothing else competes for the cores).
"""

from __future__ import annotations

import argparse
import logging
import os
import statistics
import sys
import time

import torch
from torchrl.envs import TransformedEnv

from benchmarks.common import report_against_mujoco
from cpp_rl import kernels
from cpp_rl.config import compose
from cpp_rl.contact.footprint import FootprintContact
from cpp_rl.envs.coverage import CoverageEnv
from cpp_rl.geometry.objects import build_geometry
from cpp_rl.transforms import EgocentricMaps, egocentric_maps
from cpp_rl.transforms import maps as maps_module

BEST: dict[str, float] = {}  # the last timed() call's fastest block (s per call)


def timed(fn, steps: int, repeats: int) -> float:
    """Median seconds per call of ``fn`` over ``repeats`` blocks of ``steps`` calls (the
    fastest block goes to ``BEST["last"]``)."""
    fn()  # warm-up
    blocks = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(steps):
            fn()
        blocks.append((time.perf_counter() - t0) / steps)
    BEST["last"] = min(blocks)
    return statistics.median(blocks)


def mujoco_control_rate(cfg, g, steps: int) -> float:
    """The MuJoCo backend's control steps/s on ``g``: one env, a straight stroke across the
    UV square, ``steps`` control steps after the reset's press."""
    from cpp_rl.sim.build import make_environment
    from cpp_rl.sim.paths import stroke

    path = stroke((-0.5, 0.0), (0.5, 0.0))
    menv = make_environment(cfg, g, start=path[0])
    menv.reset()
    t0 = time.perf_counter()
    k = 0
    for pose in path[:steps]:
        menv.step(pose)
        k += 1
    return k / (time.perf_counter() - t0)


def measure(cfg, g, backend: FootprintContact, maps: dict, steps: int, repeats: int,
            plain: bool = False, kernel: bool = kernels.ENABLED
            ) -> tuple[float, float, dict[str, float]]:
    """Env steps/s with maps, contact-model poses/s and the phases (ms) of one batched step
    at ``cfg.env.num_envs`` envs. ``plain``: the full-raster implementations instead (dense
    footprint, full-raster coverage and TV updates, float-layer maps), for comparison;
    ``kernel=False``: the torch implementations instead of the fused numba kernels."""
    n = cfg.env.num_envs
    base = CoverageEnv([g.raster], backend, cfg.env, cfg.reward)
    base._blocked = base._blocked and not plain
    maps_module._FAST_PATH = not plain
    maps_module._KERNEL = backend.kernel = base.kernel = kernel and not plain and kernels.ENABLED
    env = TransformedEnv(base, EgocentricMaps(**maps))
    td = env.reset()
    action = torch.zeros(n, 1)

    def step():
        nonlocal td
        td = env.step(td.set("action", action.uniform_(-0.3, 0.3)))["next"]
        if bool(td["done"].any()):
            td = env.reset()

    env_rate = n / timed(step, steps, repeats)
    best_rate = n / BEST["last"]
    # the phases of one batched step, each on the env's current state
    poses = torch.cat([base.uv, base.heading.unsqueeze(-1)], 1)
    obj = base.object_index
    t_contact = timed(lambda: backend.touched(obj, poses), steps, repeats)
    btd = base.reset()

    def base_step():
        nonlocal btd
        btd = base.step(btd.set("action", action.uniform_(-0.3, 0.3)))["next"]
        if bool(btd["done"].any()):
            btd = base.reset()

    t_env = timed(base_step, steps, repeats)
    t_blocks = None
    if base._blocked:  # the contact model as the env calls it: blocks, finished ones skipped
        skip = (base._done == 64).view(n, -1)
        bposes = torch.cat([base.uv, base.heading.unsqueeze(-1)], 1)
        t_blocks = timed(lambda: backend.touched_blocks(obj, bposes, skip=skip), steps, repeats)
    cov, val, uv, heading = (btd[k] for k in ("coverage", "valid", "uv", "heading"))
    t_maps = timed(lambda: egocentric_maps(cov, val, uv, heading, **maps), steps, repeats)
    phases = {"step_ms": 1e3 * n / env_rate, "best_block_steps_per_s": best_rate,
              "env_step_without_maps_ms": 1e3 * t_env,
              "maps_ms": 1e3 * t_maps, "contact_model_full_mask_ms": 1e3 * t_contact,
              "contact_model_in_env_ms": None if t_blocks is None else 1e3 * t_blocks}
    maps_module._FAST_PATH, maps_module._KERNEL = True, kernels.ENABLED
    backend.kernel = kernels.ENABLED
    return env_rate, n / t_contact, phases


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--object", default="bowl_procedural")
    p.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    p.add_argument("--kernel-threads", type=int, default=0,
                   help="threads of the numba kernels (0: every core)")
    p.add_argument("--sizes", type=int, nargs="*", default=[1, 16, 64, 256])
    p.add_argument("--steps", type=int, default=20, help="steps per timed block")
    p.add_argument("--repeats", type=int, default=5, help="timed blocks per figure")
    p.add_argument("--mujoco-steps", type=int, default=40)
    p.add_argument("--compare", type=int, nargs="*", default=[64],
                   help="N at which to also time the plain full-raster implementations")
    p.add_argument("--rounds", type=int, default=3,
                   help="alternating kernels-on / kernels-off rounds at the --compare sizes")
    p.add_argument("--json", default=None)
    p.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE",
                   help="config overrides (e.g. contact.normal_radius=0: the footprint "
                        "model on the point normal)")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    torch.set_num_threads(args.threads)
    kernels.set_threads(args.kernel_threads)
    kernel_threads = kernels.threads()
    cfg = compose([f"object={args.object}", *args.set])
    g = build_geometry(cfg.object, cfg.uv, cfg.data_dir, cfg.cache_dir, cfg.use_cache)
    backend = FootprintContact.from_config(cfg, [g], threads=args.threads)
    maps = {"n_scales": 4, "factor": 4.0, "size": 32}
    env_rate, contact_rate, phases = {}, {}, {}
    for n in args.sizes:
        cfg.env.num_envs = n
        env_rate[n], contact_rate[n], phases[n] = measure(cfg, g, backend, maps, args.steps,
                                                          args.repeats)
        print(f"N = {n:4d}: env {env_rate[n]:9.0f} steps/s, contact model "
              f"{contact_rate[n]:9.0f} poses/s; step {phases[n]['step_ms']:.2f} ms = env "
              f"{phases[n]['env_step_without_maps_ms']:.2f} (of which contact model "
              f"{phases[n]['contact_model_in_env_ms'] or float('nan'):.2f}) + maps "
              f"{phases[n]['maps_ms']:.2f} (+ transform overhead)", file=sys.stderr)
    # what the press limit costs: the same model without it (contact.max_compression = 0),
    # timed on the same random poses
    unlimited = FootprintContact.from_config(compose([f"object={args.object}", *args.set,
                                                      "contact.max_compression=0"]),
                                             [g], threads=args.threads)
    rng = torch.Generator().manual_seed(0)
    limit_cost = {}
    for n in args.sizes:
        k = torch.zeros(n, dtype=torch.long)
        poses = torch.cat([torch.rand(n, 2, generator=rng) * 1.4 - 0.7,
                           torch.rand(n, 1, generator=rng) * 6.28 - 3.14], 1)
        t_lim = timed(lambda: backend.touched(k, poses), args.steps, args.repeats)
        t_free = timed(lambda: unlimited.touched(k, poses), args.steps, args.repeats)
        limit_cost[n] = {"with_limit_poses_per_s": n / t_lim,
                         "without_limit_poses_per_s": n / t_free, "cost": t_lim / t_free}
        print(f"N = {n:4d}: contact model on random poses {n / t_lim:9.0f} poses/s with the "
              f"press limit, {n / t_free:9.0f} without ({t_lim / t_free:.2f}x)", file=sys.stderr)
    plain_rate, plain_phases, torch_rate, torch_phases, kernel_rounds = {}, {}, {}, {}, {}
    dense = FootprintContact.from_config(cfg, [g], threads=args.threads, mode="dense")
    for n in args.compare:
        cfg.env.num_envs = n
        if kernels.ENABLED:
            # kernels on and off in alternating rounds: the ratio resists the host's drift
            on, serial, off = [], [], []
            for _ in range(args.rounds):
                on.append(measure(cfg, g, backend, maps, args.steps, args.repeats)[0])
                kernels.set_threads(1)
                serial.append(measure(cfg, g, backend, maps, args.steps, args.repeats)[0])
                kernels.set_threads(kernel_threads)
                off.append(measure(cfg, g, backend, maps, args.steps, args.repeats,
                                   kernel=False))
            torch_rate[n], _, torch_phases[n] = \
                sorted(off, key=lambda r: r[0])[len(off) // 2]
            kernel_rounds[n] = {"kernels_on_steps_per_s": [r for r in on],
                                "kernels_serial_steps_per_s": serial,
                                "kernels_off_steps_per_s": [r[0] for r in off],
                                "speedup_median": statistics.median(
                                    a / b[0] for a, b in zip(on, off)),
                                "threads_speedup_median": statistics.median(
                                    a / b for a, b in zip(on, serial))}
            print(f"N = {n:4d}, torch (numba kernels off): env {torch_rate[n]:9.0f} steps/s; "
                  f"step {torch_phases[n]['step_ms']:.2f} ms = env "
                  f"{torch_phases[n]['env_step_without_maps_ms']:.2f} + maps "
                  f"{torch_phases[n]['maps_ms']:.2f}; alternating rounds: kernels on "
                  f"{', '.join(f'{r:.0f}' for r in on)}, on one thread "
                  f"{', '.join(f'{r:.0f}' for r in serial)}, off "
                  f"{', '.join(f'{r[0]:.0f}' for r in off)} steps/s (median speed-up "
                  f"{kernel_rounds[n]['speedup_median']:.2f}x over off, "
                  f"{kernel_rounds[n]['threads_speedup_median']:.2f}x over one thread)",
                  file=sys.stderr)
        cfg.env.num_envs = n
        plain_rate[n], _, plain_phases[n] = measure(cfg, g, dense, maps, args.steps,
                                                    args.repeats, plain=True)
        print(f"N = {n:4d}, plain full-raster implementations: env {plain_rate[n]:9.0f} "
              f"steps/s; step {plain_phases[n]['step_ms']:.2f} ms = env "
              f"{plain_phases[n]['env_step_without_maps_ms']:.2f} + maps "
              f"{plain_phases[n]['maps_ms']:.2f}", file=sys.stderr)
    mujoco_rate = mujoco_control_rate(cfg, g, args.mujoco_steps)
    result = {"object": args.object, "threads": args.threads,
              "kernel_threads": kernels.threads(), "kernels_parallel": kernels.PARALLEL,
              "resolution": g.raster.resolution,
              "maps": maps, "env_steps_per_s": env_rate, "contact_steps_per_s": contact_rate,
              "mujoco_control_steps_per_s": mujoco_rate,
              "ratio_env64_to_mujoco": env_rate.get(64, float("nan")) / mujoco_rate,
              "phases_ms": phases, "plain_env_steps_per_s": plain_rate,
              "plain_phases_ms": plain_phases, "torch_env_steps_per_s": torch_rate,
              "torch_phases_ms": torch_phases, "numba_kernels": kernels.ENABLED,
              "kernel_rounds": kernel_rounds,
              "press_limit_cost": limit_cost,
              "overrides": list(args.set),
              "load_average": os.getloadavg()[0]}
    report_against_mujoco(result, mujoco_rate, "env", args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
