"""Geometry pipeline benchmark: per object, faces, ROI area, build times and UV distortion.

    python -m benchmarks.calibration.geometry [--objects bowl1 car_door ...]
        [--boundary square disk] [--resolution 128] [--json FILE] [--markdown FILE]

Builds every object from scratch (no cache) and prints one table row per object and boundary.
SPONGE objects need the data directory ($CPP_RL_DATA or --data-dir).
"""

from __future__ import annotations

import argparse
import logging
import sys
import time

from tqdm import tqdm

from benchmarks.common import markdown, write_outputs
from cpp_rl.config import compose, known_objects
from cpp_rl.geometry.objects import build_geometry

COLUMNS = [("object", "{}"), ("boundary", "{}"), ("n_faces", "{}"), ("roi_faces", "{}"),
           ("roi_method", "{}"), ("roi_area_m2", "{:.4f}"), ("n_holes", "{}"),
           ("clean_s", "{:.3f}"), ("roi_s", "{:.3f}"), ("map_s", "{:.3f}"), ("raster_s", "{:.3f}"),
           ("weights", "{}"), ("n_flipped", "{}"), ("area_ratio_min", "{:.2f}"),
           ("area_ratio_median", "{:.2f}"), ("area_ratio_max", "{:.2f}")]


def compact_markdown(rows: list[dict]) -> str:
    """One row per object: ROI, then weights and area-ratio range for the square and the disk."""
    by_obj: dict[str, dict[str, dict]] = {}
    for r in rows:
        by_obj.setdefault(r["object"], {})[r["boundary"]] = r
    out = ["| object | ROI faces | ROI area (cm²) | holes | ROI from | square: weights, area ratio "
           "min / median / max | disk: weights, area ratio min / median / max |",
           "|---|---|---|---|---|---|---|"]
    for name, b in by_obj.items():
        any_row = next(iter(b.values()))
        cells = []
        for shape in ("square", "disk"):
            r = b.get(shape)
            cells.append("—" if r is None else f"{r['weights']}, {r['area_ratio_min']:.2f} / "
                         f"{r['area_ratio_median']:.2f} / {r['area_ratio_max']:.1f}")
        out.append(f"| {name} | {any_row['roi_faces']} | {any_row['roi_area_m2'] * 1e4:.0f} | "
                   f"{any_row['n_holes']} | {any_row['roi_method']} | {cells[0]} | {cells[1]} |")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--objects", nargs="*", default=[o for o in known_objects() if o != "mesh"])
    p.add_argument("--boundary", nargs="*", default=["square", "disk"])
    p.add_argument("--resolution", type=int, default=128)
    p.add_argument("--data-dir", default=None)
    p.add_argument("--json", default=None, help="write the rows as JSON to this file")
    p.add_argument("--markdown", default=None, help="write the table as Markdown to this file")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    rows = []
    jobs = [(o, b) for o in args.objects for b in args.boundary]
    t0 = time.perf_counter()
    for name, boundary in tqdm(jobs, desc="geometry", unit="map", file=sys.stderr):
        cfg = compose([f"object={name}", f"uv={boundary}",
                       f"uv.resolution={args.resolution}"])
        g = build_geometry(cfg.object, cfg.uv, args.data_dir or cfg.data_dir, use_cache=False)
        rows.append({k: g.info.get(k) for k, _ in COLUMNS}
                    | {"build_seconds": g.info["build_seconds"]})
    table = markdown(rows, COLUMNS) + "\n\n" + compact_markdown(rows)
    print(table)
    print(f"\n{len(rows)} maps in {time.perf_counter() - t0:.1f} s, "
          f"R = {args.resolution}, flips total {sum(r['n_flipped'] for r in rows)}")
    write_outputs(rows, table, args.json, args.markdown)
    return 0


if __name__ == "__main__":
    sys.exit(main())
