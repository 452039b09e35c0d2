"""The generalist on shapes it never saw, against zigzag and spiral, in the simulation of record.

    python -m benchmarks.paper.zero_shot [--contact mujoco] [--methods generalist zigzag spiral]
        [--objects car_door torso_back window saddle mesh] [--out DIR] [--json FILE] [--resume]

The shipped generalist (``policy.agent=generalist``, trained on bowl1-10 and the procedural
bowl, plate, disk plate and wavy patch) plans the procedural car door, human back, window frame
and saddle, and a user mesh read through ``object=mesh``: a 120-degree sector of a cylinder of
radius 20 cm and length 30 cm (a drum, or a pipe's outside), written as an OBJ file by this
script. Each cell is one episode of :mod:`benchmarks.paper.results_table` (the generalist stops
at ``env.target_coverage`` or after ``--max-steps``; zigzag and spiral run their whole plans
with each object's tuned overlap, ``object.baselines``, where
:mod:`benchmarks.paper.tune_baselines` wrote one, else the default). Writes ``DIR/zero_shot.md`` and ``DIR/zero_shot.json`` (and
each run's results_table outputs under ``DIR/procedural`` and ``DIR/mesh/<method>``).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from benchmarks.common import git_commit, markdown
from benchmarks.paper import results_table as rt

OBJECTS = ["car_door", "torso_back", "window", "saddle", "mesh"]
METHODS = ["generalist", "zigzag", "spiral"]


def write_drum(path: Path, radius: float = 0.2, length: float = 0.3, angle_deg: float = 120.0,
               n_theta: int = 48, n_len: int = 40) -> Path:
    """An open cylinder sector (axis along x, the sector's middle facing +z) as an OBJ file."""
    import numpy as np
    import trimesh

    th = np.radians(np.linspace(-angle_deg / 2, angle_deg / 2, n_theta))
    xs = np.linspace(-length / 2, length / 2, n_len)
    T, X = np.meshgrid(th, xs, indexing="ij")
    verts = np.stack([X, radius * np.sin(T), radius * np.cos(T)], -1).reshape(-1, 3)
    idx = np.arange(n_theta * n_len).reshape(n_theta, n_len)
    a, b = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel()
    c, d = idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    faces = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    mesh = trimesh.Trimesh(verts, faces, process=False)
    if mesh.face_normals[:, 2].mean() < 0:  # the outside (the wiped side) up
        mesh.invert()
    path.parent.mkdir(parents=True, exist_ok=True)
    mesh.export(path)
    return path


def mesh_overlaps(record: str | None) -> dict[str, float]:
    """``{method: overlap}`` chosen for the object ``mesh`` in a tune_baselines record."""
    if not record:
        return {}
    cells = json.loads(Path(record).read_text())["cells"]
    return {c["method"]: c["overlap"] for c in cells
            if c["object"] == "mesh" and c.get("overlap") is not None}


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--contact", default="mujoco")
    p.add_argument("--objects", nargs="+", default=OBJECTS)
    p.add_argument("--methods", nargs="+", default=METHODS, choices=rt.METHODS)
    p.add_argument("--out", default=str(Path(__file__).resolve().parent / "results" /
                                        "zero_shot"))
    p.add_argument("--json", default=None, help="also write the result here")
    p.add_argument("--resume", action="store_true", help="reuse finished cells in --out")
    p.add_argument("--max-steps", type=int, default=3000,
                   help="an episode's step limit (policy.max_steps; the car door's zigzag "
                        "takes about 1,300 steps, more than env.max_steps)")
    p.add_argument("--tuned", default=None, metavar="RECORD",
                   help="a tune_baselines record holding the user mesh's overlaps (object "
                        "mesh, tuned with --set object.path=DIR/mesh/drum.obj)")
    p.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE")
    p.add_argument("--no-progress", action="store_true")
    args = p.parse_args(argv)
    out = Path(args.out)
    flags = ["--contact", args.contact, *["--resume"] * args.resume,
             *["--no-progress"] * args.no_progress]
    extra = [f"policy.max_steps={args.max_steps}", *args.set]
    runs = []
    procedural = [o for o in args.objects if o != "mesh"]
    if procedural:
        rt.main(["--objects", *procedural, "--methods", *args.methods, "--out",
                 str(out / "procedural"), *flags, "--set", *extra])
        runs.append(out / "procedural")
    if "mesh" in args.objects:  # a user mesh has no conf/object preset to hold its overlaps
        drum = write_drum(out / "mesh" / "drum.obj")
        tuned = mesh_overlaps(args.tuned)
        for m in args.methods:
            ov = [f"policy.overlap={tuned[m]}"] if m in tuned else []
            rt.main(["--objects", "mesh", "--methods", m, "--out", str(out / "mesh" / m),
                     *flags, "--set", f"object.path={drum}", *ov, *extra])
            runs.append(out / "mesh" / m)
    cells = {}
    for folder in runs:
        for c in json.loads((folder / "results.json").read_text())["cells"]:
            cells[(c["object"], c.get("method", c["policy"]))] = c

    def fmt(c: dict | None) -> str:
        if c is None or "error" in c:
            return "n/a" if c else "—"
        dag = "†" if c.get("sim_failure") else ""
        return (f"{c['path_length_m']:.2f} m / {100 * c['coverage']:.1f} % / "
                f"{c['s_dgamma_rad']:.1f} rad{dag}")

    rows = [{"object": obj, **{rt.LABELS[m]: fmt(cells.get((obj, m))) for m in args.methods}}
            for obj in args.objects]
    table = markdown(rows, [("object", "{}"), *[(rt.LABELS[m], "{}") for m in args.methods]])
    ahead = []
    if "generalist" in args.methods and "zigzag" in args.methods:
        for obj in args.objects:
            g, z = cells.get((obj, "generalist")), cells.get((obj, "zigzag"))
            if g and z and "error" not in g and "error" not in z and not g.get("sim_failure"):
                # ahead: at least zigzag's coverage at the stop, or the target, on a shorter path
                reach = g["coverage"] >= min(z["coverage"], 0.95) - 1e-9
                if reach and g["path_length_m"] < z["path_length_m"]:
                    ahead.append(obj)
    text = (f"Zero-shot ({args.contact}): path length / coverage at the stop / S_|dgamma| "
            f"(† the stability guard fired)\n\n{table}\n\nThe generalist is ahead of zigzag "
            f"(as much coverage, or the 95 % target, on a shorter path) on {len(ahead)} of "
            f"{len(args.objects)}: {', '.join(ahead) or 'none'}.\n")
    (out / "zero_shot.md").write_text(text)
    result = {"contact": args.contact, "objects": args.objects, "methods": args.methods,
              "commit": git_commit(), "code": rt.code_version(), "ahead_of_zigzag": ahead,
              "cells": list(cells.values())}
    for path in [out / "zero_shot.json"] + ([Path(args.json)] if args.json else []):
        path.write_text(json.dumps(result, indent=2) + "\n")
    print(text)
    return result


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
