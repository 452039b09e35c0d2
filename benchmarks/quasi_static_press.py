"""Score the quasi-static sponge (:mod:`cpp_rl.contact.quasistatic`) against the MuJoCo presses.

    python benchmarks/quasi_static_press.py [--poses 200] [--objects bowl1 ... bowl10]
        [--stiffness 1000 3000] [--margins 1.5 2 2.5 3 3.5] [--seed 0] [--cache DIR]
        [--workers 2] [--json FILE]

The calibration's still presses (``calibrate_footprint.py``: the same pose sequence, the same
cached MuJoCo masks) are solved again with the quasi-static model: the flex sponge held at the
task's handle target (:meth:`~cpp_rl.sim.wiping.WipingTask.mocap_target`), pressed from
``contact.approach_height`` above against the object's coacd hulls, its contact points (the
sampled bottom face within a margin of the hulls) turned into pixels by the task's own rule
(:func:`~cpp_rl.contact.quasistatic.task_patch`). The two constants (contact stiffness, margin)
are chosen on the fit half of the poses (even, per object) by the calibration's objective and
scored on the held-out half (odd). Reported: mean / median IoU (area-weighted), area ratio
(model / MuJoCo), per object, for every (stiffness, margin), and the solve's seconds a press.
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

sys.path.insert(0, str(Path(__file__).parent))
import calibrate_footprint as cf  # noqa: E402
from _common import report_json  # noqa: E402

from cpp_rl.contact.quasistatic import HullSurface, QuasiStaticSponge, task_patch  # noqa: E402

GRAVITY = np.array([0.0, 0.0, -9.81])  # the arena's (MuJoCo's default)


def solve_object(name: str, quota: int, seed: int, cache: str, stiffness: list[float],
                 margins: list[float]) -> dict:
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
    models = [QuasiStaticSponge(cfg.sponge, k) for k in stiffness]
    area = geometry.raster.area
    iou = np.zeros((len(stiffness), len(margins), len(d["poses"])))
    ratio, seconds = np.zeros_like(iou), []
    for p, (pose, ref) in enumerate(zip(d["poses"], d["masks"])):
        pos, quat = task.mocap_target(pose)
        rot = Rotation.from_quat([*quat[1:], quat[0]]).as_matrix()
        local = surface.near(pos, reach).transformed(pos, rot)
        for i, model in enumerate(models):
            t = time.perf_counter()
            state = model.press(local, rot.T @ GRAVITY, approach=cfg.contact.approach_height)
            seconds.append(time.perf_counter() - t)
            for j, margin in enumerate(margins):
                pts = model.contacts(state, local, margin)
                mask = task_patch(task, pos + pts @ rot.T, pos, rot)
                union = (area * (mask | ref)).sum()
                iou[i, j, p] = (area * (mask & ref)).sum() / max(union, 1e-12)
                ratio[i, j, p] = (area * mask).sum() / max((area * ref).sum(), 1e-12)
    return dict(name=name, iou=iou, ratio=ratio, seconds=seconds)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--poses", type=int, default=200, help="presses in all (split over objects)")
    ap.add_argument("--objects", nargs="+", default=cf.SPONGE_OBJECTS)
    ap.add_argument("--stiffness", type=float, nargs="+", default=[1000.0, 3000.0],
                    help="contact penalty stiffnesses to try (N/m)")
    ap.add_argument("--margins", type=float, nargs="+", default=[1.5, 2.0, 2.5, 3.0, 3.5],
                    help="contact margins to try (mm)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--cache", default="/tmp/cpp_rl_footprint",
                    help="MuJoCo masks (shared with calibrate_footprint.py)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--ratio-tol", type=float, default=0.07)
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    if args.poses < 2 * len(args.objects):
        ap.error(f"--poses {args.poses}: need at least 2 per object (a fit and a held-out one)")
    if min(args.stiffness) <= 0 or min(args.margins) <= 0:
        ap.error("--stiffness and --margins must be positive")
    quota = args.poses // len(args.objects)
    margins = [m * 1e-3 for m in args.margins]
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max(1, args.workers)) as pool:
        jobs = [pool.submit(solve_object, name, quota, args.seed, args.cache, args.stiffness,
                            margins) for name in args.objects]
        runs = [j.result() for j in tqdm(jobs, desc="objects", unit="object")]
    iou = np.concatenate([r["iou"] for r in runs], axis=2)
    ratio = np.concatenate([r["ratio"] for r in runs], axis=2)
    obj = np.concatenate([[r["name"]] * r["iou"].shape[2] for r in runs])
    fit = np.concatenate([np.arange(r["iou"].shape[2]) % 2 == 0 for r in runs])
    held = ~fit
    grid = {}
    best, best_score = None, -np.inf
    for i, k in enumerate(args.stiffness):
        for j, m in enumerate(args.margins):
            score = cf.objective(iou[i, j, fit], ratio[i, j, fit], args.ratio_tol)
            grid[f"{k:g}/{m:g}"] = dict(fit_mean_iou=float(iou[i, j, fit].mean()),
                                        held_out_mean_iou=float(iou[i, j, held].mean()),
                                        area_ratio_mean=float(ratio[i, j].mean()))
            if score > best_score:
                best, best_score = (i, j), score
    i, j = best
    result = dict(
        n_poses=int(iou.shape[2]), objects=args.objects, seed=args.seed,
        stiffness=args.stiffness[i], margin_mm=args.margins[j], ratio_tol=args.ratio_tol,
        mean_iou=float(iou[i, j, held].mean()), median_iou=float(np.median(iou[i, j, held])),
        fit_mean_iou=float(iou[i, j, fit].mean()), all_mean_iou=float(iou[i, j].mean()),
        area_ratio_mean=float(ratio[i, j].mean()), area_ratio_std=float(ratio[i, j].std()),
        per_object={n: float(iou[i, j, held & (obj == n)].mean()) for n in args.objects},
        grid=grid, iou_weighting="raster.area",
        seconds_per_press=float(np.mean(np.concatenate([r["seconds"] for r in runs]))),
        seconds=time.perf_counter() - t0)
    print(f"quasi-static sponge, {result['n_poses']} presses: held-out mean IoU "
          f"{result['mean_iou']:.3f} (median {result['median_iou']:.3f}, fit "
          f"{result['fit_mean_iou']:.3f}), area ratio {result['area_ratio_mean']:.3f}; "
          f"stiffness {result['stiffness']:g} N/m, margin {result['margin_mm']:g} mm; "
          f"{result['seconds_per_press']:.1f} s a press")
    for key, g in grid.items():
        print(f"  {key:>12}: fit {g['fit_mean_iou']:.3f}  held out {g['held_out_mean_iou']:.3f}"
              f"  area ratio {g['area_ratio_mean']:.3f}")
    report_json(result, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
