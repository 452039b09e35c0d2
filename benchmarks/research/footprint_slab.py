"""What bounds the footprint IoU: the MuJoCo patch is the contacts' outline within a slab.

    python -m benchmarks.research.footprint_slab [--poses 1000] [--cache DIR] [--workers 2]
        [--seed 0] [--json FILE] [--plot PNG] [--set KEY=VALUE ...]
        [--against KEY=VALUE ... [--against-poses 20]] [--jitter MM DEG]

The simulation marks touched (``WipingTask.touched_pixels``) the pixels inside the outline of
the contact points, in the tool's xy, whose depth along the tool z lies within
``contact.contact_band`` of the contacts' depth range. This script records the contact points
of the same still presses as the calibration (``calibrate_footprint.py``: per object the same
pose sequence, split into fit (even) and held-out (odd) poses) and scores, against the task's
masks, rules that know more or less of them. Every rule marks the pixels inside the footprint
model's rectangle (its calibrated margins) whose depth ``z`` (tool frame of the pose, origin at
S(u, v), z into the surface) satisfies ``top - band < z < deepest + band`` (``band`` =
``contact.contact_band``), with ``z_b`` the task's pressed bottom (from the handle's pose) and
``top = z_b - 3 cm`` unless stated:

- ``oracle_deepest_and_highest``: the deepest and the highest contact point known;
- ``oracle_deepest``: the deepest contact point known; also with it moved by up to 3 mm
  (``oracle_deepest_shifted``: how precisely a model must predict it);
- ``constant``: ``deepest = z_b + c``, ``c`` the median on the fit poses;
- ``constant_model_bottom``: the same with the footprint model's own pressed bottom
  (``press_depth - retreat``, no hull lift) for ``z_b``;
- ``learned_deepest``: ``deepest - z_b`` predicted by a small MLP (one hidden layer) from the
  surface under the sponge: the deepest and the highest hull-surface point (within 3 cm of
  ``z_b``) in each cell of a 7 x 3 grid over the rectangle, the press limit's back-off and
  gravity along the tool x; trained on the fit poses, scored on the held-out ones (and
  trained on 1/2, 1/4, ... 1/16 of the fit poses: ``learned_deepest_by_fit_size``);
- ``learned_deepest_cnn``: the same predicted by a small CNN (three 3 x 3 convolution layers)
  from images of the surface under the sponge (24 x 16 cells over the rectangle + 8 mm: the
  deepest and the highest hull point of each cell, and whether it has one), the back-off and
  gravity;
- ``shipped``: the shipped footprint model (:class:`FootprintParams` defaults), for reference.

The area-weighted IoU is averaged per pose, as in the calibration. ``--set`` presses with config
overrides (another sponge, say); ``--against`` presses the first poses of each object again with
more overrides and reports how much the patches (mask IoU) and the deepest contact move
(``contact.settle_time=0.6``: are the presses settled?); ``--jitter MM DEG`` presses them again
moved by MM millimetres (3D, a random tangent direction) and turned by DEG degrees, and reports
the same: how far the simulation agrees with itself under a pose change no rule can resolve
(the noise floor of any model of it). Presses are cached in
``--cache`` (masks, contact points, handle poses, per object, keyed like the calibration's).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import zlib
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import torch  # noqa: E402
from tqdm import tqdm  # noqa: E402

from benchmarks.calibration import calibrate_footprint as cf  # noqa: E402
from benchmarks.common import report_json  # noqa: E402
from cpp_rl.config import to_container  # noqa: E402
from cpp_rl.contact.footprint import FootprintParams, footprint_mask, half_extent  # noqa: E402
from cpp_rl.geometry.frames import tool_frames  # noqa: E402
from cpp_rl.geometry.objects import build_geometry  # noqa: E402
from cpp_rl.io import digest  # noqa: E402

MAX_CONTACTS = 400  # contact points kept per press (a press has about 100-150)
TOP = 0.03  # the slab's fixed upper edge: this far above the pressed bottom (m)
GRID = (7, 3)  # cells of the learned predictor's surface profile over the rectangle
HEIGHTFIELD = (24, 16)  # cells of the CNN's images of the surface under the sponge
SHIFTS_MM = (-3.0, -2.0, -1.0, -0.5, 0.0, 0.5, 1.0, 2.0, 3.0)  # the deepest contact moved


def cache_file(cfg, name: str, seed: int, cache: str, jitter: tuple[float, float] = ()) -> Path:
    """Where the presses of ``name`` are cached (keyed on the configs, the sim sources and the
    pose jitter)."""
    key = digest("contacts", seed, to_container(cfg.object), to_container(cfg.uv),
                 to_container(cfg.sponge), cf.sim_contact(cfg), cfg.seed, cf.sim_version(),
                 *(["jitter", *map(float, jitter)] if jitter else []))
    return Path(cache) / f"contacts-{name}-{key}.npz"


def jittered(poses: np.ndarray, uvmap, name: str, seed: int, mm: float, deg: float
             ) -> np.ndarray:
    """``poses`` (n, 3) each moved ``mm`` millimetres on the surface (a random UV direction,
    scaled by the map's Jacobian at the pose) and turned by ``deg`` degrees (a random sign)."""
    rng = np.random.default_rng([seed, zlib.crc32(name.encode()), 1])
    phi = rng.uniform(-np.pi, np.pi, len(poses))
    e = np.c_[np.cos(phi), np.sin(phi)]
    face, _, _ = uvmap.locate(poses[:, :2])
    speed = np.linalg.norm(np.einsum("nij,nj->ni", uvmap.face_jacobians[face], e), axis=1)
    out = poses.copy()
    out[:, :2] += e * (1e-3 * mm / np.maximum(speed, 1e-9))[:, None]
    out[:, 2] += np.deg2rad(deg) * rng.choice([-1.0, 1.0], len(poses))
    return out


def press_contacts(name: str, quota: int, seed: int, cache: str,
                   overrides: tuple[str, ...] = (), jitter: tuple[float, float] = ()) -> dict:
    """The first ``quota`` kept still presses of the calibration's pose sequence of ``name``
    with their masks, contact points (world, NaN-padded), handle positions, the task's hull
    lift per pixel and the dropped count, with the config ``overrides`` on every press and the
    poses moved by ``jitter`` = (mm, degrees) (:func:`jittered`; ``index``: each kept press's
    place in the sequence). Cached in ``cache``; a larger ``quota`` extends the cached presses
    (the sequence's first poses do not depend on its length)."""
    cf.OVERRIDES[:] = overrides  # this may run in a worker process
    cfg = cf.compose_cfg(f"object={name}")
    file = cache_file(cfg, name, seed, cache, jitter)
    keys = ("poses", "masks", "contacts", "handle", "index")
    out, consumed, dropped, lift = {k: [] for k in keys}, 0, 0, None
    if file.is_file() and "index" in np.load(file).files:  # (older caches lack the index)
        z = np.load(file)
        out = {k: list(z[k]) for k in keys}
        consumed, dropped, lift = int(z["consumed"]), int(z["dropped"]), z["hull_lift"]
    if len(out["poses"]) < quota:
        from cpp_rl.sim.build import make_environment, still_press

        geometry = build_geometry(cfg.object, cfg.uv, cfg.data_dir, cfg.cache_dir,
                                  cfg.use_cache)
        cand = cf.candidate_poses(name, seed, cf.MAX_ATTEMPTS * quota)
        if jitter:
            cand = jittered(cand, geometry.uvmap, name, seed, *jitter)
        env = make_environment(cfg, geometry, start=cand[consumed])
        lift = env.task.hull_lift
        while len(out["poses"]) < quota and consumed < len(cand):
            pose, consumed = cand[consumed], consumed + 1
            mask, failure = still_press(env, pose)
            if failure:
                dropped += 1
                continue
            out["index"].append(consumed - 1)
            pts = env.task.sponge_contacts(env.physics)[0][:MAX_CONTACTS]
            padded = np.full((MAX_CONTACTS, 3), np.nan)
            padded[:len(pts)] = pts
            out["poses"].append(pose)
            out["masks"].append(mask)
            out["contacts"].append(padded)
            out["handle"].append(env.task.tool_pose(env.physics)[:3])
        cf.save_npz(file, **{k: np.stack(v) for k, v in out.items()}, hull_lift=lift,
                    consumed=np.array(consumed), dropped=np.array(dropped))
    result = {k: np.stack(v[:quota]) for k, v in out.items()}
    result.update(hull_lift=lift, dropped=np.array(dropped))
    return result


def contact_depths(d: dict, uvmap, cfg) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per press of ``d`` (:func:`press_contacts`): the depth of the deepest and of the highest
    contact point and of the task's pressed bottom (the handle + the sponge's height), along
    the tool z of the pose's frame (origin S(u, v), z into the surface). (P,) each, metres."""
    rot = tool_frames(uvmap, d["poses"][:, :2], d["poses"][:, 2], cfg.contact.normal_radius)
    S = uvmap.point(d["poses"][:, :2])
    depth = np.einsum("pki,pi->pk", d["contacts"] - S[:, None], rot[:, :, 2])
    bottom = np.einsum("pi,pi->p", d["handle"] - S, rot[:, :, 2]) + cfg.sponge.size[2]
    return np.nanmax(depth, 1), np.nanmin(depth, 1), bottom


