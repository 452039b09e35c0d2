"""The paper's Tables I and II: every method on the ten SPONGE objects, next to the published
numbers.

    python -m benchmarks.paper.results_table [--objects bowl1 ...] [--methods zigzag spiral ...]
        [--contact mujoco|footprint|flex|...] [--checkpoint CKPT] [--out DIR] [--json FILE]
        [--resume] [--set KEY=VALUE ...]

Each (object, method) cell is one episode of :func:`cpp_rl.evaluate.evaluate` (the same loop
as ``python -m cpp_rl.plan``) in the chosen contact backend (default ``mujoco``, the simulation
of record). Methods and their UV domain (as in the paper, Sec. IV-B): ``zigzag`` on the square,
``spiral`` on the disk, ``sponge`` (the SPONGE baseline, when its module and trained model are
available), ``random`` on the square (``env.max_steps`` steps, omega within
``--random-turn-deg``), ``sac`` (the learned agent: each object's shipped agent,
``policy.agent=<object>``, or the file ``--checkpoint``), ``generalist`` (the shipped
generalist, one network for every object); both stop at ``env.target_coverage`` (95 %) like
in training. A cell whose method is
not available is reported as such, not run; a cell whose simulation fails (the stability guard's
``sim_failure``) keeps the figures up to the failure, marked with a dagger.

Writes into ``DIR`` (default ``benchmarks/paper/results/<contact>``): ``table1.md`` / ``table1.csv``
(path length m, coverage %), ``table2.md`` / ``table2.csv`` (S_|dgamma| rad), ``extra.md``
(length to 90 / 95 %, coverage efficiency, steps, stop reason), ``results.json`` (every cell's
metrics, the paper's numbers, the run's settings), ``cells/<object>/<method>/`` (the
``cpp_rl.plan`` outputs: metrics.json, path.csv, episode.npz, and with ``--cell-figures``
path.png and coverage.png) and
``figures/<object>.png`` (every method's path on the object, side by side, as the paper's
Fig. 4).
"""

from __future__ import annotations

import argparse
import csv
import importlib.util
import json
import logging
import math
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

from tqdm import tqdm  # noqa: E402

from cpp_rl.config import CONF_DIR, compose  # noqa: E402
from cpp_rl.errors import CppRLError  # noqa: E402

log = logging.getLogger("results_table")

OBJECTS = [f"bowl{i}" for i in range(1, 11)]
METHODS = ["zigzag", "spiral", "sponge", "random", "sac", "generalist"]
LABELS = {"zigzag": "Zigzag", "spiral": "Spiral", "sponge": "SPONGE", "random": "Random",
          "sac": "RL (ours, per object)", "generalist": "RL (ours, generalist)"}
BOUNDARY = {"zigzag": "square", "spiral": "disk", "sponge": "square", "random": "square",
            "sac": "square", "generalist": "square"}
AGENT = {"generalist": "generalist"}  # a method that is a shipped agent (the sac policy)

