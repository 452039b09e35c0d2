"""How fast the agent learns here: SAC from scratch on one object for a wall-clock budget,
evaluated on fixed starts every few minutes against zigzag and the random walk (the paper's
Fig. 5, and the minute at which the agent first beats zigzag).

    python -m benchmarks.paper.learning --object plate --minutes 60
    python -m benchmarks.paper.learning --object bowl1 --minutes 60 --set model=cpu32 reward.scale=none
    python -m benchmarks.paper.learning --object bowl7 --minutes 60 --mujoco 4

1. Baselines on the training backend (``contact=footprint`` unless ``--set contact=...``):
   zigzag with its lane overlap tuned on this object (the smallest of ``--overlaps`` whose plan
   reaches 95 % coverage: the shortest zigzag that does; beating a zigzag that never reaches
   95 % would prove nothing), and the random walk from the evaluation's start poses, both
   through :func:`cpp_rl.evaluate.evaluate` like the agent.
2. Training: :class:`cpp_rl.train.Trainer` for ``--minutes`` of training wall time (evaluation
   time excluded), evaluating the deterministic actor every ``--eval-every`` minutes on
   ``--episodes`` fixed starts (``train.eval_*``): mean coverage, steps, 3D path length, the
   fraction of starts reaching 90 % and 95 %, and the mean length to 95 % over the starts
   that reach it. Each evaluation records the machine's 1-minute load average, so that slow
   spells can be told apart.
3. The agent beats zigzag at the first evaluation where every start reaches 95 % and the mean
   length to 95 % is below zigzag's (``beats_zigzag_minute``; null if never).
4. ``--mujoco K``: the best evaluated agent (``<run dir>/best.pt``: most starts at 95 %, then
   the shortest length) and the tuned zigzag in the simulation of record on K of the starts
   (``contact=mujoco``, the agent stopped at 95 %).

The run directory (``--run-dir``) keeps the checkpoint, logs and summary. Writes ``--json`` (default ``benchmarks/records/learning_<object>.json``: the settings, the
baselines, every evaluation, the outcome) and ``--plot`` (default beside it, ``.png``: steps
per episode against training frames, as the paper's Fig. 5, and length to 95 % against training
minutes with the baselines' lines).
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

log = logging.getLogger("learning")

RECORDS = Path(__file__).resolve().parents[1] / "records"


def _episode_row(ep, geometry, cfg) -> dict:
    m = ep.metrics(geometry, cfg)
    return {k: m[k] for k in ("coverage", "path_length_m", "n_steps", "length_to_90_m",
                              "length_to_95_m", "s_dgamma_rad")} | {
        "stop_reason": ep.stop_reason}


def _summary(rows: list[dict]) -> dict:
    """Mean figures of a set of episodes (lengths to 95 % over the episodes that reach it)."""
    import numpy as np

    def mean(key, rs):
        vals = [r[key] for r in rs if r[key] is not None]
        return float(np.mean(vals)) if vals else None

    return {"episodes": len(rows), "coverage": mean("coverage", rows),
            "steps": mean("n_steps", rows), "path_length_m": mean("path_length_m", rows),
            "reached_90": float(np.mean([r["length_to_90_m"] is not None for r in rows])),
            "reached_95": float(np.mean([r["length_to_95_m"] is not None for r in rows])),
            "length_to_90_m": mean("length_to_90_m", rows),
            "length_to_95_m": mean("length_to_95_m", rows)}


def tuned_zigzag(cfg, geometry, overlaps, backend) -> dict:
    """Zigzag with the smallest overlap in ``overlaps`` whose plan reaches 95 % coverage (the
    largest overlap tried if none does), one episode each through the evaluation loop
    (:func:`benchmarks.paper.tune_baselines.search_overlap` over ``overlaps``, no bisection)."""
    from dataclasses import replace

    from benchmarks.paper.tune_baselines import episode_trial, search_overlap

    zcfg = replace(cfg, policy=replace(cfg.policy, name="zigzag", stop_coverage=1.0))

    def logged(row: dict) -> None:
        log.info("zigzag overlap %.2f: coverage %.3f, length %.2f m, to 95 %% %s",
                 row["overlap"], row["coverage"], row["path_length_m"], row["length_to_95_m"])

    found = search_overlap(lambda o: episode_trial(zcfg, geometry, o, backend), 0.95,
                           sorted(float(o) for o in overlaps), tol=None, on_trial=logged)
    return {"chosen": found["chosen"] or found["trials"][-1], "tried": found["trials"]}


def random_walk(cfg, geometry, seeds, backend) -> dict:
    """The random walk from the evaluation's start seeds, stopped at 95 % or the step limit."""
    from dataclasses import replace

    from cpp_rl.evaluate import evaluate_episodes
    from cpp_rl.policies import make_policy

    rcfg = replace(cfg, policy=replace(cfg.policy, name="random"))
    eps = evaluate_episodes(make_policy(rcfg), geometry, rcfg, seeds, backend,
                            stop_coverage=cfg.env.target_coverage, max_steps=cfg.env.max_steps)
    return _summary([_episode_row(e, geometry, rcfg) for e in eps])


