"""Calibrate the footprint contact model against the MuJoCo still press (simulation of record).

    python -m benchmarks.calibration.calibrate_footprint [--poses 200]
        [--objects bowl1 ... bowl10] [--json FILE] [--seed 0] [--cache DIR]
        [--check-objects plate ...] [--check-poses 10] [--set KEY=VALUE ...]
        [--ratio-tol 0.03]

1. Random poses over the objects (uv uniform in [-0.7, 0.7]^2, heading uniform; the same poses
   for the same seed), each pressed still in MuJoCo (reset at the pose, one control step);
   presses with ``task.failure`` set are dropped (and counted) and replaced by the next pose.
   The touched masks are cached in ``--cache`` (default ``/tmp/cpp_rl_footprint``, shared
   with the scripts that score the same presses) under a hash of the configs and of the
   ``cpp_rl/sim`` sources, so a re-run skips the simulation (and a changed simulation is re-run).
2. The poses are split per object into a fit half (even) and a held-out half (odd).
   :class:`~cpp_rl.contact.footprint.FootprintParams` (margins, bands, min_cos, sag, curl,
   free_curl and its span) are fitted on the fit half by coordinate descent over grids (from
   the start point and 3 random ones), maximising the mean IoU with a penalty when the mean
   area ratio leaves 1 +- 3 % (``--ratio-tol``); then each of min_cos, band_above, band_below,
   sag, curl, free_curl moves to its most conservative value that costs at most 0.001 of the
   objective.
   Then the free-end curl (``free_curl``, ``free_curl_span``: the ends of a press that does
   not back off lift off) is fitted alone on the even poses of ``--check-objects`` (default:
   the flat plate, where no press backs off; the bowls rarely show it) and checked on the odd
   ones. For the simulation's force press (``contact.press=force``), which never backs off,
   there is one stage instead, on the even poses of the bowls and the check objects together,
   with the bottom's depth (``press_depth``: where the force balance leaves it) among the
   fitted parameters and no press limit; the result goes to ``FORCE_PRESS_PARAMS``.
3. Reported on the fit half, the held-out half and all: mean / median IoU (area-weighted with
   ``raster.area``; the pixel-count IoU too), area ratio (footprint touched area / MuJoCo
   touched area) mean and std, per-object mean IoU; the simulation's own repeatability
   (``mujoco_perturbation_iou``: the IoU between the patches of a pose and of the same pose
   moved about 1 mm and 1 degree, ``--perturb-poses`` per object); where the held-out misses lie
   (by height above the model's pressed bottom); and the model's speed
   (``contact_steps_per_s``: poses per second of ``touched`` at N = 1, 16, 64, 256 on the
   procedural bowl, R = 128, one thread).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import os
import sys
import time
import zlib
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import torch  # noqa: E402
from tqdm import tqdm  # noqa: E402

from cpp_rl.config import compose, to_container  # noqa: E402
from cpp_rl.contact.footprint import (  # noqa: E402
    FORCE_PRESS_PARAMS,
    FootprintContact,
    FootprintParams,
    footprint_mask,
    half_extent,
    press_retreat,
)
from cpp_rl.geometry.objects import build_geometry  # noqa: E402
from cpp_rl.io import digest  # noqa: E402

SPONGE_OBJECTS = [f"bowl{i}" for i in range(1, 11)]
MAX_ATTEMPTS = 4  # poses drawn per kept pose at most
# Coordinate-descent grids (metres, cosine).
GRIDS = {
    "margin_x": np.round(np.arange(-0.006, 0.0121, 0.001), 4),
    "margin_y": np.round(np.arange(-0.006, 0.0121, 0.001), 4),
    "band_above": np.array([0.005, 0.01, 0.015, 0.02, 0.025, 0.03, 0.04, 0.05, 0.06, 0.08]),
    "band_below": np.round(np.arange(0.0, 0.0121, 0.001), 4),
    "min_cos": np.array([-1.0, 0.0, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9]),
    "sag": np.round(np.arange(0.0, 0.0401, 0.0025), 4),
    "curl": np.array([-3.0, -2.0, -1.0, 0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 4.0, 5.0, 6.0, 8.0]),
    "free_curl": np.array([0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0]),
    "free_curl_span": np.array([0.002, 0.005, 0.01, 0.02]),
}
# The force press's bottom depth (m into the surface at S), fitted with the rest.
DEPTH_GRID = np.round(np.arange(-0.006, 0.0061, 0.001), 4)
# The free-end curl acts where the press does not back off, which the SPONGE bowls rarely see:
# it is fitted on the flat check objects (stage 2), the rest on the bowls (stage 1).
FREE = ("free_curl", "free_curl_span")
FIT_GRIDS = {k: v for k, v in GRIDS.items() if k not in FREE}
FREE_GRIDS = {k: GRIDS[k] for k in FREE}
# After the descent, each of these moves to its most conservative grid value that costs at most
# PREFER_TOL of the objective: +1 prefers larger values, -1 smaller.
PREFER = {"min_cos": +1, "band_above": -1, "band_below": -1, "sag": -1, "curl": -1}
FREE_PREFER = {"free_curl": -1}
PREFER_TOL = 1e-3
RATIO_TOL = 0.03  # no penalty while |mean area ratio - 1| <= this (--ratio-tol)
RATIO_WEIGHT = 2.0


OVERRIDES: list[str] = []  # --set: config overrides for every object (simulation and model)


def compose_cfg(*overrides: str):
    """The config with ``--set``'s overrides (:data:`OVERRIDES`), then ``overrides``."""
    return compose((*OVERRIDES, *overrides))