# The paper's Table I (Zhang, Ma, Wu), transcribed from its LaTeX source in its object order:
# per object, (length m, coverage %) of Ours (-> sac), SPONGE, Zigzag, Spiral.
_T1 = {
    1: ((0.54, 97.0), (0.81, 89.5), (0.68, 94.1), (0.84, 93.3)),
    2: ((0.50, 98.5), (0.81, 97.3), (0.57, 98.5), (0.48, 95.8)),
    3: ((1.11, 91.0), (1.18, 92.1), (1.15, 94.4), (0.72, 97.7)),
    4: ((0.82, 95.0), (1.37, 87.6), (1.13, 98.9), (0.91, 96.7)),
    5: ((0.75, 94.0), (0.71, 94.6), (1.06, 98.7), (0.81, 95.4)),
    6: ((1.12, 90.0), (1.06, 88.5), (1.33, 90.0), (1.25, 89.7)),
    7: ((0.47, 98.0), (0.70, 96.2), (0.51, 95.8), (0.49, 98.4)),
    8: ((0.53, 99.0), (0.55, 98.7), (0.60, 98.5), (0.54, 98.1)),
    9: ((1.06, 96.0), (1.23, 97.9), (1.24, 97.9), (1.22, 95.3)),
    10: ((0.64, 96.0), (1.16, 100.0), (0.85, 91.8), (0.67, 92.1)),
}
# Its "Total" row as published (length: the sum; coverage: the mean, except Spiral's 87.0,
# whose column mean is 95.25).
_T1_TOTAL = ((7.54, 95.5), (9.57, 94.2), (9.12, 95.6), (7.94, 87.0))
_T1_ORDER = ("sac", "sponge", "zigzag", "spiral")
# Table II: S_|dgamma| of SPONGE and Ours.
_T2 = {1: (12.99, 12.15), 2: (21.50, 12.72), 3: (24.17, 14.61), 4: (23.04, 15.99),
       5: (10.45, 14.78), 6: (17.44, 11.10), 7: (13.30, 14.82), 8: (11.29, 11.50),
       9: (24.29, 13.58), 10: (29.25, 12.57)}
_T2_TOTAL = (187.73, 133.81)


def paper_numbers() -> dict:
    """``{object: {method: {"length_m", "coverage_pct", "s_dgamma_rad"}}}`` plus ``"total"``."""
    out: dict = {}
    for i, row in list(_T1.items()) + [("total", _T1_TOTAL)]:
        key = f"bowl{i}" if i != "total" else "total"
        out[key] = {m: {"length_m": L, "coverage_pct": A} for m, (L, A) in zip(_T1_ORDER, row)}
    for i, (sponge, ours) in list(_T2.items()) + [("total", _T2_TOTAL)]:
        key = f"bowl{i}" if i != "total" else "total"
        out[key]["sponge"]["s_dgamma_rad"] = sponge
        out[key]["sac"]["s_dgamma_rad"] = ours
    return out


PAPER = paper_numbers()


# ------------------------------------------------------------------------------- running
def agent_name(obj: str, method: str, checkpoint: str | None) -> str | None:
    """The shipped agent (:mod:`cpp_rl.agents`) a cell plans with: ``sac`` the object's own
    (unless ``--checkpoint`` names a file), ``generalist`` the generalist; None otherwise."""
    if method == "sac":
        return None if checkpoint else obj
    return AGENT.get(method)


def availability(method: str, checkpoint: str | None, obj: str | None = None) -> str | None:
    """None when ``method`` can run on ``obj``, else why not (shown in the tables)."""
    from cpp_rl.agents import known_agents

    name = agent_name(obj, method, checkpoint) if obj else None
    if name is not None and name not in known_agents():
        return f"no shipped agent '{name}' (cpp_rl/agents; or pass --checkpoint)"
    if method == "sac" and checkpoint and not Path(checkpoint).exists():
        return f"checkpoint {checkpoint} not found"
    module = {"sponge": "cpp_rl.policies.sponge.planner", "sac": "cpp_rl.policies.sac"}.get(method)
    if module and importlib.util.find_spec(module) is None:
        return f"{module} not implemented yet"
    return None


def overrides_for(obj: str, method: str, contact: str, checkpoint: str | None,
                  extra: list[str], random_turn_deg: float = 0.0) -> list[str]:
    policy = "sac" if method in AGENT else method
    ov = [f"object={obj}", f"policy={policy}", f"contact={contact}",
          f"uv={BOUNDARY[method]}"]
    if policy == "sac":
        name = agent_name(obj, method, checkpoint)
        ov += [f"policy.agent={name}" if name else f"policy.checkpoint={checkpoint}",
               "policy.stop_coverage=${env.target_coverage}"]
    if method == "random" and random_turn_deg:
        ov.append(f"policy.turn_step_deg={random_turn_deg}")
    return ov + list(extra)


