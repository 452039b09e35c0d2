"""UV pose sequences for exercising the simulation (the planners proper are the policies).

A pose is ``(u, v, heading)``. Like the agent (fixed speed, bounded angular velocity), these
paths never turn in place: they move ``step`` UV units a pose and turn along arcs.
"""

from __future__ import annotations

import numpy as np


def _line(p0: np.ndarray, p1: np.ndarray, step: float) -> np.ndarray:
    seg = p1 - p0
    n = max(1, round(float(np.linalg.norm(seg)) / step))
    s = np.arange(1, n + 1)[:, None] / n
    h = np.arctan2(seg[1], seg[0])
    return np.column_stack([p0 + s * seg, np.full(n, h)])


def _arc(centre: np.ndarray, radius: float, a0: float, a1: float, step: float) -> np.ndarray:
    """Poses along a circular arc from angle a0 to a1 (counter-clockwise if a1 > a0)."""
    n = max(1, int(np.ceil(abs(a1 - a0) * radius / step)))
    a = a0 + (a1 - a0) * np.arange(1, n + 1) / n
    pts = centre + radius * np.column_stack([np.cos(a), np.sin(a)])
    return np.column_stack([pts, a + np.sign(a1 - a0) * np.pi / 2])


def zigzag_sweep(n_lanes: int = 5, margin: float = 0.8, step: float = 0.02) -> np.ndarray:
    """A boustrophedon over ``[-margin, margin]^2``: ``n_lanes`` lanes along u joined by
    half-circles (turn per pose = step / radius). (N, 3)."""
    v = np.linspace(-margin, margin, n_lanes)
    radius = (v[1] - v[0]) / 2 if n_lanes > 1 else margin
    x0, x1 = -margin + radius, margin - radius
    poses = [np.array([[x0, v[0], 0.0]])]
    for k, vk in enumerate(v):
        forward = k % 2 == 0
        a, b = (np.array([x0, vk]), np.array([x1, vk])) if forward else (
            np.array([x1, vk]), np.array([x0, vk]))
        poses.append(_line(a, b, step))
        if k + 1 < n_lanes:
            c = np.array([b[0], vk + radius])
            poses.append(_arc(c, radius, -np.pi / 2, np.pi / 2, step) if forward
                         else _arc(c, radius, -np.pi / 2, -3 * np.pi / 2, step))
    out = np.vstack(poses)
    out[:, 2] = (out[:, 2] + np.pi) % (2 * np.pi) - np.pi
    return out


def stroke(start, end, step: float = 0.02) -> np.ndarray:
    """A straight stroke from ``start`` to ``end`` (UV), the first pose at ``start``. (N, 3)."""
    p0, p1 = np.asarray(start, np.float64), np.asarray(end, np.float64)
    line = _line(p0, p1, step)
    return np.vstack([[[*p0, line[0, 2]]], line])


def random_walk(seed: int, n: int = 300, step: float = 0.02, limit: float = 0.95,
                max_turn: float = 0.35) -> np.ndarray:
    """A random walk like an untrained agent's: fixed speed ``step`` (UV units a pose), the
    heading turned by a uniform draw in ``[-max_turn, max_turn]`` (radians) each pose, and by
    ``max_turn`` more where the next point would leave ``[-limit, limit]^2`` (then clipped).
    Starts at a uniform point of ``[-0.5, 0.5]^2`` with a uniform heading. (n, 3)."""
    rng = np.random.default_rng(seed)
    p, h = rng.uniform(-0.5, 0.5, 2), rng.uniform(-np.pi, np.pi)
    out = np.empty((n, 3))
    for k in range(n):
        h += rng.uniform(-max_turn, max_turn)
        q = p + step * np.array([np.cos(h), np.sin(h)])
        if np.abs(q).max() > limit:
            h += max_turn
            q = p + step * np.array([np.cos(h), np.sin(h)])
        p = np.clip(q, -limit, limit)
        out[k] = (*p, (h + np.pi) % (2 * np.pi) - np.pi)
    return out