def slab_mask(q: torch.Tensor, valid: torch.Tensor, half: tuple[float, float],
              top: torch.Tensor, deepest: torch.Tensor, band: float) -> torch.Tensor:
    """(P, M) bool: pixels inside the rectangle ``half`` whose depth z lies in
    ``(top - band, deepest + band)``; q (P, M, >= 3) tool-frame coordinates, top and deepest
    (P,) metres."""
    x, y, z = q[..., 0], q[..., 1], q[..., 2]
    return (valid & (x.abs() <= half[0]) & (y.abs() <= half[1])
            & (z > top[:, None] - band) & (z < deepest[:, None] + band))


def profile(q: torch.Tensor, valid: torch.Tensor, lift: torch.Tensor, zb: torch.Tensor,
            size) -> torch.Tensor:
    """(P, 2 * cells) the deepest and the highest hull-surface point (relative to the pressed
    bottom ``zb``, within 3 cm of it; +-3 cm where a cell has none) in each cell of
    :data:`GRID` over the sponge's nominal rectangle."""
    hx, hy = 0.5 * size[0], 0.5 * size[1]
    x, y = q[..., 0], q[..., 1]
    h = q[..., 2] - lift * q[..., 3] - zb[:, None]  # the hull surface, about
    inside = valid & (x.abs() <= hx) & (y.abs() <= hy) & (h.abs() < TOP)
    cx = ((x + hx) / (2 * hx) * GRID[0]).long().clamp(0, GRID[0] - 1)
    cy = ((y + hy) / (2 * hy) * GRID[1]).long().clamp(0, GRID[1] - 1)
    cell = cx * GRID[1] + cy
    out = []
    for c in range(GRID[0] * GRID[1]):
        m = inside & (cell == c)
        out.append(torch.where(m, h, -TOP).amax(1))
        out.append(torch.where(m, h, TOP).amin(1))
    return torch.stack(out, 1)