def get_geometry(cfg, geometries: dict):
    """The geometry of ``cfg`` (object and UV settings), built once per run."""
    from cpp_rl.geometry.objects import build_geometry

    key = (cfg.object.name, cfg.uv.boundary.value, cfg.uv.resolution)
    if key not in geometries:
        geometries[key] = build_geometry(cfg.object, cfg.uv, cfg.data_dir, cfg.cache_dir,
                                         cfg.use_cache)
    return geometries[key]


def run_cell(obj: str, method: str, args, geometries: dict) -> dict:
    """Evaluate one cell, write its outputs, return its metrics (or its error)."""
    from cpp_rl.evaluate import evaluate
    from cpp_rl.io import atomic_dir
    from cpp_rl.plan import write_outputs
    from cpp_rl.policies import make_policy

    cell_dir = Path(args.out) / "cells" / obj / method
    digest = code_version()["sim_digest"]
    if args.resume and (cell_dir / "metrics.json").is_file():
        m = json.loads((cell_dir / "metrics.json").read_text())
        m.pop("config", None)
        if m.get("sim_digest") == digest:
            return {**m, "method": method}
        log.warning("%s/%s: its cell was measured with other simulation code (%s, now %s): "
                    "run again", obj, method, m.get("sim_digest"), digest)
    cfg = compose(overrides_for(obj, method, args.contact, args.checkpoint, args.set,
                                args.random_turn_deg))
    geometry = get_geometry(cfg, geometries)
    policy = make_policy(cfg)
    episode = evaluate(policy, geometry, cfg, seed=cfg.seed)
    m = {**episode.metrics(geometry, cfg), "sim_digest": digest}
    with atomic_dir(cell_dir) as tmp:
        write_outputs(tmp, geometry, episode, m, cfg, figures=args.cell_figures)
    return {**m, "method": method}


def path_figures(objects: list[str], methods: list[str], cells: dict, args,
                 geometries: dict) -> None:
    """figures/<object>.png: each available method's path on the object, side by side."""
    import numpy as np

    from cpp_rl.viz import plot_paths_grid

    out = Path(args.out)

    (out / "figures").mkdir(parents=True, exist_ok=True)
    for obj in objects:
        panels = []
        for method in methods:
            m = cells.get((obj, method))
            npz = out / "cells" / obj / method / "episode.npz"
            if not m or "error" in m or not npz.is_file():
                continue
            g = get_geometry(compose(overrides_for(obj, method, args.contact,
                                                   args.checkpoint, args.set,
                                                   args.random_turn_deg)), geometries)
            flag = "†" if m.get("sim_failure") else ""
            panels.append((g, np.load(npz)["points"],
                           f"{LABELS[method]}: {m['path_length_m']:.2f} m, "
                           f"{m['coverage_pct']:.1f} %{flag}"))
        if panels:
            plot_paths_grid(panels, out / "figures" / f"{obj}.png")


# ------------------------------------------------------------------------------- tables
def _fmt(value, fmt: str) -> str:
    return "—" if value is None or (isinstance(value, float) and math.isnan(value)) \
        else fmt.format(value)


def _cell(m: dict | None, key: str, fmt: str, scale: float = 1.0) -> str:
    if m is None:
        return "—"
    if "error" in m:
        return "n/a"
    v = m.get(key)
    return _fmt(None if v is None else v * scale, fmt) + ("†" if m.get("sim_failure") else "")


def _paper(obj: str, method: str, key: str):
    return PAPER.get(obj, {}).get(method, {}).get(key)


def _with_paper(ours: str, paper, fmt: str) -> str:
    return ours if paper is None else f"{ours} ({fmt.format(paper)})"


