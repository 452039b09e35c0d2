"""Build the reduced basis of the flex backends' batched solve from full solves (POD).

    python -m benchmarks.calibration.flex_basis [--objects bowl1 ... wavy] [--poses 60]
        [--seed 1] [--modes 16] [--grid 0.002] [--out NPZ (default: the shipped basis)]

Presses ``--poses`` random poses per object (the calibration's pose sampler with another
seed, so the calibration's own presses stay held out) with the full batched solve
(:class:`~cpp_rl.contact.flex.solve.BatchedSponge`, all 72 free node coordinates), keeps the
free nodes' displacement from rest after every increment of the approach, and takes the
leading right singular vectors of the snapshot matrix (uncentred: the rest shape stays at
q = 0). Prints the relative residual of the snapshots with 4-32 modes and writes the first
``--modes`` with the singular values and what built them.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import torch  # noqa: E402
from scipy.spatial.transform import Rotation  # noqa: E402
from tqdm import tqdm  # noqa: E402

from benchmarks.calibration import calibrate_footprint as cf  # noqa: E402
from cpp_rl.contact.flex.solve import SHIPPED_BASIS, BatchedSponge, HullGrid  # noqa: E402

GRAVITY = np.array([0.0, 0.0, -9.81])  # the arena's (MuJoCo's default)
TRAIN_OBJECTS = [*cf.SPONGE_OBJECTS, "bowl_procedural", "saddle", "wavy"]


def handle_targets(task, poses: np.ndarray) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The task's handle targets (origin (B, 3), axes (B, 3, 3)) and gravity in the handle
    frame (B, 3) for UV ``poses`` (B, 3)."""
    pos, rot = [], []
    for pose in poses:
        p, q = task.mocap_target(pose)
        pos.append(p)
        rot.append(Rotation.from_quat([*q[1:], q[0]]).as_matrix())
    pos, rot = np.array(pos), np.array(rot)
    return (torch.as_tensor(pos), torch.as_tensor(rot),
            torch.as_tensor(np.einsum("bji,j->bi", rot, GRAVITY)))


def snapshots(name: str, poses: int, seed: int, h: float) -> np.ndarray:
    """(k, 72) free-node displacements along the approach of ``poses`` presses of ``name``."""
    from cpp_rl.contact.flex.model import HullSurface
    from cpp_rl.sim.build import make_task, object_hulls

    cfg = cf.compose_cfg(f"object={name}")
    task = make_task(cfg)
    grid = HullGrid.from_surface(HullSurface.from_hulls(object_hulls(cfg)[0].parts), h)
    model = BatchedSponge(cfg.sponge)
    origin, rot, gravity = handle_targets(task, cf.candidate_poses(name, seed, poses))
    trace: list = []
    model.press(grid, origin, rot, gravity, approach=cfg.contact.approach_height, trace=trace)
    free = model.free
    return torch.cat([(x[:, free] - model.rest[free]).reshape(len(x), -1)
                      for x in trace]).numpy()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--objects", nargs="+", default=TRAIN_OBJECTS)
    ap.add_argument("--poses", type=int, default=60, help="presses per object")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--modes", type=int, default=16)
    ap.add_argument("--grid", type=float, default=0.002, help="hull grid spacing (m)")
    ap.add_argument("--out", default=str(SHIPPED_BASIS))
    args = ap.parse_args(argv)
    if args.modes < 1 or args.poses < 1:
        ap.error("--modes and --poses must be >= 1")
    torch.set_num_threads(1)
    t0 = time.perf_counter()
    snaps = [snapshots(n, args.poses, args.seed, args.grid)
             for n in tqdm(args.objects, desc="objects", unit="object")]
    X = np.concatenate(snaps)
    _, s, vt = np.linalg.svd(X, full_matrices=False)
    if args.modes > len(s):
        ap.error(f"--modes {args.modes}: only {len(s)} snapshot directions")
    total = float((X ** 2).sum())
    for m in (4, 8, 12, 16, 20, 24, 32):
        if m <= len(s):
            rms = np.sqrt(max(total - float((s[:m] ** 2).sum()), 0.0) / X.size)
            print(f"{m:3d} modes: residual {rms * 1e3:.3f} mm rms over {len(X)} snapshots")
    cfg = cf.compose_cfg()
    out = Path(args.out)
    tmp = out.with_suffix(".tmp.npz")
    np.savez(tmp, basis=vt[:args.modes].T, singular_values=s, objects=np.array(args.objects),
             poses=args.poses, seed=args.seed, grid=args.grid,
             sponge=np.array(repr(sorted(vars(cfg.sponge).items()))))
    os.replace(tmp, out)
    print(f"wrote {out} ({args.modes} modes) in {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
