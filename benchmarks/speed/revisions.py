"""Env throughput of two revisions of this repository, measured side by side on one machine.

    python -m benchmarks.speed.revisions [--base REV] [--head DIR] [--backends footprint flex]
        [--n 64] [--rounds 4] [--blocks 10] [--steps 60] [--turns] [--json FILE]

On a shared machine the absolute steps/s swing by 30% and more from one minute to the next,
so a speed-up between two versions of the code shows only when both see the same machine:
this script checks ``--base`` (a git revision, default ``HEAD~1``) out into a temporary
worktree and, for each backend, runs the base and the head (``--head``, default this
checkout) ``--rounds`` times **at the same time**, each process pinned to its own core with
the kernels on one thread (``CPP_RL_NUMBA_THREADS=1``), the two swapping cores from one round
to the next. Each process builds the coverage env with full observations (4 scales of
32 x 32, factor 4, R = 128) at N = ``--n`` on the procedural bowl and times ``--blocks``
blocks of ``--steps`` random steps (envs that finish are reset), reporting its median and
fastest block. The script prints, per backend, the medians over rounds and the head / base
ratios of each round and overall: what the change gives one core. ``--turns`` runs the two
one after the other instead, on all cores (the env's own setting; the ratios then carry the
machine's drift). A first untimed run per revision compiles its kernels (numba caches them in
the worktree). ``flex`` is the flex backend on outline tables (``contact=flex``, in a revision
from before the contact registry ``contact=sponge_outline``; its table is built once into
``CPP_RL_CACHE`` if missing), ``footprint`` the default backend.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def measure(root: str, backend: str, n: int, blocks: int, steps: int) -> dict:
    """Median and fastest env steps/s of ``blocks`` blocks of ``steps`` steps, with the code
    of ``root`` (run in a fresh process: ``--measure``)."""
    sys.path[:0] = [root]
    import torch
    from torchrl.envs import TransformedEnv

    try:
        from cpp_rl.config import compose
    except ImportError as err:
        raise RuntimeError(f"{root} has no cpp_rl.config.compose: pass a --base revision "
                           f"that has it") from err

    import cpp_rl
    from cpp_rl.contact.footprint import FootprintContact
    from cpp_rl.envs.coverage import CoverageEnv
    from cpp_rl.geometry.objects import build_geometry
    from cpp_rl.transforms import EgocentricMaps

    if not cpp_rl.__file__.startswith(root):
        raise RuntimeError(f"imported cpp_rl from {cpp_rl.__file__}, not from {root}")
    try:
        from cpp_rl.contact import make_backend
        flex = "contact=flex"
    except ImportError:  # a revision from before the contact registry and the flex names
        from cpp_rl.envs.coverage import make_backend
        flex = "contact=sponge_outline"

    torch.set_num_threads(1)
    cfg = compose(["object=bowl_procedural"] + ([flex] if backend == "flex" else []))
    cfg.env.num_envs = n
    g = build_geometry(cfg.object, cfg.uv, cfg.data_dir, cfg.cache_dir, cfg.use_cache)
    be = (make_backend(cfg, [g], [0] * n) if backend == "flex"
          else FootprintContact.from_config(cfg, [g], threads=1))
    env = TransformedEnv(CoverageEnv([g.raster], be, cfg.env, cfg.reward),
                         EgocentricMaps(n_scales=4, factor=4.0, size=32))
    gen = torch.Generator().manual_seed(0)
    td = env.reset()

    def step():
        nonlocal td
        action = (torch.rand(n, 1, generator=gen) - 0.5) * 0.6
        td = env.step(td.set("action", action))["next"]
        if bool(td["done"].any()):
            td = env.reset(td.select().set("_reset", td["done"].clone()))

    for _ in range(steps):
        step()
    times = []
    for _ in range(blocks):
        t0 = time.perf_counter()
        for _ in range(steps):
            step()
        times.append((time.perf_counter() - t0) / steps)
    return {"median_steps_per_s": n / statistics.median(times),
            "best_steps_per_s": n / min(times)}


def start(root: str, backend: str, args, core: int | None = None) -> subprocess.Popen:
    """A ``--measure`` process for ``root`` (pinned to ``core``, kernels on one thread)."""
    cmd = [sys.executable, __file__, "--measure", root, "--backends", backend, "--n",
           str(args.n), "--blocks", str(args.blocks), "--steps", str(args.steps)]
    env = dict(os.environ)
    pin = None
    if core is not None:
        env["CPP_RL_NUMBA_THREADS"] = "1"
        pin = lambda: os.sched_setaffinity(0, {core})  # noqa: E731
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=env, preexec_fn=pin)


def result_of(proc: subprocess.Popen) -> dict:
    out, err = proc.communicate()
    if proc.returncode:
        raise RuntimeError(f"a measuring process failed:\n{err[-3000:]}")
    return json.loads(out.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--base", default="HEAD~1", help="git revision to compare against")
    p.add_argument("--head", default=str(REPO), help="checkout of the new code")
    p.add_argument("--backends", nargs="+", default=["footprint", "flex"],
                   choices=["footprint", "flex"])
    p.add_argument("--n", type=int, default=64)
    p.add_argument("--rounds", type=int, default=4)
    p.add_argument("--blocks", type=int, default=10)
    p.add_argument("--steps", type=int, default=60)
    p.add_argument("--turns", action="store_true",
                   help="run base and head one after the other on all cores")
    p.add_argument("--json", default=None)
    p.add_argument("--measure", default=None, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.measure:
        print(json.dumps(measure(args.measure, args.backends[0], args.n, args.blocks,
                                 args.steps)))
        return 0
    for name in ("n", "rounds", "blocks", "steps"):
        if getattr(args, name) < 1:
            p.error(f"--{name} must be at least 1, got {getattr(args, name)}")
    if not (Path(args.head) / "cpp_rl" / "__init__.py").is_file():
        p.error(f"--head {args.head} is not a checkout of this project (no cpp_rl/ in it)")
    got = subprocess.run(["git", "-C", str(REPO), "rev-parse", "--verify", "--quiet",
                          f"{args.base}^{{commit}}"], capture_output=True, text=True)
    if got.returncode:
        p.error(f"--base {args.base!r} is not a git revision of {REPO}; pass a commit, tag or "
                f"branch (e.g. HEAD~1)")
    rev = got.stdout.strip()
    with tempfile.TemporaryDirectory(prefix="cpp_rl_base_") as tmp:
        base = str(Path(tmp) / "base")
        subprocess.run(["git", "-C", str(REPO), "worktree", "add", "--detach", "-q", base, rev],
                       check=True)
        try:
            result = {"base": rev, "head": args.head, "n": args.n, "rounds": args.rounds,
                      "blocks": args.blocks, "steps": args.steps,
                      "mode": "turns, all cores" if args.turns else
                      "side by side, one core each", "backends": {}}
            pinned = not args.turns
            cores = sorted(os.sched_getaffinity(0))
            if pinned and len(cores) < 2:
                raise SystemExit("side-by-side runs need 2 cores; pass --turns")
            for backend in args.backends:
                for root in (base, args.head):  # compile the kernels, build any table
                    result_of(start(root, backend, argparse.Namespace(n=args.n, blocks=1,
                                                                      steps=5)))
                runs = {"base": [], "head": []}
                for r in range(args.rounds):
                    roots = (("base", base), ("head", args.head))
                    if pinned:  # both at once, swapping cores every round
                        procs = [start(root, backend, args, cores[(i + r) % 2])
                                 for i, (_, root) in enumerate(roots)]
                        got = [result_of(q) for q in procs]
                    else:
                        got = [result_of(start(root, backend, args)) for _, root in roots]
                    for (name, _), res in zip(roots, got):
                        runs[name].append(res)
                    b, h = (x["median_steps_per_s"] for x in got)
                    print(f"{backend} round {r + 1}/{args.rounds}: base {b:,.0f}, head {h:,.0f} "
                          f"steps/s (median blocks; head / base {h / b:.2f})", file=sys.stderr)
                summary = {}
                for name, rs in runs.items():
                    summary[name] = {k: statistics.median(x[k] for x in rs)
                                     for k in ("median_steps_per_s", "best_steps_per_s")}
                summary["head_over_base_median"] = (summary["head"]["median_steps_per_s"]
                                                    / summary["base"]["median_steps_per_s"])
                summary["head_over_base_best"] = (summary["head"]["best_steps_per_s"]
                                                  / summary["base"]["best_steps_per_s"])
                summary["head_over_base_rounds"] = [
                    h["median_steps_per_s"] / b["median_steps_per_s"]
                    for b, h in zip(runs["base"], runs["head"])]
                summary["runs"] = runs
                result["backends"][backend] = summary
        finally:
            subprocess.run(["git", "-C", str(REPO), "worktree", "remove", "--force", base],
                           check=False)
    result["load_average"] = os.getloadavg()[0]
    text = json.dumps(result, indent=2)
    print(text)
    if args.json:
        Path(args.json).write_text(text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