# the contact keys the simulation does not read (the flex models' own node, the config's name)
MODEL_ONLY = ("flex", "deprecated_name")


def sim_contact(cfg) -> dict:
    """``cfg.contact`` as the simulation sees it, for the press caches' keys: the models' own
    keys (:data:`MODEL_ONLY`) left out, so that they do not re-run the presses."""
    return {k: v for k, v in to_container(cfg.contact).items() if k not in MODEL_ONLY}


def sim_version() -> str:
    """Hash of the simulation's source files (the cached masks depend on them)."""
    import cpp_rl.sim

    folder = Path(cpp_rl.sim.__file__).parent
    return digest(*[p.read_bytes() for p in sorted(folder.glob("*.py"))])


def candidate_poses(name: str, seed: int, n: int) -> np.ndarray:
    """The object's pose sequence (n, 3): uv in [-0.7, 0.7]^2, heading in [-pi, pi)."""
    rng = np.random.default_rng([seed, zlib.crc32(name.encode())])
    x = rng.uniform(size=(n, 3))
    return np.c_[-0.7 + 1.4 * x[:, :2], -np.pi + 2 * np.pi * x[:, 2]]


def save_npz(file: Path, **arrays) -> None:
    """Write ``file`` whole or not at all (a temporary file, then an atomic rename)."""
    file.parent.mkdir(parents=True, exist_ok=True)
    tmp = file.with_suffix(".tmp.npz")
    np.savez_compressed(tmp, **arrays)
    os.replace(tmp, file)


PERTURB = np.array([0.01, 0.0, np.deg2rad(1.0)])  # about 1 mm and 1 degree on the bowls


def perturbation_iou(name: str, d: dict, count: int, cache: Path, bar: tqdm) -> list[float]:
    """The simulation's own repeatability: area-weighted IoU between the MuJoCo patch of each
    of the first ``count`` kept poses and that of the pose moved by :data:`PERTURB` (cached
    like the masks). No model can beat it by much: it bounds the calibration IoU."""
    cfg = compose_cfg(f"object={name}")
    key = digest("perturb", PERTURB.tolist(), to_container(cfg.object), to_container(cfg.uv),
                 to_container(cfg.sponge), sim_contact(cfg), cfg.seed, sim_version())
    file = cache / f"perturb-{name}-{key}.npz"
    poses = d["poses"][:count] + PERTURB
    if file.is_file() and len(np.load(file)["masks"]) == len(poses):
        masks = np.load(file)["masks"]
    else:
        from cpp_rl.sim.build import make_environment, still_press

        env = make_environment(cfg, d["geometry"], start=poses[0])
        masks = []
        for pose in poses:
            masks.append(still_press(env, pose)[0])
            bar.update(1)
        masks = np.stack(masks)
        save_npz(file, masks=masks, poses=poses)
    area = d["geometry"].raster.area
    return [float((area * (a & b)).sum() / max((area * (a | b)).sum(), 1e-12))
            for a, b in zip(d["masks"][:count], masks)]


