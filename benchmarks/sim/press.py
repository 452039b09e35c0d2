"""The two presses of the simulation of record side by side: what a still press touches.

    python -m benchmarks.sim.press [--objects bowl1 bowl4 bowl7 plate] [--points 0,0 0.4,0 0.7,0]
        [--presses force position] [--steps 10] [--sweep-poses 200] [--json FILE]
        [--set KEY=VALUE ...]

For each object, UV point (heading 0) and press (``contact.press=force`` with the default
``press_force``, ``contact.press=position`` with the default ``press_depth`` and press limit),
the sponge is pressed there and held still for ``--steps`` control steps; reported: the area
touched in the last step over the sponge's bottom area (how much of the footprint conforms to
the surface), the median summed normal force over the held steps (N), the plunger's travel
(force press; mm, negative: pushed back by the surface) and the guard's verdict. Near a bowl's
rim the surface under the 10.5 cm sponge rises: the position press backs off and bridges it,
the force press sinks until the surface carries the force.

Then, per object and press, the first ``--sweep-poses`` poses of the boustrophedon of
``benchmarks.speed.sim`` (:func:`cpp_rl.sim.paths.zigzag_sweep`): control steps/s on one core
(the presses take turns object by object, so their ratio is what counts on a shared host),
the coverage reached and the guard's verdict.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from tqdm import tqdm  # noqa: E402

from benchmarks.common import markdown, write_outputs  # noqa: E402
from cpp_rl.config import compose  # noqa: E402
from cpp_rl.sim.build import make_environment  # noqa: E402
from cpp_rl.sim.paths import zigzag_sweep  # noqa: E402

COLUMNS = [("object", "{}"), ("u", "{:.2f}"), ("v", "{:.2f}"), ("press", "{}"),
           ("touched_over_footprint", "{:.2f}"), ("median_force_n", "{:.1f}"),
           ("plunger_mm", "{:.1f}"), ("sim_failure", "{}")]


SWEEP_COLUMNS = [("object", "{}"), ("press", "{}"), ("poses", "{}"),
                 ("control_steps_per_s", "{:.1f}"), ("cost_vs_position", "{:.2f}"),
                 ("coverage", "{:.3f}"), ("sim_failure", "{}")]


def sweep(name: str, press: str, poses: int, overrides: tuple[str, ...] = ()) -> dict:
    """The first ``poses`` poses of the boustrophedon with ``press``: speed and coverage."""
    cfg = compose([f"object={name}", "contact=mujoco", f"contact.press={press}", *overrides])
    path = zigzag_sweep()[:poses]
    env = make_environment(cfg, start=path[0])
    env.reset()
    t0, n = time.perf_counter(), 0
    for pose in path:
        n += 1
        if env.step(pose.astype(np.float32)).last():
            break
    dt = time.perf_counter() - t0
    task = env.task
    return {"object": name, "press": press, "poses": n, "control_steps_per_s": n / dt,
            "coverage": float(task.raster.coverage(task.coverage)),
            "sim_failure": task.failure or ""}


def held_press(name: str, uv: tuple[float, float], press: str, steps: int,
               overrides: tuple[str, ...] = ()) -> dict:
    """Press the sponge at ``uv`` (heading 0) on ``name`` with ``press`` and hold it."""
    cfg = compose([f"object={name}", "contact=mujoco", f"contact.press={press}", *overrides])
    pose = np.array([uv[0], uv[1], 0.0])
    env = make_environment(cfg, start=pose)
    env.reset()
    task, forces = env.task, []
    for _ in range(steps):
        env.step(pose.astype(np.float32))
        forces.append(task.normal_force)
        if task.failure is not None:
            break
    slide = (float(env.physics.bind(task.sponge.press_joint).qpos[0]) * 1e3
             if task.force_press else float("nan"))
    area = float(task.raster.area[task.touched].sum())
    return {"object": name, "u": uv[0], "v": uv[1], "press": press,
            "touched_over_footprint": area / (cfg.sponge.size[0] * cfg.sponge.size[1]),
            "touched_cm2": area * 1e4, "median_force_n": float(np.median(forces)),
            "plunger_mm": slide, "sim_failure": task.failure or "",
            "press_force_n": float(cfg.contact.press_force),
            "press_depth_m": float(cfg.contact.press_depth)}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--objects", nargs="*", default=["bowl1", "bowl4", "bowl7", "plate"])
    p.add_argument("--points", nargs="*", default=["0,0", "0.4,0", "0.7,0"],
                   help="UV points u,v")
    p.add_argument("--presses", nargs="*", default=["force", "position"],
                   choices=["force", "position"])
    p.add_argument("--steps", type=int, default=10, help="control steps held still")
    p.add_argument("--sweep-poses", type=int, default=200,
                   help="poses of the boustrophedon per object and press (0: no sweep)")
    p.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE")
    p.add_argument("--json", default=None)
    p.add_argument("--markdown", default=None)
    args = p.parse_args(argv)
    try:
        points = [tuple(float(x) for x in s.split(",")) for s in args.points]
    except ValueError:
        p.error(f"--points takes u,v pairs such as 0.4,0; got {args.points}")
    if any(len(pt) != 2 or max(abs(x) for x in pt) > 1 for pt in points):
        p.error(f"--points: each must be u,v inside [-1, 1]^2; got {args.points}")
    logging.basicConfig(level=logging.ERROR)
    jobs = [(o, pt, pr) for o in args.objects for pt in points for pr in args.presses]
    rows = [held_press(o, pt, pr, args.steps, tuple(args.set))
            for o, pt, pr in tqdm(jobs, desc="presses", unit="press", file=sys.stderr)]
    table = markdown(rows, COLUMNS)
    sweeps = []
    if args.sweep_poses > 0:
        jobs = [(o, pr) for o in args.objects for pr in args.presses]
        sweeps = [sweep(o, pr, args.sweep_poses, tuple(args.set))
                  for o, pr in tqdm(jobs, desc="sweeps", unit="sweep", file=sys.stderr)]
        speed = {(r["object"], r["press"]): r["control_steps_per_s"] for r in sweeps}
        for r in sweeps:
            ref = speed.get((r["object"], "position"))
            r["cost_vs_position"] = ref / r["control_steps_per_s"] if ref else float("nan")
        table += "\n\n" + markdown(sweeps, SWEEP_COLUMNS)
    print(table)
    write_outputs({"rows": rows, "sweeps": sweeps, "steps": args.steps,
                   "sweep_poses": args.sweep_poses, "overrides": args.set},
                  table, args.json, args.markdown)
    return 0


if __name__ == "__main__":
    sys.exit(main())
