"""The timing harness of benchmarks/step_parts.py: wrappers restored, inputs restored."""

import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).parents[1] / "benchmarks"))
import step_parts as sp  # noqa: E402

from cpp_rl import kernels  # noqa: E402
from cpp_rl.envs.coverage import CoverageEnv  # noqa: E402


def test_timed_parts_times_the_calls_and_puts_them_back():
    finite, observation = kernels.finite, CoverageEnv.__dict__["_observation"]
    acc, captures, capture = {}, {}, [True]
    with sp.timed_parts(acc, captures, capture):
        assert kernels.finite is not finite
        assert kernels.finite(torch.zeros(3)) is True
        assert kernels.finite(torch.tensor([0.0, float("nan")])) is False
    assert kernels.finite is finite and CoverageEnv.__dict__["_observation"] is observation
    assert set(acc) == {"action check"} and acc["action check"] > 0.0
    assert captures == {}  # only kernels are captured


def test_isolated_calls_see_the_captured_inputs():
    """A "kernel" that adds b into a (and records what it saw): each timed call starts from
    the captured a, so every call sees [1, 2]; the read-only b is not restored or copied."""
    seen = []

    def add(a, b):
        seen.append(a.copy())
        a += b

    a, b = np.array([1.0, 2.0]), np.array([10.0, 20.0])
    snap = sp._snapshot([a, b])
    assert snap[0] is not a and np.array_equal(snap[0], a)
    t = sp.isolated([(add, [a, b])], calls=4)
    assert t >= 0.0
    assert len(seen) == 5  # the trial call, then 4 timed ones
    assert all(np.array_equal(s, [1.0, 2.0]) for s in seen)
    assert np.array_equal(b, [10.0, 20.0])
