"""Score the flex backends (``contact=flex_solve``, ``contact=flex``) against the MuJoCo presses.

    python -m benchmarks.calibration.calibrate_flex [--poses 200] [--objects bowl1 ... bowl10]
        [--check-objects plate] [--stiffness 200 300 500] [--margins 4 4.5]
        [--basis shipped|PATH|none] [--outline STRIDE HEADINGS K] [--whole-table] [--seed 0]
        [--cache DIR] [--time-mujoco 2] [--ratio-tol 0.07] [--json FILE] [--plot PNG]

The calibration's still presses (``calibrate_footprint.py``: the same pose sequence, the same
cached MuJoCo masks) pressed again by :class:`~cpp_rl.contact.flex.backend.FlexContact`, built
as the environments build it (its raster-sampled handle targets, the reduced compiled solve
with the shipped basis, the batched pixel rule): ``contact=flex_solve``, or with ``--outline``
``contact=flex`` on outline tables of that lattice. The two constants of the contact (penalty
stiffness, contact margin) are chosen on the fit half (even poses of each object) by the
calibration's objective (mean IoU, penalised when the mean area ratio leaves 1 +-
``--ratio-tol``) and scored on the held-out half (odd); the check objects (flat, never used
for a choice) are scored whole. Reported: mean / median IoU (area-weighted) and area ratio
(model / MuJoCo) for every grid point, per object; the backend's seconds a still press
(batched, per object) against MuJoCo's still press timed in the same run.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import torch  # noqa: E402
from tqdm import tqdm  # noqa: E402

from benchmarks.calibration import calibrate_footprint as cf  # noqa: E402
from benchmarks.common import report_json  # noqa: E402
from cpp_rl.contact.flex.backend import FlexContact, load_basis  # noqa: E402
from cpp_rl.contact.flex.kernel import ReducedKernel  # noqa: E402
from cpp_rl.contact.flex.tables import outline_tables  # noqa: E402


def score_object(name: str, quota: int, seed: int, cache: Path, basis, stiffness: list[float],
                 margins: list[float], time_mujoco: int, outline=None, whole: bool = False
                 ) -> dict:
    """IoU and area ratio (stiffness, margin, pose) of the flex backend on ``name``;
    ``outline`` (stride, headings, K): its presses read from outline tables (built per
    stiffness and margin): only the entries these poses read (``whole``: the whole tables,
    cached)."""
    cfg = cf.compose_cfg(f"object={name}", "contact=flex_solve")
    with tqdm(total=0, disable=True) as bar:
        d = cf.collect(name, quota, seed, cache, bar)
    geometry, poses = d["geometry"], torch.as_tensor(d["poses"])
    sc = FlexContact([cfg], [geometry], [0] * len(poses), basis=basis)
    obj = torch.zeros(len(poses), dtype=torch.long)
    area = geometry.raster.area
    iou = np.zeros((len(stiffness), len(margins), len(poses)))
    ratio, seconds = np.zeros_like(iou), []
    example = np.zeros((len(stiffness), len(margins), *d["masks"][0].shape), bool)
    for i, k in enumerate(stiffness):
        sc.model.contact_stiffness = float(k)
        if sc.kernel is not None:
            sc.kernel = ReducedKernel(sc.model, sc.grids)
        for j, m in enumerate(margins):
            sc.margin = float(m)
            if outline is not None:  # the outline tables are built with the margin
                sc.use_tables(outline_tables(cfg, sc, *outline,
                                             poses=None if whole else [d["poses"]]))
            sc.press(obj[:1], poses[:1])  # compiled and warm
            t = time.perf_counter()
            masks = sc.press(obj, poses).numpy()
            seconds.append((time.perf_counter() - t) / len(poses))
            for p, (mask, ref) in enumerate(zip(masks, d["masks"])):
                iou[i, j, p] = cf.iou_of(mask, ref, area)
                ratio[i, j, p] = (area * mask).sum() / max((area * ref).sum(), 1e-12)
            example[i, j] = masks[1]  # the first held-out press, for the plot
    mujoco_seconds = []
    if time_mujoco > 0:
        from cpp_rl.sim.build import make_environment, still_press

        env = make_environment(cf.compose_cfg(f"object={name}"), geometry, start=d["poses"][0])
        for pose in d["poses"][:time_mujoco]:
            t = time.perf_counter()
            still_press(env, pose)
            mujoco_seconds.append(time.perf_counter() - t)
    return dict(name=name, iou=iou, ratio=ratio, seconds=seconds, mujoco_seconds=mujoco_seconds,
                example=example, example_ref=d["masks"][1], valid=geometry.raster.valid)


def plot(runs: list[dict], i: int, j: int, result: dict, path: str,
         shown=("bowl1", "bowl4", "bowl6", "bowl9")) -> None:
    """Top: the held-out presses' IoU (histogram, the bound) and the mean per object; bottom:
    the first held-out press of some objects in UV, MuJoCo's patch against the backend's."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    shown = [r for r in runs if r["name"] in shown] or runs[:4]
    fig = plt.figure(figsize=(11, 6.2))
    a = fig.add_subplot(2, 2, 1)
    held = np.concatenate([r["iou"][i, j, 1::2] for r in runs])
    a.hist(held, bins=np.linspace(0, 1, 26), color="tab:blue")
    a.axvline(0.8, color="r", lw=1, label="bound 0.8 (on the mean)")
    a.axvline(held.mean(), color="k", ls="--", label=f"mean {held.mean():.3f}")
    a.set(xlabel="IoU with MuJoCo's patch", ylabel="held-out presses",
          title="flex backend, held-out presses")
    a.legend(fontsize=7)
    b = fig.add_subplot(2, 2, 2)
    names = list(result["per_object"])
    b.bar(range(len(names)), [result["per_object"][n] for n in names], color="tab:blue")
    b.axhline(0.8, color="r", lw=1)
    b.set_xticks(range(len(names)), names, rotation=45, fontsize=7)
    b.set(ylim=(0, 1), ylabel="held-out mean IoU", title="per object")
    for c, r in enumerate(shown[:4]):
        ax = fig.add_subplot(2, 4, 5 + c)
        ref, got = r["example_ref"], r["example"][i, j]
        img = np.zeros((*ref.shape, 3))
        img[r["valid"]] = 0.4
        img[ref & got] = (0.9, 0.9, 0.9)
        img[ref & ~got] = (0.85, 0.2, 0.2)
        img[got & ~ref] = (0.2, 0.4, 0.95)
        ax.imshow(img, origin="lower", extent=(-1, 1, -1, 1))
        ax.set(title=f"{r['name']}: IoU {r['iou'][i, j, 1]:.2f}", xticks=[], yticks=[])
        ax.title.set_fontsize(8)
    fig.text(0.5, 0.01, "UV patches: both (white), MuJoCo only (red), flex backend only "
             "(blue), rest of the domain (grey)", ha="center", fontsize=8)
    fig.tight_layout(rect=(0, 0.03, 1, 1))
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--poses", type=int, default=200, help="presses in all (split over objects)")
    ap.add_argument("--objects", nargs="+", default=cf.SPONGE_OBJECTS)
    ap.add_argument("--check-objects", nargs="*", default=["plate"],
                    help="objects scored whole, never used for the choice")
    ap.add_argument("--check-poses", type=int, default=20)
    ap.add_argument("--stiffness", type=float, nargs="+", default=[200.0, 300.0, 500.0],
                    help="penalty stiffnesses to try (N/m)")
    ap.add_argument("--margins", type=float, nargs="+", default=[4.0, 4.5],
                    help="contact margins to try (mm)")
    ap.add_argument("--basis", default="shipped",
                    help="reduced basis: shipped, a path, or none (the full torch solve)")
    ap.add_argument("--outline", type=int, nargs=3, default=None,
                    metavar=("STRIDE", "HEADINGS", "K"),
                    help="contact=flex: read the contacts from outline tables on this lattice "
                         "with K support points (contact.flex.table_stride, table_headings, "
                         "table_outline; 2 64 16 is contact=flex's)")
    ap.add_argument("--whole-table", action="store_true",
                    help="with --outline: build (and cache) whole tables; by default only the "
                         "entries the scored poses read are pressed, which gives the same "
                         "presses at a fraction of the cost")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--cache", default="/tmp/cpp_rl_footprint",
                    help="MuJoCo masks (shared with calibrate_footprint.py)")
    ap.add_argument("--time-mujoco", type=int, default=2,
                    help="MuJoCo still presses timed per object (0: none)")
    ap.add_argument("--ratio-tol", type=float, default=0.07)
    ap.add_argument("--json", default=None)
    ap.add_argument("--plot", default=None, metavar="PNG",
                    help="draw the held-out IoU and example patches here")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    if args.poses < 2 * len(args.objects):
        ap.error(f"--poses {args.poses}: need at least 2 per object (a fit and a held-out one)")
    if min(args.stiffness) <= 0 or min(args.margins) <= 0:
        ap.error("--stiffness and --margins must be positive")
    torch.set_num_threads(1)
    basis = None if args.basis == "none" else load_basis(args.basis)
    margins = [m * 1e-3 for m in args.margins]
    quota = args.poses // len(args.objects)
    cache = Path(args.cache)
    t0 = time.perf_counter()
    if args.outline and basis is None:
        ap.error("--outline needs the reduced basis (not --basis none)")
    outline = tuple(args.outline) if args.outline else None
    runs = [score_object(n, quota, args.seed, cache, basis, args.stiffness, margins,
                         args.time_mujoco, outline, args.whole_table)
            for n in tqdm(args.objects, desc="objects", unit="object")]
    checks = [score_object(n, args.check_poses, args.seed, cache, basis, args.stiffness, margins,
                           0, outline, args.whole_table) for n in args.check_objects]
    iou, ratio, obj, fit = cf.gather(runs)
    held = ~fit
    grid, (i, j) = cf.choose(iou, ratio, fit, args.stiffness, args.margins, args.ratio_tol)
    mujoco = np.concatenate([r["mujoco_seconds"] for r in runs]) if args.time_mujoco else []
    result = dict(
        backend="flex" if outline else "flex_solve", basis=args.basis, outline=args.outline,
        table_entries=None if outline is None else "whole" if args.whole_table else "read",
        n_poses=int(iou.shape[2]),
        objects=args.objects,
        seed=args.seed, stiffness=args.stiffness[i], margin_mm=args.margins[j],
        ratio_tol=args.ratio_tol,
        mean_iou=float(iou[i, j, held].mean()), median_iou=float(np.median(iou[i, j, held])),
        fit_mean_iou=float(iou[i, j, fit].mean()), all_mean_iou=float(iou[i, j].mean()),
        area_ratio_mean=float(ratio[i, j].mean()), area_ratio_std=float(ratio[i, j].std()),
        area_ratio_held_out=float(ratio[i, j, held].mean()),
        per_object={n: float(iou[i, j, held & (obj == n)].mean()) for n in args.objects},
        checks={r["name"]: dict(mean_iou=float(r["iou"][i, j].mean()),
                                area_ratio_mean=float(r["ratio"][i, j].mean()))
                for r in checks},
        grid=grid, iou_weighting="raster.area",
        seconds_per_press=float(np.mean(np.concatenate([r["seconds"] for r in runs]))),
        mujoco_seconds_per_press=float(np.mean(mujoco)) if len(mujoco) else None,
        seconds=time.perf_counter() - t0)
    mode = "" if outline is None else (
        f", outline tables {outline[0]} px x {outline[1]} headings, {outline[2]} support points")
    print(f"{result['backend']} ({args.basis} basis{mode}), {result['n_poses']} presses: "
          f"held-out mean IoU {result['mean_iou']:.3f} (median {result['median_iou']:.3f}, fit "
          f"{result['fit_mean_iou']:.3f}), area ratio {result['area_ratio_mean']:.3f} +- "
          f"{result['area_ratio_std']:.3f}; stiffness {result['stiffness']:g} N/m, margin "
          f"{result['margin_mm']:g} mm; {result['seconds_per_press'] * 1e3:.1f} ms a still "
          f"press (MuJoCo: {(result['mujoco_seconds_per_press'] or float('nan')):.2f} s)")
    print("  per object (held out): " + ", ".join(f"{n} {v:.2f}"
                                                  for n, v in result["per_object"].items()))
    for n, c in result["checks"].items():
        print(f"  check {n}: IoU {c['mean_iou']:.3f}, area ratio {c['area_ratio_mean']:.3f}")
    cf.print_grid(grid)
    if args.plot:
        plot(runs, i, j, result, args.plot)
    report_json(result, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
