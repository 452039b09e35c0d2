"""Fit SPONGE's contact predictor and score it on held-out presses.

Training: Adam on the binary cross-entropy of every point's touched label, positives weighted by
the negatives-to-positives ratio of the training points (patches cover ~1/3 of a crop); each
step sees ``points`` points drawn at random from each press's crop (a fresh draw every epoch).
The decision threshold is then picked on the training presses (the one of 0.2 ... 0.8 with the
best mean IoU).

Scores (:func:`score`), per press over its crop's points, then averaged over presses:
area-weighted IoU of the predicted and the MuJoCo-touched points, and the mean BCE with the
training's positive weight w (the loss that was minimised). Baselines on the same points: the
*constant* predictor (the same probability everywhere: the one minimising the weighted BCE on
the training points, w p / (w p + 1 - p) for a prior p; thresholded it predicts nothing, IoU 0,
or everything, IoU = the touched fraction: the better of the two is reported) and the calibrated
*footprint model* (:mod:`cpp_rl.contact.footprint`) at the same pose (its BCE with 0/1
probabilities clipped to 1e-6 is large by construction; compare its IoU).
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from cpp_rl.policies.sponge.dataset import (
    CROP_RADIUS,
    Samples,
    concat_samples,
    generate_presses,
    load_object,
    make_samples,
    sponge_cache,
)
from cpp_rl.policies.sponge.pointnet import ContactPredictor, PointNetSeg

log = logging.getLogger(__name__)


@dataclass
class TrainConfig:
    """Training settings (CLI: ``python -m cpp_rl.policies.sponge train --help``)."""

    epochs: int = 30
    points: int = 512  # points drawn from each crop per step
    batch: int = 16
    lr: float = 2e-3
    hidden: int = 64
    seed: int = 0
    threads: int | None = 1  # torch intra-op threads (None: leave as is); 1 on shared cores


def _draw(samples: Samples, idx: np.ndarray, points: int, rng: np.random.Generator
          ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """A batch: features (B, points, 6), cond (B, 5), labels (B, points) float."""
    x, y = [], []
    for i in idx:
        k = len(samples.labels[i])
        pick = rng.choice(k, size=points, replace=k < points)
        x.append(samples.features[i][pick])
        y.append(samples.labels[i][pick])
    return (torch.from_numpy(np.stack(x)), torch.from_numpy(samples.cond[idx]),
            torch.from_numpy(np.stack(y).astype(np.float32)))


def fit(train: Samples, tc: TrainConfig | None = None, radius: float = CROP_RADIUS,
        progress: Callable[[float], None] | None = None) -> tuple[ContactPredictor, dict]:
    """Train a :class:`PointNetSeg` on ``train``; returns the predictor and a history dict
    (``loss`` per epoch, ``seconds``, ``pos_weight``, ``threshold``). ``progress`` is called
    with each epoch's mean loss."""
    tc = tc or TrainConfig()
    if len(train) == 0:
        raise ValueError("no training presses")
    old = torch.get_num_threads()
    if tc.threads:
        torch.set_num_threads(tc.threads)
    try:
        torch.manual_seed(tc.seed)
        rng = np.random.default_rng(tc.seed)
        net = PointNetSeg(tc.hidden)
        p = min(max(train.positive_fraction, 1e-3), 1 - 1e-3)
        pos_weight = torch.tensor((1 - p) / p)
        loss_fn = nn.BCEWithLogitsLoss(pos_weight=pos_weight)
        opt = torch.optim.Adam(net.parameters(), lr=tc.lr)
        steps = tc.epochs * math.ceil(len(train) / tc.batch)
        sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=tc.lr, total_steps=steps)
        history: dict = {"loss": [], "pos_weight": float(pos_weight)}
        t0 = time.perf_counter()
        net.train()
        for _ in range(tc.epochs):
            order, total = rng.permutation(len(train)), 0.0
            for s in range(0, len(order), tc.batch):
                x, c, y = _draw(train, order[s:s + tc.batch], tc.points, rng)
                loss = loss_fn(net(x, c), y)
                opt.zero_grad()
                loss.backward()
                opt.step()
                sched.step()
                total += loss.item() * len(x)
            history["loss"].append(total / len(train))
            if progress is not None:
                progress(history["loss"][-1])
        history["seconds"] = time.perf_counter() - t0
        pred = ContactPredictor(net, 0.5, radius, {"train": asdict(tc)})
        probs = pred.probabilities(train.features, train.cond)
        grid = np.round(np.arange(0.2, 0.81, 0.05), 2)
        ious = [np.mean([_iou(pr >= t, lab, a) for pr, lab, a in
                         zip(probs, train.labels, train.area)]) for t in grid]
        pred.threshold = float(grid[int(np.argmax(ious))])
        history["threshold"] = pred.threshold
        return pred, history
    finally:
        torch.set_num_threads(old)


