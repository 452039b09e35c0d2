"""Coverage policies: the learned agent and the baselines, behind one interface."""

from cpp_rl.policies.base import Policy, PolicyContext, PolicyState
from cpp_rl.policies.registry import known_policies, make_policy, register

__all__ = ["Policy", "PolicyContext", "PolicyState", "known_policies", "make_policy", "register"]
