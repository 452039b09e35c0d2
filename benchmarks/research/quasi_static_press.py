"""Score the single-press flex sponge (:mod:`benchmarks.research.quasistatic`) against MuJoCo.

    python -m benchmarks.research.quasi_static_press [--poses 200] [--objects bowl1 ... bowl10]
        [--law penalty|mujoco] [--rule vertices|face] [--stiffness 200 300 500]
        [--margins 3.5 4 4.5]
        [--engage MM] [--seed 0] [--cache DIR] [--workers 2]
        [--time-mujoco 2] [--ceiling] [--ratio-tol 0.07] [--json FILE]

The calibration's still presses (``calibrate_footprint.py``: the same pose sequence, the same
cached MuJoCo masks) are solved again with the quasi-static model: the flex sponge held at the
task's handle target (:meth:`~cpp_rl.sim.wiping.WipingTask.mocap_target`), pressed from
``contact.approach_height`` above against the object's coacd hulls, its contact points (the
vertices, or the sampled bottom face, within a margin of the hulls) turned into pixels by the
task's own rule
(:func:`~cpp_rl.contact.flex.backend.task_patch`). The two constants (contact stiffness, margin)
are chosen on the fit half of the poses (even, per object) by the calibration's objective
(mean IoU, penalised when the mean area ratio leaves 1 +- ``--ratio-tol``) and scored on the
held-out half (odd). ``--law mujoco`` replaces the penalty stiffness by MuJoCo's soft-contact
law per vertex, and ``--stiffness`` then lists its multiplicities. Reported: mean / median IoU
(area-weighted), area ratio (model / MuJoCo), per object, for every (stiffness, margin); the
solve's seconds a press, the force left after it (median, p90) and, timed in the same run,
MuJoCo's still press on the first ``--time-mujoco`` poses of each object. ``--ceiling``
presses every pose in MuJoCo again and scores the same contact rule on MuJoCo's own sponge
state: what a perfect solve would reach with this rule; and the chosen model's deepest contact
point against MuJoCo's (mean absolute error, mm).
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
from scipy.spatial.transform import Rotation  # noqa: E402
from tqdm import tqdm  # noqa: E402

from benchmarks.calibration import calibrate_footprint as cf  # noqa: E402
from benchmarks.common import report_json  # noqa: E402
from benchmarks.research.quasistatic import QuasiStaticSponge  # noqa: E402
from cpp_rl.contact.flex.backend import task_patch  # noqa: E402
from cpp_rl.contact.flex.model import REACH, HullSurface  # noqa: E402

GRAVITY = np.array([0.0, 0.0, -9.81])  # the arena's (MuJoCo's default)


def solve_object(name: str, quota: int, seed: int, cache: str, stiffness: list[float],
                 margins: list[float], engage: float | None = None, law: str = "penalty",
                 time_mujoco: int = 2,
                 ceiling: bool = False, rule: str = "vertices") -> dict:
    """IoU and area ratio (stiffness, margin, pose) of the quasi-static model on ``name``."""
    from cpp_rl.sim.build import make_task, object_hulls

    cfg = cf.compose_cfg(f"object={name}")
    with tqdm(total=0, disable=True) as bar:
        d = cf.collect(name, quota, seed, Path(cache), bar)
    geometry = d["geometry"]
    task = make_task(cfg, geometry, start=d["poses"][0])
    parts = object_hulls(cfg)[0].parts
    surface = HullSurface.from_hulls(parts)
    reach = float(np.linalg.norm(cfg.sponge.size)) + cfg.contact.approach_height + 0.01
    # law "penalty": the values are stiffnesses (N/m); "mujoco": contact multiplicities
    models = [QuasiStaticSponge(cfg.sponge, k if law == "penalty" else 1000.0, engage=engage,
                                law=law, multiplicity=1.0 if law == "penalty" else k)
              for k in stiffness]
    area = geometry.raster.area
    iou = np.zeros((len(stiffness), len(margins), len(d["poses"])))
    ratio, seconds, residual = np.zeros_like(iou), [], []
    deepest = np.full_like(iou, np.nan)  # the model's deepest contact (handle frame z, m)
    for p, (pose, ref) in enumerate(zip(d["poses"], d["masks"])):
        pos, quat = task.mocap_target(pose)
        rot = Rotation.from_quat([*quat[1:], quat[0]]).as_matrix()
        local = surface.near(pos, reach).transformed(pos, rot)
        for i, model in enumerate(models):
            t = time.perf_counter()
            state = model.press(local, rot.T @ GRAVITY, approach=cfg.contact.approach_height)
            seconds.append(time.perf_counter() - t)
            residual.append(state.residual)
            for j, margin in enumerate(margins):
                pts = model.contacts(state, local, margin, rule)
                if len(pts):
                    deepest[i, j, p] = pts[:, 2].max()
                mask = task_patch(task, pos + pts @ rot.T, pos, rot)
                iou[i, j, p] = cf.iou_of(mask, ref, area)
                ratio[i, j, p] = (area * mask).sum() / max((area * ref).sum(), 1e-12)
    mujoco_seconds, ceiling_iou = [], np.full((len(margins), len(d["poses"])), np.nan)
    mujoco_deepest = np.full(len(d["poses"]), np.nan)
    if time_mujoco > 0 or ceiling:
        from cpp_rl.sim.build import make_environment, still_press

        env = make_environment(cfg, geometry, start=d["poses"][0])
        count = len(d["poses"]) if ceiling else time_mujoco
        for p, (pose, ref) in enumerate(zip(d["poses"][:count], d["masks"])):
            t = time.perf_counter()
            still_press(env, pose)
            mujoco_seconds.append(time.perf_counter() - t)
            if ceiling:  # the contact rule on MuJoCo's own sponge state
                held = env.task.tool_pose(env.physics)  # the handle's actual pose
                pos = held[:3].astype(np.float64)
                rot = Rotation.from_quat([*held[4:], held[3]]).as_matrix()
                local = surface.near(pos, reach).transformed(pos, rot)
                state = models[0].state_of(env.physics, pos, rot, local)
                mj_pts = env.task.sponge_contacts(env.physics)[0]
                if len(mj_pts):
                    mujoco_deepest[p] = ((mj_pts - pos) @ rot)[:, 2].max()
                for j, margin in enumerate(margins):
                    pts = models[0].contacts(state, local, margin, rule)
                    mask = task_patch(task, pos + pts @ rot.T, pos, rot)
                    ceiling_iou[j, p] = cf.iou_of(mask, ref, area)
    return dict(name=name, iou=iou, ratio=ratio, seconds=seconds, residual=residual,
                mujoco_seconds=mujoco_seconds, ceiling_iou=ceiling_iou, deepest=deepest,
                mujoco_deepest=mujoco_deepest)


def deepest_error(runs: list[dict], i: int, j: int, held: np.ndarray) -> dict:
    """Mean / median absolute and mean signed error (mm) of the chosen model's deepest contact
    point against MuJoCo's, on the held-out presses."""
    err = 1e3 * (np.concatenate([r["deepest"][i, j] for r in runs])
                 - np.concatenate([r["mujoco_deepest"] for r in runs]))[held]
    err = err[np.isfinite(err)]
    return dict(mean_abs=float(np.abs(err).mean()), median_abs=float(np.median(np.abs(err))),
                bias=float(err.mean()), n=int(len(err)))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--poses", type=int, default=200, help="presses in all (split over objects)")
    ap.add_argument("--objects", nargs="+", default=cf.SPONGE_OBJECTS)
    ap.add_argument("--law", choices=["penalty", "mujoco"], default="penalty",
                    help="contact law (QuasiStaticSponge.contact_force)")
    ap.add_argument("--stiffness", type=float, nargs="+", default=[200.0, 300.0, 500.0],
                    help="penalty stiffnesses to try (N/m); with --law mujoco: multiplicities")
    ap.add_argument("--margins", type=float, nargs="+", default=[3.5, 4.0, 4.5],
                    help="contact margins to try (mm)")
    ap.add_argument("--engage", type=float, default=None,
                    help="gap (mm) below which contacts push (default: sponge.touch_margin)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--cache", default="/tmp/cpp_rl_footprint",
                    help="MuJoCo masks (shared with calibrate_footprint.py)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--rule", choices=["vertices", "face"], default="vertices",
                    help="contact points: the vertices, or the sampled bottom face")
    ap.add_argument("--ceiling", action="store_true",
                    help="also press every pose in MuJoCo and score the contact rule on its "
                         "own sponge state")
    ap.add_argument("--time-mujoco", type=int, default=2,
                    help="MuJoCo still presses timed per object, for the speed ratio (0: none)")
    ap.add_argument("--ratio-tol", type=float, default=0.07)
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    if args.poses < 2 * len(args.objects):
        ap.error(f"--poses {args.poses}: need at least 2 per object (a fit and a held-out one)")
    if args.time_mujoco < 0:
        ap.error("--time-mujoco must be >= 0")
    limit = 1e3 * (REACH - cf.compose_cfg().sponge.radius)
    if max(args.margins) >= limit:
        ap.error(f"--margins must stay below {limit:g} mm (the hull distances reach "
                 f"{REACH * 1e3:g} mm)")
    if min(args.stiffness) <= 0 or min(args.margins) <= 0:
        ap.error("--stiffness and --margins must be positive")
    quota = args.poses // len(args.objects)
    margins = [m * 1e-3 for m in args.margins]
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max(1, args.workers)) as pool:
        jobs = [pool.submit(solve_object, name, quota, args.seed, args.cache, args.stiffness,
                            margins, None if args.engage is None else args.engage * 1e-3,
                            args.law,
                            args.time_mujoco, args.ceiling, args.rule)
                for name in args.objects]
        runs = [j.result() for j in tqdm(jobs, desc="objects", unit="object")]
    iou, ratio, obj, fit = cf.gather(runs)
    held = ~fit
    grid, (i, j) = cf.choose(iou, ratio, fit, args.stiffness, args.margins, args.ratio_tol)
    result = dict(
        n_poses=int(iou.shape[2]), objects=args.objects, seed=args.seed,
        law=args.law, rule=args.rule,
        engage_mm=(cf.compose_cfg().sponge.touch_margin * 1e3 if args.engage is None
                   else args.engage),
        stiffness=args.stiffness[i], margin_mm=args.margins[j], ratio_tol=args.ratio_tol,
        mean_iou=float(iou[i, j, held].mean()), median_iou=float(np.median(iou[i, j, held])),
        fit_mean_iou=float(iou[i, j, fit].mean()), all_mean_iou=float(iou[i, j].mean()),
        area_ratio_mean=float(ratio[i, j].mean()), area_ratio_std=float(ratio[i, j].std()),
        per_object={n: float(iou[i, j, held & (obj == n)].mean()) for n in args.objects},
        grid=grid, iou_weighting="raster.area",
        # the deepest contact point, model against MuJoCo's (the same press, --ceiling), mm
        deepest_error_mm=(deepest_error(runs, i, j, held) if args.ceiling else None),
        ceiling_mean_iou=({f"{m:g}": float(np.mean(np.concatenate(
            [r["ceiling_iou"][j] for r in runs]))) for j, m in enumerate(args.margins)}
            if args.ceiling else None),
        seconds_per_press=float(np.mean(np.concatenate([r["seconds"] for r in runs]))),
        mujoco_seconds_per_press=(float(np.mean(np.concatenate([r["mujoco_seconds"]
                                                                for r in runs])))
                                  if args.time_mujoco > 0 else None),
        # the largest force (N) left on a free node after the final solve, over all solves
        residual_median=float(np.median(np.concatenate([r["residual"] for r in runs]))),
        residual_p90=float(np.percentile(np.concatenate([r["residual"] for r in runs]), 90)),
        seconds=time.perf_counter() - t0)
    print(f"quasi-static sponge, {result['n_poses']} presses: held-out mean IoU "
          f"{result['mean_iou']:.3f} (median {result['median_iou']:.3f}, fit "
          f"{result['fit_mean_iou']:.3f}), area ratio {result['area_ratio_mean']:.3f}; "
          f"stiffness {result['stiffness']:g} N/m, margin {result['margin_mm']:g} mm; "
          f"{result['seconds_per_press']:.1f} s a press (one stiffness; MuJoCo's still press: "
          f"{result['mujoco_seconds_per_press'] or float('nan'):.1f} s)")
    if args.ceiling:
        e = result["deepest_error_mm"]
        print(f"  deepest contact against MuJoCo's (held out): {e['mean_abs']:.2f} mm mean abs "
              f"(median {e['median_abs']:.2f}, bias {e['bias']:+.2f})")
        print("  the contact rule on MuJoCo's own sponge state (all presses): "
              + ", ".join(f"{m} mm {v:.3f}" for m, v in result["ceiling_mean_iou"].items()))
    cf.print_grid(grid)
    report_json(result, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