def fit_mlp(Xn: torch.Tensor, Yc: torch.Tensor, hidden: int, steps: int,
            desc: str) -> torch.nn.Sequential:
    """One hidden layer (tanh) fitted full-batch to standardised inputs Xn (P, F) and targets
    Yc (P,) in cm (Adam, smooth L1): the network of :func:`learn_deepest` (seed the RNG
    first)."""
    net = torch.nn.Sequential(torch.nn.Linear(Xn.shape[1], hidden), torch.nn.Tanh(),
                              torch.nn.Linear(hidden, 1))
    opt = torch.optim.Adam(net.parameters(), 3e-3, weight_decay=1e-2)
    for _ in tqdm(range(steps), desc=desc, leave=False):
        loss = torch.nn.functional.smooth_l1_loss(net(Xn).squeeze(1), Yc, beta=0.2)
        opt.zero_grad()
        loss.backward()
        opt.step()
    return net


def learn_deepest(X: torch.Tensor, Y: torch.Tensor, fit: torch.Tensor, seed: int,
                  hidden: int = 64, steps: int = 2000) -> torch.Tensor:
    """Predict Y (P,) from X (P, F) with an MLP trained on the rows ``fit``; in cm."""
    torch.manual_seed(seed)
    mu, sd = X[fit].mean(0), X[fit].std(0) + 1e-6
    Xn, Yc = (X - mu) / sd, 100 * Y
    net = fit_mlp(Xn[fit], Yc[fit], hidden, steps, "deepest-contact MLP")
    with torch.no_grad():
        return net(Xn).squeeze(1) / 100