def _totals(objects, method, cells, key, reduce):
    vals = [cells[(o, method)].get(key) for o in objects
            if (o, method) in cells and "error" not in cells[(o, method)]]
    vals = [v for v in vals if v is not None]
    if not vals or len(vals) < len(objects):
        return None
    return reduce(vals)


def _dagger(objects, method, cells) -> str:
    """'†' when a cell of the column had a sim failure (its total includes a cut episode)."""
    return "†" if any((cells.get((o, method)) or {}).get("sim_failure") for o in objects) else ""


def build_tables(objects, methods, cells, contact, random_turn_deg: float = 0.0
                 ) -> dict[str, str]:
    """Markdown of Table I, Table II and the extra metrics."""
    notes = []
    unavailable = {m: cells[(objects[0], m)]["error"] for m in methods
                   if (objects[0], m) in cells and "error" in cells[(objects[0], m)]}
    # Table I
    head = ["object"] + [f"{LABELS[m]} {q}" for m in methods for q in ("length m", "coverage %")]
    rows = []
    for obj in objects:
        row = [obj]
        for m in methods:
            c = cells.get((obj, m))
            row.append(_with_paper(_cell(c, "path_length_m", "{:.2f}"),
                                   _paper(obj, m, "length_m"), "{:.2f}"))
            row.append(_with_paper(_cell(c, "coverage", "{:.1f}", 100.0),
                                   _paper(obj, m, "coverage_pct"), "{:.1f}"))
        rows.append(row)
    full = objects == OBJECTS
    total = ["**total** (length sum, mean coverage)"]
    for m in methods:
        L = _totals(objects, m, cells, "path_length_m", sum)
        A = _totals(objects, m, cells, "coverage", lambda v: 100 * sum(v) / len(v))
        flag = _dagger(objects, m, cells) if L is not None else ""
        total.append(_with_paper(_fmt(L, "{:.2f}") + flag, _paper("total", m, "length_m")
                                 if full else None, "{:.2f}"))
        total.append(_with_paper(_fmt(A, "{:.1f}") + flag, _paper("total", m, "coverage_pct")
                                 if full else None, "{:.1f}"))
    rows.append(total)
    t1 = _md(head, rows)
    # Table II
    head2 = ["object"] + [f"{LABELS[m]} S_abs_dgamma rad" for m in methods]
    rows2 = []
    for obj in objects:
        rows2.append([obj] + [_with_paper(_cell(cells.get((obj, m)), "s_dgamma_rad", "{:.2f}"),
                                          _paper(obj, m, "s_dgamma_rad"), "{:.2f}")
                              for m in methods])
    def total2(m):
        v = _totals(objects, m, cells, "s_dgamma_rad", sum)
        return _fmt(v, "{:.2f}") + (_dagger(objects, m, cells) if v is not None else "")

    rows2.append(["**total**"] + [
        _with_paper(total2(m), _paper("total", m, "s_dgamma_rad") if full else None, "{:.2f}")
        for m in methods])
    t2 = _md(head2, rows2)
    # Extra metrics
    head3 = ["object", "method", "steps", "length to 90 % m", "length to 95 % m",
             "coverage efficiency", "stop", "steps/s"]
    rows3 = []
    for obj in objects:
        for m in methods:
            c = cells.get((obj, m))
            if c is None or "error" in c:
                continue
            stop = c["stop_reason"] + (f" ({c['failure_cause']})" if c.get("sim_failure")
                                       else "")
            rows3.append([obj, m, str(c["n_steps"]), _fmt(c["length_to_90_m"], "{:.2f}"),
                          _fmt(c["length_to_95_m"], "{:.2f}"),
                          _fmt(c["coverage_efficiency"], "{:.2f}"), stop,
                          _fmt(c.get("steps_per_s"), "{:.0f}")])
    t3 = _md(head3, rows3)
    t4 = equal_coverage(objects, methods, cells)
    failed = any(c.get("sim_failure") for c in cells.values())
    notes.append(f"Measured with the `{contact}` contact backend; in parentheses the paper's "
                 f"published number (its Tables I-II, Objects 1-10 = bowl1-bowl10; its 'Ours' "
                 f"is the RL row).")
    if failed:
        order = {k: i for i, k in enumerate((o, m) for o in objects for m in methods)}
        notes.append("† the simulation's stability guard fired (`sim_failure`: "
                      + ", ".join(f"{o}/{m}: {c['failure_cause']}" for (o, m), c in
                                  sorted(cells.items(), key=lambda kv: order.get(kv[0], 0))
                                  if c.get("sim_failure"))
                      + "): the figures are those up to the failure; a total with † "
                      "includes such a cut episode.")
    if "random" in methods:
        notes.append(f"Random: uniform omega in +-{random_turn_deg or 45:g} degrees a step, "
                     f"env.speed a step, for env.max_steps steps.")
    for m, why in unavailable.items():
        notes.append(f"{LABELS[m]}: not run, {why}.")
    if full:
        notes.append("The paper's Spiral coverage total (87.0) is as published; its column "
                     "mean is 95.25.")
    notes.append("Totals are shown only for methods with a value on every object.")
    foot = "\n".join(f"- {n}" for n in notes)
    return {"table1": f"Table I: total path length (m) and coverage (%)\n\n{t1}\n\n{foot}\n",
            "table2": f"Table II: summed yaw change S_|Δγ| (rad)\n\n{t2}\n\n{foot}\n",
            "extra": f"Further metrics\n\n{t3}\n" + (f"\n{t4}\n" if t4 else "")}


