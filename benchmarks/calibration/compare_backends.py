"""Path-level agreement of the two contact backends: the same planned paths, covered in each.

    python -m benchmarks.calibration.compare_backends
        [--footprint benchmarks/paper/results/footprint/results.json]
        [--mujoco benchmarks/paper/results/mujoco/results.json] [--methods zigzag spiral]
        [--json FILE]

Reads two ``results_table.py`` runs (one per ``--contact``) and compares, per object and method,
the coverage each backend gives the same path (zigzag and spiral are planned from the geometry
alone, so both backends run identical poses). Cells where either simulation failed are left
out. Prints a Markdown table, the mean signed and absolute coverage difference (footprint minus
MuJoCo, percentage points) per method, and their correlation over the objects.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

RESULTS = Path(__file__).resolve().parents[1] / "paper" / "results"


def load_cells(file: Path) -> dict[tuple[str, str], dict]:
    if not file.is_file():
        raise SystemExit(f"{file} not found; run python -m benchmarks.paper.results_table "
                         f"--contact {'footprint' if 'footprint' in str(file) else 'mujoco'} first")
    with open(file) as fh:
        return {(c["object"], c["policy"]): c for c in json.load(fh)["cells"]}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--footprint", default=str(RESULTS / "footprint" / "results.json"))
    p.add_argument("--mujoco", default=str(RESULTS / "mujoco" / "results.json"))
    p.add_argument("--methods", nargs="*", default=["zigzag", "spiral"])
    p.add_argument("--json", default=None)
    args = p.parse_args(argv)
    fp, mj = load_cells(Path(args.footprint)), load_cells(Path(args.mujoco))
    rows, summary = [], {}
    for method in args.methods:
        pairs = []
        for (obj, pol), m in mj.items():  # in the tables' object order
            f = fp.get((obj, pol))
            if pol != method or f is None or m["sim_failure"] or f["sim_failure"]:
                continue
            pairs.append((obj, f["coverage_pct"], m["coverage_pct"]))
            rows.append((obj, method, f["coverage_pct"], m["coverage_pct"]))
        if not pairs:
            continue
        d = np.array([a - b for _, a, b in pairs])
        a, b = np.array([x[1] for x in pairs]), np.array([x[2] for x in pairs])
        summary[method] = {"objects": len(pairs), "mean_diff_pp": float(d.mean()),
                           "mean_abs_diff_pp": float(np.abs(d).mean()),
                           "max_abs_diff_pp": float(np.abs(d).max()),
                           "correlation": float(np.corrcoef(a, b)[0, 1]) if len(a) > 2 else None,
                           "footprint_mean_pct": float(a.mean()),
                           "mujoco_mean_pct": float(b.mean())}
    print("| object | method | footprint coverage % | MuJoCo coverage % | difference pp |")
    print("|---|---|---|---|---|")
    for obj, method, a, b in rows:
        print(f"| {obj} | {method} | {a:.1f} | {b:.1f} | {a - b:+.1f} |")
    print("\n| method | objects | footprint mean % | MuJoCo mean % | mean diff pp "
          "| mean abs diff pp | max abs diff pp | correlation |")
    print("|---|---|---|---|---|---|---|---|")
    for method, s in summary.items():
        corr = "-" if s["correlation"] is None else f"{s['correlation']:.2f}"
        print(f"| {method} | {s['objects']} | {s['footprint_mean_pct']:.1f} | "
              f"{s['mujoco_mean_pct']:.1f} | {s['mean_diff_pp']:+.1f} | "
              f"{s['mean_abs_diff_pp']:.1f} | {s['max_abs_diff_pp']:.1f} | {corr} |")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"cells": [dict(zip(("object", "method", "footprint_pct", "mujoco_pct"), r))
                                 for r in rows], "summary": summary,
                       "footprint": args.footprint, "mujoco": args.mujoco}, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
