"""Where a coverage env step goes: its parts timed inside the real step loop.

    python -m benchmarks.speed.step_parts [--contact flex] [--object bowl_procedural]
        [--envs 64] [--steps 40] [--repeats 12] [--threads 2 1] [--json FILE]

Runs the env with full observations (egocentric maps, 4 scales of 32 x 32, factor 4, R = 128)
as ``throughput.py`` does, and times, within each timed block of ``--steps`` steps, the
calls the step makes (their wall time, summed, each less the timed calls inside it): the fused
press kernel and its Python wrapper (``press_into``), the maps kernel and its wrapper, the
observation (built by the torch path and at resets), the reward terms, the turn (with the
action check) and the move, and the partial resets of the envs that finish (the env's, the
maps', TorchRL's merge); ``serial rest`` is the step's wall time less all of them (TorchRL's
step machinery, the env's own Python and torch ops, the loop). Then each kernel
alone, called back to back on the arguments it had in the step (copied in four rounds spread
over the run; the arrays it writes restored before each call: ``isolated``): the gap
to its time inside the step is what the step around it costs it (caches, the second thread
waking). The kernel threads take turns block by block (``--threads``), so that their figures
share the machine's spells. Each figure is the median over ``--repeats`` blocks.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import statistics
import time

import numpy as np
import torch
from torchrl.envs.transforms import _base as torchrl_transforms

from benchmarks.common import markdown, report_json
from benchmarks.speed.throughput_flex import env_stepper
from cpp_rl import kernels
from cpp_rl.config import compose
from cpp_rl.contact import footprint as footprint_mod
from cpp_rl.contact import make_backend
from cpp_rl.contact.flex import backend as flex_mod
from cpp_rl.envs import coverage as coverage_mod
from cpp_rl.geometry.objects import build_geometry
from cpp_rl.kernels import maps as kernel_maps
from cpp_rl.kernels import press as kernel_press
from cpp_rl.transforms import maps as maps_mod

# (label, module, attribute): the calls timed, each less the timed calls inside it (so that
# "press_into (Python)" is the wrapper without its kernel); a kernel's label ends in "kernel"
PARTS = [
    ("press_into (Python)", flex_mod.FlexContact, "press_into"),
    ("press_into (Python)", footprint_mod.FootprintContact, "press_into"),
    ("press kernel", flex_mod, "_press_kernel"),
    ("press kernel", kernel_press, "_press_kernel"),
    ("maps transform (Python)", maps_mod.EgocentricMaps, "_call"),
    ("maps kernel", kernel_maps, "_maps_kernel"),
    ("observation", coverage_mod.CoverageEnv, "_observation"),
    ("reward terms", kernels, "step_terms"),
    ("turn", kernels, "turn"),
    ("move", kernels, "move"),
    # the partial resets of the envs that finish (summed over the block, so per step they are
    # the resets' share): the env's own, the maps' and TorchRL's merge of the reset tensordict
    ("env reset", coverage_mod.CoverageEnv, "_reset"),
    ("maps reset (Python)", maps_mod.EgocentricMaps, "_reset"),
    ("reset merge (TorchRL)", torchrl_transforms, "_update_during_reset"),
]


CAPTURES = 4  # the kernels' arguments are captured (copied whole) in this many rounds


def _snapshot(args) -> list:
    """A kernel's arguments as they are now, every array copied (so that calling the kernel on
    them leaves the env alone)."""
    return [a.copy() if isinstance(a, np.ndarray) else a for a in args]


def _parts(block: dict, steps: int) -> dict:
    """One timed block's ms a step per part (each already less the timed parts inside it), and
    the step less every part (``serial rest``)."""
    parts = {k: 1e3 * v / steps for k, v in block.items()}
    parts["serial rest"] = parts["step"] - sum(v for k, v in parts.items() if k != "step")
    return parts


@contextlib.contextmanager
def timed_parts(acc: dict, captures: dict, capture: list, parts: list | None = None):
    """Wrap the calls of ``parts`` (default :data:`PARTS`) so that each adds its wall time,
    less that of the wrapped calls it makes, to ``acc[label]``; while ``capture[0]`` is set, a
    kernel's call also appends ``(kernel, its arguments before the call)`` to
    ``captures[label]`` (the wrappers are removed on exit)."""
    saved, inner = [], [0.0]  # inner[-1]: the wrapped calls' time inside the current one

    def wrap(label, fn):
        def timed(*args, **kw):
            if capture[0] and label.endswith("kernel"):
                captures.setdefault(label, []).append((fn, _snapshot(args)))
            inner.append(0.0)
            t0 = time.perf_counter()
            try:
                return fn(*args, **kw)
            finally:
                dt = time.perf_counter() - t0
                acc[label] = acc.get(label, 0.0) + dt - inner.pop()
                inner[-1] += dt
        return timed

    for label, owner, name in PARTS if parts is None else parts:
        fn = owner.__dict__.get(name) if isinstance(owner, type) else getattr(owner, name, None)
        if fn is None:
            continue
        saved.append((owner, name, fn))
        setattr(owner, name, wrap(label, fn))
    try:
        yield
    finally:
        for owner, name, fn in saved:
            setattr(owner, name, fn)


def isolated(captured: list, calls: int = 10) -> float:
    """Median seconds of a kernel called back to back on the arguments captured in the step
    (``(kernel, args)`` pairs, one per capturing round), each call on the arguments as the step
    gave them: the arrays a call writes (found by one trial call) are restored before each
    call, outside the timing."""
    times = []
    for fn, args in captured:
        fresh = _snapshot(args)
        fn(*args)
        written = [i for i, (w, f) in enumerate(zip(args, fresh))
                   if isinstance(w, np.ndarray) and not np.array_equal(w, f, equal_nan=True)]
        for _ in range(calls):
            for i in written:
                np.copyto(args[i], fresh[i])
            t0 = time.perf_counter()
            fn(*args)
            times.append(time.perf_counter() - t0)
    return statistics.median(times)


def measure(step, threads: list[int], steps: int, repeats: int) -> dict:
    """Per kernel thread count: the step's wall ms and each part's (each block's parts, then
    their medians over the blocks), and each kernel's isolated ms."""
    out = {t: {"blocks": []} for t in threads}
    acc, captures, capture = {}, {}, [False]
    with timed_parts(acc, captures, capture):
        for t in threads:  # warm-up (compiles, caches)
            kernels.set_threads(t)
            for _ in range(5):
                step()
        every = max(repeats // CAPTURES, 1)
        for r in range(repeats):
            for t in threads:
                kernels.set_threads(t)
                # the kernels' arguments, in CAPTURES rounds spread over the run
                capture[0] = t == threads[0] and r % every == 0 and r // every < CAPTURES
                step()
                capture[0] = False
                acc.clear()
                t0 = time.perf_counter()
                for _ in range(steps):
                    step()
                wall = time.perf_counter() - t0
                out[t]["blocks"].append({"step": wall, **dict(acc)})
    for t in threads:
        kernels.set_threads(t)
        blocks = [_parts(b, steps) for b in out[t].pop("blocks")]
        labels = sorted({k for b in blocks for k in b})
        out[t]["ms"] = {k: statistics.median(b.get(k, 0.0) for b in blocks) for k in labels}
        out[t]["isolated_ms"] = {k: 1e3 * isolated(v) for k, v in captures.items()}
    kernels.set_threads(0)
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--contact", default="flex",
                   help="contact backend (conf/contact): flex or footprint")
    p.add_argument("--object", default="bowl_procedural")
    p.add_argument("--envs", type=int, default=64)
    p.add_argument("--steps", type=int, default=40, help="steps per timed block")
    p.add_argument("--repeats", type=int, default=12, help="timed blocks per thread count")
    p.add_argument("--threads", type=int, nargs="+", default=[2, 1],
                   help="kernel thread counts, taking turns block by block")
    p.add_argument("--json", default=None)
    args = p.parse_args(argv)
    for name in ("envs", "steps", "repeats"):
        if getattr(args, name) < 1:
            p.error(f"--{name} must be at least 1, got {getattr(args, name)}")
    if min(args.threads) < 1:
        p.error(f"--threads takes thread counts of at least 1, got {args.threads}")
    logging.basicConfig(level=logging.WARNING)
    torch.set_num_threads(1)
    cfg = compose([f"object={args.object}", f"contact={args.contact}",
                   f"env.num_envs={args.envs}"])
    g = build_geometry(cfg.object, cfg.uv, cfg.data_dir, cfg.cache_dir, cfg.use_cache)
    backend = make_backend(cfg, [g], [0] * args.envs)
    step, _ = env_stepper(cfg, g, backend, {"n_scales": 4, "factor": 4.0, "size": 32})
    res = measure(step, args.threads, args.steps, args.repeats)
    rows = []
    for t, r in res.items():
        for part, ms in sorted(r["ms"].items(), key=lambda kv: -kv[1]):
            rows.append({"threads": t, "part": part, "ms": ms,
                         "share": ms / r["ms"]["step"] if part != "step" else 1.0,
                         "isolated": r["isolated_ms"].get(part, float("nan"))})
    print(markdown(rows, [("threads", "{}"), ("part", "{}"), ("ms", "{:.3f}"),
                          ("share", "{:.0%}"), ("isolated", "{:.3f}")]))
    steps_per_s = {t: args.envs / (r["ms"]["step"] / 1e3) for t, r in res.items()}
    report_json({"contact": args.contact, "object": args.object, "envs": args.envs,
                 "steps": args.steps, "repeats": args.repeats,
                 "env_steps_per_s": steps_per_s,
                 "parts_ms": {t: r["ms"] for t, r in res.items()},
                 "isolated_kernel_ms": {t: r["isolated_ms"] for t, r in res.items()}},
                args.json)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
