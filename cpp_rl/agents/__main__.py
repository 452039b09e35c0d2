"""``python -m cpp_rl.agents``: list the shipped agents, or ``ship`` one (:mod:`cpp_rl.agents`)."""

from __future__ import annotations

import argparse
import math
import sys
from typing import Any

from cpp_rl.agents import manifest, ship
from cpp_rl.errors import ConfigError


def _fmt(v: Any, spec: str) -> str:
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, spec)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m cpp_rl.agents", description="Trained agents shipped by name: list them, or ship one.")
    sub = p.add_subparsers(dest="cmd")
    s = sub.add_parser("ship", help="add or replace a shipped agent from a training file")
    s.add_argument("source", help="a training run's best.pt or checkpoint.pt")
    s.add_argument("--name", required=True, help="the agent's name (policy.agent=NAME)")
    s.add_argument("--command", default=None, help="the command that trained it")
    s.add_argument("--revision", default=None,
                   help="the code revision it was trained at, if the file records none")
    s.add_argument("--folder", default=None,
                   help="the zoo's folder (default: cpp_rl/agents, or $CPP_RL_AGENTS)")
    args = p.parse_args(argv)
    try:
        if args.cmd == "ship":
            entry = ship(args.source, args.name, args.command, args.folder, args.revision)
            print(f"shipped {args.name}: {entry['file']} ({entry['bytes'] / 1e3:.0f} kB), "
                  f"trained on {', '.join(entry['objects'])}")
            return 0
        entries = manifest()
        if not entries:
            print("no agents shipped")
            return 0
        print(f"{'name':<12} {'objects':<24} {'preset':<24} {'frames':>10} {'min':>6} "
              f"{'kB':>5}  revision")
        for n, e in sorted(entries.items()):
            objs = ", ".join(e["objects"])
            objs = objs if len(objs) <= 24 else f"{len(e['objects'])} objects"
            pre = f"{e['preset']['algo']} {e['preset']['model']} {e['preset']['contact']}"
            print(f"{n:<12} {objs:<24} {pre:<24} {_fmt(e['frames'], ',d'):>10} "
                  f"{_fmt(e['train_minutes'], '.1f'):>6} {e['bytes'] / 1e3:>5.0f}  "
                  f"{(e['code_revision'] or '-')[:12]}")
        return 0
    except ConfigError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
