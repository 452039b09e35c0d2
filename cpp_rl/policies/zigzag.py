"""The zigzag baseline (paper Sec. IV-B, after Sheng et al. 2005), and the pieces every
open-loop planner shares.

The region of interest is mapped to the UV square ``[-1, 1]^2`` (``uv=square``); the zigzag runs
lanes along u at equal intervals in v, joined at alternating ends, and each UV pose is pressed
at S(u, v) on the surface by the same evaluation loop (and contact backend) as the agent.

Lane layout (lengths in metres at the config surface, converted to UV through the map):

- lane spacing ``s = policy.lane_spacing``, default the sponge's swept width (its long edge,
  ``sponge.size[0]``, which lies across the motion) times ``1 - overlap``, the overlap from
  :func:`cpp_rl.policies.base.resolve_overlap` (``policy.overlap``, else the object's tuned
  ``object.baselines.zigzag.overlap``, else 0.1; the plan logs which);
- metres -> UV: ``s_uv = s / q``, with ``q`` the ``policy.scale_quantile`` quantile (0.5: the
  median, 1.0: the max, i.e. the densest lanes) of the map's local scale across the lanes,
  ``|dS/dv|`` in metres per UV unit, over the ROI's real pixels (a harmonic map is not
  isometric: one quantile gives the equal UV intervals the paper describes);
- ``n = ceil(2 / s_uv)`` lanes, at ``v_k = -1 + (k + 1/2) 2 / n`` (equal intervals ``2 / n <=
  s_uv``; the outer lanes half an interval from the border, so their footprint reaches it);
- the lane ends stand ``policy.end_margin`` metres inside the border along u (default: half the
  sponge's short edge x ``1 - overlap``, so the pressed sponge reaches the border);
- turns (``policy.turns``): ``sharp`` (default; the classic boustrophedon of the paper's Fig. 4c:
  straight lanes joined by a straight step-over, the tool turning in place by at most
  ``policy.turn_step_deg`` a step at each corner, so the 90-degree corners count fully in
  S_|dgamma| and add no length) or ``arc`` (half circles of diameter ``2 / n``).

Every planner resamples its path at ``policy.step`` (default ``env.speed``, in
``env.speed_unit``: UV units or metres of 3D travel) since MuJoCo moves the sponge from one pose
to the next within one control step.
"""

from __future__ import annotations

import logging
import math
from abc import ABC, abstractmethod
from typing import Optional, Sequence

import numpy as np

from cpp_rl.errors import ConfigError
from cpp_rl.policies.base import PolicyContext, PolicyState, resolve_overlap

log = logging.getLogger(__name__)


def wrap_angles(a: np.ndarray | float) -> np.ndarray:
    """Angles wrapped to [-pi, pi)."""
    return np.mod(np.asarray(a, np.float64) + np.pi, 2 * np.pi) - np.pi


def pixel_uv(resolution: int) -> np.ndarray:
    """UV of the pixel centres. (R, R, 2) float: ``[..., 0]`` = u (columns), ``[..., 1]`` = v."""
    c = (np.arange(resolution) + 0.5) / resolution * 2 - 1
    u, v = np.meshgrid(c, c)  # row = v, column = u
    return np.stack([u, v], axis=-1)


def local_scale_quantile(geometry, direction: str, quantile: float) -> float:
    """A quantile of the map's stretch ``|J d|`` (metres per UV unit) over the ROI's real pixels.

    Parameters
    ----------
    geometry : Geometry
    direction : {"u", "v", "radial", "tangential"}
        ``d``: +u, +v, or the radial / tangential unit vector of the pixel's UV position (disk).
    quantile : float in [0, 1]

    Returns
    -------
    float, metres per UV unit.
    """
    r = geometry.raster
    real = r.valid & ~r.hole & (r.face >= 0)
    jac = geometry.uvmap.face_jacobians[r.face[real]]  # (n, 3, 2)
    uv = pixel_uv(r.resolution)[real]
    if direction == "u":
        d = np.tile([1.0, 0.0], (len(uv), 1))
    elif direction == "v":
        d = np.tile([0.0, 1.0], (len(uv), 1))
    elif direction in ("radial", "tangential"):
        phi = np.arctan2(uv[:, 1], uv[:, 0])
        d = np.stack([np.cos(phi), np.sin(phi)], axis=1)
        if direction == "tangential":
            d = np.stack([-d[:, 1], d[:, 0]], axis=1)
    else:
        raise ConfigError(f"unknown scale direction '{direction}'; use u, v, radial or "
                          f"tangential")
    stretch = np.linalg.norm(np.einsum("kij,kj->ki", jac, d), axis=1)
    return float(np.quantile(stretch, quantile))


