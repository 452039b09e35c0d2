"""Reachability on the Kinova Jaco: can the arm execute the paths of the results table?

    python -m benchmarks.sim.reach [--cells benchmarks/paper/results/mujoco/cells]
        [--objects bowl1 ... bowl10] [--methods zigzag spiral sponge sac generalist]
        [--mask] [--json FILE] [--md FILE] [--video-cell bowl3/zigzag --video FILE.mp4]
        [--set robot.KEY=VALUE ...]

Per cell of a results table (``benchmarks.paper.results_table``'s ``cells/<object>/<method>/``,
whose ``path.csv`` is the path that cell measured), :func:`cpp_rl.reach.reach_report` with
``robot.base=auto`` (a base searched per path, :mod:`cpp_rl.reach`): the reachable fraction,
the poses out of tolerance or limits, the joint jumps, the joint-limit margin, the
manipulability, the joint velocities against the arm's limits at the control step, the base.
Nothing is written into the cells. ``--mask``: per object, the share of the ROI that
``object.reach_mask=true`` removes (its base searched over the ROI's poses). ``--video-cell``
renders that cell's plan with the arm (``cpp_rl.render video=``) into ``--video`` (and a still
beside it). A tqdm bar on stderr, the table on stdout.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

ROOT = Path(__file__).resolve().parents[2]
CELLS = ROOT / "benchmarks" / "paper" / "results" / "mujoco" / "cells"
METHODS = ["zigzag", "spiral", "sponge", "sac", "generalist"]


def robot_config(sets: list[str]):
    from cpp_rl.config import compose

    return compose([s if s.startswith("robot.") else f"robot.{s}" for s in sets]).robot


def cell_row(cell: Path, robot) -> dict:
    from cpp_rl.reach import path_poses, plan_control_step, reach_report

    position, rotation = path_poses(cell / "path.csv")
    report, _ = reach_report(position, rotation, robot, plan_control_step(cell, 0.02))
    v, b = report["joint_velocity"], report["base"]
    return {"reachable_pct": 100 * report["reachable_fraction"], "n_poses": report["n_poses"],
            "n_unreachable": report["n_unreachable"],
            "out_of_tolerance_or_limits": report["n_out_of_tolerance_or_limits"],
            "joint_jumps": report["n_joint_jumps"],
            "limit_margin_min_deg": report["joint_limit_margin_deg"]["min"],
            "manipulability_min": report["manipulability"]["min"],
            "manipulability_median": report["manipulability"]["median"],
            "max_joint_step_deg": report["max_joint_step_deg"],
            "velocity_ratio_max": v["max_ratio_to_limit"],
            "steps_over_velocity_limit_pct": 100 * (v["steps_over_limit_fraction"] or 0.0),
            "base": [round(b[k], 3) for k in ("x", "y", "z", "yaw_deg")],
            "seconds": report["seconds"]}


def mask_row(obj: str, robot) -> dict:
    from cpp_rl.config import compose
    from cpp_rl.geometry.objects import build_geometry
    from cpp_rl.reach import apply_reach_mask

    cfg = compose([f"object={obj}"])
    t0 = time.perf_counter()
    g = apply_reach_mask(build_geometry(cfg.object, cfg.uv, cfg.data_dir, cfg.cache_dir,
                                        cfg.use_cache), robot)
    info = g.info["reach_mask"]
    return {"object": obj, "removed_pct": 100 * info["removed_fraction"],
            "disconnected_pct": 100 * info["disconnected_removed_fraction"],
            "base": [round(b, 3) for b in info["base"]],
            "seconds": round(time.perf_counter() - t0, 2)}


def render_cell(cell: Path, video: Path, robot) -> dict:
    """Render a cell's plan with the arm, from a scratch copy of the cell (the reach files are
    written there, not into the table)."""
    from cpp_rl.config import compose
    from cpp_rl.render import render_video

    planned = json.loads((cell / "metrics.json").read_text())["config"]
    cfg = compose([f"object={planned['object']['name']}",
                   f"uv={planned['uv']['boundary']}"])
    cfg.robot = robot
    with tempfile.TemporaryDirectory() as tmp:
        for name in ("path.csv", "metrics.json", "episode.npz"):
            shutil.copy(cell / name, Path(tmp) / name)
        return render_video(cfg, tmp, video)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--cells", default=str(CELLS))
    p.add_argument("--objects", nargs="+", default=[f"bowl{i}" for i in range(1, 11)])
    p.add_argument("--methods", nargs="+", default=METHODS)
    p.add_argument("--mask", action="store_true", help="also the share object.reach_mask "
                   "removes per object")
    p.add_argument("--json", default=None)
    p.add_argument("--md", default=None)
    p.add_argument("--video-cell", default=None, metavar="OBJECT/METHOD")
    p.add_argument("--video", default=None, metavar="FILE.mp4")
    p.add_argument("--set", nargs="*", default=[], metavar="robot.KEY=VALUE")
    args = p.parse_args(argv)
    from tqdm import tqdm

    from benchmarks.common import git_commit, markdown, write_outputs
    from cpp_rl.errors import CppRLError

    try:
        robot = robot_config(args.set)
        cells = Path(args.cells)
        todo = [(o, m) for o in args.objects for m in args.methods]
        missing = [f"{o}/{m}" for o, m in todo if not (cells / o / m / "path.csv").is_file()]
        if missing:
            raise CppRLError(f"no path.csv in {cells} for {', '.join(missing)}; run "
                             f"benchmarks.paper.results_table for them first")
        rows = []
        for obj, method in tqdm(todo, desc="reach", file=sys.stderr):
            rows.append({"object": obj, "method": method,
                         **cell_row(cells / obj / method, robot)})
        masks = [mask_row(o, robot) for o in tqdm(args.objects, desc="mask",
                                                  file=sys.stderr)] if args.mask else []
        video = None
        if args.video_cell:
            if not args.video:
                raise CppRLError("--video-cell needs --video FILE.mp4")
            video = render_cell(cells / args.video_cell, Path(args.video), robot)
    except CppRLError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    table = markdown(rows, [("object", "{}"), ("method", "{}"), ("reachable_pct", "{:.1f}"),
                            ("n_poses", "{}"), ("out_of_tolerance_or_limits", "{}"),
                            ("joint_jumps", "{}"), ("limit_margin_min_deg", "{:.0f}"),
                            ("manipulability_median", "{:.3f}"),
                            ("velocity_ratio_max", "{:.1f}"),
                            ("steps_over_velocity_limit_pct", "{:.0f}")])
    per_method = []
    for m in args.methods:
        sel = [r for r in rows if r["method"] == m]
        per_method.append({"method": m, "poses": sum(r["n_poses"] for r in sel),
                           "unreachable": sum(r["n_unreachable"] for r in sel),
                           "min_pct": min(r["reachable_pct"] for r in sel),
                           "bowls_99": sum(r["reachable_pct"] >= 99 for r in sel)})
    summary = markdown(per_method, [("method", "{}"), ("poses", "{}"), ("unreachable", "{}"),
                                    ("min_pct", "{:.1f}"), ("bowls_99", "{}")])
    text = table + "\n\n" + summary
    if masks:
        text += "\n\n" + markdown(masks, [("object", "{}"), ("removed_pct", "{:.2f}"),
                                          ("disconnected_pct", "{:.2f}"), ("base", "{}")])
    print(text)
    if video:
        print(f"video: {args.video} ({video['frames']} frames of {video['steps']} steps, "
              f"{video['bytes'] / 1e3:.0f} kB), still {video['still']}")
    write_outputs({"commit": git_commit(), "cells": str(cells), "robot": vars(robot),
                   "rows": rows, "per_method": per_method, "masks": masks, "video": video},
                  text, args.json, args.md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