def collect(name: str, quota: int, seed: int, cache: Path, bar: tqdm) -> dict:
    """MuJoCo still-press masks of ``quota`` sane poses of one object (cached).

    Returns dict with ``geometry``, ``poses`` (n, 3), ``masks`` (n, R, R) bool (kept only),
    ``dropped`` (list of (pose, failure)), ``sim_s`` (seconds simulated this run).
    """
    cfg = compose_cfg(f"object={name}")
    geometry = build_geometry(cfg.object, cfg.uv, cfg.data_dir, cfg.cache_dir, cfg.use_cache)
    key = digest(seed, to_container(cfg.object), to_container(cfg.uv), to_container(cfg.sponge),
                 sim_contact(cfg), cfg.seed, sim_version())
    file = cache / f"masks-{name}-{key}.npz"
    cand = candidate_poses(name, seed, MAX_ATTEMPTS * quota)
    R = geometry.raster.resolution
    done: dict[int, tuple[str, np.ndarray]] = {}
    if file.is_file():
        z = np.load(file)
        for i, f, m in zip(z["index"], z["failure"], z["masks"]):
            done[int(i)] = (str(f), m)
    env, sim_s, kept, i = None, 0.0, [], 0
    while len(kept) < quota and i < len(cand):
        if i not in done:
            if env is None:
                from cpp_rl.sim.build import make_environment, still_press

                env = make_environment(cfg, geometry, start=cand[i])
            t = time.perf_counter()
            touched, failure = still_press(env, cand[i])
            sim_s += time.perf_counter() - t
            done[i] = (failure, touched)
            bar.update(1)
        if not done[i][0]:
            kept.append(i)
        i += 1
    if sim_s:
        idx = sorted(done)
        save_npz(file, index=np.array(idx), failure=np.array([done[j][0] for j in idx]),
                 masks=np.stack([done[j][1] for j in idx]).reshape(-1, R, R), poses=cand[idx])
    dropped = [(cand[j].tolist(), done[j][0]) for j in range(i) if done[j][0]]
    return dict(geometry=geometry, poses=cand[kept], masks=np.stack([done[j][1] for j in kept]),
                dropped=dropped, sim_s=sim_s)


# --------------------------------------------------------------------------- scoring


def scores(pred: torch.Tensor, ref: torch.Tensor, area: torch.Tensor) -> dict[str, torch.Tensor]:
    """Area-weighted IoU and area ratio per pose. pred, ref (P, M) bool; area (P, M) m^2."""
    inter = (area * (pred & ref)).sum(1)
    union = (area * (pred | ref)).sum(1)
    a_ref = (area * ref).sum(1)
    px = (pred & ref).sum(1) / (pred | ref).sum(1).clamp_min(1)
    return {"iou": inter / union.clamp_min(1e-12), "iou_pixels": px.double(),
            "ratio": (area * pred).sum(1) / a_ref.clamp_min(1e-12)}


def objective(iou: torch.Tensor, ratio: torch.Tensor, ratio_tol: float = RATIO_TOL) -> float:
    """The mean IoU, less RATIO_WEIGHT times how far the mean area ratio leaves 1 +- ratio_tol."""
    dev = abs(float(ratio.mean()) - 1.0)
    return float(iou.mean()) - RATIO_WEIGHT * max(0.0, dev - ratio_tol)


def iou_of(mask: np.ndarray, ref: np.ndarray, area: np.ndarray) -> float:
    """Area-weighted IoU of two (R, R) masks."""
    return float((area * (mask & ref)).sum() / max((area * (mask | ref)).sum(), 1e-12))


