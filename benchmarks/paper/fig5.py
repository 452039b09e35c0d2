"""The paper's Fig. 5: steps per episode against training steps, from a training run's logs.

    python -m benchmarks.paper.fig5 --run outputs/agents/scratch/bowl3 \\
        --learning benchmarks/records/agents/bowl3_scratch.json \\
        --json benchmarks/records/agents/fig5_bowl3.json --plot benchmarks/records/agents/fig5_bowl3.png

Reads the run's CSV log ``logs/scalars/train/episode_steps.csv`` (per log interval, the mean
length of the training episodes that ended in it: the stochastic policy, stopped at
``env.target_coverage`` or ``env.max_steps``) and, when given, the
:mod:`benchmarks.paper.learning` record of the same run (its deterministic evaluations on fixed
starts, and the zigzag and random-walk baselines from those starts). Writes the curve (thinned
to at most ``--points``) and the evaluations as JSON, and the figure: the logged curve, its
running mean, the evaluations, and the baselines' lines.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

import numpy as np


def read_log(run: Path, name: str = "episode_steps") -> tuple[np.ndarray, np.ndarray]:
    """(frames, values) of a scalar of the run's CSV logger (``logs/scalars/train/NAME.csv``)."""
    path = Path(run) / "logs" / "scalars" / "train" / f"{name}.csv"
    if not path.is_file():
        raise SystemExit(f"error: {path} not found; give the run directory of a "
                         f"`python -m cpp_rl.train` run with logger=csv")
    with open(path, newline="") as fh:
        rows = [(float(a), float(b)) for a, b, *_ in csv.reader(fh)
                if a.replace(".", "", 1).isdigit()]
    arr = np.array(rows, dtype=float).reshape(-1, 2)
    return arr[:, 0], arr[:, 1]


def running_mean(y: np.ndarray, window: int) -> np.ndarray:
    window = max(1, min(window, len(y)))
    c = np.cumsum(np.insert(y, 0, 0.0))
    head = c[1:window] / np.arange(1, window)  # the first points: the mean so far
    return np.concatenate([head, (c[window:] - c[:-window]) / window])


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--run", required=True, help="the training run directory")
    p.add_argument("--learning", default=None, help="its benchmarks.paper.learning record")
    p.add_argument("--object", default=None, help="title (default: the record's object)")
    p.add_argument("--points", type=int, default=400)
    p.add_argument("--window", type=int, default=25, help="running mean over this many logs")
    p.add_argument("--json", required=True)
    p.add_argument("--plot", required=True)
    args = p.parse_args(argv)
    frames, steps = read_log(Path(args.run))
    smooth = running_mean(steps, args.window)
    keep = np.unique(np.linspace(0, len(frames) - 1, min(args.points, len(frames))).astype(int))
    rec = json.loads(Path(args.learning).read_text()) if args.learning else {}
    obj = args.object or rec.get("object", "")
    evals = [{k: h[k] for k in ("frames", "train_minutes", "steps", "coverage", "reached_95",
                                "length_to_95_m")} for h in rec.get("history", [])]
    zz, rnd = (rec.get("zigzag") or {}).get("chosen"), rec.get("random")
    result = {"object": obj, "run": str(args.run), "window": args.window,
              "frames": frames[keep].tolist(), "steps": steps[keep].tolist(),
              "steps_running_mean": smooth[keep].tolist(), "evaluations": evals,
              "zigzag_steps": zz and zz.get("n_steps"), "random_steps": rnd and rnd.get("steps"),
              "first_steps_mean": float(steps[:args.window].mean()),
              "last_steps_mean": float(steps[-args.window:].mean())}
    Path(args.json).write_text(json.dumps(result, indent=2) + "\n")
    plot(result, Path(args.plot))
    print(f"{obj}: training episodes {result['first_steps_mean']:.0f} steps at the start, "
          f"{result['last_steps_mean']:.0f} at the end ({len(frames)} logs, "
          f"{frames[-1]:,.0f} frames); wrote {args.json} and {args.plot}")
    return result


def plot(result: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 3.8))
    ax.plot(result["frames"], result["steps"], color="C0", alpha=0.3, lw=0.8,
            label="training episodes (logged mean)")
    ax.plot(result["frames"], result["steps_running_mean"], color="C0", lw=2,
            label=f"running mean ({result['window']} logs)")
    ev = result["evaluations"]
    if ev:
        ax.plot([e["frames"] for e in ev], [e["steps"] for e in ev], "s", color="C3", ms=5,
                label="evaluations (deterministic, fixed starts)")
    if result.get("zigzag_steps"):
        ax.axhline(result["zigzag_steps"], color="C1", ls="--", label="zigzag (tuned)")
    if result.get("random_steps"):
        ax.axhline(result["random_steps"], color="grey", ls=":", label="random walk")
    ax.set(xlabel="training steps (env frames)", ylabel="steps per episode",
           title=f"Fig. 5: {result['object']}, steps per episode during training")
    ax.ticklabel_format(axis="x", style="sci", scilimits=(3, 3))
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
