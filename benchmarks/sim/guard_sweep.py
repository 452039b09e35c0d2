"""Guard sweep: every policy's episode on every object in the simulation of record, and whether
its stability guard fired.

    python -m benchmarks.sim.guard_sweep [--objects bowl1 ... car_door torso_back window
        car_door_wide_window] [--policies random zigzag spiral] [--steps 300] [--seeds 1]
        [--plan-steps N] [--contact mujoco] [--json FILE] [--set KEY=VALUE ...]

Each episode is one :func:`cpp_rl.evaluate.evaluate` (the loop of ``python -m cpp_rl.plan``),
composed as ``benchmarks.paper.results_table`` composes its cells (its ``overrides_for``: the
policy's UV domain, zigzag and random on the square, spiral on the disk) in the chosen contact
backend (default ``mujoco``, the simulation of record, with its default press and guard):

- ``random``: the registered random policy, omega uniform in +-45 degrees a step
  (``policy.turn_step_deg=45``, the agent's bound), ``--steps`` steps from a random start, one
  episode per seed (``--seeds`` N: seeds ``seed`` .. ``seed + N - 1``);
- ``zigzag``, ``spiral``: the whole plan (or its first ``--plan-steps`` moves); the planners
  are deterministic, so one episode each whatever ``--seeds``.

Reported per episode: the moves run (and planned), the coverage, the stop reason, the guard's
``sim_failure`` with its cause, the step it fired at and its detail, the commanded pose
``(u, v, heading)`` there with its surface point, the surface tilt, the share of the sponge over
a hole and the turn into it, the handle's actual pose, the most inverted tetrahedra seen at
once, the presses with most of the sponge over a hole (``presses_over_holes``) and the path
points inside a hole (``points_in_holes``). A table at the end (stdout), a tqdm bar (stderr);
``--json`` writes every episode and the run's settings (the press and
sponge configs, the commit and the simulation code's digest).

Exit status: 0 when no episode failed the guard, 1 when one did (or could not run: its error is
recorded), 2 for a bad input (one line on stderr).
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys
import time
from pathlib import Path
from typing import Any, Optional

from benchmarks.paper.results_table import (  # first: it sets OMP_NUM_THREADS and MUJOCO_GL
    OBJECTS as SPONGE_OBJECTS,
    code_version,
    contact_backends,
    get_geometry,
    overrides_for,
)

import numpy as np  # noqa: E402
from tqdm import tqdm  # noqa: E402

from benchmarks.common import git_commit, markdown  # noqa: E402
from cpp_rl.cli import fail  # noqa: E402
from cpp_rl.config import compose, to_container  # noqa: E402
from cpp_rl.errors import ConfigError, CppRLError  # noqa: E402
from cpp_rl.geometry.objects import check_object_name  # noqa: E402

log = logging.getLogger("guard_sweep")

OBJECTS = [*SPONGE_OBJECTS, "car_door", "torso_back", "window", "car_door_wide_window"]
POLICIES = ["random", "zigzag", "spiral"]
RANDOM_TURN_DEG = 45.0

COLUMNS = [("object", "{}"), ("policy", "{}"), ("seed", "{}"), ("steps", "{}"),
           ("coverage %", "{}"), ("stop", "{}"), ("failure", "{}"), ("at step", "{}"),
           ("pose (u, v, heading deg)", "{}"), ("max inverted", "{}"),
           ("presses over holes", "{}"), ("points in holes", "{}"), ("s", "{}")]


def _pose_facts(geometry, cfg, episode) -> dict[str, Any]:
    """Where the episode ended: its last commanded pose and what lay under it."""
    from cpp_rl.policies.holes import hole_fraction

    poses = episode.poses
    pose = poses[-1]
    uv = pose[None, :2]
    normal = np.asarray(geometry.uvmap.normal(uv), np.float64)[0]
    turn = 0.0
    if len(poses) > 1:
        turn = math.degrees(math.remainder(float(pose[2] - poses[-2][2]), 2 * math.pi))
    return {
        "pose_uv": [float(pose[0]), float(pose[1]), math.degrees(float(pose[2]))],
        "point_m": [float(x) for x in episode.points[-1]],
        "normal_tilt_deg": math.degrees(math.acos(np.clip(normal[2] / np.linalg.norm(normal),
                                                          -1.0, 1.0))),
        "hole_fraction": float(hole_fraction(geometry, cfg.sponge.size, pose[None])[0]),
        "turn_deg": turn,
        "move_uv": float(np.linalg.norm(pose[:2] - poses[-2][:2])) if len(poses) > 1 else 0.0,
        "tool_pose": None if episode.tool_pose is None
        else [float(x) for x in episode.tool_pose[-1]],
    }


def points_in_holes(geometry, poses: np.ndarray) -> int:
    """How many of the tool centres ``poses`` (T, 3) lie on a hole pixel of the raster."""
    from cpp_rl.geometry.raster import uv_to_pixel

    r = geometry.raster
    ij = uv_to_pixel(np.asarray(poses)[:, :2], r.resolution)
    return int(r.hole[ij[:, 0], ij[:, 1]].sum())


def episode_row(obj: str, policy_name: str, seed: int, geometry, cfg, episode, policy,
                backend) -> dict[str, Any]:
    """The JSON row of one evaluated episode (see the module docstring)."""
    m = episode.metrics(geometry, cfg)
    envs = getattr(backend, "envs", None)
    task = envs[0].task if envs else None
    facts = _pose_facts(geometry, cfg, episode)
    return {
        "object": obj, "policy": policy_name, "seed": seed, "boundary": m["boundary"],
        "steps": episode.n_steps, "planned_steps": getattr(policy, "n_planned", None),
        "coverage": m["coverage"], "path_length_m": m["path_length_m"],
        "stop_reason": episode.stop_reason, "sim_failure": episode.sim_failure,
        "failure_cause": episode.failure_cause,
        "failure_step": episode.n_steps if episode.sim_failure else None,
        "failure_detail": episode.failure_detail,
        "failure_pose": facts if episode.sim_failure else None,
        "end_pose": None if episode.sim_failure else facts,
        "max_inverted_elements": None if task is None else int(task.max_inverted_elements),
        "has_holes": bool(geometry.raster.hole.any()),
        "presses_over_holes": int(m.get("presses_over_holes", 0)),
        "points_in_holes": points_in_holes(geometry, episode.poses),
        "wall_time_s": episode.wall_time_s, "steps_per_s": m["steps_per_s"],
    }


def run_episodes(obj: str, policy_name: str, seeds: list[int], args, geometries: dict
                 ) -> list[dict[str, Any]]:
    """Every episode of one (object, policy): one backend, one episode per seed."""
    from cpp_rl.evaluate import evaluate, make_backend
    from cpp_rl.policies import make_policy

    extra = list(args.set)
    cfg = compose(overrides_for(obj, policy_name, args.contact, None, extra,
                                RANDOM_TURN_DEG if policy_name == "random" else 0.0))
    geometry = get_geometry(cfg, geometries)
    backend = make_backend(cfg, geometry)
    limit = args.steps if policy_name == "random" else (args.plan_steps or None)
    rows = []
    for seed in seeds:
        policy = make_policy(cfg)
        episode = evaluate(policy, geometry, cfg, backend=backend, seed=seed, max_steps=limit)
        rows.append(episode_row(obj, policy_name, seed, geometry, cfg, episode, policy, backend))
    return rows


def _fmt_pose(row: dict) -> str:
    p = row["failure_pose"]
    if not p:
        return ""
    u, v, h = p["pose_uv"]
    return f"({u:+.3f}, {v:+.3f}, {h:+.0f})"


def table(rows: list[dict]) -> str:
    """The Markdown table of the episodes."""
    cells = []
    for r in rows:
        if "error" in r:
            cells.append({c: "" for c, _ in COLUMNS} | {"object": r["object"],
                         "policy": r["policy"], "seed": str(r["seed"]), "stop": "error",
                         "failure": r["error"]})
            continue
        steps = str(r["steps"]) + (f"/{r['planned_steps']}" if r["planned_steps"] else "")
        cells.append({
            "object": r["object"], "policy": r["policy"], "seed": str(r["seed"]),
            "steps": steps, "coverage %": f"{100 * r['coverage']:.1f}", "stop": r["stop_reason"],
            "failure": r["failure_cause"] or "", "at step": "" if r["failure_step"] is None
            else str(r["failure_step"]), "pose (u, v, heading deg)": _fmt_pose(r),
            "max inverted": "—" if r["max_inverted_elements"] is None
            else str(r["max_inverted_elements"]),
            "presses over holes": str(r["presses_over_holes"]) if r["has_holes"] else "—",
            "points in holes": str(r["points_in_holes"]) if r["has_holes"] else "—",
            "s": f"{r['wall_time_s']:.0f}",
        })
    return markdown(cells, COLUMNS)


def failed(row: dict) -> bool:
    """An episode that fails the sweep: the guard fired, or it could not run."""
    return "error" in row or bool(row.get("sim_failure"))


def summary(rows: list[dict]) -> str:
    """One line per failure (cause, step, pose, detail), then the count."""
    lines = []
    for r in rows:
        if "error" in r:
            lines.append(f"{r['object']}/{r['policy']} seed {r['seed']}: error: {r['error']}")
        elif r["sim_failure"]:
            p = r["failure_pose"]
            lines.append(f"{r['object']}/{r['policy']} seed {r['seed']}: {r['failure_cause']} "
                         f"at step {r['failure_step']}, pose {_fmt_pose(r)}, point "
                         f"{np.round(p['point_m'], 3).tolist()} m, tilt "
                         f"{p['normal_tilt_deg']:.0f} deg, over a hole "
                         f"{100 * p['hole_fraction']:.0f} %, turn {p['turn_deg']:+.0f} deg: "
                         f"{r['failure_detail']}")
    n = sum(failed(r) for r in rows)
    lines.append(f"{n} of {len(rows)} episodes failed the guard" if n
                 else f"all {len(rows)} episodes passed the guard")
    return "\n".join(lines)


def parse_args(argv: Optional[list[str]]) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--objects", nargs="+", default=OBJECTS)
    p.add_argument("--policies", nargs="+", default=POLICIES, choices=POLICIES)
    p.add_argument("--steps", type=int, default=300, help="random: steps an episode")
    p.add_argument("--seeds", type=int, default=1, help="random: episodes (seeds) per object")
    p.add_argument("--plan-steps", type=int, default=0,
                   help="zigzag, spiral: at most this many moves (0: the whole plan)")
    p.add_argument("--contact", default="mujoco", choices=contact_backends())
    p.add_argument("--json", default=None, help="write the episodes and settings here")
    p.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE",
                   help="extra config overrides for every episode")
    p.add_argument("--no-progress", action="store_true")
    args = p.parse_args(argv)
    for name in ("steps", "seeds"):
        if getattr(args, name) < 1:
            fail(f"--{name}={getattr(args, name)} is invalid; use a whole number >= 1")
    if args.plan_steps < 0:
        fail(f"--plan-steps={args.plan_steps} is invalid; use 0 (the whole plan) or more")
    return args


def main(argv: Optional[list[str]] = None) -> int:
    args = parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    try:  # a bad object, override or backend: one line, exit 2, before any episode runs
        base = compose(overrides_for(args.objects[0], args.policies[0], args.contact, None,
                                     args.set))
        for obj in args.objects:
            check_object_name(obj)
    except CppRLError as err:
        fail(str(err))
    seeds = [int(base.seed) + k for k in range(args.seeds)]
    todo = [(o, p) for o in args.objects for p in args.policies]
    geometries: dict = {}
    rows: list[dict] = []
    t0 = time.time()
    bar = tqdm(todo, desc="guard sweep", unit="run", disable=args.no_progress, file=sys.stderr)
    for obj, policy in bar:
        bar.set_postfix_str(f"{obj}/{policy}")
        runs = seeds if policy == "random" else seeds[:1]
        try:
            new = run_episodes(obj, policy, runs, args, geometries)
        except ConfigError as err:
            fail(str(err))
        except CppRLError as err:
            log.warning("%s/%s: %s", obj, policy, err)
            new = [{"object": obj, "policy": policy, "seed": s, "error": str(err)} for s in runs]
        for r in new:
            if "error" not in r:
                tqdm.write(f"{obj:22s} {policy:7s} seed {r['seed']}: {r['steps']} steps "
                           f"{100 * r['coverage']:.1f} % {r['stop_reason']}"
                           f"{' ' + str(r['failure_cause']) if r['sim_failure'] else ''} "
                           f"({r['wall_time_s']:.0f} s)", file=sys.stderr)
        rows += new
    n_failed = sum(failed(r) for r in rows)
    result = {"contact": args.contact, "code": code_version(), "commit": git_commit(),
              "contact_config": to_container(base.contact),
              "sponge_config": to_container(base.sponge),
              "objects": args.objects, "policies": args.policies, "steps": args.steps,
              "seeds": seeds, "plan_steps": args.plan_steps or None,
              "random_turn_deg": RANDOM_TURN_DEG, "overrides": args.set,
              "run_time_s": time.time() - t0, "failed": n_failed, "episodes": rows}
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(result, indent=2) + "\n")
    print(table(rows))
    print()
    print(summary(rows))
    return 1 if n_failed else 0


if __name__ == "__main__":
    sys.exit(main())