def heightfield(q: torch.Tensor, valid: torch.Tensor, lift: torch.Tensor, zb: torch.Tensor,
                size) -> torch.Tensor:
    """(P, 3, 24, 16) images of the surface under the sponge (cells of about 4.4 x 4.1 mm over
    its rectangle + 8 mm): the deepest and the highest hull-surface point of each cell relative
    to ``zb`` (within 3 cm of it; +-3 cm where a cell has none) and whether it has one, in cm."""
    gx, gy = HEIGHTFIELD
    hx, hy = 0.5 * size[0] + 0.008, 0.5 * size[1] + 0.008
    x, y = q[..., 0], q[..., 1]
    h = q[..., 2] - lift * q[..., 3] - zb[:, None]
    inside = valid & (x.abs() <= hx) & (y.abs() <= hy) & (h.abs() < TOP)
    cx = ((x + hx) / (2 * hx) * gx).long().clamp(0, gx - 1)
    cy = ((y + hy) / (2 * hy) * gy).long().clamp(0, gy - 1)
    cell = torch.where(inside, cx * gy + cy, gx * gy)  # outside: a spare cell, dropped
    n = len(q)
    deep = torch.full((n, gx * gy + 1), -TOP).scatter_reduce_(
        1, cell, torch.where(inside, h, -TOP), "amax")
    high = torch.full((n, gx * gy + 1), TOP).scatter_reduce_(
        1, cell, torch.where(inside, h, TOP), "amin")
    seen = torch.zeros(n, gx * gy + 1).scatter_add_(1, cell, inside.float()).clamp_(max=1.0)
    return 100 * torch.stack([deep, high, TOP * seen], 1)[..., :-1].reshape(n, 3, gx, gy)