def densify(poly: np.ndarray, max_gap: float) -> np.ndarray:
    """The polyline (K, 2) with points inserted so no gap exceeds ``max_gap``. (M, 2)."""
    poly = np.asarray(poly, np.float64)
    out = [poly[:1]]
    for a, b in zip(poly[:-1], poly[1:]):
        n = max(1, int(math.ceil(np.linalg.norm(b - a) / max_gap)))
        out.append(a + (b - a) * (np.arange(1, n + 1) / n)[:, None])
    return np.vstack(out)


def resample(poly: np.ndarray, step: float, uvmap=None) -> np.ndarray:
    """Points at equal arc length along a UV polyline, both ends kept.

    Parameters
    ----------
    poly : (K, 2) float
        UV polyline.
    step : float
        Wanted spacing: UV units, or metres of 3D travel when ``uvmap`` is given. The spacing
        used is the segment's length over ``ceil(length / step)`` (never longer than ``step``).
    uvmap : UVMap or None
        Measure arc length on the surface S(u, v) instead of in UV.

    Returns
    -------
    (M, 2) float, M >= 1 (one point for a zero-length polyline).
    """
    poly = np.asarray(poly, np.float64)
    if uvmap is not None:
        poly = densify(poly, 0.002)
        pts = uvmap.point(poly)
    else:
        pts = poly
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
    if s[-1] <= 0:
        return poly[:1].copy()
    n = max(1, int(math.ceil(s[-1] / step - 1e-9)))
    t = np.linspace(0.0, s[-1], n + 1)
    return np.column_stack([np.interp(t, s, poly[:, 0]), np.interp(t, s, poly[:, 1])])


def assemble(segments: Sequence[np.ndarray], step: float, turn_step: float, uvmap=None
             ) -> np.ndarray:
    """Poses along consecutive polylines, each resampled at ``step``, with in-place turns.

    The heading of a pose is the direction of the move that reaches it (the env's kinematics:
    turn, then move); the first pose takes the first move's direction. Wherever the heading
    would change by more than ``turn_step`` in one move, the tool first turns in place (poses at
    the same UV point) in equal increments of at most ``turn_step``.

    Parameters
    ----------
    segments : list of (K, 2) float
        UV polylines, each starting where the previous one ends.
    step : float
        Spacing (UV units, or metres with ``uvmap``).
    turn_step : float
        Largest heading change a move, radians.
    uvmap : UVMap or None

    Returns
    -------
    (T, 3) float: ``(u, v, heading)``.
    """
    pts = [resample(segments[0], step, uvmap)]
    for seg in segments[1:]:
        pts.append(resample(seg, step, uvmap)[1:])
    p = np.vstack(pts)
    if len(p) == 1:
        return np.array([[p[0, 0], p[0, 1], 0.0]])
    d = np.diff(p, axis=0)
    h = np.arctan2(d[:, 1], d[:, 0])  # heading of the move into p[i + 1]
    poses = [[p[0, 0], p[0, 1], h[0]]]
    for i in range(len(h)):
        prev = poses[-1][2]
        dh = float(wrap_angles(h[i] - prev))
        k = max(1, int(math.ceil(abs(dh) / turn_step - 1e-9)))
        for j in range(1, k):  # turn in place at p[i]; the last increment comes with the move
            poses.append([p[i, 0], p[i, 1], float(wrap_angles(prev + dh * j / k))])
        poses.append([p[i + 1, 0], p[i + 1, 1], float(wrap_angles(prev + dh))])
    return np.asarray(poses, np.float64)


