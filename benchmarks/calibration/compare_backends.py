"""Path-level agreement of a contact backend with MuJoCo: the same planned paths, covered in each.

    python -m benchmarks.calibration.compare_backends
        [--backend benchmarks/paper/results/footprint/results.json]
        [--mujoco benchmarks/paper/results/mujoco/results.json] [--methods zigzag spiral]
        [--json FILE]

Reads two ``results_table`` runs (one per ``--contact``: ``--backend`` the backend compared,
``--mujoco`` the simulation of record) and compares, per object and method, the coverage each
gives the same path (zigzag and spiral are planned from the geometry alone, so both runs press
identical poses). Cells where either simulation failed are left out. Prints a Markdown table,
the mean signed and absolute coverage difference (backend minus MuJoCo, percentage points) per
method, and their correlation over the objects.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

RESULTS = Path(__file__).resolve().parents[1] / "paper" / "results"


def load_run(file: Path) -> tuple[str, dict[tuple[str, str], dict]]:
    """The contact backend of a ``results_table`` run and its cells by (object, method)."""
    if not file.is_file():
        raise SystemExit(f"{file} not found; run python -m benchmarks.paper.results_table "
                         f"--contact {file.parent.name} first")
    with open(file) as fh:
        run = json.load(fh)
    return run["contact"], {(c["object"], c["policy"]): c for c in run["cells"]}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--backend", default=str(RESULTS / "footprint" / "results.json"),
                   help="results.json of the backend compared (default: the footprint table)")
    p.add_argument("--mujoco", default=str(RESULTS / "mujoco" / "results.json"))
    p.add_argument("--methods", nargs="*", default=["zigzag", "spiral"])
    p.add_argument("--json", default=None)
    args = p.parse_args(argv)
    (contact, fp), (_, mj) = load_run(Path(args.backend)), load_run(Path(args.mujoco))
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
                           "backend_mean_pct": float(a.mean()),
                           "mujoco_mean_pct": float(b.mean())}
    print(f"| object | method | {contact} coverage % | MuJoCo coverage % | difference pp |")
    print("|---|---|---|---|---|")
    for obj, method, a, b in rows:
        print(f"| {obj} | {method} | {a:.1f} | {b:.1f} | {a - b:+.1f} |")
    print(f"\n| method | objects | {contact} mean % | MuJoCo mean % | mean diff pp "
          "| mean abs diff pp | max abs diff pp | correlation |")
    print("|---|---|---|---|---|---|---|---|")
    for method, s in summary.items():
        corr = "-" if s["correlation"] is None else f"{s['correlation']:.2f}"
        print(f"| {method} | {s['objects']} | {s['backend_mean_pct']:.1f} | "
              f"{s['mujoco_mean_pct']:.1f} | {s['mean_diff_pp']:+.1f} | "
              f"{s['mean_abs_diff_pp']:.1f} | {s['max_abs_diff_pp']:.1f} | {corr} |")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"contact": contact,
                       "cells": [dict(zip(("object", "method", "backend_pct", "mujoco_pct"), r))
                                 for r in rows], "summary": summary,
                       "backend": args.backend, "mujoco": args.mujoco}, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