def beats_zigzag(history: list[dict], zigzag: dict) -> dict | None:
    """The first evaluation where every start reached 95 % with a mean length to 95 % below
    zigzag's (None if there is none, or zigzag never reaches 95 %)."""
    target = zigzag["length_to_95_m"]
    if target is None:
        return None
    for h in history:
        if h["reached_95"] >= 1.0 and h["length_to_95_m"] is not None \
                and h["length_to_95_m"] < target:
            return h
    return None


def plot(result: dict, path: Path) -> None:
    """Three panels: steps per episode against training frames (Fig. 5), mean coverage and
    length to 95 % against training minutes, each with the baselines' lines."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    hist, zz, rnd = result["history"], result["zigzag"]["chosen"], result["random"]
    minutes = [h["train_minutes"] for h in hist]
    fig, (a, b, c) = plt.subplots(1, 3, figsize=(14, 3.8))
    a.plot([h["frames"] for h in hist], [h["steps"] for h in hist], "o-", label="agent")
    a.axhline(rnd["steps"], color="grey", ls=":", label="random walk")
    a.axhline(zz["n_steps"], color="C1", ls="--", label="zigzag")
    a.set(xlabel="training frames (env steps)", ylabel="steps per episode (lower is better)",
          title=f"{result['object']}: steps to {100 * result['target']:.0f} % or the limit")
    a.ticklabel_format(axis="x", style="sci", scilimits=(3, 3))
    a.legend(fontsize=8)
    b.plot(minutes, [h["coverage"] for h in hist], "o-", label="agent (mean)")
    b.axhline(zz["coverage"], color="C1", ls="--", label="zigzag")
    b.axhline(rnd["coverage"], color="grey", ls=":", label="random walk")
    b.set(xlabel="training minutes", ylabel="coverage at the stop", title="coverage")
    b.legend(fontsize=8)
    lengths = [h["length_to_95_m"] if h["length_to_95_m"] is not None else math.nan
               for h in hist]
    c.plot(minutes, lengths, "o-", label="agent (mean over starts reaching 95 %)")
    if zz["length_to_95_m"] is not None:
        c.axhline(zz["length_to_95_m"], color="C1", ls="--", label="zigzag")
    if rnd["length_to_95_m"] is not None:
        c.axhline(rnd["length_to_95_m"], color="grey", ls=":", label="random walk")
    for h, y in zip(hist, lengths):
        if not math.isnan(y):
            c.annotate(f"{100 * h['reached_95']:.0f}%", (h["train_minutes"], y), fontsize=7,
                       textcoords="offset points", xytext=(0, 4), ha="center")
    c.set(xlabel="training minutes (2 CPU cores)", ylabel="3D length to 95 % coverage (m)",
          title="length to 95 % (labels: starts reaching it)")
    c.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_compare(runs: dict[str, dict], path: Path) -> None:
    """Several learners on one object: the share of starts reaching 95 % and the mean length
    to 95 % against training minutes, with the tuned zigzag's length."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.8))
    first = next(iter(runs.values()))
    for k, (label, r) in enumerate(runs.items()):
        hist = r["history"]
        minutes = [h["train_minutes"] for h in hist]
        a.plot(minutes, [100 * h["reached_95"] for h in hist], "o-", color=f"C{k}", label=label)
        b.plot(minutes, [math.nan if h["length_to_95_m"] is None else h["length_to_95_m"]
                         for h in hist], "o-", color=f"C{k}", label=label)
    zz = first["zigzag"]["chosen"]
    if zz["length_to_95_m"] is not None:
        b.axhline(zz["length_to_95_m"], color="k", ls="--",
                  label=f"zigzag (overlap {zz['overlap']})")
    a.set(xlabel="training minutes", ylabel="starts reaching 95 % (%)", ylim=(-5, 105),
          title=f"{first['object']}: starts reaching 95 %")
    b.set(xlabel="training minutes", ylabel="3D length to 95 % (m)",
          title="mean length to 95 % (starts reaching it)")
    a.legend(fontsize=8)
    b.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def mujoco_check(cfg, geometry, checkpoint: str, seeds, zigzag_overlap: float) -> dict:
    """The agent of ``checkpoint`` (stopped at the target) and the tuned zigzag in the
    simulation of record, on ``seeds``."""
    from dataclasses import replace

    from cpp_rl.evaluate import evaluate, evaluate_episodes
    from cpp_rl.policies import make_policy

    mcfg = replace(cfg, contact=replace(cfg.contact, backend="mujoco"))
    scfg = replace(mcfg, policy=replace(mcfg.policy, name="sac", checkpoint=checkpoint,
                                        stop_coverage=cfg.env.target_coverage))
    eps = evaluate_episodes(make_policy(scfg), geometry, scfg, seeds,
                            stop_coverage=cfg.env.target_coverage, max_steps=cfg.env.max_steps)
    agent = _summary([_episode_row(e, geometry, scfg) for e in eps])
    agent["sim_failures"] = int(sum(e.sim_failure for e in eps))
    zcfg = replace(mcfg, policy=replace(mcfg.policy, name="zigzag", overlap=zigzag_overlap,
                                        stop_coverage=1.0))
    zz = _episode_row(evaluate(make_policy(zcfg), geometry, zcfg), geometry, zcfg)
    return {"agent": agent, "zigzag": zz}


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--object", default="plate")
    p.add_argument("--minutes", type=float, default=60.0, help="training wall-clock budget")
    p.add_argument("--eval-every", type=float, default=5.0, help="minutes between evaluations")
    p.add_argument("--episodes", type=int, default=16, help="fixed evaluation starts")
    p.add_argument("--overlaps", type=float, nargs="+",
                   default=[0.1, 0.2, 0.3, 0.4, 0.5, 0.6], help="zigzag overlaps tried")
    p.add_argument("--mujoco", type=int, default=0, metavar="K",
                   help="evaluate the final agent and zigzag in MuJoCo on K starts")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--run-dir", default=None,
                   help="training run directory (default outputs/learning/<object>-<time>): the "
                        "checkpoint stays there, e.g. for cpp_rl.plan policy=sac")
    p.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE",
                   help="config overrides (Hydra syntax), e.g. model=cpu32 reward.scale=none")
    p.add_argument("--json", default=None)
    p.add_argument("--plot", default=None)
    p.add_argument("--replot", default=None, metavar="JSON",
                   help="only redraw the plot of a written JSON (to --plot or beside it)")
    p.add_argument("--compare", nargs="+", default=None, metavar="LABEL=JSON",
                   help="only draw the runs of several written JSONs of one object side by "
                        "side (to --plot), e.g. sac=a.json ppo=b.json")
    args = p.parse_args(argv)
    if args.compare:
        runs = {}
        for item in args.compare:
            label, sep, path = item.partition("=")
            if not sep:
                p.error(f"--compare takes LABEL=JSON, got '{item}'")
            runs[label] = json.loads(Path(path).read_text())
        plot_compare(runs, Path(args.plot or "learning_compare.png"))
        return runs
    if args.replot:
        result = json.loads(Path(args.replot).read_text())
        plot(result, Path(args.plot) if args.plot else Path(args.replot).with_suffix(".png"))
        return result
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s")

    from dataclasses import replace

    from cpp_rl.config import compose
    from cpp_rl.contact import make_backend
    from cpp_rl.geometry.objects import build_geometry
    from cpp_rl.train import make_trainer

    overrides = [f"object={args.object}", f"seed={args.seed}", "logger=csv",
                 f"train.max_minutes={args.minutes}", f"train.eval_every_min={args.eval_every}",
                 f"train.eval_episodes={args.episodes}", "train.eval_every_frames=0",
                 "train.progress=false", *args.set]
    cfg = compose(overrides, config_name="train")
    geometry = build_geometry(cfg.object, cfg.uv, cfg.data_dir, cfg.cache_dir, cfg.use_cache)
    backend = make_backend(cfg, [geometry])
    seeds = [cfg.seed + 10_000 + i for i in range(args.episodes)]  # Trainer.evaluate's starts

    t0 = time.perf_counter()
    zigzag = tuned_zigzag(cfg, geometry, args.overlaps, backend)
    random = random_walk(cfg, geometry, seeds, backend)
    log.info("baselines in %.0f s: zigzag to 95 %% %s m, random reaches 95 %% in %.0f %%",
             time.perf_counter() - t0, zigzag["chosen"]["length_to_95_m"],
             100 * random["reached_95"])

    run_dir = Path(args.run_dir or Path("outputs") / "learning" /
                   f"{args.object}-{time.strftime('%Y-%m-%d_%H-%M-%S')}")
    trainer = make_trainer(cfg, run_dir)
    summary = trainer.run()
    history = trainer.history
    mujoco = None
    if args.mujoco:
        mujoco = mujoco_check(cfg, geometry, str(run_dir / "best.pt"),
                              seeds[:args.mujoco], zigzag["chosen"]["overlap"])
    beat = beats_zigzag(history, zigzag["chosen"])
    result = {
        "object": args.object, "run_dir": str(run_dir), "target": cfg.env.target_coverage, "minutes": args.minutes,
        "overrides": overrides, "model": cfg.model.name, "algo": cfg.algo.name,
        "reward": {"name": cfg.reward.name, "scale": str(cfg.reward.scale)},
        "contact": cfg.contact.backend, "num_envs": cfg.env.num_envs,
        "cpus": os.cpu_count(), "torch_threads": summary.get("torch_threads"),
        "zigzag": zigzag, "random": random, "history": history,
        "final": {k: v for k, v in summary.items() if k != "history"},
        "beats_zigzag_minute": None if beat is None else beat["train_minutes"],
        "beats_zigzag_frames": None if beat is None else beat["frames"],
        "mujoco": mujoco,
    }
    json_path = Path(args.json) if args.json else RECORDS / f"learning_{args.object}.json"
    json_path.write_text(json.dumps(result, indent=2) + "\n")
    plot_path = Path(args.plot) if args.plot else json_path.with_suffix(".png")
    plot(result, plot_path)
    best = min((h for h in history if h["reached_95"] >= 1.0),
               key=lambda h: h["length_to_95_m"], default=None)
    print(f"{args.object}: zigzag (overlap {zigzag['chosen']['overlap']:.1f}) to 95 %: "
          f"{zigzag['chosen']['length_to_95_m']} m; random reaches 95 % in "
          f"{100 * random['reached_95']:.0f} % of starts")
    print(f"agent: {len(history)} evaluations over {args.minutes:.0f} min; best with every start "
          f"at 95 %: {None if best is None else round(best['length_to_95_m'], 3)} m; beats "
          f"zigzag at minute {result['beats_zigzag_minute']}")
    print(f"wrote {json_path} and {plot_path}")
    return result


if __name__ == "__main__":
    main()