def equal_coverage(objects, methods, cells) -> str:
    """Markdown: every method's length to 95 % per object (— not reached), and for each RL
    method (``sac``, ``generalist``) every method's lengths to 95 % summed over the objects that
    RL method reaches it on (the comparison at equal coverage); "" without an RL method."""
    rl = [m for m in ("sac", "generalist") if m in methods]
    if not rl:
        return ""

    def l95(o, m):
        c = cells.get((o, m)) or {}
        return None if "error" in c or c.get("sim_failure") else c.get("length_to_95_m")

    shown = [m for m in methods if m != "random"]
    rows = [[o] + [_fmt(l95(o, m), "{:.2f}") for m in shown] for o in objects]
    for r in rl:
        reached = [o for o in objects if l95(o, r) is not None]
        sums = {m: sum(l95(o, m) for o in reached) if all(l95(o, m) is not None
                                                            for o in reached) else None
                for m in shown}
        label = f"**sum over the {len(reached)} objects {LABELS[r]} reaches**"
        rows.append([label] + [_fmt(sums[m], "{:.2f}") + (
            "" if m == r or sums[m] is None or not sums[r] else f" ({sums[r] / sums[m]:.2f}x)")
            for m in shown])
    head = ["object"] + [f"{LABELS[m]} length to 95 % m" for m in shown]

    def turn(o, m):
        c = cells.get((o, m)) or {}
        return None if "error" in c or c.get("sim_failure") else c.get("s_dgamma_rad")

    yaw_rows = []
    for r in rl:  # the yaw change of each method's whole episode on the same objects
        reached = [o for o in objects if l95(o, r) is not None]
        sums = {m: sum(turn(o, m) for o in reached) if all(turn(o, m) is not None
                                                             for o in reached) else None
                for m in shown}
        yaw_rows.append([f"**sum over the {len(reached)} objects {LABELS[r]} reaches**"] + [
            _fmt(sums[m], "{:.1f}") + ("" if m == r or not sums[m] or sums[r] is None
                                       else f" ({sums[r] / sums[m]:.2f}x)") for m in shown])
    yaw_head = ["objects"] + [f"{LABELS[m]} S_abs_dgamma rad" for m in shown]
    return ("Length to 95 % coverage (— not reached); in the sums, the RL method's length as a "
            "multiple of each method's\n\n" + _md(head, rows)
            + "\n\nS_|Δγ| of each method's episode (the agents stop at 95 %, the baselines run "
            "their whole plans) summed over the same objects; the RL method's as a multiple of "
            "each method's\n\n" + _md(yaw_head, yaw_rows))