class PlannedPolicy(ABC):
    """Base of the open-loop planners: :meth:`plan` gives the whole pose sequence at reset.

    Attributes
    ----------
    poses : (T, 3) float
        The planned ``(u, v, heading)`` poses (after :meth:`reset`).
    n_planned : int
        Moves in the plan (T - 1): the evaluation loop runs at least this many steps.
    """

    name = "planned"

    def __init__(self, cfg) -> None:
        self.cfg = cfg
        self.poses: Optional[np.ndarray] = None
        self._i = 0

    # ---- shared settings
    @property
    def overlap(self) -> float:
        """The lane overlap (:func:`cpp_rl.policies.base.resolve_overlap`)."""
        return resolve_overlap(self.cfg)[0]

    def log_overlap(self, ctx: PolicyContext) -> None:
        """Log the overlap the plan uses and where it comes from."""
        value, source = resolve_overlap(self.cfg)
        spacing = ("" if self.cfg.policy.lane_spacing is None
                   else f" (lane spacing {self.cfg.policy.lane_spacing} m set)")
        log.info("%s on %s: overlap %.3f from %s%s", self.name, ctx.geometry.name, value,
                 source, spacing)

    def spacing_m(self) -> float:
        """Lane spacing, metres."""
        p = self.cfg.policy
        if p.lane_spacing is not None:
            return float(p.lane_spacing)
        return float(self.cfg.sponge.size[0]) * (1.0 - self.overlap)

    def turn_step(self) -> float:
        """Largest heading change a step, radians."""
        deg = self.cfg.policy.turn_step_deg or self.cfg.env.max_turn_deg
        return math.radians(float(deg))

    def _assemble(self, ctx: PolicyContext, segments: Sequence[np.ndarray]) -> np.ndarray:
        step = float(self.cfg.policy.step or self.cfg.env.speed)
        uvmap = ctx.geometry.uvmap if self.cfg.env.speed_unit == "metres" else None
        return assemble(segments, step, self.turn_step(), uvmap)

    # ---- Policy protocol
    @abstractmethod
    def plan(self, ctx: PolicyContext) -> np.ndarray:
        """The whole pose sequence (T, 3) of an episode, the start pose first."""

    @property
    def n_planned(self) -> int:
        return 0 if self.poses is None else len(self.poses) - 1

    def reset(self, ctx: PolicyContext) -> np.ndarray:
        self.poses = np.asarray(self.plan(ctx), np.float64)
        self._i = 0
        return self.poses[0].copy()

    def next_pose(self, state: PolicyState) -> Optional[np.ndarray]:
        self._i += 1
        if self.poses is None or self._i >= len(self.poses):
            return None
        return self.poses[self._i].copy()


class ZigzagPolicy(PlannedPolicy):
    """Zigzag (boustrophedon) lanes along u on the UV square (see the module docstring)."""

    name = "zigzag"
    boundary = "square"  # the UV domain it plans on

    def layout(self, ctx: PolicyContext) -> dict:
        """The lane layout: ``n_lanes``, ``lane_v`` (n,), ``lane_u`` (u0, u1) of the sharp
        variant, ``interval_uv``, ``end_margin_uv``, ``scale_u``, ``scale_v`` (m per UV)."""
        g, p = ctx.geometry, self.cfg.policy
        if g.uvmap.shape != "square":
            raise ConfigError(f"the zigzag plans on the UV square but '{g.name}' is mapped to "
                              f"the {g.uvmap.shape}; use uv=square")
        scale_v = local_scale_quantile(g, "v", p.scale_quantile)
        scale_u = local_scale_quantile(g, "u", p.scale_quantile)
        s_uv = self.spacing_m() / scale_v
        n = max(1, int(math.ceil(2.0 / s_uv - 1e-9)))
        dv = 2.0 / n
        end_m = (p.end_margin if p.end_margin is not None
                 else 0.5 * float(self.cfg.sponge.size[1]) * (1.0 - self.overlap))
        e_uv = end_m / scale_u
        inset = e_uv + (dv / 2 if p.turns == "arc" else 0.0)
        if inset >= 0.95:
            raise ConfigError(f"the zigzag's lane ends ({end_m:.3f} m in from the border) leave "
                              f"no lane on '{g.name}'; lower policy.end_margin or "
                              f"policy.lane_spacing")
        return {"n_lanes": n, "lane_v": -1.0 + (np.arange(n) + 0.5) * dv,
                "lane_u": (-1.0 + inset, 1.0 - inset), "interval_uv": dv,
                "end_margin_uv": e_uv, "scale_u": scale_u, "scale_v": scale_v}

    def hole_margin_m(self) -> float:
        """How far (metres) the tool's centre keeps from a hole: half the sponge's short edge
        x ``1 - overlap``, as the lane ends keep from the border."""
        return 0.5 * float(self.cfg.sponge.size[1]) * (1.0 - self.overlap)

    def plan(self, ctx: PolicyContext) -> np.ndarray:
        self.log_overlap(ctx)
        lay = self.layout(ctx)
        if ctx.geometry.raster.hole.any():
            from cpp_rl.policies.holes import HoleMap

            holes = HoleMap.of(ctx.geometry, self.hole_margin_m())
            return self._assemble(ctx, boustrophedon(lay, holes))
        (u0, u1), lanes, dv = lay["lane_u"], lay["lane_v"], lay["interval_uv"]
        segments = []
        far = 1.0 - lay["end_margin_uv"]  # lane ends without a turn reach the full margin
        for k, v in enumerate(lanes):
            a, b = (u0, u1) if k % 2 == 0 else (u1, u0)
            if k == 0:
                a = -far
            if k + 1 == len(lanes):
                b = far if k % 2 == 0 else -far
            segments.append(np.array([[a, v], [b, v]]))
            if k + 1 == len(lanes):
                break
            if self.cfg.policy.turns == "sharp":
                segments.append(np.array([[b, v], [b, lanes[k + 1]]]))
            else:  # half circle of radius dv / 2 around (b, v + dv / 2), bulging outwards
                r, c = dv / 2, np.array([b, v + dv / 2])
                side = 1.0 if k % 2 == 0 else -1.0  # bulge out of the square's side
                t = np.linspace(-np.pi / 2, np.pi / 2, 181)
                arc = c + r * np.column_stack([side * np.cos(t), np.sin(t)])
                segments.append(arc)
        return self._assemble(ctx, segments)


