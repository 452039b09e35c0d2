"""The policy registry: every planner, learned or baseline, by name.

An explicit table (name -> ``module:Class``), imported lazily so a policy's heavy dependencies
load only when it is used. Each class is built as ``Class(cfg)`` from the whole composed config
and implements :class:`cpp_rl.policies.base.Policy`.

>>> make_policy(cfg)            # cfg.policy.name == "zigzag"               # doctest: +SKIP
"""

from __future__ import annotations

import importlib

from cpp_rl.errors import ConfigError
from cpp_rl.policies.base import Policy

_REGISTRY: dict[str, str] = {
    "zigzag": "cpp_rl.policies.zigzag:ZigzagPolicy",
    "spiral": "cpp_rl.policies.spiral:SpiralPolicy",
    "sponge": "cpp_rl.policies.sponge.planner:SpongePolicy",
    "random": "cpp_rl.policies.random:RandomPolicy",
    "sac": "cpp_rl.policies.sac:SACPolicy",
}


def register(name: str, target: str) -> None:
    """Register ``target`` (``"package.module:Class"``) as policy ``name``."""
    if ":" not in target:
        raise ConfigError(f"policy target must be 'module:Class', got '{target}'")
    _REGISTRY[name] = target


def known_policies() -> list[str]:
    """The registered policy names."""
    return list(_REGISTRY)


def policy_class(name: str) -> type:
    """The class registered as ``name``; a clear error listing the known names otherwise."""
    if name not in _REGISTRY:
        raise ConfigError(f"unknown policy '{name}'; known policies: "
                          f"{', '.join(known_policies())}")
    module, cls = _REGISTRY[name].split(":")
    return getattr(importlib.import_module(module), cls)


def make_policy(cfg) -> Policy:
    """The policy ``cfg.policy.name``, built from the composed config ``cfg``."""
    return policy_class(cfg.policy.name)(cfg)
