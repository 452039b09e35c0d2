"""The TSP solvers that order SPONGE's press centres, against brute force."""

from __future__ import annotations

import numpy as np
import pytest

from cpp_rl.errors import ConfigError
from cpp_rl.policies.sponge.tsp import brute_force_tsp, distance_matrix, solve_tsp, tour_length


def _instance(seed: int, n: int = 8, dim: int = 2) -> np.ndarray:
    return distance_matrix(np.random.default_rng(seed).uniform(size=(n, dim)))


def test_hand_computed_square_and_line():
    square = distance_matrix(np.array([[0, 0], [1, 1], [1, 0], [0, 1]], float))
    order, length = brute_force_tsp(square, closed=True)
    assert length == pytest.approx(4.0)
    assert tour_length(order, square, closed=True) == pytest.approx(4.0)
    assert brute_force_tsp(square, closed=False)[1] == pytest.approx(3.0)
    line = distance_matrix(np.array([[3.0], [0.0], [5.0], [1.0], [4.0], [2.0], [7.0], [6.0]]))
    for method in ("lkh", "local"):
        path = solve_tsp(line, closed=False, method=method)
        assert tour_length(path, line) == pytest.approx(7.0)  # end to end, sorted
        fixed = solve_tsp(line, closed=False, start=0, method=method)  # from x = 3
        assert fixed[0] == 0
        assert tour_length(fixed, line) == pytest.approx(3.0 + 7.0)  # 3 -> 7 -> 0 or 3 -> 0 -> 7


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("closed,start", [(False, None), (False, 3), (True, None)])
def test_lkh_matches_brute_force(seed, closed, start):
    d = _instance(seed, n=8 if seed % 2 else 9, dim=2 if seed < 3 else 3)
    best_order, best = brute_force_tsp(d, closed, start)
    order = solve_tsp(d, closed=closed, start=start, method="lkh")
    assert sorted(order.tolist()) == list(range(len(d)))
    if start is not None:
        assert order[0] == start
    assert tour_length(order, d, closed) == pytest.approx(best, rel=1e-5)
    assert tour_length(best_order, d, closed) == pytest.approx(best)


@pytest.mark.parametrize("seed", range(4))
def test_local_search_is_a_two_opt_optimum(seed):
    d = _instance(seed, n=12)
    order = solve_tsp(d, closed=False, method="local")
    assert sorted(order.tolist()) == list(range(12))
    length = tour_length(order, d)
    for i in range(len(order) - 1):  # no segment reversal shortens it
        for j in range(i + 1, len(order)):
            cand = np.r_[order[:i], order[i:j + 1][::-1], order[j + 1:]]
            assert tour_length(cand, d) >= length - 1e-9
    small = _instance(seed, n=8)
    ref = brute_force_tsp(small)[1]
    got = tour_length(solve_tsp(small, method="local"), small)
    assert ref - 1e-9 <= got <= 1.1 * ref  # a heuristic: near the optimum on small instances


def test_large_instance_beats_nearest_neighbour():
    pts = np.random.default_rng(5).uniform(size=(80, 3))
    d = distance_matrix(pts)
    order = solve_tsp(d, method="lkh")
    assert sorted(order.tolist()) == list(range(80))
    # the nearest-neighbour path from city 0 (what a naive planner does)
    nn, seen = [0], {0}
    for _ in range(79):
        row = [(d[nn[-1], j], j) for j in range(80) if j not in seen]
        nn.append(min(row)[1])
        seen.add(nn[-1])
    assert tour_length(order, d) < 0.95 * tour_length(np.array(nn), d)


def test_bad_input():
    with pytest.raises(ConfigError, match="square"):
        solve_tsp(np.zeros((3, 4)))
    with pytest.raises(ConfigError, match="start"):
        solve_tsp(_instance(0), start=20)
    with pytest.raises(ConfigError, match="method"):
        solve_tsp(_instance(0, n=10), method="genetic")
    with pytest.raises(ConfigError, match="non-negative"):
        solve_tsp(-_instance(0))