def learn_deepest_cnn(img: torch.Tensor, extra: torch.Tensor, Y: torch.Tensor,
                      fit: torch.Tensor, seed: int, epochs: int = 60) -> torch.Tensor:
    """Predict Y (P,) from the heightfield images (P, 3, H, W) and per-pose extras (P, E) with
    a small CNN trained on the rows ``fit``."""
    torch.manual_seed(seed)
    conv = torch.nn.Sequential(
        torch.nn.Conv2d(img.shape[1], 16, 3, padding=1), torch.nn.ReLU(), torch.nn.MaxPool2d(2),
        torch.nn.Conv2d(16, 32, 3, padding=1), torch.nn.ReLU(), torch.nn.MaxPool2d(2),
        torch.nn.Conv2d(32, 32, 3, padding=1), torch.nn.ReLU(),
        torch.nn.AdaptiveAvgPool2d((3, 2)), torch.nn.Flatten())
    head = torch.nn.Sequential(torch.nn.Linear(32 * 6 + extra.shape[1], 64), torch.nn.ReLU(),
                               torch.nn.Linear(64, 1))
    ex = 100 * extra

    def net(rows: torch.Tensor) -> torch.Tensor:
        return head(torch.cat([conv(img[rows]), ex[rows]], 1)).squeeze(1)

    opt = torch.optim.Adam([*conv.parameters(), *head.parameters()], 2e-3, weight_decay=1e-4)
    rows = torch.nonzero(fit).squeeze(1)
    for _ in tqdm(range(epochs), desc="deepest-contact CNN", leave=False):
        for b in rows[torch.randperm(len(rows))].split(128):
            loss = torch.nn.functional.smooth_l1_loss(net(b), 100 * Y[b], beta=0.1)
            opt.zero_grad()
            loss.backward()
            opt.step()
    with torch.no_grad():
        return torch.cat([net(b) for b in torch.arange(len(img)).split(1024)]) / 100


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--poses", type=int, default=1000, help="kept poses over all objects")
    p.add_argument("--objects", nargs="*", default=cf.SPONGE_OBJECTS)
    p.add_argument("--cache", default="/tmp/cpp_rl_footprint")
    p.add_argument("--workers", type=int, default=2, help="processes pressing objects")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", default=None)
    p.add_argument("--plot", default=None, help="PNG of the IoU against the deepest contact's "
                   "error and of the learning curve")
    p.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE",
                   help="config overrides for every press (e.g. sponge.pinned_depth=0.5)")
    p.add_argument("--against", nargs="*", default=[], metavar="KEY=VALUE",
                   help="also press the first --against-poses poses of each object with these "
                        "overrides added, and report how much the patches and the deepest "
                        "contact change (e.g. contact.settle_time=0.6)")
    p.add_argument("--against-poses", type=int, default=20)
    p.add_argument("--jitter", nargs=2, type=float, default=[], metavar=("MM", "DEG"),
                   help="also press the first --against-poses poses of each object moved by MM "
                        "millimetres and turned by DEG degrees, and report the same")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    quota = args.poses // len(args.objects)
    base = tuple(args.set)
    with ProcessPoolExecutor(max(1, args.workers)) as pool:
        jobs = [pool.submit(press_contacts, n, quota, args.seed, args.cache, base)
                for n in args.objects]
        if args.against:
            alt = [pool.submit(press_contacts, n, min(args.against_poses, quota), args.seed,
                               args.cache, base + tuple(args.against)) for n in args.objects]
        if args.jitter:
            jit = [pool.submit(press_contacts, n, min(args.against_poses, quota), args.seed,
                               args.cache, base, tuple(args.jitter)) for n in args.objects]
        presses = [j.result() for j in tqdm(jobs, desc="objects pressed (or cached)")]
        if args.against:
            alt = [j.result() for j in tqdm(alt, desc="objects pressed again (--against)")]
        if args.jitter:
            jit = [j.result() for j in tqdm(jit, desc="objects pressed again (--jitter)")]
    cf.OVERRIDES[:] = base
    cfg = cf.compose_cfg(f"object={args.objects[0]}")
    size, band = tuple(cfg.sponge.size), cfg.contact.contact_band
    params = dataclasses.replace(FootprintParams(), press_depth=cfg.contact.press_depth,
                                 max_compression=cfg.contact.max_compression)
    half = half_extent(size, params)
    data = []
    for name, d in zip(args.objects, presses):
        c = cf.compose_cfg(f"object={name}")
        g = build_geometry(c.object, c.uv, c.data_dir, c.cache_dir, c.use_cache)
        data.append(dict(geometry=g, poses=d["poses"], masks=d["masks"]))
    f = cf.features(data, size, params, cfg.contact.normal_radius)
    q, valid, ref, areas = f["q"], f["valid"], f["ref"], f["areas"]
    n = len(q)
    odd = f["rank"] % 2 == 1
    # The contacts and the handle in each pose's tool frame (origin S, z into the surface).
    deepest, highest, zb, lift = [], [], [], []
    for d, item in zip(presses, data):
        low, high, bottom = contact_depths(d, item["geometry"].uvmap, cfg)
        deepest.append(low)
        highest.append(high)
        zb.append(bottom)
        lift.append(np.repeat(d["hull_lift"].reshape(1, -1), len(d["poses"]), 0))
    deepest, highest, zb = (torch.as_tensor(np.concatenate(v), dtype=torch.float32)
                            for v in (deepest, highest, zb))
    lift = torch.as_tensor(np.concatenate(lift), dtype=torch.float32)

    def iou(pred: torch.Tensor) -> dict:
        s = cf.scores(pred, ref, areas)["iou"]
        return {"fit": float(s[~odd].mean()), "held_out": float(s[odd].mean())}

    top = zb - TOP
    rules = {"oracle_deepest_and_highest": iou(slab_mask(q, valid, half, highest, deepest, band)),
             "oracle_deepest": iou(slab_mask(q, valid, half, top, deepest, band))}
    shifted = [{"shift_mm": mm, "held_out_iou": iou(slab_mask(q, valid, half, top,
                                                             deepest + mm * 1e-3, band))
                ["held_out"]} for mm in SHIFTS_MM]
    offset = float((deepest - zb)[~odd].median())
    rules["constant"] = iou(slab_mask(q, valid, half, top, zb + offset, band))
    zm = params.press_depth - f["retreat"][:, 0]  # the model's own pressed bottom
    off_m = float((deepest - zm)[~odd].median())
    rules["constant_model_bottom"] = iou(slab_mask(q, valid, half, zm - TOP, zm + off_m, band))
    X = torch.cat([profile(q, valid, lift, zb, size), f["retreat"], f["down_x"]], 1)
    pred = zb + learn_deepest(X, deepest - zb, ~odd, args.seed)
    rules["learned_deepest"] = iou(slab_mask(q, valid, half, top, pred, band))
    extra = torch.cat([f["retreat"], f["down_x"]], 1)
    pred_cnn = zb + learn_deepest_cnn(heightfield(q, valid, lift, zb, size), extra,
                                      deepest - zb, ~odd, args.seed)
    rules["learned_deepest_cnn"] = iou(slab_mask(q, valid, half, top, pred_cnn, band))
    err_cnn = (pred_cnn - deepest)[odd].abs()
    # Learning curve: the same held-out poses, fewer fit poses (every 2nd / 4th of them).
    curve = []
    for every in (16, 8, 4, 2, 1):
        sub = ~odd & (f["rank"] % (2 * every) == 0)
        guess = zb + learn_deepest(X, deepest - zb, sub, args.seed)
        curve.append({"fit_poses": int(sub.sum()),
                      "held_out_iou": iou(slab_mask(q, valid, half, top, guess, band))["held_out"],
                      "held_out_abs_error_mm": 1e3 * float((guess - deepest)[odd].abs().mean())})
    rules["shipped"] = iou(footprint_mask(q, valid, half, params, f["down_x"], f["retreat"]))
    err = (pred - deepest)[odd].abs()
    result = {"n_poses": n, "n_fit": int((~odd).sum()),
              "dropped": int(sum(int(d["dropped"]) for d in presses)),
              "deepest_minus_bottom_mm": {"median": 1e3 * float((deepest - zb).median()),
                                          "std": 1e3 * float((deepest - zb).std())},
              "constant_offset_mm": 1e3 * offset,
              "learned_deepest_abs_error_mm": {"mean": 1e3 * float(err.mean()),
                                               "median": 1e3 * float(err.median())},
              "learned_deepest_cnn_abs_error_mm": {"mean": 1e3 * float(err_cnn.mean()),
                                                   "median": 1e3 * float(err_cnn.median())},
              "mean_iou": rules, "oracle_deepest_shifted": shifted,
              "learned_deepest_by_fit_size": curve, "overrides": list(base)}
    if args.against:
        result["against"] = against(presses, alt, data, cfg, args.against)
    if args.jitter:
        result["jitter"] = against(presses, jit, data, cfg,
                                   [f"moved {args.jitter[0]} mm", f"turned {args.jitter[1]} deg"])
    for k, v in rules.items():
        print(f"{k:32s} fit {v['fit']:.3f}  held out {v['held_out']:.3f}", file=sys.stderr)
    report_json(result, args.json)
    if args.plot:
        plot(result, args.plot)
    return 0