def _iou(pred: np.ndarray, ref: np.ndarray, area: np.ndarray) -> float:
    """Area-weighted IoU of two point masks (1 when both are empty)."""
    union = float(area[pred | ref].sum())
    return float(area[pred & ref].sum()) / union if union > 0 else 1.0


def _bce(prob: np.ndarray, ref: np.ndarray, pos_weight: float = 1.0) -> float:
    p = np.clip(prob, 1e-6, 1 - 1e-6)
    return float(-np.mean(np.where(ref, pos_weight * np.log(p), np.log(1 - p))))


def score(prob: Sequence[np.ndarray], samples: Samples, threshold: float = 0.5,
          pos_weight: float = 1.0) -> dict:
    """Mean IoU (area-weighted, thresholded) and mean BCE (positives weighted ``pos_weight``)
    of per-point probabilities ``prob`` (list of (k_i,)) against the samples' labels."""
    iou = [_iou(p >= threshold, lab, a) for p, lab, a in zip(prob, samples.labels, samples.area)]
    bce = [_bce(p, lab, pos_weight) for p, lab in zip(prob, samples.labels)]
    return {"iou": float(np.mean(iou)), "iou_median": float(np.median(iou)),
            "bce": float(np.mean(bce)), "presses": len(samples)}


def constant_scores(samples: Samples, prior: float, pos_weight: float = 1.0) -> dict:
    """The best constant predictor for a training prior ``prior`` on ``samples``."""
    c = pos_weight * prior / (pos_weight * prior + 1 - prior)
    const = [np.full(len(lab), c) for lab in samples.labels]
    none = score(const, samples, c + 1e-9, pos_weight)
    every = score(const, samples, c - 1e-9, pos_weight)
    best = every if every["iou"] >= none["iou"] else none
    return {**best, "probability": float(c), "predicts": "all" if best is every else "none"}


def footprint_scores(geometry, cfg, poses: np.ndarray, samples: Samples,
                     radius: float = CROP_RADIUS, pos_weight: float = 1.0) -> dict:
    """The footprint model's patches at ``poses`` (N, 3), scored on the samples' crops."""
    from cpp_rl.contact.footprint import FootprintContact
    from cpp_rl.policies.sponge.dataset import ObjectCloud

    fc = FootprintContact.from_config(cfg, [geometry])
    touched = fc.touched(torch.zeros(len(poses), dtype=torch.long),
                         torch.as_tensor(poses, dtype=torch.float32)).numpy()
    cloud = ObjectCloud(geometry)
    prob = []
    for (idx, _, _), t in zip(cloud.local(poses, radius), touched.reshape(len(poses), -1)):
        prob.append(t[cloud.pixels[idx]].astype(np.float64))
    return score(prob, samples, 0.5, pos_weight)


def load_object_samples(names: Sequence[str], presses: int, seed: int, overrides: Sequence[str],
                        cache_dir=None) -> list[tuple]:
    """Per object ``(cfg, geometry, sane poses, Samples, PressSet)`` from the cached MuJoCo
    presses (``python -m cpp_rl.policies.sponge generate``; missing ones raise a CppRLError)."""
    out = []
    for name in names:
        cfg, geo = load_object(name, list(overrides))
        ps = generate_presses(cfg, geo, presses, seed, cache_dir, simulate=False)
        poses, touched = ps.poses[ps.ok], ps.touched[ps.ok]
        out.append((cfg, geo, poses, make_samples(geo, poses, touched), ps))
    return out


