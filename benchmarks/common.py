"""Shared pieces of the benchmark scripts: Markdown tables, outputs and the code's commit
(:func:`cpp_rl.io.git_commit`). (Configs are composed by :func:`cpp_rl.config.compose`, as on
the command line.)"""

from __future__ import annotations

import json
from typing import Any, Sequence

from cpp_rl.io import git_commit  # noqa: F401  (re-exported for the benchmark scripts)


def markdown(rows: list[dict], columns: Sequence[tuple[str, str]]) -> str:
    """A Markdown table of ``rows`` with ``columns`` = (key, format) pairs."""
    head = "| " + " | ".join(c for c, _ in columns) + " |"
    sep = "|" + "|".join("---" for _ in columns) + "|"
    body = ["| " + " | ".join(f.format(r[c]) for c, f in columns) + " |" for r in rows]
    return "\n".join([head, sep, *body])


def report_json(result: Any, path: str | None) -> None:
    """Print ``result`` as JSON and write it to ``path`` when given."""
    print(json.dumps(result, indent=2))
    if path:
        with open(path, "w") as fh:
            json.dump(result, fh, indent=2)


def report_against_mujoco(result: dict, mujoco_rate: float, env: str, path: str | None) -> None:
    """Print the N = 64 ``env`` rate against MuJoCo's control steps/s with the host's load, then
    :func:`report_json` the result."""
    import os

    print(f"MuJoCo backend: {mujoco_rate:.1f} control steps/s; N = 64 {env} / MuJoCo = "
          f"{result['ratio_env64_to_mujoco']:.0f}x (1-minute load average "
          f"{result['load_average']:.1f} on {os.cpu_count()} cores)")
    report_json(result, path)


def write_outputs(rows: Any, table: str, json_path: str | None, md_path: str | None) -> None:
    """Write the rows as JSON and the table as Markdown, where asked."""
    if json_path:
        with open(json_path, "w") as fh:
            json.dump(rows, fh, indent=2)
    if md_path:
        with open(md_path, "w") as fh:
            fh.write(table + "\n")