def _md(head: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def write_csv(path: Path, objects, methods, cells, keys: list[tuple[str, str, float]]) -> None:
    """Wide CSV: per object, per method and metric the measured value, the paper's value and
    the sim_failure flag (empty where none)."""
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        head = ["object"]
        for m in methods:
            for key, pkey, _ in keys:
                head += [f"{m}_{key}", f"{m}_{key}_paper"]
            head += [f"{m}_sim_failure", f"{m}_note"]
        w.writerow(head)
        for obj in objects:
            row = [obj]
            for m in methods:
                c = cells.get((obj, m)) or {}
                for key, pkey, scale in keys:
                    v = None if "error" in c else c.get(key)
                    row += ["" if v is None else f"{v * scale:.6g}",
                            "" if _paper(obj, m, pkey) is None else _paper(obj, m, pkey)]
                row += [c.get("failure_cause") or "" if c.get("sim_failure") else "",
                        c.get("error", "")]
            w.writerow(row)


def code_version() -> dict:
    """Where the package was imported from and a digest of the simulation's code and configs
    (``cpp_rl/sim``, ``cpp_rl/contact``, ``conf/contact``, ``conf/sponge``), so a table can be
    matched to the simulation it was measured with."""
    import hashlib

    import cpp_rl

    root = Path(cpp_rl.__file__).resolve().parents[1]
    h = hashlib.sha256()
    files = sorted([*root.glob("cpp_rl/sim/*.py"), *root.glob("cpp_rl/contact/**/*.py"),
                    *root.glob("conf/contact/*.yaml"), *root.glob("conf/sponge/*.yaml")])
    for f in files:
        h.update(f.relative_to(root).as_posix().encode() + b"\0" + f.read_bytes() + b"\0")
    return {"package": str(root), "sim_digest": h.hexdigest()[:16], "files": len(files)}


def reuse_cells(path: str | None, objects, methods, contact: str) -> dict:
    """``{(object, method): metrics}`` of the cells of the results.json at ``path`` among
    ``objects`` x ``methods`` (none when ``path`` is None); its backend must be ``contact``."""
    if not path:
        return {}
    try:
        old = json.loads(Path(path).read_text())
    except (OSError, ValueError) as err:
        raise SystemExit(f"error: --reuse {path}: cannot read it as a results.json ({err})")
    if old.get("contact") != contact:
        raise SystemExit(f"error: --reuse {path} was measured with --contact "
                         f"{old.get('contact')}, this run is {contact}")
    cells = {(c["object"], c.get("method", c["policy"])): c for c in old.get("cells", [])
             if "error" not in c}
    return {k: {**c, "method": k[1]} for k, c in cells.items()
            if k[0] in objects and k[1] in methods}


def contact_backends() -> list[str]:
    """The contact configs of ``conf/contact/``: what ``--contact`` takes."""
    return sorted(p.stem for p in (CONF_DIR / "contact").glob("*.yaml"))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--objects", nargs="+", default=OBJECTS)
    p.add_argument("--methods", nargs="+", default=METHODS, choices=METHODS)
    p.add_argument("--contact", default="mujoco", choices=contact_backends(),
                   help="a contact config (conf/contact/); default %(default)s")
    p.add_argument("--checkpoint", default=None,
                   help="a training checkpoint for the sac row on every object (default: each "
                        "object's shipped agent, policy.agent=<object>)")
    p.add_argument("--out", default=None, help="output folder (benchmarks/paper/results/<contact>)")
    p.add_argument("--json", default=None, help="also write results.json here")
    p.add_argument("--resume", action="store_true",
                   help="reuse finished cells in --out measured with this simulation code")
    p.add_argument("--reuse", default=None, metavar="RESULTS_JSON",
                   help="take the cells this results.json holds instead of running them (e.g. "
                        "the baselines of an earlier table beside a new RL row); its code "
                        "version is kept with them")
    p.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE",
                   help="extra config overrides for every cell (e.g. env.max_steps=300)")
    p.add_argument("--random-turn-deg", type=float, default=15.0,
                   help="random: omega bound in degrees a step (0: env.max_turn_deg = 45; "
                        "MuJoCo's 30-degree tracking guard trips at 45)")
    p.add_argument("--cell-figures", action="store_true",
                   help="also draw each cell's path.png and coverage.png (6 MB a table)")
    p.add_argument("--no-progress", action="store_true")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    args.out = args.out or str(Path(__file__).resolve().parent / "results" / args.contact)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    cells: dict = {}
    geometries: dict = {}
    reused = reuse_cells(args.reuse, args.objects, args.methods, args.contact)
    cells.update(reused)
    todo = [(o, m) for o in args.objects for m in args.methods if (o, m) not in reused]
    t0 = time.time()
    bar = tqdm(todo, desc="cells", unit="cell", disable=args.no_progress, file=sys.stderr)
    for obj, method in bar:
        bar.set_postfix_str(f"{obj}/{method}")
        why = availability(method, args.checkpoint, obj)
        if why is not None:
            cells[(obj, method)] = {"object": obj, "policy": method, "method": method,
                                    "error": why}
            continue
        try:
            cells[(obj, method)] = run_cell(obj, method, args, geometries)
        except CppRLError as err:  # e.g. a SPONGE model that is not trained yet
            cells[(obj, method)] = {"object": obj, "policy": method, "method": method,
                                    "error": str(err)}
            log.warning("%s/%s: %s", obj, method, err)
        c = cells[(obj, method)]
        if "error" not in c:
            tqdm.write(f"{obj:8s} {method:7s} {c['path_length_m']:.3f} m "
                       f"{100 * c['coverage']:.1f} % S|dg| {c['s_dgamma_rad']:.2f} "
                       f"{c['n_steps']} steps {c['stop_reason']}"
                       f"{' ' + str(c['failure_cause']) if c.get('sim_failure') else ''} "
                       f"({c['wall_time_s']:.0f} s)", file=sys.stderr)
    path_figures(args.objects, args.methods, cells, args, geometries)
    tables = build_tables(args.objects, args.methods, cells, args.contact, args.random_turn_deg)
    for name, text in tables.items():
        (out / f"{name}.md").write_text(text)
    write_csv(out / "table1.csv", args.objects, args.methods, cells,
              [("path_length_m", "length_m", 1.0), ("coverage_pct", "coverage_pct", 1.0)])
    write_csv(out / "table2.csv", args.objects, args.methods, cells,
              [("s_dgamma_rad", "s_dgamma_rad", 1.0)])
    result = {"contact": args.contact, "code": code_version(),
              "objects": args.objects, "methods": args.methods,
              "checkpoint": args.checkpoint, "overrides": args.set,
              "reused": ({"file": args.reuse, "code": json.loads(Path(args.reuse).read_text())
                          .get("code"), "cells": sorted(f"{o}/{m}" for o, m in reused)}
                         if reused else None),
              "random_turn_deg": args.random_turn_deg,
              "run_time_s": time.time() - t0,
              "episodes_time_s": sum(c.get("wall_time_s", 0.0) for c in cells.values()),
              "paper": PAPER,
              "cells": [c for c in cells.values()]}
    for path in [out / "results.json"] + ([Path(args.json)] if args.json else []):
        path.write_text(json.dumps(result, indent=2) + "\n")
    print(tables["table1"])
    print(tables["table2"])
    return 0


if __name__ == "__main__":
    sys.exit(main())