def against(presses: list[dict], alt: list[dict], data: list[dict], cfg,
            change: list[str]) -> dict:
    """How much the patches and the deepest contact change when the same poses of the
    sequence (matched by ``index``; a pose kept in only one run is left out) are pressed
    again (``alt``: with more overrides, or jittered), against the base presses."""
    ious, moved = [], []
    for d, e, item in zip(presses, alt, data):
        common, i, j = np.intersect1d(d["index"], e["index"], return_indices=True)
        if len(common) == 0:
            continue
        area = item["geometry"].raster.area
        a, b = d["masks"][i], e["masks"][j]
        ious += list((area * (a & b)).sum((1, 2)) / np.maximum((area * (a | b)).sum((1, 2)),
                                                                1e-12))
        moved += list(contact_depths(e, item["geometry"].uvmap, cfg)[0][j]
                      - contact_depths(d, item["geometry"].uvmap, cfg)[0][i])
    moved = 1e3 * np.abs(np.array(moved))
    return {"change": change, "n_poses": len(ious), "mask_iou_mean": float(np.mean(ious)),
            "mask_iou_median": float(np.median(ious)),
            "deepest_moved_mm": {"mean": float(moved.mean()), "median": float(np.median(moved)),
                                 "p90": float(np.percentile(moved, 90))}}


def plot(result: dict, path: str) -> None:
    """Two panels: the held-out IoU against an error in the deepest contact, and the learned
    predictor's held-out IoU against its number of fit poses."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rules = result["mean_iou"]
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.8))
    sh = result["oracle_deepest_shifted"]
    a.plot([r["shift_mm"] for r in sh], [r["held_out_iou"] for r in sh], "o-",
           label="rectangle + slab, deepest contact known, moved")
    for key, style in (("shipped", "k:"), ("constant", "g--"), ("learned_deepest", "m-."),
                       ("learned_deepest_cnn", "c-.")):
        a.axhline(rules[key]["held_out"], ls=style[1:], color=style[0], label=key)
    a.axhline(0.8, color="r", lw=0.8, label="bound 0.8")
    a.set(xlabel="error in the deepest contact (mm)", ylabel="held-out mean IoU",
          title="IoU against the task's patches")
    a.legend(fontsize=7)
    cu = result["learned_deepest_by_fit_size"]
    b.semilogx([r["fit_poses"] for r in cu], [r["held_out_iou"] for r in cu], "mo-")
    b.set_xticks([r["fit_poses"] for r in cu], [str(r["fit_poses"]) for r in cu])
    b.minorticks_off()
    b.axhline(rules["oracle_deepest"]["held_out"], color="b", ls="--", label="deepest known")
    b.axhline(0.8, color="r", lw=0.8, label="bound 0.8")
    b.set(xlabel="fit poses", ylabel="held-out mean IoU", title="learned deepest contact (MLP)")
    b.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(main())
