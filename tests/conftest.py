"""Shared fixtures: a private cache, the SPONGE data directory, composed configs."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

if not os.environ.get("DISPLAY"):
    os.environ.setdefault("MUJOCO_GL", "egl")  # headless: no GLFW window system

REPO = Path(__file__).resolve().parents[1]
SHARED_SPONGE = REPO.parent / "shared" / "datasets" / "sponge"


def sponge_dir() -> Path | None:
    for cand in (os.environ.get("CPP_RL_DATA"), SHARED_SPONGE):
        if cand and (Path(cand) / "bowl_ycb.obj").is_file():
            return Path(cand)
    return None


@pytest.fixture(scope="session", autouse=True)
def _private_cache(tmp_path_factory):
    """Every test run builds into its own cache, so cached results never hide a change."""
    os.environ["CPP_RL_CACHE"] = str(tmp_path_factory.mktemp("cache"))
    if sponge_dir() is not None:
        os.environ["CPP_RL_DATA"] = str(sponge_dir())
    yield


needs_sponge = pytest.mark.skipif(sponge_dir() is None,
                                  reason="SPONGE meshes not found (set CPP_RL_DATA)")


def compose_cfg(*overrides: str):
    """The typed config for ``overrides``, composed like the command line does."""
    from cpp_rl.config import compose

    return compose(overrides)


_GEOMETRY: dict = {}


def geometry(name: str, boundary: str = "square", *extra: str):
    """Build (once per test run) the geometry of a catalog object."""
    from cpp_rl.geometry.objects import build_geometry

    key = (name, boundary, extra)
    if key not in _GEOMETRY:
        cfg = compose_cfg(f"object={name}", f"uv={boundary}", *extra)
        _GEOMETRY[key] = build_geometry(cfg.object, cfg.uv, cfg.data_dir, use_cache=False)
    return _GEOMETRY[key]


def env_rollout(env, steps: int, seed: int, hook=None):
    """``steps`` random steps of a batched coverage env (actions uniform in +-0.8 rad, from a
    generator seeded ``seed``), resetting the envs that finish; ``hook(env)`` after each step.
    Returns the steps' outputs stacked (steps, N)."""
    import torch

    n = env.batch_size[0]
    gen = torch.Generator().manual_seed(seed)
    td, out = env.reset(), []
    for _ in range(steps):
        td = env.step(td.set("action", (torch.rand(n, 1, generator=gen) * 2 - 1) * 0.8))
        td = td["next"]
        out.append(td.clone())
        if hook is not None:
            hook(env)
        if td["done"].any():
            td = env.reset(td.select().set("_reset", td["done"].clone()))
    return torch.stack(out)
