"""How far can a per-pixel rule get? A flexible learned classifier on the footprint's features.

    python -m benchmarks.research.footprint_ceiling [--poses 1000] [--cache DIR] [--hidden 32]
        [--epochs 20] [--json FILE]

The calibration (``calibrate_footprint.py``) fits a handful of geometric parameters. This
script asks what *any* rule of the same kind could reach: it trains a small MLP (two hidden
layers) to classify each pixel near the sponge as touched or not, from the features the
footprint model sees and more:

- per pixel: tool-frame x, y, z, the normal cosine, the height above the model's pressed
  bottom, x^2 (all normalised by the sponge's half sides), gravity along the tool x;
- per pose (the surface under the sponge, which decides how the MuJoCo sponge seats and
  bends): the press limit's back-off, the highest and lowest surface point under the nominal
  rectangle, the highest point under its two ends, its middle and its two long halves, and the
  pixel's height relative to each of them.

Same MuJoCo still presses, same split as the calibration (per object: fit on the even poses,
scored on the odd ones; masks cached with ``calibrate_footprint.py``'s ``--cache`` layout, so
both scripts share them), area-weighted IoU. The MLP is trained with area-weighted binary
cross-entropy on the candidate pixels (within 2 cm of the rectangle and 6 cm of the contact
plane; the JSON counts the MuJoCo pixels outside them). Printed and in the JSON: the shipped
model's held-out IoU and the MLP's, fit and held out, after every 5 epochs. A held-out IoU far
below the fit one means the poses do not determine the patch through these features.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

import torch  # noqa: E402
from tqdm import tqdm  # noqa: E402

from benchmarks.calibration import calibrate_footprint as cf  # noqa: E402
from benchmarks.common import report_json  # noqa: E402
from cpp_rl.contact.footprint import FootprintParams, footprint_mask, half_extent  # noqa: E402

MARGIN = 0.02  # candidate pixels: within this of the nominal rectangle (m) ...
DEPTH = 0.06  # ... and of the contact plane


def pose_context(q: torch.Tensor, valid: torch.Tensor, retreat: torch.Tensor, size
                 ) -> torch.Tensor:
    """(n, 8) per pose: rises (-z, m) of the highest / lowest point under the nominal
    rectangle, the highest under its ends (|x| > hx / 3), middle and long halves, and the
    back-off."""
    x, y, z = q[..., 0], q[..., 1], q[..., 2]
    hx, hy = 0.5 * size[0], 0.5 * size[1]
    rect = (x.abs() <= hx) & (y.abs() <= hy) & valid

    def top(m):
        return torch.where(m, -z, -1.0).amax(1, keepdim=True).clamp_min(-DEPTH)

    low = torch.where(rect, -z, 1.0).amin(1, keepdim=True).clamp_max(DEPTH)
    return torch.cat([top(rect), low, top(rect & (x < -hx / 3)), top(rect & (x > hx / 3)),
                      top(rect & (x.abs() <= hx / 3)), top(rect & (y < 0)), top(rect & (y > 0)),
                      retreat], 1)


def pixel_features(f: dict, i: int, ctx: torch.Tensor, params: FootprintParams, size
                   ) -> tuple[torch.Tensor, torch.Tensor]:
    """Features (m, 22) of pose i's candidate pixels and their mask (M,) bool."""
    q, valid = f["q"][i], f["valid"][i]
    x, y, z, c = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    hx, hy = 0.5 * size[0], 0.5 * size[1]
    m = valid & (x.abs() <= hx + MARGIN) & (y.abs() <= hy + MARGIN) & (z.abs() < DEPTH)
    height = params.press_depth - f["retreat"][i] - z[m]
    k = int(m.sum())
    pix = torch.stack([x[m] / hx, y[m] / hy, 100 * z[m], c[m], 100 * height, (x[m] / hx) ** 2,
                       f["down_x"][i].expand(k)], 1)
    pose = 100 * ctx[i].expand(k, -1)
    rel = -100 * z[m].unsqueeze(1) - pose[:, :7]  # the pixel against each rise
    return torch.cat([pix, pose, rel], 1), m


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--poses", type=int, default=1000, help="kept poses over all objects")
    p.add_argument("--objects", nargs="*", default=cf.SPONGE_OBJECTS)
    p.add_argument("--cache", default="/tmp/cpp_rl_footprint")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--hidden", type=int, default=32)
    p.add_argument("--epochs", type=int, default=20)
    p.add_argument("--json", default=None)
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    torch.manual_seed(args.seed)
    quota = args.poses // len(args.objects)
    bar = tqdm(total=0, desc="MuJoCo presses (uncached)", unit="press")
    data = [cf.collect(n, quota, args.seed, Path(args.cache), bar) for n in args.objects]
    bar.close()
    cfg = cf.compose_cfg(f"object={args.objects[0]}")
    size = tuple(cfg.sponge.size)
    params = dataclasses.replace(FootprintParams(), press_depth=cfg.contact.press_depth,
                                 max_compression=cfg.contact.max_compression)
    f = cf.features(data, size, params, cfg.contact.normal_radius)
    odd = f["rank"] % 2 == 1
    n, M = f["ref"].shape
    shipped = cf.scores(footprint_mask(f["q"], f["valid"], half_extent(size, params), params,
                                       f["down_x"], f["retreat"]), f["ref"], f["areas"])["iou"]
    ctx = pose_context(f["q"], f["valid"], f["retreat"], size)
    rows = [pixel_features(f, i, ctx, params, size) for i in range(n)]
    outside = sum(int((f["ref"][i] & ~m).sum()) for i, (_, m) in enumerate(rows))
    fit = [i for i in range(n) if not odd[i]]
    X = torch.cat([rows[i][0] for i in fit])
    Y = torch.cat([f["ref"][i][rows[i][1]].float() for i in fit])
    W = torch.cat([f["areas"][i][rows[i][1]] for i in fit])
    W = W / W.mean()
    mu, sd = X.mean(0), X.std(0) + 1e-6
    X = (X - mu) / sd
    h = args.hidden
    net = torch.nn.Sequential(torch.nn.Linear(X.shape[1], h), torch.nn.ReLU(),
                              torch.nn.Linear(h, h), torch.nn.ReLU(), torch.nn.Linear(h, 1))
    opt = torch.optim.Adam(net.parameters(), 3e-3)
    print(f"{n} poses ({len(fit)} fit), {len(X)} candidate pixels to fit, {X.shape[1]} "
          f"features; shipped model held-out IoU {float(shipped[odd].mean()):.3f}",
          file=sys.stderr)

    def iou() -> tuple[float, float]:
        out = torch.zeros(n, dtype=torch.float64)
        with torch.no_grad():
            for i, (feat, m) in enumerate(rows):
                pred = torch.zeros(M, dtype=torch.bool)
                pred[m] = net((feat - mu) / sd).squeeze(1) > 0
                out[i] = cf.scores(pred[None], f["ref"][i][None], f["areas"][i][None])["iou"][0]
        return float(out[~odd].mean()), float(out[odd].mean())

    curve = []
    for epoch in tqdm(range(1, args.epochs + 1), desc="MLP epochs"):
        for b in torch.randperm(len(X)).split(4096):
            loss = (torch.nn.functional.binary_cross_entropy_with_logits(
                net(X[b]).squeeze(1), Y[b], reduction="none") * W[b]).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
        if epoch % 5 == 0 or epoch == args.epochs:
            a, b = iou()
            curve.append({"epoch": epoch, "fit_iou": a, "held_out_iou": b})
            print(f"epoch {epoch}: MLP fit IoU {a:.3f}, held-out IoU {b:.3f}", file=sys.stderr)
    result = {"n_poses": n, "n_fit": len(fit), "hidden": h, "features": int(X.shape[1]),
              "mujoco_pixels_outside_candidates": outside,
              "shipped_held_out_iou": float(shipped[odd].mean()),
              "shipped_fit_iou": float(shipped[~odd].mean()),
              "mlp_best_held_out_iou": max(c["held_out_iou"] for c in curve), "curve": curve}
    report_json(result, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
