"""The baselines' lane overlap per object: the smallest ``policy.overlap`` whose plan reaches the
target coverage, i.e. the shortest zigzag (spiral) that does.

    python -m benchmarks.paper.tune_baselines [--objects bowl1 ...] [--methods zigzag spiral]
        [--contact mujoco] [--target 0.95] [--json FILE] [--write-conf] [--resume]
        [--grid 0.0 0.1 ...] [--tol 0.025] [--start X | --start-from RECORD]
        [--set KEY=VALUE ...]

A lane (a spiral turn) wipes a band narrower than the sponge's long edge, and how much narrower
depends on the object's curvature and the press, so the overlap of two neighbouring lanes is
tuned per object in the contact backend of record. For each (object, method), each trial is one
episode of :func:`cpp_rl.evaluate.evaluate` (the loop of ``python -m cpp_rl.plan``, the whole
plan run) with ``policy.overlap`` set; the cell's config is composed as
``benchmarks/paper/results_table.py`` composes it (:func:`overrides_for`). Coverage and path
length both grow with the overlap, so :func:`search_overlap` scans an increasing grid
(``--grid``, default 0.0, 0.1, ..., 0.7), stops at the first overlap that reaches
``--target``, then bisects between it and the last that did not, down to an interval of
``--tol``; the chosen overlap is the smallest that reached the target. ``--start`` (or
``--start-from`` a record, e.g. one measured in the fast ``footprint`` backend) begins the scan
nearer the answer and walks the grid down or up from there (:func:`search_overlap`). A trial
ending in a ``sim_failure`` (the stability guard) counts as not reaching it and is reported. A
cell where no grid value reaches the target has no chosen overlap.

Writes ``--json`` (default ``benchmarks/records/tune_baselines_<contact>.json``) after every
trial: the settings, and per (object, method) every trial (overlap, coverage, path length,
steps, stop reason, sim failure) and the chosen one. Cells of other objects or methods already in
the file are kept, so one object is rerun alone with ``--objects``; ``--resume`` reuses the
file's trials measured with the same contact, overrides and simulation code. ``--write-conf``
writes each chosen overlap into ``conf/object/<object>.yaml``'s ``baselines:`` block (only that
block is edited), where ``policy.overlap: null`` (the default) picks it up:
``python -m cpp_rl.plan object=bowl4 policy=zigzag`` plans with it, an explicit
``policy.overlap=...`` still wins.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import re
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Callable, Optional, Sequence

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

from tqdm import tqdm  # noqa: E402

from benchmarks.common import git_commit  # noqa: E402
from benchmarks.paper.results_table import (OBJECTS, code_version, contact_backends,  # noqa: E402
                                            get_geometry, overrides_for)
from cpp_rl.config import CONF_DIR, compose  # noqa: E402
from cpp_rl.errors import ConfigError  # noqa: E402

log = logging.getLogger("tune_baselines")

RECORDS = Path(__file__).resolve().parents[1] / "records"
METHODS = ["zigzag", "spiral"]
GRID = [round(0.1 * i, 6) for i in range(8)]  # 0.0, 0.1, ..., 0.7
TOL = 0.025
# What a trial records of the episode's metrics (cpp_rl.evaluate.Episode.metrics).
TRIAL_KEYS = ("coverage", "path_length_m", "n_steps", "length_to_90_m", "length_to_95_m",
              "s_dgamma_rad", "stop_reason", "sim_failure", "failure_cause", "failure_detail",
              "wall_time_s")


# ------------------------------------------------------------------------------- search
def reaches(row: dict, target: float) -> bool:
    """A trial reaches ``target`` when its final coverage does, without a sim failure."""
    return not row.get("sim_failure") and row["coverage"] >= target - 1e-12


def search_overlap(trial: Callable[[float], dict], target: float,
                   grid: Sequence[float] = GRID, tol: Optional[float] = TOL,
                   on_trial: Optional[Callable[[dict], None]] = None,
                   start: Optional[float] = None) -> dict:
    """The smallest overlap whose trial reaches ``target`` coverage.

    Scans ``grid`` (increasing) up to the first value that reaches the target, then (``tol``
    not None) bisects between the last value that did not and that one while they lie more
    than ``tol`` apart. With ``start``, the scan begins at the grid value nearest it and walks
    down the grid while the target is reached, up while it is not: the same bracket as the scan
    from the grid's start where coverage grows with the overlap, in fewer trials when the start
    lies near the answer.

    Parameters
    ----------
    trial : callable
        ``trial(overlap) -> dict`` with at least ``coverage`` (final fraction) and
        ``sim_failure``; called once per overlap tried, in order.
    target : float
        Coverage fraction to reach.
    grid : increasing sequence of float
    tol : float or None
        Width of the bracket the bisection stops at; None: the grid only.
    on_trial : callable or None
        Called with each trial's row (``overlap`` and ``reached`` added) once it is run.
    start : float or None
        Where the scan begins (None: the grid's first value).

    Returns
    -------
    dict
        ``overlap`` (the chosen value, None when no grid value reaches the target),
        ``chosen`` (its trial row), ``trials`` (every row in the order run, each with
        ``overlap`` and ``reached``), ``sim_failures`` (how many trials failed).
    """
    grid = [float(g) for g in grid]
    if not grid or any(b <= a for a, b in zip(grid, grid[1:])):
        raise ConfigError(f"the overlap grid must be a non-empty increasing list, got {grid}")
    if tol is not None and not tol > 0:
        raise ConfigError(f"the bisection tolerance must be positive, got {tol}")
    trials: list[dict] = []

    def run(overlap: float) -> bool:
        row = dict(trial(overlap))
        row["overlap"] = overlap
        row["reached"] = reaches(row, target)
        trials.append(row)
        if on_trial is not None:
            on_trial(row)
        return row["reached"]

    lo = hi = None
    i = 0 if start is None else min(range(len(grid)), key=lambda k: abs(grid[k] - start))
    if i > 0 and run(grid[i]):  # walk down to the first value below that does not reach it
        hi = grid[i]
        for g in reversed(grid[:i]):
            if not run(g):
                lo = g
                break
            hi = g
    else:
        if i > 0:
            lo = grid[i]
            i += 1
        for g in grid[i:]:
            if run(g):
                hi = g
                break
            lo = g
    if hi is not None and lo is not None and tol is not None:
        while hi - lo > tol + 1e-9:
            mid = round(0.5 * (lo + hi), 6)
            if run(mid):
                hi = mid
            else:
                lo = mid
    chosen = None if hi is None else next(t for t in trials if t["overlap"] == hi)
    return {"overlap": hi, "chosen": chosen, "trials": trials,
            "sim_failures": sum(bool(t.get("sim_failure")) for t in trials)}


def episode_trial(cfg, geometry, overlap: float, backend=None) -> dict:
    """One episode of ``cfg``'s policy with ``policy.overlap = overlap`` through
    :func:`cpp_rl.evaluate.evaluate` (the whole plan): the :data:`TRIAL_KEYS` of its metrics."""
    from cpp_rl.evaluate import evaluate
    from cpp_rl.policies import make_policy

    tcfg = replace(cfg, policy=replace(cfg.policy, overlap=float(overlap)))
    episode = evaluate(make_policy(tcfg), geometry, tcfg, backend, seed=tcfg.seed)
    m = episode.metrics(geometry, tcfg)
    return {k: m.get(k) for k in TRIAL_KEYS}


# ------------------------------------------------------------------------------- records
def settings_key(cell: dict) -> tuple:
    """What a cached trial must share with a new one to stand for it."""
    return (cell.get("contact"), tuple(cell.get("overrides") or ()), cell.get("sim_digest"))


def load_record(path: Path) -> dict:
    if not path.is_file():
        return {"cells": []}
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise ConfigError(f"--json {path} is not a JSON record of this benchmark ({err}); give "
                          f"another file or remove it") from err
    if not isinstance(data, dict) or not isinstance(data.get("cells"), list):
        raise ConfigError(f"--json {path} is not a record of this benchmark (no 'cells' list); "
                          f"give another file or remove it")
    return data


def save_record(path: Path, record: dict) -> None:
    from cpp_rl.io import atomic_file

    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_file(path) as tmp:
        tmp.write_text(json.dumps(record, indent=2) + "\n")


def put_cell(record: dict, cell: dict) -> None:
    """Replace (or add) the record's cell of the same object, method and contact."""
    key = (cell["object"], cell["method"], cell["contact"])
    cells = [c for c in record["cells"] if (c["object"], c["method"], c["contact"]) != key]
    record["cells"] = cells + [cell]


# ------------------------------------------------------------------------------- conf
def object_yaml(obj: str) -> Path:
    return CONF_DIR / "object" / f"{obj}.yaml"


def format_entry(method: str, cell: dict) -> str:
    c = cell["chosen"]
    return (f"  {method}: {{overlap: {round(float(cell['overlap']), 6)!r}}}  # {cell['contact']}: "
            f"{100 * c['coverage']:.1f} %, {c['path_length_m']:.2f} m, {c['n_steps']} steps")


def write_baselines(text: str, entries: dict[str, str], header: str) -> str:
    """``text`` (an object's YAML) with its ``baselines:`` block holding ``entries``
    (``{method: line}``, each line a complete ``  method: {...}`` entry), the other methods'
    entries of the block kept as they are; the block is appended when there is none. Nothing
    outside the block changes."""
    import yaml

    lines = text.splitlines()
    start = next((i for i, ln in enumerate(lines) if re.match(r"baselines\s*:", ln)), None)
    if start is None:  # appended after the last non-blank line
        while lines and not lines[-1].strip():
            lines.pop()
        start = end = len(lines)
        old, kept = {}, []
    else:
        end = start + 1
        while end < len(lines) and (lines[end].startswith((" ", "\t")) or not lines[end].strip()):
            end += 1
        while end > start + 1 and not lines[end - 1].strip():
            end -= 1
        block = "\n".join(lines[start:end])
        old = (yaml.safe_load(block) or {}).get("baselines") or {}
        if not isinstance(old, dict):
            raise ConfigError(f"the 'baselines:' block of the object file is not a mapping; fix "
                              f"it by hand ({block!r})")
        kept = lines[start + 1:end]
    out_block = [header]
    own = {m: ln for m in old for ln in kept if re.match(rf"\s+{re.escape(m)}\s*:", ln)}
    for m in old:
        if m in entries:
            out_block.append(entries[m])
        elif m in own and re.match(rf"\s+{re.escape(m)}\s*:\s*\{{.*\}}", own[m]):
            out_block.append(own[m])  # a one-line entry, kept with its comment
        else:
            out_block.append(f"  {m}: {json.dumps(old[m])}")
    out_block += [entries[m] for m in entries if m not in old]
    new = lines[:start] + out_block + lines[end:]
    result = "\n".join(new) + "\n"
    parsed = yaml.safe_load(result)["baselines"]  # the block must read back as written
    for m in entries:
        if m not in parsed or "overlap" not in parsed[m]:
            raise ConfigError(f"writing the baselines block went wrong for {m}: {parsed}")
    return result


def write_conf(cells: list[dict], target: float) -> list[Path]:
    """Write each cell's chosen overlap into its object's YAML (cells without one are left
    out). Returns the files written."""
    from cpp_rl.io import atomic_file

    by_obj: dict[str, dict[str, str]] = {}
    for cell in cells:
        if cell["overlap"] is not None:
            by_obj.setdefault(cell["object"], {})[cell["method"]] = format_entry(cell["method"],
                                                                                 cell)
    header = (f"baselines:  # smallest policy.overlap reaching {100 * target:g} % coverage "
              f"(benchmarks/paper/tune_baselines.py)")
    written = []
    for obj, entries in by_obj.items():
        path = object_yaml(obj)
        text = write_baselines(path.read_text(), entries, header)
        with atomic_file(path) as tmp:
            tmp.write_text(text)
            os.chmod(tmp, path.stat().st_mode & 0o777)
        written.append(path)
    return written


# ------------------------------------------------------------------------------- report
def table(cells: list[dict], target: float) -> str:
    head = (f"| object | method | overlap | coverage % | length m | steps | trials | "
            f"sim failures |\n|---|---|---|---|---|---|---|---|")
    rows = []
    for c in cells:
        ch = c["chosen"]
        if ch is None:
            best = max(c["trials"], key=lambda t: t["coverage"])
            rows.append(f"| {c['object']} | {c['method']} | none reaches {100 * target:g} % "
                        f"(best {100 * best['coverage']:.1f} % at {best['overlap']:g}) | | | | "
                        f"{len(c['trials'])} | {c['sim_failures']} |")
        else:
            rows.append(f"| {c['object']} | {c['method']} | {c['overlap']:g} | "
                        f"{100 * ch['coverage']:.1f} | {ch['path_length_m']:.3f} | "
                        f"{ch['n_steps']} | {len(c['trials'])} | {c['sim_failures']} |")
    return "\n".join([head] + rows)


def trial_line(obj: str, method: str, row: dict) -> str:
    fail = f" sim_failure {row['failure_cause']}" if row.get("sim_failure") else ""
    return (f"{obj:8s} {method:7s} overlap {row['overlap']:.4g}: {100 * row['coverage']:.1f} % "
            f"{row['path_length_m']:.3f} m {row['n_steps']} steps "
            f"({row['wall_time_s']:.0f} s){fail}{' *' if row['reached'] else ''}")


# ------------------------------------------------------------------------------- main
def cell_settings(obj: str, method: str, args) -> dict:
    return {"object": obj, "method": method, "contact": args.contact, "overrides": args.set,
            "target": args.target, "grid": args.grid, "tol": args.tol,
            "sim_digest": args.code["sim_digest"], "commit": args.code.get("commit")}


def tune_cell(obj: str, method: str, args, geometries: dict, cached: dict,
              on_trial: Callable[[dict], None]) -> dict:
    """Search one (object, method); ``cached``: ``{overlap: row}`` of earlier trials."""
    from cpp_rl.evaluate import make_backend

    cfg = compose(overrides_for(obj, method, args.contact, None, args.set))
    geometry = get_geometry(cfg, geometries)
    backend = None
    t0 = time.time()

    def trial(overlap: float) -> dict:
        nonlocal backend
        key = f"{overlap:.6f}"
        if key in cached:
            return {k: cached[key].get(k) for k in TRIAL_KEYS}
        if backend is None:  # built once per cell; evaluate resets it at each episode
            backend = make_backend(cfg, geometry)
        return episode_trial(cfg, geometry, overlap, backend)

    start = args.starts.get((obj, method), args.start)
    found = search_overlap(trial, args.target, args.grid, args.tol, on_trial, start)
    return cell_settings(obj, method, args) | {
        "start": start, "complete": True, "overlap": found["overlap"], "chosen": found["chosen"],
        "sim_failures": found["sim_failures"], "trials": found["trials"],
        "time_s": time.time() - t0}


def main(argv=None) -> int:
    from cpp_rl.cli import fail

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--objects", nargs="+", default=OBJECTS)
    p.add_argument("--methods", nargs="+", default=METHODS, choices=METHODS)
    p.add_argument("--contact", default="mujoco", choices=contact_backends(),
                   help="a contact config (conf/contact/); default %(default)s")
    p.add_argument("--target", type=float, default=0.95, help="coverage fraction to reach")
    p.add_argument("--grid", type=float, nargs="+", default=GRID,
                   help="increasing overlaps scanned (default 0.0 0.1 ... 0.7)")
    p.add_argument("--tol", type=float, default=TOL,
                   help="bisect down to this bracket (default %(default)s)")
    p.add_argument("--start", type=float, default=None,
                   help="begin the scan at the grid value nearest this (default: the first)")
    p.add_argument("--start-from", default=None, metavar="RECORD",
                   help="begin each cell's scan at its chosen overlap in this record (e.g. "
                        "one measured with --contact footprint); --start where it has none")
    p.add_argument("--json", default=None,
                   help="record (default benchmarks/records/tune_baselines_<contact>.json)")
    p.add_argument("--resume", action="store_true",
                   help="reuse the record's trials of the same contact, overrides and sim code")
    p.add_argument("--write-conf", action="store_true",
                   help="write the chosen overlaps into conf/object/<object>.yaml (baselines:)")
    p.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE",
                   help="extra config overrides for every trial (not policy.overlap)")
    p.add_argument("--no-progress", action="store_true")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    try:
        if not 0.0 < args.target <= 1.0:
            raise ConfigError(f"--target {args.target} is a coverage fraction; give one in "
                              f"(0, 1], e.g. --target 0.95")
        if any(s.split("=")[0].lstrip("+~") == "policy.overlap" for s in args.set):
            raise ConfigError("--set policy.overlap: the overlap is what this benchmark "
                              "searches; leave it out (use --grid to choose the values tried)")
        if any(not 0.0 <= g < 1.0 for g in args.grid):
            raise ConfigError(f"--grid {args.grid}: overlaps lie in [0, 1)")
        for obj in args.objects:
            if not object_yaml(obj).is_file():
                raise ConfigError(f"--objects {obj}: no conf/object/{obj}.yaml")
        args.code = code_version() | {"commit": git_commit()}
        path = Path(args.json or RECORDS / f"tune_baselines_{args.contact}.json")
        record = load_record(path)
        args.starts = {}
        if args.start_from:
            prior = load_record(Path(args.start_from))
            args.starts = {(c["object"], c["method"]): c["overlap"] for c in prior["cells"]
                           if c.get("overlap") is not None}
        search_overlap(lambda o: {"coverage": 1.0}, args.target, args.grid, args.tol)  # checks
    except ConfigError as err:
        fail(str(err))
    me = {"contact": args.contact, "overrides": args.set, "sim_digest": args.code["sim_digest"]}
    old = {(c["object"], c["method"]): c for c in record["cells"]
           if args.resume and settings_key(c) == settings_key(me)}
    record.update({"contact": args.contact, "target": args.target, "grid": args.grid,
                   "tol": args.tol, "overrides": args.set, "code": args.code})
    geometries: dict = {}
    done: list[dict] = []
    todo = [(o, m) for o in args.objects for m in args.methods]
    bar = tqdm(todo, desc="tune", unit="cell", disable=args.no_progress, file=sys.stderr)
    t0 = time.time()
    for obj, method in bar:
        bar.set_postfix_str(f"{obj}/{method}")
        prev = old.get((obj, method))
        cached = {f"{t['overlap']:.6f}": t for t in prev["trials"]} if prev else {}
        partial = cell_settings(obj, method, args) | {
            "complete": False, "overlap": None, "chosen": None, "sim_failures": 0,
            "trials": list(cached.values())}

        def on_trial(row, obj=obj, method=method, partial=partial):
            bar.set_postfix_str(f"{obj}/{method} overlap {row['overlap']:g}: "
                                f"{100 * row['coverage']:.1f} %")
            tqdm.write(trial_line(obj, method, row), file=sys.stderr)
            if f"{row['overlap']:.6f}" not in cached:  # kept at once: a rerun resumes here
                partial["trials"].append(row)
                put_cell(record, partial)
                save_record(path, record)

        try:
            cell = tune_cell(obj, method, args, geometries, cached, on_trial)
        except ConfigError as err:
            fail(f"{obj}/{method}: {err}")
        done.append(cell)
        put_cell(record, cell)
        record["run_time_s"] = time.time() - t0
        save_record(path, record)
        if cell["sim_failures"]:
            log.warning("%s/%s: %d of %d trials ended in a sim failure (%s)", obj, method,
                        cell["sim_failures"], len(cell["trials"]),
                        ", ".join(f"{t['overlap']:g}: {t['failure_cause']}"
                                  for t in cell["trials"] if t.get("sim_failure")))
        if cell["overlap"] is None:
            log.warning("%s/%s: no overlap of %s reaches %.0f %% coverage", obj, method,
                        args.grid, 100 * args.target)
    print(table(done, args.target))
    print(f"record: {path}")
    if args.write_conf:
        for f in write_conf(done, args.target):
            print(f"wrote {f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
