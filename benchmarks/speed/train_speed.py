"""SAC training speed per preset: env frames/s, SAC updates/s, time per phase.

    python -m benchmarks.speed.train_speed [--object bowl1] [--threads 1] [--updates 20]
        [--variants] [--compile] [--json FILE] [--md FILE]

For each preset (``cpu16`` = model=cpu16 algo=sac_cpu, the CPU default; ``cpu32`` = model=cpu32
algo=sac_cpu at batch 256; ``paper64`` = model=paper64 algo=sac_paper; the footprint backend, env.num_envs from the preset, 16 by default), in one
process:

* collection: frames/s of the TorchRL collector stepping the batched env with the policy (maps
  -> SGCNN -> TanhNormal), and the share of it spent building the maps (``maps_ms``);
* sampling: ms per batch drawn from the compact replay buffer (for ``packed`` storage this
  includes unpacking the rasters and building the maps of obs and next obs);
* update: ms per SAC update (one trunk forward + backward, one target-trunk forward, twin Q,
  actor, temperature, three fused Adam steps, Polyak targets);
* ``train_frames_per_s``: the resulting training rate, 1 / (1 / frames_per_s + utd_ratio *
  (sample + update) s).

``--variants`` adds cpu32 rows with NCHW convolutions and with 2 threads; ``--compile`` a row
with ``model.compile=true`` (torch.compile of the trunk; compilation time excluded). The JSON
maps preset name -> its figures (``updates_per_s``, ``frames_per_s`` ...).
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import tempfile
import time

import torch

from benchmarks.common import markdown, write_outputs
from cpp_rl.config import compose


CPU32 = ["model=cpu32", "algo=sac_cpu", "algo.batch_size=256"]  # its layout at batch 256
PRESETS = {
    "cpu16": ["model=cpu16", "algo=sac_cpu"],  # the CPU default (batch 128)
    "cpu32": CPU32,
    "paper64": ["model=paper64", "algo=sac_paper"],
}
VARIANTS = {
    "cpu32_nchw": [*CPU32, "model.channels_last=false"],
    "cpu32_2threads": [*CPU32, "train.threads=2"],
}


def measure(name: str, overrides: list[str], args) -> dict:
    from torchrl.collectors import Collector

    from cpp_rl.train import Trainer

    cfg = compose([f"object={args.object}", "logger=none", "train.progress=false",
                   f"train.threads={args.threads}", f"device={args.device}", *overrides],
                  config_name="train")
    cfg.algo.buffer_size = max(4 * cfg.algo.batch_size, 4096)
    with tempfile.TemporaryDirectory() as tmp:
        tr = Trainer(cfg, tmp)
        fpb = cfg.algo.frames_per_batch
        n_batches = max(2, -(-args.frames // fpb))
        collector = Collector(tr.env, tr.agent.policy, frames_per_batch=fpb,
                              total_frames=fpb * (n_batches + 1), device=tr.device,
                              auto_register_policy_transforms=False)
        it = iter(collector)
        tr.replay.extend(next(it), tr.object_index)  # warm-up batch
        t_collect = t_extend = 0.0
        t0 = time.perf_counter()
        for _ in range(n_batches):
            t1 = time.perf_counter()
            batch = next(it)
            t2 = time.perf_counter()
            tr.replay.extend(batch, tr.object_index)
            t_collect += t2 - t1
            t_extend += time.perf_counter() - t2
        collector.shutdown()
        frames = n_batches * fpb
        # the maps share of acting: the map builder alone on one env batch
        td = tr.env.reset()
        tr.agent.maps(td)
        t1 = time.perf_counter()
        for _ in range(5):
            tr.agent.maps(td)
        maps_ms = (time.perf_counter() - t1) / 5 * 1e3
        tr.update(tr.replay.sample())  # warm-up (and compilation, if any)
        t_sample = t_update = 0.0
        per_update_s = []
        for _ in range(args.updates):
            t1 = time.perf_counter()
            sample = tr.replay.sample()
            t2 = time.perf_counter()
            tr.update(sample)
            if tr.device.type == "cuda":
                torch.cuda.synchronize()
            t_sample += t2 - t1
            t_update += time.perf_counter() - t2
            per_update_s.append(time.perf_counter() - t2)
        total = time.perf_counter() - t0
        per_frame = (t_collect + t_extend) / frames
        per_update = (t_sample + t_update) / args.updates
        row = {
            "preset": name, "overrides": " ".join(overrides), "device": str(tr.device),
            "threads": tr.threads, "num_envs": cfg.env.num_envs,
            "batch_size": cfg.algo.batch_size, "storage": cfg.algo.storage,
            "bytes_per_transition": tr.replay.nbytes_per_transition(),
            "frames_per_s": 1.0 / per_frame,
            "collect_ms_per_frame": t_collect / frames * 1e3,
            "extend_ms_per_frame": t_extend / frames * 1e3,
            "maps_ms_per_env_step": maps_ms,
            "sample_ms": t_sample / args.updates * 1e3,
            "update_ms": t_update / args.updates * 1e3,
            "update_ms_min": min(per_update_s) * 1e3,  # robust to other processes' load
            "updates_per_s": 1.0 / per_update,
            "utd_ratio": cfg.algo.utd_ratio,
            "train_frames_per_s": 1.0 / (per_frame + cfg.algo.utd_ratio * per_update),
            "wall_s": total,
        }
    print(f"{name}: {row['frames_per_s']:.0f} frames/s, {row['updates_per_s']:.2f} updates/s "
          f"(sample {row['sample_ms']:.0f} ms, update {row['update_ms']:.0f} ms)",
          file=sys.stderr, flush=True)
    return row


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--object", default="bowl1")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--device", default="auto")
    p.add_argument("--frames", type=int, default=512, help="collected frames per preset")
    p.add_argument("--updates", type=int, default=20, help="timed SAC updates per preset")
    p.add_argument("--presets", nargs="*", default=list(PRESETS))
    p.add_argument("--variants", action="store_true", help="cpu32 in NCHW and on 2 threads")
    p.add_argument("--compile", action="store_true", help="cpu32 with torch.compile")
    p.add_argument("--json", default=None)
    p.add_argument("--md", default=None)
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    todo = {k: PRESETS[k] for k in args.presets}
    if args.variants:
        todo.update(VARIANTS)
    if args.compile:
        todo["cpu32_compile"] = [*CPU32, "model.compile=true"]
    rows = [measure(name, over, args) for name, over in todo.items()]
    table = markdown(rows, [("preset", "{}"), ("device", "{}"), ("threads", "{}"),
                            ("storage", "{}"), ("bytes_per_transition", "{:,}"),
                            ("frames_per_s", "{:.0f}"), ("collect_ms_per_frame", "{:.2f}"),
                            ("extend_ms_per_frame", "{:.2f}"), ("sample_ms", "{:.1f}"),
                            ("update_ms", "{:.1f}"), ("update_ms_min", "{:.1f}"),
                            ("updates_per_s", "{:.2f}"),
                            ("train_frames_per_s", "{:.1f}")])
    print(table)
    by = {r["preset"]: r for r in rows}
    if "cpu16" in by and "cpu32" in by:  # the CPU default's update against cpu32's, same run
        ratio = by["cpu16"]["update_ms"] / by["cpu32"]["update_ms"]
        by["cpu16"]["update_vs_cpu32"] = ratio
        print(f"cpu16 update / cpu32 update (same run): {ratio:.3f}")
    write_outputs(by, table, args.json, args.md)
    print(json.dumps({r["preset"]: {k: r[k] for k in ("updates_per_s", "frames_per_s")}
                      for r in rows}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
