"""Train the agents of record and ship them by name (cpp_rl/agents): a generalist across many
objects, then a short fine-tune per object starting from it.

    python -m benchmarks.paper.train_agents generalist --minutes 55
    python -m benchmarks.paper.train_agents finetune --objects bowl1 bowl2 ... --minutes 8 \\
        --from outputs/agents/generalist/checkpoint.pt [--minutes-for bowl7=12]
    python -m benchmarks.paper.train_agents select --from outputs/agents/generalist/checkpoint.pt \\
        [--contact mujoco --seeds 1 2]

The recipe of record: PPO (``algo=ppo``) on the SGCNN ``model=cpu16`` with ``reward=paper``
(``reward.scale=sweep``) in the ``footprint`` training backend, one torch thread and one kernel
thread (so that two runs share the 2-core machine), seed 0. The generalist of record is trained
in stages, each a ``generalist`` run with ``--set train.init_from=`` the last stage's
``checkpoint.pt`` and its reward terms (``reward.turn``, ``reward.collision``) in ``--set``; the
fine-tunes take the same ``--set`` (benchmarks/RESULTS.md gives the commands).

- ``generalist``: one run of ``python -m cpp_rl.train`` with ``train.objects`` = bowl1-10 and
  the procedural bowl, plate, disk plate and wavy patch (the 64 envs round robin over them) for
  ``--minutes`` of training time, evaluated every ``--eval-every`` minutes on 2 starts per
  object; its ``best.pt`` (the evaluation with the most starts at 95 %, then the shortest
  length) is shipped as ``generalist``. Car door, human back, window frame, saddle and user
  meshes stay unseen (:mod:`benchmarks.paper.zero_shot`).
- ``finetune``: per object, :mod:`benchmarks.paper.learning` (the footprint zigzag with its
  overlap tuned on the object and the random walk from the same starts, then training with
  evaluations on ``--episodes`` fixed starts; the JSON and the Fig. 5 plot in
  ``benchmarks/records/agents/``) with ``train.init_from`` = ``--from``; the run's ``best.pt`` is
  shipped under the object's name.
- ``select``: per object, the fine-tune's best agent against its start (the generalist) on the
  same starts, in the footprint backend or (``--contact mujoco --seeds 1 2``) validated in the
  simulation of record on starts other than the tables'; where the start ranks higher it is
  shipped under the object's name instead.

Each shipped agent's manifest entry records the command that trained it and the code
revision. A run whose directory holds a checkpoint resumes (``train.resume``).
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import sys
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

RECORDS = Path(__file__).resolve().parents[1] / "records" / "agents"
GENERALIST_OBJECTS = [f"bowl{i}" for i in range(1, 11)] + ["bowl_procedural", "plate",
                                                          "disk_plate", "wavy"]
RECIPE = ["algo=ppo", "model=cpu16", "reward=paper", "contact=footprint",
          "train.threads=1", "train.kernel_threads=1", "seed=0"]


def generalist(args) -> dict:
    from cpp_rl.agents import ship
    from cpp_rl.config import compose
    from cpp_rl.train import make_trainer

    run_dir = Path(args.run_dir or "outputs/agents/generalist")
    overrides = [*RECIPE, f"object={GENERALIST_OBJECTS[0]}",
                 f"train.objects=[{','.join(GENERALIST_OBJECTS)}]",
                 f"train.max_minutes={args.minutes}", "train.eval_every_frames=0",
                 f"train.eval_every_min={args.eval_every}", "train.eval_episodes=2",
                 "train.progress=false", *args.set]
    cfg = compose(overrides, config_name="train")
    if args.ship_only:  # a finished run of this recipe: check it is one, then ship it
        import torch

        from cpp_rl.config import to_container

        if not (run_dir / "checkpoint.pt").is_file():
            raise SystemExit(f"error: --ship-only: {run_dir} holds no checkpoint.pt; give the "
                             f"finished run's directory with --run-dir")
        ran = torch.load(run_dir / "checkpoint.pt", map_location="cpu", weights_only=False)
        expected = to_container(cfg)
        if cfg.algo.ppo.num_envs:  # PPOTrainer's env count replaces env.num_envs
            expected["env"]["num_envs"] = cfg.algo.ppo.num_envs
        def training_keys(c: dict) -> dict:  # without the planners' keys
            return {k: ({kk: vv for kk, vv in v.items() if kk != "baselines"}
                        if k == "object" else v) for k, v in c.items() if k != "policy"}

        if training_keys(ran["config"]) != training_keys(expected):
            raise SystemExit(f"error: {run_dir} was not trained with these settings; train it "
                             f"here (without --ship-only)")
        summary = json.loads((run_dir / "summary.json").read_text())
    else:
        summary = make_trainer(cfg, run_dir).run()
    command = ("python -m cpp_rl.train " + " ".join(shlex.quote(o) for o in overrides)
               + f" hydra.run.dir={run_dir}")
    entry = ship(run_dir / "best.pt", "generalist", command=command, revision=args.revision)
    RECORDS.mkdir(parents=True, exist_ok=True)
    record = {"agent": "generalist", "run_dir": str(run_dir), "command": command,
              "entry": entry, "history": summary["history"],
              "final": {k: v for k, v in summary.items() if k != "history"}}
    (RECORDS / "generalist.json").write_text(json.dumps(record, indent=2) + "\n")
    print(f"shipped generalist ({entry['frames']:,} frames, {entry['train_minutes']} min)")
    return record


def finetune(args) -> dict:
    from benchmarks.paper import learning
    from cpp_rl.agents import ship

    minutes_for = dict(item.split("=") for item in args.minutes_for)
    out = {}
    RECORDS.mkdir(parents=True, exist_ok=True)
    for obj in args.objects:
        minutes = float(minutes_for.get(obj, args.minutes))
        run_dir = Path(args.run_dir or "outputs/agents") / obj
        sets = [*RECIPE, *([f"train.init_from={args.init_from}"] if args.init_from else []),
                *args.set]
        argv = ["--object", obj, "--minutes", str(minutes), "--eval-every",
                str(args.eval_every), "--episodes", str(args.episodes), "--overlaps",
                *map(str, args.overlaps), "--run-dir", str(run_dir),
                "--json", str(RECORDS / f"{obj}{args.suffix}.json"),
                "--plot", str(RECORDS / f"{obj}{args.suffix}.png"),
                "--set", *sets]
        result = learning.main(argv)
        command = "python -m benchmarks.paper.learning " + " ".join(map(shlex.quote, argv))
        if args.no_ship:
            continue
        entry = ship(run_dir / "best.pt", obj, command=command)
        out[obj] = {"entry": entry, "zigzag_to_95_m": result["zigzag"]["chosen"]
                    .get("length_to_95_m")}
        print(f"shipped {obj}: to 95 % in {100 * (entry['eval']['reached_95'] or 0):.0f} % of "
              f"the starts, {entry['eval']['length_to_95_m']} m (zigzag "
              f"{out[obj]['zigzag_to_95_m']} m)")
    return out


def select(args) -> dict:
    """Per object, the better of its fine-tuned agent (the run's ``best.pt``) and the agent it
    started from, both evaluated on the same starts in ``--contact`` (default the fine-tune's
    own evaluation: its ``--episodes`` fixed starts in the footprint backend; ``--contact
    mujoco --seeds 1 2`` validates in the simulation of record on starts other than the
    tables' seed 0), the deterministic actor stopped at 95 % or the step limit, ranked by
    :func:`cpp_rl.train.eval_rank`. A fine-tune that does not beat its start is replaced by the
    start under the object's name. Writes ``benchmarks/records/agents/selection[_CONTACT].json``."""
    from cpp_rl.agents import manifest, ship
    from cpp_rl.config import compose
    from cpp_rl.evaluate import evaluate_episodes, make_backend
    from cpp_rl.geometry.objects import build_geometry
    from cpp_rl.policies.sac import SACPolicy, load_agent
    from cpp_rl.train import episode_figures, eval_rank, eval_row

    start, _ = load_agent(args.init_from)
    out = {}
    for obj in args.objects:
        if not (RECORDS / f"{obj}.json").is_file():
            raise SystemExit(f"error: {obj}: no fine-tune record {RECORDS / obj}.json; run "
                             f"`train_agents finetune --objects {obj}` first")
        rec = json.loads((RECORDS / f"{obj}.json").read_text())
        overrides = [o for o in rec["overrides"] if not o.startswith("train.init_from")]
        cfg = compose([*overrides, *([f"contact={args.contact}"] if args.contact else [])],
                      config_name="train")
        geometry = build_geometry(cfg.object, cfg.uv, cfg.data_dir, cfg.cache_dir,
                                  cfg.use_cache)
        backend = make_backend(cfg, geometry)
        seeds = args.seeds or [cfg.seed + 10_000 + i for i in range(cfg.train.eval_episodes)]
        tuned, _ = load_agent(Path(rec["run_dir"]) / "best.pt")
        figures = {}
        for name, agent in (("fine-tune", tuned), ("start", start)):
            eps = evaluate_episodes(SACPolicy(cfg, agent=agent, deterministic=True), geometry,
                                    cfg, seeds, backend, stop_coverage=cfg.env.target_coverage,
                                    max_steps=cfg.train.eval_max_steps or cfg.env.max_steps)
            figures[name] = eval_row(episode_figures(eps))
        keep = ("fine-tune" if eval_rank(figures["fine-tune"]) >= eval_rank(figures["start"])
                else "start")
        out[obj] = {**figures, "kept": keep, "seeds": seeds, "contact": cfg.contact.backend}
        if keep == "start":
            command = (f"the start of its fine-tune ({args.init_from}), which the fine-tune "
                       f"did not beat on {len(seeds)} starts in {cfg.contact.backend}; "
                       f"fine-tune: {manifest().get(obj, {}).get('command')}")
            ship(args.init_from, obj, command=command, revision=args.revision)
        f, s0 = figures["fine-tune"], figures["start"]
        print(f"{obj} ({cfg.contact.backend}, {len(seeds)} starts): fine-tune "
              f"{f['reached_95']:.2f} at 95 %, {f['length_to_95_m']} m, coverage "
              f"{f['coverage']:.3f}; start {s0['reached_95']:.2f}, {s0['length_to_95_m']} m, "
              f"{s0['coverage']:.3f}: kept the {keep}")
    path = RECORDS / ("selection" + (f"_{args.contact}" if args.contact else "") + ".json")
    kept = json.loads(path.read_text())["objects"] if path.is_file() else {}  # other objects'
    path.write_text(json.dumps({"from": args.init_from, "objects": {**kept, **out}},
                               indent=2) + "\n")
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    g = sub.add_parser("generalist", help="train and ship the generalist")
    g.add_argument("--minutes", type=float, default=55.0)
    g.add_argument("--eval-every", type=float, default=11.0)
    g.add_argument("--ship-only", action="store_true",
                   help="ship the finished run in --run-dir (trained with these settings)")
    g.add_argument("--revision", default=None,
                   help="with --ship-only: the code revision it was trained at, if its files "
                        "record none")
    f = sub.add_parser("finetune", help="fine-tune and ship one agent per object")
    f.add_argument("--objects", nargs="+", default=[f"bowl{i}" for i in range(1, 11)])
    f.add_argument("--minutes", type=float, default=8.0)
    f.add_argument("--minutes-for", nargs="*", default=[], metavar="OBJECT=MIN")
    f.add_argument("--eval-every", type=float, default=2.0)
    f.add_argument("--episodes", type=int, default=8)
    f.add_argument("--overlaps", type=float, nargs="+",
                   default=[0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7])
    f.add_argument("--suffix", default="", help="appended to the records' names")
    f.add_argument("--no-ship", action="store_true", help="train and record only")
    f.add_argument("--from", dest="init_from", default=None,
                   help="start from this checkpoint (the generalist's best.pt); none: scratch")
    for q in (g, f):
        q.add_argument("--run-dir", default=None)
        q.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE")
    c = sub.add_parser("select", help="keep the better of each fine-tune and its start")
    c.add_argument("--objects", nargs="+", default=[f"bowl{i}" for i in range(1, 11)])
    c.add_argument("--from", dest="init_from", required=True,
                   help="the checkpoint the fine-tunes started from")
    c.add_argument("--revision", default=None,
                   help="the code revision the start was trained at, if its file records none")
    c.add_argument("--contact", default=None,
                   help="evaluate in this backend (default: the fine-tune's, footprint)")
    c.add_argument("--seeds", type=int, nargs="+", default=None,
                   help="start seeds (default: the fine-tune's evaluation starts)")
    args = p.parse_args(argv)
    from cpp_rl.errors import CppRLError

    try:
        {"generalist": generalist, "finetune": finetune, "select": select}[args.cmd](args)
    except CppRLError as err:  # bad input: one line, as the package's CLIs give it
        print(f"error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
