"""The timing harness of benchmarks/speed/step_parts.py: wrappers restored, inputs restored."""

import numpy as np
import torch

from benchmarks.speed import step_parts as sp
from cpp_rl import kernels
from cpp_rl.envs.coverage import CoverageEnv


def test_timed_parts_times_the_calls_and_puts_them_back():
    turn, observation = kernels.turn, CoverageEnv.__dict__["_observation"]
    acc, captures, capture = {}, {}, [True]
    with sp.timed_parts(acc, captures, capture):
        assert kernels.turn is not turn
        heading = torch.zeros(2)
        assert kernels.turn(heading, torch.tensor([0.25, -0.5]), 1.0) is True
        assert kernels.turn(heading, torch.tensor([0.0, float("nan")]), 1.0) is False
        assert torch.equal(heading, torch.tensor([0.25, -0.5]))
    assert kernels.turn is turn and CoverageEnv.__dict__["_observation"] is observation
    assert set(acc) == {"turn"} and acc["turn"] > 0.0
    assert captures == {}  # only kernels are captured


def test_isolated_calls_see_the_captured_inputs():
    """A "kernel" that adds b into a (and records what it saw): each timed call starts from
    the captured a, so every call sees [1, 2]; the read-only b is not restored or copied."""
    seen = []

    def add(a, b):
        seen.append(a.copy())
        a += b

    a, b = np.array([1.0, 2.0]), np.array([10.0, 20.0])
    snap = sp._snapshot([a, b, 3])
    assert snap[0] is not a and np.array_equal(snap[0], a) and snap[2] == 3
    t = sp.isolated([(add, [a, b])], calls=4)
    assert t >= 0.0
    assert len(seen) == 5  # the trial call, then 4 timed ones
    assert all(np.array_equal(s, [1.0, 2.0]) for s in seen)
    assert np.array_equal(b, [10.0, 20.0])


def test_parts_of_a_block_by_hand():
    """Two steps: 4 ms in all, 1 ms in the press kernel, 0.5 ms of press_into's own Python,
    0.5 ms of observation: per step 2, 0.5, 0.25, 0.25, and 1 ms left."""
    parts = sp._parts({"step": 4e-3, "press kernel": 1e-3, "press_into (Python)": 0.5e-3,
                       "observation": 0.5e-3}, steps=2)
    expect = {"step": 2.0, "press kernel": 0.5, "press_into (Python)": 0.25,
              "observation": 0.25, "serial rest": 1.0}
    assert parts.keys() == expect.keys()
    assert all(abs(parts[k] - v) < 1e-12 for k, v in expect.items())


def test_a_wrapped_call_inside_another_counts_once():
    """An outer call of 0.02 s that makes an inner one of 0.03 s: the inner gets its 0.03 s,
    the outer only its own 0.02 s (the time outside the inner call)."""
    import time
    from types import SimpleNamespace

    ns = SimpleNamespace()
    ns.inner = lambda: time.sleep(0.03)
    ns.outer = lambda: (time.sleep(0.02), ns.inner())
    acc = {}
    with sp.timed_parts(acc, {}, [False], [("outer", ns, "outer"), ("inner", ns, "inner")]):
        ns.outer()
    assert 0.03 <= acc["inner"] < 0.045
    assert 0.02 <= acc["outer"] < 0.03