def boustrophedon(lay: dict, holes) -> list[np.ndarray]:
    """The zigzag's polylines on a region with holes (``lay``: :meth:`ZigzagPolicy.layout`;
    ``holes``: :class:`cpp_rl.policies.holes.HoleMap`): a boustrophedon cell decomposition.

    Each lane at ``v_k`` runs between the border margins, cut where it meets a hole (dilated by
    the hole margin) into free stretches. Cells are the runs of stretches on consecutive lanes
    that overlap one to one; where a hole splits a stretch in two or two merge into one, cells
    end and new ones begin. Each cell is swept as a zigzag (alternate directions, each lane end
    joined to the next lane's start by a free route, a straight step-over where nothing is in
    the way); the cells are taken greedily, the next one the cell whose entry (either end of
    its first or last lane) lies nearest, joined by a route around the holes. No point of the
    path lies in a hole."""
    far = 1.0 - lay["end_margin_uv"]
    lanes = [holes.free_intervals(float(v), -far, far) for v in lay["lane_v"]]

    def overlap(s, t) -> bool:
        return min(s[1], t[1]) - max(s[0], t[0]) > 0.5 * holes.pixel

    cells: list[list[tuple[int, tuple[float, float]]]] = []
    open_cells: list[int] = []
    for k, stretches in enumerate(lanes):
        links = [(c, i) for c in open_cells for i, t in enumerate(stretches)
                 if overlap(cells[c][-1][1], t)]
        now = []
        for i, t in enumerate(stretches):
            parents = [c for c, j in links if j == i]
            if len(parents) == 1 and sum(c == parents[0] for c, _ in links) == 1:
                cells[parents[0]].append((k, t))
                now.append(parents[0])
            else:
                cells.append([(k, t)])
                now.append(len(cells) - 1)
        open_cells = now
    if not cells:
        raise ConfigError("the zigzag finds no free lane around the holes; lower policy.overlap "
                          "or the sponge size")

    def sweep(cell, reverse: bool, leftwards: bool) -> list[np.ndarray]:
        order = cell[::-1] if reverse else cell
        out = []
        for n, (k, (a, b)) in enumerate(order):
            v = float(lay["lane_v"][k])
            left = leftwards ^ (n % 2 == 1)
            out.append(np.array([[b, v], [a, v]]) if left else np.array([[a, v], [b, v]]))
        return out

    segments: list[np.ndarray] = []
    todo = list(range(len(cells)))
    here = None
    while todo:
        best = None
        for c in todo:
            for reverse in (False, True):
                for leftwards in (False, True):
                    lanes_c = sweep(cells[c], reverse, leftwards)
                    d = 0.0 if here is None else float(np.linalg.norm(lanes_c[0][0] - here))
                    if here is None and (c, reverse, leftwards) != (todo[0], False, False):
                        continue  # the first cell as the zigzag without holes: lane 0, left first
                    if best is None or d < best[0]:
                        best = (d, c, lanes_c)
        _, c, lanes_c = best
        todo.remove(c)
        for lane in lanes_c:
            if here is not None and float(np.linalg.norm(lane[0] - here)) > 0:
                segments.append(holes.route(here, lane[0]))
            segments.append(lane)
            here = lane[-1]
    return segments


def zigzag_length_uv(n_lanes: int, lane_length: float, interval: float, turns: str) -> float:
    """Analytic UV length of the zigzag: ``n`` lanes plus ``n - 1`` step-overs (sharp) or half
    circles of diameter ``interval`` (arc)."""
    join = interval if turns == "sharp" else np.pi * interval / 2
    return n_lanes * lane_length + (n_lanes - 1) * join


__all__ = ["ZigzagPolicy", "PlannedPolicy", "assemble", "resample", "densify",
           "local_scale_quantile", "zigzag_length_uv"]