def evaluate_predictor(pred: ContactPredictor, objects: list[tuple], prior: float,
                       pos_weight: float = 1.0) -> dict:
    """Scores of ``pred``, the constant predictor and the footprint model per object and over
    all presses of ``objects`` (from :func:`load_object_samples`)."""
    w = pos_weight
    rows, all_p, all_s, fp = {}, [], [], []
    t0 = time.perf_counter()
    for cfg, geo, poses, smp, _ in objects:
        prob = pred.probabilities(smp.features, smp.cond)
        all_p += prob
        all_s.append(smp)
        f = footprint_scores(geo, cfg, poses, smp, pred.radius, w)
        fp.append((f, len(smp)))
        rows[geo.name] = {"pointnet": score(prob, smp, pred.threshold, w),
                          "constant": constant_scores(smp, prior, w), "footprint": f,
                          "patch_inside_crop": float(smp.inside.mean())}
    allsmp = concat_samples(all_s)
    n = sum(k for _, k in fp)
    return {"objects": rows,
            "all": {"pointnet": score(all_p, allsmp, pred.threshold, w),
                    "constant": constant_scores(allsmp, prior, w),
                    "footprint": {"iou": sum(f["iou"] * k for f, k in fp) / max(n, 1),
                                  "bce": sum(f["bce"] * k for f, k in fp) / max(n, 1)}},
            "predict_seconds_per_press": (time.perf_counter() - t0) / max(n, 1)}


def default_model_path(cache_dir=None) -> Path:
    """``<cache>/sponge/pointnet.pt``."""
    return sponge_cache(cache_dir) / "pointnet.pt"


def run_training(objects: Sequence[str], held_out: Sequence[str], presses: int, seed: int,
                 tc: TrainConfig, overrides: Sequence[str] = (), cache_dir=None,
                 out: str | None = None, progress: Callable[[float], None] | None = None
                 ) -> dict:
    """Load the cached presses, fit on ``objects``, score on ``held_out``; writes the
    model to ``out`` (default :func:`default_model_path`) and ``<out>.json``."""
    import json

    train_objs = load_object_samples(objects, presses, seed, overrides, cache_dir)
    test_objs = load_object_samples(held_out, presses, seed, overrides, cache_dir)
    train = concat_samples([o[3] for o in train_objs])
    pred, hist = fit(train, tc, progress=progress)
    prior = train.positive_fraction
    report = {
        "data": {"train_objects": list(objects), "held_out_objects": list(held_out),
                 "train_presses": len(train), "held_out_presses": sum(len(o[3]) for o in
                                                                       test_objs),
                 "failed_presses": {o[1].name: int((~o[4].ok).sum())
                                    for o in train_objs + test_objs},
                 "simulated_seconds": sum(o[4].seconds for o in train_objs + test_objs),
                 "mean_crop_points": float(np.mean([len(f) for f in train.features])),
                 "positive_fraction": prior},
        "train": {**asdict(tc), "seconds": hist["seconds"], "final_loss": hist["loss"][-1],
                  "first_loss": hist["loss"][0], "threshold": pred.threshold,
                  "pos_weight": hist["pos_weight"]},
        "train_scores": evaluate_predictor(pred, train_objs, prior, hist["pos_weight"])["all"],
        "held_out": (evaluate_predictor(pred, test_objs, prior, hist["pos_weight"])
                     if test_objs else None),
    }
    pred.meta.update({"prior": prior, "pos_weight": hist["pos_weight"], "report": report})
    path = Path(out) if out else default_model_path(cache_dir)
    pred.save(path)
    path.with_suffix(".json").write_text(json.dumps(report, indent=2) + "\n")
    report["model"] = str(path)
    return report


def run_evaluation(held_out: Sequence[str], presses: int, seed: int,
                   overrides: Sequence[str] = (), cache_dir=None,
                   model: str | None = None) -> dict:
    """Score a saved model on ``held_out`` objects' presses."""
    pred = ContactPredictor.load(model or default_model_path(cache_dir))
    objs = load_object_samples(held_out, presses, seed, overrides, cache_dir)
    return evaluate_predictor(pred, objs, float(pred.meta.get("prior", 0.3)),
                              float(pred.meta.get("pos_weight", 1.0)))
