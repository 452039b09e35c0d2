"""``python -m cpp_rl.policies.sponge``: generate SPONGE's contact-patch data, train and score
its predictor.

    python -m cpp_rl.policies.sponge generate [--objects bowl2 ...] [--presses 120] [--seed 0]
    python -m cpp_rl.policies.sponge train [--objects ...] [--held-out bowl8] [--epochs 30]
                                            [--out PATH]
    python -m cpp_rl.policies.sponge evaluate [--model PATH] [--held-out bowl8]

``generate`` still-presses the MuJoCo sponge (the simulation of record) on each object and caches
the touched patches in ``$CPP_RL_CACHE/sponge/`` (resumable). ``train`` fits the PointNet on the
training objects' presses, scores it on the held-out objects' (IoU against the MuJoCo patches,
against a constant predictor and the footprint model) and writes the model (default
``$CPP_RL_CACHE/sponge/pointnet.pt``) and a JSON report next to it. Extra ``key=value`` Hydra
overrides (``uv.resolution=128``, ``sponge=stiff`` ...) apply to every object.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
import time

os.environ.setdefault("MUJOCO_GL", "egl")

from cpp_rl.errors import CppRLError
from cpp_rl.policies.sponge.dataset import (
    HELD_OUT_OBJECTS,
    TRAIN_OBJECTS,
    load_object,
    sponge_cache,
)


def cmd_generate(args) -> None:
    from tqdm import tqdm

    from cpp_rl.policies.sponge.dataset import generate_presses

    objects = list(args.objects) + list(args.held_out)
    t0 = time.perf_counter()
    with tqdm(total=args.presses * len(objects), desc="presses", unit="press",
              mininterval=5.0) as bar:
        for name in objects:
            cfg, geo = load_object(name, args.overrides)
            ps = generate_presses(cfg, geo, args.presses, args.seed, args.cache,
                                  progress=bar.update, fresh=args.fresh)
            bar.write(f"{name}: {int(ps.ok.sum())} sane of {len(ps.poses)} presses, "
                      f"{ps.seconds:.0f} s simulated in total; failures: "
                      f"{sorted(set(ps.failure[~ps.ok]))}")
    print(f"done in {time.perf_counter() - t0:.0f} s; data in {sponge_cache(args.cache)}")


def cmd_train(args) -> None:
    from cpp_rl.io import check_output_file
    from cpp_rl.policies.sponge.train import TrainConfig, default_model_path, run_training

    check_output_file(args.out or default_model_path(args.cache), key="--out")  # before the work
    tc = TrainConfig(epochs=args.epochs, points=args.points, batch=args.batch, lr=args.lr,
                     hidden=args.hidden, seed=args.seed, threads=args.threads)
    from tqdm import tqdm

    with tqdm(total=args.epochs, desc="epochs", mininterval=5.0) as bar:
        def progress(loss: float) -> None:
            bar.set_postfix(loss=f"{loss:.4f}", refresh=False)
            bar.update(1)

        report = run_training(list(args.objects), list(args.held_out), args.presses, args.seed,
                              tc, args.overrides, args.cache, args.out, progress)
    print(json.dumps(report, indent=2))


def cmd_evaluate(args) -> None:
    from cpp_rl.policies.sponge.train import run_evaluation

    report = run_evaluation(list(args.held_out), args.presses, args.seed, args.overrides,
                            args.cache, args.model)
    print(json.dumps(report, indent=2))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m cpp_rl.policies.sponge", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    for name in ("generate", "train", "evaluate"):
        s = sub.add_parser(name)
        s.add_argument("--objects", nargs="*", default=list(TRAIN_OBJECTS))
        s.add_argument("--held-out", nargs="*", default=list(HELD_OUT_OBJECTS))
        s.add_argument("--presses", type=int, default=120, help="presses per object")
        s.add_argument("--seed", type=int, default=0)
        s.add_argument("--cache", default=None, help="cache folder (default $CPP_RL_CACHE)")
        s.add_argument("overrides", nargs="*", help="Hydra overrides, e.g. uv.resolution=128")
        if name == "generate":
            s.add_argument("--fresh", action="store_true", help="re-simulate cached presses")
        if name == "train":
            s.add_argument("--epochs", type=int, default=30)
            s.add_argument("--points", type=int, default=512)
            s.add_argument("--batch", type=int, default=16)
            s.add_argument("--lr", type=float, default=2e-3)
            s.add_argument("--hidden", type=int, default=64)
            s.add_argument("--threads", type=int, default=1)
        if name in ("train", "evaluate"):
            s.add_argument("--out" if name == "train" else "--model", default=None,
                           help="model file (default $CPP_RL_CACHE/sponge/pointnet.pt)")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    try:
        {"generate": cmd_generate, "train": cmd_train, "evaluate": cmd_evaluate}[args.cmd](args)
    except CppRLError as err:
        sys.stderr.write(f"error: {err}\n")
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
