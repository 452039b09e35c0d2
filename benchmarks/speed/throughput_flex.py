"""Throughput of the coverage environment on the flex backends (``contact=flex_solve``, ``flex``).

    python -m benchmarks.speed.throughput_flex [--object bowl_procedural] [--sizes 1 16 64 256]
        [--iterations 3] [--kernel-threads 0] [--outline STRIDE HEADINGS K]
        [--warm-check] [--json FILE]

Measures, in one process, as ``throughput.py`` does for the footprint backend: env steps/s
(N environments x steps / wall time) with full observations (egocentric maps, 4 scales of
32 x 32, factor 4, R = 128) at each N on ``contact=flex_solve``; that backend alone
(``touched``: poses/s) and its phases (handle targets, the reduced solve, the pixel rule); a
reset's still press (the approach); the footprint backend's env at the same N, and the MuJoCo
backend's control steps/s on the same object (one env, a straight stroke), so that the ratios
hold on a shared machine. ``--outline`` also runs the env on ``contact=flex``'s outline tables
on that lattice (built or loaded first; 2 64 16 is contact=flex's) at each N.
``--warm-check`` also scores the warm start: the patches of sponges moved on with 1 / 2 / 3 /
12 Newton steps a control step against fresh still presses at the same poses.
Each figure is the median of ``--repeats`` timed blocks of ``--steps`` steps; the envs at an N
(flex_solve, footprint, flex) take turns block by block, so that their ratios hold on a shared
machine.
"""

from __future__ import annotations

import argparse
import logging
import os
import statistics
import sys
import time

import numpy as np
import torch
from torchrl.envs import TransformedEnv

from benchmarks.common import report_against_mujoco
from benchmarks.speed.throughput import mujoco_control_rate, timed
from cpp_rl import kernels
from cpp_rl.config import compose
from cpp_rl.contact.flex.backend import FlexContact, load_basis, make_flex_solve
from cpp_rl.contact.flex.tables import outline_tables
from cpp_rl.contact.footprint import FootprintContact
from cpp_rl.envs.coverage import CoverageEnv
from cpp_rl.geometry.objects import build_geometry
from cpp_rl.transforms import EgocentricMaps


def env_stepper(cfg, g, backend, maps):
    """One step of a fresh env with maps on ``backend`` (resetting the envs that finish), and
    the env (its state moved on)."""
    n = cfg.env.num_envs
    base = CoverageEnv([g.raster], backend, cfg.env, cfg.reward)
    env = TransformedEnv(base, EgocentricMaps(**maps))
    td = env.reset()
    action = torch.zeros(n, 1)

    def step():
        nonlocal td
        td = env.step(td.set("action", action.uniform_(-0.3, 0.3)))["next"]
        if bool(td["done"].any()):
            td = env.reset(td.select().set("_reset", td["done"].clone()))

    return step, base


def interleaved(fns: dict, steps: int, repeats: int) -> tuple[dict, dict]:
    """Median and fastest seconds per call of each of ``fns`` (name -> function), timed in
    ``repeats`` rounds of one block of ``steps`` calls each, the functions taking turns, so
    that a slow spell of a shared machine falls on all of them alike."""
    for fn in fns.values():
        fn()  # warm-up
    blocks = {k: [] for k in fns}
    for _ in range(repeats):
        for k, fn in fns.items():
            t0 = time.perf_counter()
            for _ in range(steps):
                fn()
            blocks[k].append((time.perf_counter() - t0) / steps)
    return ({k: statistics.median(v) for k, v in blocks.items()},
            {k: min(v) for k, v in blocks.items()})