def gather(runs: list[dict]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The objects' runs as one: IoU and area ratio (S, M, poses), each pose's object, and
    the fit half (the even poses of each object; the odd ones are held out)."""
    iou = np.concatenate([r["iou"] for r in runs], axis=2)
    ratio = np.concatenate([r["ratio"] for r in runs], axis=2)
    obj = np.concatenate([[r["name"]] * r["iou"].shape[2] for r in runs])
    fit = np.concatenate([np.arange(r["iou"].shape[2]) % 2 == 0 for r in runs])
    return iou, ratio, obj, fit


def choose(iou: np.ndarray, ratio: np.ndarray, fit: np.ndarray, stiffness: list[float],
           margins: list[float], ratio_tol: float) -> tuple[dict, tuple[int, int]]:
    """The grid's figures per (stiffness, margin) of ``iou`` and ``ratio`` (S, M, poses) and
    the point the calibration's objective picks on the ``fit`` poses (the rest held out)."""
    grid, best, best_score = {}, (0, 0), -np.inf
    for i, k in enumerate(stiffness):
        for j, m in enumerate(margins):
            score = objective(iou[i, j, fit], ratio[i, j, fit], ratio_tol)
            grid[f"{k:g}/{m:g}"] = dict(fit_mean_iou=float(iou[i, j, fit].mean()),
                                        held_out_mean_iou=float(iou[i, j, ~fit].mean()),
                                        area_ratio_mean=float(ratio[i, j].mean()))
            if score > best_score:
                best, best_score = (i, j), score
    return grid, best


def print_grid(grid: dict) -> None:
    """One line per grid point: fit and held-out mean IoU, mean area ratio."""
    for key, g in grid.items():
        print(f"  {key:>12}: fit {g['fit_mean_iou']:.3f}  held out {g['held_out_mean_iou']:.3f}"
              f"  area ratio {g['area_ratio_mean']:.3f}")


def fit(q: torch.Tensor, valid: torch.Tensor, down_x: torch.Tensor, ref: torch.Tensor,
        area: torch.Tensor, size, start: FootprintParams, restarts: int = 3, rounds: int = 6,
        seed: int = 0, retreat: torch.Tensor | float = 0.0, grids: dict | None = None,
        prefer: dict | None = None,
        ratio_tol: float = RATIO_TOL) -> tuple[FootprintParams, float]:
    """Coordinate descent of the objective over ``grids`` (default :data:`GRIDS`; fit poses
    only) from ``start`` and ``restarts`` random grid points, the best kept; then the
    ``prefer`` step (default :data:`PREFER`); ``ratio_tol``: of :func:`objective`."""
    grids = FIT_GRIDS if grids is None else grids
    prefer = PREFER if prefer is None else prefer
    def evaluate(params: FootprintParams) -> float:
        pred = footprint_mask(q, valid, half_extent(size, params), params, down_x, retreat)
        s = scores(pred, ref, area)
        return objective(s["iou"], s["ratio"], ratio_tol)

    def replaced(params: FootprintParams, **kw) -> FootprintParams | None:
        try:
            return dataclasses.replace(params, **{k: float(v) for k, v in kw.items()})
        except Exception:  # an invalid combination (e.g. an empty band)
            return None

    def descend(params: FootprintParams) -> tuple[FootprintParams, float]:
        best, best_val = params, evaluate(params)
        for _ in range(rounds):
            improved = False
            for name, grid in grids.items():
                for value in grid:
                    cand = replaced(best, **{name: value})
                    if cand is not None and (val := evaluate(cand)) > best_val + 1e-6:
                        best, best_val, improved = cand, val, True
            if not improved:
                break
        return best, best_val

    rng = np.random.default_rng(seed)
    starts = [start] + [s for s in (replaced(start, **{n: rng.choice(g) for n, g in grids.items()})
                                    for _ in range(restarts)) if s is not None]
    best, best_val = max((descend(s) for s in starts), key=lambda r: r[1])
    for name, sign in prefer.items():
        for value in sorted(grids[name], key=lambda v: -sign * v):
            cand = replaced(best, **{name: value})
            if cand is not None and (val := evaluate(cand)) >= best_val - PREFER_TOL:
                best, best_val = cand, val
                break
    return best, best_val


def features(data: list[dict], size, start: FootprintParams, normal_radius: float) -> dict:
    """Every pose's pixels in its tool frame (``q``, ``valid``, ``down_x``), the press limit's
    back-off (it depends on press_depth and max_compression only, not on the fitted
    parameters), the MuJoCo masks ``ref``, pixel areas, object index and rank within the
    object, for the poses of ``data`` (:func:`collect` results)."""
    backend = FootprintContact([d["geometry"].raster for d in data],
                               [d["geometry"].uvmap for d in data], size, start,
                               normal_radius=normal_radius)
    obj = torch.cat([torch.full((len(d["poses"]),), i, dtype=torch.long)
                     for i, d in enumerate(data)])
    poses = torch.as_tensor(np.concatenate([d["poses"] for d in data]), dtype=torch.float32)
    M = backend.resolution ** 2
    q, valid, down_x = backend.tool_coordinates(obj, poses, dtype=torch.float32)
    q, valid, down_x = q.view(len(obj), M, 4), valid.view(len(obj), M), down_x.view(-1, 1)
    areas = torch.stack([torch.as_tensor(d["geometry"].raster.area, dtype=torch.float32).ravel()
                         for d in data])[obj]
    return {"q": q, "valid": valid, "down_x": down_x,
            "retreat": press_retreat(q, valid, size, start).view(-1, 1),
            "ref": torch.as_tensor(np.concatenate([d["masks"] for d in data])).view(len(obj), M),
            "areas": areas, "obj": obj, "poses": poses,
            "rank": torch.cat([torch.arange(len(d["poses"])) for d in data])}


def score_params(f: dict, size, params: FootprintParams) -> dict[str, np.ndarray]:
    pred = footprint_mask(f["q"], f["valid"], half_extent(size, params), params, f["down_x"],
                          f["retreat"])
    return {k: v.numpy().astype(np.float64) for k, v in scores(pred, f["ref"], f["areas"]).items()}


HEIGHT_BINS_MM = (-1000, -10, -5, -2, 0, 2, 5, 10, 25, 1000)


def misses_by_height(f: dict, size, params: FootprintParams, sel: torch.Tensor) -> list[dict]:
    """Where the model and MuJoCo disagree, on the poses ``sel``: the missed (MuJoCo touched,
    model not) and extra (model touched, MuJoCo not) area per pose (cm²) of the pixels inside
    the model's rectangle, by their height above the model's pressed bottom (mm; negative:
    below it), in :data:`HEIGHT_BINS_MM`."""
    q, retreat = f["q"][sel], f["retreat"][sel]
    ref, area, valid = f["ref"][sel], f["areas"][sel], f["valid"][sel]
    pred = footprint_mask(q, valid, half_extent(size, params), params, f["down_x"][sel], retreat)
    x = q[..., 0] - params.sag * f["down_x"][sel]
    hx, hy = half_extent(size, params)
    rect = (x.abs() <= hx) & (q[..., 1].abs() <= hy) & valid
    height = 1e3 * (params.press_depth - retreat - q[..., 2]
                    - params.curl_at(retreat) * x * x)
    n, out = max(int(sel.sum()), 1), []
    for lo, hi in zip(HEIGHT_BINS_MM[:-1], HEIGHT_BINS_MM[1:]):
        b = rect & (height >= lo) & (height < hi)
        out.append({"height_mm": [lo, hi],
                    "missed_cm2": float((area * (ref & ~pred & b)).sum()) * 1e4 / n,
                    "extra_cm2": float((area * (pred & ~ref & b)).sum()) * 1e4 / n,
                    "both_cm2": float((area * (pred & ref & b)).sum()) * 1e4 / n})
    return out


def summary(s: dict[str, np.ndarray], sel: np.ndarray) -> dict:
    iou, ratio = s["iou"][sel], s["ratio"][sel]
    return {"n_poses": int(len(iou)), "mean_iou": float(iou.mean()),
            "median_iou": float(np.median(iou)), "area_ratio_mean": float(ratio.mean()),
            "area_ratio_std": float(ratio.std()),
            "mean_iou_pixels": float(s["iou_pixels"][sel].mean())}


def speed(params: FootprintParams, sizes=(1, 16, 64, 256), seconds: float = 1.0) -> dict:
    """Poses per second of ``touched`` on the procedural bowl, R = 128, one thread."""
    cfg = compose_cfg("object=bowl_procedural")
    g = build_geometry(cfg.object, cfg.uv, cfg.data_dir, cfg.cache_dir, cfg.use_cache)
    backend = FootprintContact([g.raster], [g.uvmap], tuple(cfg.sponge.size), params, threads=1,
                               normal_radius=cfg.contact.normal_radius)
    rng = np.random.default_rng(0)
    out = {}
    for n in sizes:
        k = torch.zeros(n, dtype=torch.long)
        p = torch.as_tensor(np.c_[rng.uniform(-0.7, 0.7, (n, 2)), rng.uniform(-np.pi, np.pi, n)],
                            dtype=torch.float32)
        backend.touched(k, p)
        calls, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < seconds:
            backend.touched(k, p)
            calls += 1
        out[str(n)] = calls * n / (time.perf_counter() - t0)
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--max-compression", type=float, default=None,
                   help="the press limit the footprint models (m; default: the simulation's "
                        "contact.max_compression; 0: off)")
    p.add_argument("--poses", type=int, default=200, help="kept poses over all objects")
    p.add_argument("--objects", nargs="*", default=SPONGE_OBJECTS)
    p.add_argument("--json", default=None)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--cache", default="/tmp/cpp_rl_footprint",
                   help="folder of the cached MuJoCo masks (shared with the scripts that "
                        "score the same presses)")
    p.add_argument("--check-objects", nargs="*", default=["plate"],
                   help="flat objects: their even poses fit the free-end curl only, the odd "
                        "ones check it")
    p.add_argument("--check-poses", type=int, default=20, help="poses per check object")
    p.add_argument("--perturb-poses", type=int, default=4,
                   help="poses per object pressed again ~1 mm / 1 degree away (the "
                        "simulation's own repeatability; 0: skip)")
    p.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE",
                   help="config overrides for every press (e.g. sponge.pinned_length=1.0)")
    p.add_argument("--ratio-tol", type=float, default=RATIO_TOL,
                   help="the fit's objective penalises a mean area ratio (footprint / MuJoCo) "
                        "outside 1 +- this (default %(default)s; the calibration's bound is 0.1)")
    args = p.parse_args(argv)
    if not 0.0 <= args.ratio_tol < 1.0:
        p.error(f"--ratio-tol must be in [0, 1), got {args.ratio_tol}")
    OVERRIDES[:] = args.set
    logging.basicConfig(level=logging.ERROR)
    t_start = time.perf_counter()
    cache = Path(args.cache)
    K = len(args.objects)
    quotas = [args.poses // K + (i < args.poses % K) for i in range(K)]

    # 1. MuJoCo masks
    data = []
    with tqdm(total=sum(quotas), desc="mujoco presses", unit="press", file=sys.stderr) as bar:
        for name, quota in zip(args.objects, quotas):
            data.append(collect(name, quota, args.seed, cache, bar))
        bar.total += args.check_poses * len(args.check_objects)
        checks = [collect(name, args.check_poses, args.seed, cache, bar)
                  for name in args.check_objects]
        bar.total += args.perturb_poses * len(args.objects)
        perturbed = [v for name, d in zip(args.objects, data)
                     for v in perturbation_iou(name, d, args.perturb_poses, cache, bar)]
    sim_s = sum(d["sim_s"] for d in data + checks)
    dropped = {n: d["dropped"] for n, d in zip(args.objects, data) if d["dropped"]}
    n_dropped = sum(len(v) for v in dropped.values())
    print(f"{sum(len(d['poses']) for d in data)} presses kept, {n_dropped} dropped "
          f"(task.failure: {sorted({f for v in dropped.values() for _, f in v}) or 'none'}); "
          f"{sim_s:.0f} s simulated this run (cache: {cache})")

    # 2. features of every pose's pixels, fit / held-out split
    cfg = compose_cfg()
    size = tuple(cfg.sponge.size)
    force = cfg.contact.press == "force"
    limit = cfg.contact.max_compression if args.max_compression is None else args.max_compression
    start = FootprintParams(margin_x=0.0, margin_y=0.0, band_above=0.03, band_below=0.002,
                            min_cos=0.0, press_depth=float(cfg.contact.press_depth), sag=0.0,
                            curl=0.0, max_compression=float(limit), free_curl=0.0)
    # 3. fit. Position press: stage 1 on the bowls, stage 2 (the free-end curl, which acts where
    # the press does not back off) on the check objects' even poses. Force press: it never backs
    # off, so there is one stage, on the even poses of the bowls and the check objects together,
    # the bottom's depth (where the force balance leaves it) fitted with the rest.
    t_fit = time.perf_counter()
    if force:
        start = dataclasses.replace(start, press_depth=0.0, max_compression=0.0)
    f = features(data, size, start, cfg.contact.normal_radius)
    fc = features(checks, size, start, cfg.contact.normal_radius) if checks else None
    check_fit = fc["rank"] % 2 == 0 if fc is not None else None
    if force:
        fa = features(data + checks, size, start, cfg.contact.normal_radius)
        a = fa["rank"] % 2 == 0
        params, _ = fit(fa["q"][a], fa["valid"][a], fa["down_x"][a], fa["ref"][a],
                        fa["areas"][a], size, start, retreat=fa["retreat"][a],
                        grids={**FIT_GRIDS, "press_depth": DEPTH_GRID}, ratio_tol=args.ratio_tol)
    else:
        e = f["rank"] % 2 == 0
        params, _ = fit(f["q"][e], f["valid"][e], f["down_x"][e], f["ref"][e], f["areas"][e],
                        size, start, retreat=f["retreat"][e], ratio_tol=args.ratio_tol)
        if fc is not None:
            c = check_fit
            params, _ = fit(fc["q"][c], fc["valid"][c], fc["down_x"][c], fc["ref"][c],
                            fc["areas"][c], size, params, retreat=fc["retreat"][c],
                            grids=FREE_GRIDS, prefer=FREE_PREFER, ratio_tol=args.ratio_tol)
    q, valid, down_x, retreat = f["q"], f["valid"], f["down_x"], f["retreat"]
    ref, areas, obj, rank = f["ref"], f["areas"], f["obj"], f["rank"]
    fit_sel, held_sel = rank % 2 == 0, rank % 2 == 1
    fit_s = time.perf_counter() - t_fit
    s = score_params(f, size, params)
    ablation = {}  # held-out mean IoU with one term switched off (others as fitted)
    for term in ("sag", "curl", "free_curl"):
        off = dataclasses.replace(params, **{term: 0.0})
        iou = scores(footprint_mask(q, valid, half_extent(size, off), off, down_x, retreat),
                     ref, areas)["iou"]
        ablation[f"no_{term}"] = float(iou[held_sel].mean())
    shipped = (FORCE_PRESS_PARAMS if force else
               dataclasses.replace(FootprintParams(), press_depth=start.press_depth,
                                   max_compression=start.max_compression))
    s_def = score_params(features(data, size, shipped, cfg.contact.normal_radius), size, shipped)
    fit_np, held_np, obj_np = fit_sel.numpy(), held_sel.numpy(), obj.numpy()
    result = {
        **summary(s, np.ones(len(obj_np), bool)),
        "fit": summary(s, fit_np),
        "held_out": summary(s, held_np),
        "per_object": {name: {"n_poses": int((obj_np == i).sum()),
                              "mean_iou": float(s["iou"][obj_np == i].mean()),
                              "held_out_mean_iou": float(s["iou"][(obj_np == i) & held_np].mean())
                              if ((obj_np == i) & held_np).any() else None,
                              "area_ratio_mean": float(s["ratio"][obj_np == i].mean()),
                              "dropped": len(dropped.get(name, []))}
                       for i, name in enumerate(args.objects)},
        "params": params.as_dict(),
        "press": cfg.contact.press,
        "default_params": shipped.as_dict(),
        "default_params_mean_iou": float(s_def["iou"].mean()),
        "held_out_mean_iou_ablation": ablation,
        "default_params_area_ratio_mean": float(s_def["ratio"].mean()),
        "n_dropped": n_dropped,
        "dropped": {n: [[round(x, 4) for x in pose] + [f] for pose, f in v]
                    for n, v in dropped.items()},
        "iou_weighting": "raster.area",
        "seed": args.seed,
        "ratio_tol": args.ratio_tol,
        "overrides": args.set,
        "sim_version": sim_version(),
        "objects": args.objects,
    }
    result["check"] = {}
    if fc is not None:
        sc = score_params(fc, size, params)
        c_obj, c_fit = fc["obj"].numpy(), check_fit.numpy()
        for i, (name, d) in enumerate(zip(args.check_objects, checks)):
            mine = c_obj == i
            result["check"][name] = {**summary(sc, mine), "dropped": len(d["dropped"]),
                                     "fit_half": summary(sc, mine & c_fit),
                                     "held_out": summary(sc, mine & ~c_fit)}
    result["held_out_misses_by_height"] = misses_by_height(f, size, params, held_sel)
    result["mujoco_perturbation_iou"] = float(np.mean(perturbed)) if perturbed else None
    result["mujoco_perturbation_poses"] = len(perturbed)
    result["contact_steps_per_s"] = speed(params)
    result["sim_seconds"] = sim_s
    result["fit_seconds"] = fit_s
    result["seconds"] = time.perf_counter() - t_start

    # 4. report
    print("\nfitted FootprintParams: " + ", ".join(f"{k}={v:g}" for k, v in
                                                   result["params"].items()))
    print("\n| object | poses | dropped | mean IoU | held-out IoU | area ratio |")
    print("|---|---|---|---|---|---|")
    for name, r in result["per_object"].items():
        held = "-" if r["held_out_mean_iou"] is None else f"{r['held_out_mean_iou']:.3f}"
        print(f"| {name} | {r['n_poses']} | {r['dropped']} | {r['mean_iou']:.3f} | {held} | "
              f"{r['area_ratio_mean']:.3f} |")
    print("\n| split | poses | mean IoU | median IoU | area ratio mean | area ratio std |")
    print("|---|---|---|---|---|---|")
    for label, r in (("fit", result["fit"]), ("held-out", result["held_out"]), ("all", result)):
        print(f"| {label} | {r['n_poses']} | {r['mean_iou']:.3f} | {r['median_iou']:.3f} | "
              f"{r['area_ratio_mean']:.3f} | {r['area_ratio_std']:.3f} |")
    for name, r in result["check"].items():
        for label, part in (("fit half: " + ("fitted with the bowls" if force else
                                             "free-end curl only"), r["fit_half"]),
                            ("held-out", r["held_out"])):
            print(f"| {name}, {label} | {part['n_poses']} | {part['mean_iou']:.3f} | "
                  f"{part['median_iou']:.3f} | {part['area_ratio_mean']:.3f} | "
                  f"{part['area_ratio_std']:.3f} |")
    print("held-out mean IoU with a term switched off: "
          + ", ".join(f"{k} {v:.3f}" for k, v in ablation.items()))
    print(f"current defaults ({'FORCE_PRESS_PARAMS' if force else 'FootprintParams()'}): mean IoU {result['default_params_mean_iou']:.3f}, "
          f"area ratio {result['default_params_area_ratio_mean']:.3f}")
    print("contact_steps_per_s (poses/s, bowl_procedural, R=128, 1 thread): "
          + ", ".join(f"N={n}: {v:.0f}" for n, v in result["contact_steps_per_s"].items()))
    print("\nheld-out disagreement inside the rectangle by height above the model's bottom "
          "(cm² a pose):\n| height mm | missed (MuJoCo only) | extra (model only) | both |\n"
          "|---|---|---|---|")
    for r in result["held_out_misses_by_height"]:
        lo, hi = r["height_mm"]
        label = f"< {hi}" if lo <= -1000 else f">= {lo}" if hi >= 1000 else f"{lo} .. {hi}"
        print(f"| {label} | {r['missed_cm2']:.2f} | {r['extra_cm2']:.2f} | {r['both_cm2']:.2f} |")
    if perturbed:
        print(f"MuJoCo against itself, {len(perturbed)} poses moved ~1 mm / 1 degree: mean IoU "
              f"{result['mujoco_perturbation_iou']:.3f} (the ceiling of any model's IoU)")
    ok_iou = result["held_out"]["mean_iou"] >= 0.8
    ok_ratio = abs(result["area_ratio_mean"] - 1) <= 0.1
    print(f"targets: held-out mean IoU >= 0.8: {'met' if ok_iou else 'MISSED'}; "
          f"area ratio within 10 %: {'met' if ok_ratio else 'MISSED'}")
    print(f"time: {result['seconds']:.0f} s (simulation {sim_s:.0f} s, fit {fit_s:.1f} s)")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        with open(args.json, "w") as fh:
            json.dump(result, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
