"""Trained agents shipped by name: the actor weights of training runs, with a manifest.

    python -m cpp_rl.plan object=bowl7 policy=sac policy.agent=bowl7
    python -m cpp_rl.plan object=torso_back policy=sac policy.agent=generalist
    python -m cpp_rl.agents                                  # list them
    python -m cpp_rl.agents ship RUN/best.pt --name bowl7    # add or replace one

Each agent is one file ``<name>.pt`` in this folder (``$CPP_RL_AGENTS`` names another): the trunk and actor weights (what the
``sac`` policy acts with; no critic, optimiser or buffer), the training config and the
evaluation that chose it. ``manifest.json`` lists, per name: the file and its SHA-256, the
objects it was trained on, the preset (algo, model, contact backend, reward), the frames and
training minutes, the code revision it was trained at, the command that trained it and its
last evaluation in training. :func:`agent_path` checks the checksum before a file is loaded.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import os
from pathlib import Path
from typing import Any

from cpp_rl.errors import ConfigError
from cpp_rl.io import atomic_file, write_json

AGENTS_DIR = Path(__file__).resolve().parent
MANIFEST = "manifest.json"
KIND = "cpp_rl.agent"  # the `kind` of a shipped file (a training checkpoint has none)
MAX_BYTES = 5_000_000  # a shipped agent stays well under this (the actor only)


def sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def agents_dir(folder: str | Path | None = None) -> Path:
    """``folder``, or the shipped agents' folder (this package; ``$CPP_RL_AGENTS`` overrides
    it, e.g. for a zoo of one's own)."""
    return Path(folder or os.environ.get("CPP_RL_AGENTS") or AGENTS_DIR)


def manifest(folder: str | Path | None = None) -> dict[str, dict[str, Any]]:
    """``{name: entry}`` of the agents in ``folder`` (empty when it has no manifest)."""
    path = agents_dir(folder) / MANIFEST
    if not path.is_file():
        return {}
    return json.loads(path.read_text())["agents"]


def known_agents(folder: str | Path | None = None) -> list[str]:
    return sorted(manifest(folder))


def agent_path(name: str, folder: str | Path | None = None) -> Path:
    """The file of the shipped agent ``name``, its checksum checked; a :class:`ConfigError`
    naming the known agents when there is none, or saying so when the file was altered."""
    entries = manifest(folder)
    if name not in entries:
        known = ", ".join(sorted(entries)) or "none shipped"
        raise ConfigError(f"policy.agent={name}: no such agent; known agents: {known} (or "
                          f"policy.checkpoint=PATH for a training run's checkpoint.pt / best.pt)")
    entry = entries[name]
    path = agents_dir(folder) / entry["file"]
    if not path.is_file():
        raise ConfigError(f"policy.agent={name}: its file {path} is missing; reinstall cpp_rl "
                          f"(git checkout {path.name})")
    if sha256(path) != entry["sha256"]:
        raise ConfigError(f"policy.agent={name}: {path} does not match its checksum in "
                          f"{MANIFEST}; restore it (git checkout) or ship it again")
    return path


def trained_objects(train_cfg: dict) -> list[str]:
    """The objects a training config trained on: ``train.objects``, else ``object.name``."""
    return list(train_cfg.get("train", {}).get("objects") or [train_cfg["object"]["name"]])


def ship(source: str | Path, name: str, command: str | None = None,
         folder: str | Path | None = None, revision: str | None = None) -> dict[str, Any]:
    """Write the agent of the training file ``source`` (a run's ``best.pt`` or
    ``checkpoint.pt``) as ``<folder>/<name>.pt`` and its manifest entry (both atomically);
    returns the entry. ``command``: how it was trained (kept in the manifest); ``revision``:
    the code revision it was trained at, where the file does not record one."""
    import torch

    from cpp_rl.policies.sac import load_agent

    if not name.replace("_", "").replace("-", "").isalnum():
        raise ConfigError(f"agent name '{name}': use letters, digits, '-' and '_' only")
    load_agent(source)  # the same checks (and one-line errors) as the planner's
    state = torch.load(Path(source).expanduser(), map_location="cpu", weights_only=False)
    cfg = state["config"]
    counters = state.get("counters") or {}
    row = state.get("eval") or (state.get("history") or [{}])[-1]
    rev = state.get("code_revision") or revision
    out = {"version": 1, "kind": KIND, "name": name, "config": cfg,
           "modules": {"trunk": state["modules"]["trunk"], "actor": state["modules"]["actor"]},
           "eval": row, "code_revision": rev, "counters": counters}
    folder = agents_dir(folder)
    target = folder / f"{name}.pt"
    with atomic_file(target) as tmp:  # (removed, and nothing replaced, when it is too large)
        torch.save(out, tmp)
        size = tmp.stat().st_size
        if size > MAX_BYTES:
            raise ConfigError(f"{source}: the actor takes {size / 1e6:.1f} MB, over the "
                              f"{MAX_BYTES / 1e6:.0f} MB a shipped agent may take; ship a "
                              f"smaller model (model=cpu16)")
    train_s = counters.get("elapsed_s", 0.0) - counters.get("eval_s", 0.0)
    entry = {"file": target.name, "sha256": sha256(target), "bytes": size,
             "objects": trained_objects(cfg),
             "preset": {"algo": cfg["algo"]["name"], "model": cfg["model"]["name"],
                        "contact": cfg["contact"]["backend"], "reward": cfg["reward"]["name"],
                        "reward_scale": cfg["reward"].get("scale")},
             "frames": row.get("frames", counters.get("frames")),
             "train_minutes": round(row.get("train_minutes", train_s / 60), 2),
             "code_revision": rev,
             "command": command,
             "eval": {k: row.get(k) for k in ("coverage", "reached_95", "length_to_95_m",
                                              "steps")}}
    with open(folder / (MANIFEST + ".lock"), "w") as lock:  # two runs may ship at once
        fcntl.flock(lock, fcntl.LOCK_EX)
        entries = manifest(folder)
        entries[name] = entry
        with atomic_file(folder / MANIFEST) as tmp:
            write_json(tmp, {"agents": dict(sorted(entries.items()))})
    return entry