def warm_agreement(cfg, g, n: int = 16, steps: int = 40, iterations=(1, 2, 3, 12),
                   seed: int = 0, outline=None) -> dict:
    """Mean IoU between the patch of a sponge moved on with k Newton steps a control step
    and a fresh still press at the same pose, over ``n`` random walks of ``steps`` steps
    (0.03 UV a step, the heading turning up to 0.4 rad): what the warm start costs; with
    ``outline`` (stride, headings, K) also the outline tables' (key ``"outline"``)."""
    basis = load_basis(cfg.contact.flex.basis)
    models = {k: FlexContact([cfg], [g], [0] * n, basis=basis, step_iterations=k)
              for k in iterations}
    if outline is not None:
        models["outline"] = FlexContact([cfg], [g], [0] * n, basis=basis)
        models["outline"].use_tables(outline_tables(cfg, models["outline"], *outline))
    rng = np.random.default_rng(seed)
    uv, h = rng.uniform(-0.5, 0.5, (n, 2)), rng.uniform(-np.pi, np.pi, n)
    obj = torch.zeros(n, dtype=torch.long)
    for m in models.values():
        m.reset(torch.arange(n), obj, torch.as_tensor(np.c_[uv, h]))
    area = torch.as_tensor(g.raster.area)
    ious = {k: [] for k in models}
    for _ in range(steps):
        h = h + rng.uniform(-0.4, 0.4, n)
        uv = np.clip(uv + 0.03 * np.c_[np.cos(h), np.sin(h)], -0.85, 0.85)
        poses = torch.as_tensor(np.c_[uv, h])
        fresh = models[max(iterations)].press(obj, poses)
        for k, m in models.items():
            got = m.touched(obj, poses)
            inter = (area * (got & fresh)).sum((1, 2))
            union = (area * (got | fresh)).sum((1, 2)).clamp(min=1e-12)
            ious[k].append(float((inter / union).mean()))
    return {k: float(np.mean(v)) for k, v in ious.items()}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--object", default="bowl_procedural")
    p.add_argument("--sizes", type=int, nargs="*", default=[1, 16, 64, 256])
    p.add_argument("--iterations", type=int, default=None,
                   help="Newton steps a control step (default: contact.flex.iterations)")
    p.add_argument("--kernel-threads", type=int, default=0,
                   help="threads of the numba kernels (0: every core)")
    p.add_argument("--steps", type=int, default=20, help="steps per timed block")
    p.add_argument("--repeats", type=int, default=5, help="timed blocks per figure")
    p.add_argument("--mujoco-steps", type=int, default=40)
    p.add_argument("--outline", type=int, nargs=3, default=None,
                   metavar=("STRIDE", "HEADINGS", "K"),
                   help="also time the env on contact=flex's outline tables on this lattice "
                        "with K support points (2 64 16 is contact=flex's)")
    p.add_argument("--warm-check", action="store_true",
                   help="also measure how far the warm-started patches stray from fresh still "
                        "presses with 1, 2, 3 and 12 Newton steps a control step")
    p.add_argument("--json", default=None)
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    torch.set_num_threads(1)
    kernels.set_threads(args.kernel_threads)
    over = [f"object={args.object}", "contact=flex_solve"]
    if args.iterations is not None:
        over.append(f"contact.flex.iterations={args.iterations}")
    cfg = compose(over)
    g = build_geometry(cfg.object, cfg.uv, cfg.data_dir, cfg.cache_dir, cfg.use_cache)
    fcfg = compose([f"object={args.object}", "contact=footprint"])
    footprint = FootprintContact.from_config(fcfg, [g])
    maps = {"n_scales": 4, "factor": 4.0, "size": 32}
    rates, best, contact, phases, fp_rates, outline_rates = {}, {}, {}, {}, {}, {}
    outline = tuple(args.outline) if args.outline else None
    if outline:  # built (or loaded) once, outside the timings
        outline_tables(cfg, make_flex_solve(cfg, [g], [0]), *outline)
    for n in args.sizes:
        cfg.env.num_envs = fcfg.env.num_envs = n
        backend = make_flex_solve(cfg, [g], [0] * n)
        envs = {"flex_solve": env_stepper(cfg, g, backend, maps),
                "footprint": env_stepper(fcfg, g, footprint, maps)}
        if outline:
            ob = make_flex_solve(cfg, [g], [0] * n)
            ob.use_tables(outline_tables(cfg, ob, *outline))  # from the cache
            envs["outline"] = env_stepper(cfg, g, ob, maps)
        med, fast = interleaved({k: v[0] for k, v in envs.items()}, args.steps, args.repeats)
        rates[n], best[n], fp_rates[n] = n / med["flex_solve"], n / fast["flex_solve"], \
            n / med["footprint"]
        base = envs["flex_solve"][1]
        poses = torch.cat([base.uv, base.heading.unsqueeze(-1)], 1).double().numpy()
        obj = np.zeros(n, np.int64)
        t_touch = timed(lambda: backend.touched(torch.as_tensor(obj), torch.as_tensor(poses)),
                        args.steps, args.repeats)
        origin, rot, S = backend.targets(obj, poses)
        slots = np.arange(n)
        pts, on = backend._solve(obj, origin, rot, slots, warm=True)
        ph = {"targets_ms": 1e3 * timed(lambda: backend.targets(obj, poses), args.steps,
                                        args.repeats),
              "solve_ms": 1e3 * timed(lambda: backend._solve(obj, origin, rot, slots, True),
                                      args.steps, args.repeats),
              "patches_ms": 1e3 * timed(lambda: backend._patches(obj, S, origin, rot, pts, on),
                                        args.steps, args.repeats),
              "still_press_ms": 1e3 * timed(lambda: backend.still_contacts(obj, origin, rot),
                                            1, max(1, args.repeats // 2)) / n,
              "step_ms": 1e3 * n / rates[n]}
        contact[n], phases[n] = n / t_touch, ph
        if "outline" in envs:
            outline_rates[n] = n / med["outline"]
            be = envs["outline"][1].backend
            ph["outline_touched_ms"] = 1e3 * timed(
                lambda: be.touched(torch.as_tensor(obj), torch.as_tensor(poses)), args.steps,
                args.repeats)
            print(f"N = {n:4d}: flex env (outline tables) {outline_rates[n]:8.0f} steps/s, its "
                  f"backend alone {ph['outline_touched_ms']:.2f} ms a step", file=sys.stderr)
        print(f"N = {n:4d}: flex_solve env {rates[n]:8.0f} steps/s (fastest block "
              f"{best[n]:.0f}; footprint env {fp_rates[n]:.0f}), backend alone "
              f"{contact[n]:8.0f} poses/s = targets "
              f"{ph['targets_ms']:.2f} + solve {ph['solve_ms']:.2f} + pixels "
              f"{ph['patches_ms']:.2f} ms; a still press (reset) {ph['still_press_ms']:.2f} ms "
              f"a pose", file=sys.stderr)
    warm = warm_agreement(cfg, g, outline=outline) if args.warm_check else None
    if warm:
        names = {"outline": "outline tables"}
        print("warm start against fresh still presses (mean IoU): " + ", ".join(
            f"{names[k]} {v:.3f}" if k in names else f"{k} steps {v:.3f}"
            for k, v in warm.items()), file=sys.stderr)
    mujoco_rate = mujoco_control_rate(cfg, g, args.mujoco_steps)
    result = {"object": args.object, "backend": "flex_solve",
              "iterations": int(cfg.contact.flex.iterations),
              "basis": cfg.contact.flex.basis, "kernel_threads": kernels.threads(),
              "kernels_parallel": kernels.PARALLEL, "resolution": g.raster.resolution,
              "maps": maps, "env_steps_per_s": rates, "best_block_steps_per_s": best,
              "contact_steps_per_s": contact, "phases_ms": phases,
              "footprint_env_steps_per_s": fp_rates, "warm_start_iou": warm,
              "outline": args.outline, "outline_env_steps_per_s": outline_rates or None,
              "mujoco_control_steps_per_s": mujoco_rate,
              "ratio_env64_to_mujoco": rates.get(64, float("nan")) / mujoco_rate,
              "load_average": os.getloadavg()[0]}
    report_against_mujoco(result, mujoco_rate, "flex_solve env", args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
