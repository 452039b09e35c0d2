"""The SPONGE baseline (Le et al., 2023): predicted contact patches, then a TSP tour.

Planning, at :meth:`SpongePolicy.reset` (open loop):

1. The ROI as a point cloud: ``policy.sponge_points`` raster pixels (valid, not holes) drawn
   uniformly (the training crops are uniform over pixels too), each with its 3D point, normal,
   area and UV centre.
2. Greedy patch selection (SPONGE's first stage): while at least ``policy.sponge_min_uncovered``
   points are uncovered (SPONGE: 10), draw ``policy.sponge_candidates`` uncovered points at
   random (seeded) as press points; for each and each of ``policy.sponge_yaws`` yaws evenly
   over [-90, 90) degrees (SPONGE's range) the PointNet (:mod:`cpp_rl.policies.sponge.pointnet`)
   predicts the patch on the cloud around the point; the press with the largest newly covered
   area is kept and its patch marked covered. A press point whose best prediction covers
   nothing new is marked covered itself (unreachable for the sponge) and no press is added.
   A point counts as covered at the model's threshold, or at ``policy.sponge_plan_threshold``
   (higher: smaller planned patches, more overlap). With ``policy.sponge_yaw_tolerance`` > 0 each point is also tried at the *held* yaw (the
   tool's yaw gamma of the last kept press, :func:`heading_for_yaw`), and among the presses
   within that fraction of the largest new area the one nearest the held gamma (modulo pi) is
   kept (:func:`choose_press`): the tool turns for a press only where turning covers more.
3. The press centres S(u, v) are ordered by an open TSP path with a free start
   (:func:`cpp_rl.policies.sponge.tsp.solve_tsp`, LKH-3 by default; SPONGE: 2-opt) on the 3D
   Euclidean distances plus, with ``policy.sponge_heading=hold``, ``policy.sponge_turn_cost``
   metres per radian of the turn between the two presses' yaws (:func:`turn_matrix`).
4. Poses: moves between consecutive centres (round the holes) resampled at ``policy.step``
   (default ``env.speed``).

   - ``policy.sponge_heading=hold`` (default, :func:`hold_tour_poses`): the tool keeps its yaw
     gamma (the angle S_|dgamma| sums, :func:`world_yaw`) along each move, turning on the way
     from the last press's gamma to the next press's nearest equivalent (the rectangle is
     symmetric), so that the tour turns the tool by the sum of what the presses need; the
     heading is not the motion's (every backend takes the pose's heading as given). A move
     that would slide the sponge along its long edge where the surface tilts more than
     ``policy.sponge_steep_deg`` (default 20) faces its motion instead (lengthwise up a
     bowl's wall the sponge's leading end digs in: MuJoCo's penetration guard on bowl7 at
     27-60 degrees of tilt).
   - ``policy.sponge_heading=motion`` (:func:`tour_poses`): heading along each move (long edge
     across it, as the lane planners), with ``policy.sponge_turn_at_centres`` an in-place
     turn at each centre to the press's yaw (its equivalent nearest the heading).

   Turns go by at most ``policy.turn_step_deg`` (default ``env.max_turn_deg``) a step: of the
   tool's yaw with ``hold``, of the UV heading with ``motion``.

SPONGE is described only as picking uncovered points and touring the patch centres; ours are the
random draw with a best-of-a-few choice of point and yaw, the plan threshold, the held yaw and
its tolerance, the turn cost of the tour and the held-yaw moves with their steep-wall rule.

The evaluation loop (:mod:`cpp_rl.evaluate`) presses the sponge at every pose and measures the
real coverage with its backend; the plan's predicted coverage is in :attr:`SpongePolicy.info`.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from cpp_rl.errors import ConfigError, CppRLError
from cpp_rl.geometry.frames import tool_frames
from cpp_rl.geometry.raster import pixel_centers
from cpp_rl.policies.base import PolicyContext, resolve_tuned
from cpp_rl.policies.sponge.tsp import distance_matrix, solve_tsp, tour_length
from cpp_rl.policies.zigzag import PlannedPolicy, wrap_angles, resample

log = logging.getLogger(__name__)

DEFAULT_YAWS = 6  # yaws tried per press point (policy.sponge_yaws, object.baselines.sponge)


def world_yaw(uvmap, uv: np.ndarray, heading: np.ndarray) -> np.ndarray:
    """The tool's yaw gamma at UV poses: the third intrinsic XYZ Euler angle of the tool frame
    on the point normal (:func:`cpp_rl.metrics.yaw`'s angle, not unwrapped), radians (N,)."""
    uv = np.asarray(uv, np.float64).reshape(-1, 2)
    T = tool_frames(uvmap, uv, np.broadcast_to(np.asarray(heading, np.float64), len(uv)))
    return np.arctan2(-T[:, 0, 1], T[:, 0, 0])


def half_turn(a: np.ndarray | float) -> np.ndarray:
    """Angles wrapped to [-pi/2, pi/2): the turn between two yaws of the symmetric rectangle
    (yaw and yaw + pi press the same patch)."""
    return np.mod(np.asarray(a, np.float64) + np.pi / 2, np.pi) - np.pi / 2


def heading_for_yaw(uvmap, uv: np.ndarray, gamma: np.ndarray) -> np.ndarray:
    """UV headings (N,) at which the tool's yaw (:func:`world_yaw`) is ``gamma`` at ``uv``.

    In closed form: turning the tool frame about its z (the inward point normal) by theta turns
    gamma by theta (the first row of ``R = Rx Ry Rz`` holds the tool axes' world-x components),
    so the wanted tool y is a reference tangent frame turned by ``gamma - gamma_ref``; the
    heading is the UV direction the map's Jacobian (projected on the tangent plane) takes to it.
    """
    uv = np.asarray(uv, np.float64).reshape(-1, 2)
    gamma = np.broadcast_to(np.asarray(gamma, np.float64), len(uv))
    T = tool_frames(uvmap, uv, np.zeros(len(uv)))  # the reference frame: heading 0
    x0, y0, z = T[:, :, 0], T[:, :, 1], T[:, :, 2]
    theta = gamma - np.arctan2(-y0[:, 0], x0[:, 0])
    y = -np.sin(theta)[:, None] * x0 + np.cos(theta)[:, None] * y0
    J = uvmap.jacobian(uv)  # (N, 3, 2)
    PJ = J - z[:, :, None] * np.einsum("ki,kij->kj", z, J)[:, None, :]  # on the tangent plane
    A = np.einsum("kia,kib->kab", PJ, PJ)
    d = np.linalg.solve(A, np.einsum("kia,ki->ka", PJ, y)[..., None])[..., 0]
    return np.arctan2(d[:, 1], d[:, 0])


def choose_press(gain: np.ndarray, gamma: np.ndarray, held: float, tolerance: float) -> int:
    """The press to keep: among those whose ``gain`` (N,) is at least ``1 - tolerance`` times
    the largest, the one whose tool yaw ``gamma`` (N,) is nearest ``held`` modulo pi (the
    larger gain, then the first, on a tie)."""
    gain = np.asarray(gain, np.float64)
    ok = np.flatnonzero(gain >= (1.0 - tolerance) * gain.max())
    turn = np.abs(half_turn(np.asarray(gamma, np.float64)[ok] - held))
    near = ok[turn <= turn.min() + 1e-9]
    return int(near[np.argmax(gain[near])])


def plan_presses(cloud, predictor, uv: np.ndarray, n_yaws: int = 6, n_candidates: int = 4,
                 min_uncovered: int = 10, max_presses: int = 200, seed: int = 0,
                 yaw_tolerance: float = 0.0, uvmap=None, threshold: float | None = None
                 ) -> dict:
    """SPONGE's greedy patch selection on a point cloud.

    Parameters
    ----------
    cloud : cpp_rl.policies.sponge.dataset.ObjectCloud
        The ROI's points (P of them).
    predictor : cpp_rl.policies.sponge.pointnet.ContactPredictor
    uv : (P, 2) float
        UV of each point (the press pose of a point).
    n_yaws, n_candidates, min_uncovered, max_presses, seed : see the module docstring.
    yaw_tolerance : float in [0, 1)
        0: the press of the largest new area. Else, each candidate point is also tried at the
        *held* yaw (the tool's yaw gamma of the last kept press, :func:`heading_for_yaw`), and
        among the presses covering at least ``1 - yaw_tolerance`` times the largest new area
        the one whose gamma is nearest the last press's (modulo pi) is kept (needs ``uvmap``).
    uvmap : UVMap, optional
        The object's map (the tool's yaw gamma of a pose).
    threshold : float, optional
        The predicted contact probability a point needs to count as covered (None: the
        predictor's own threshold; higher: smaller planned patches, more overlap).

    Returns
    -------
    dict
        ``uv`` (K, 2) and ``yaw`` (K,) of the presses in the order chosen, ``gamma`` (K,) their
        tool yaw (NaN without ``uvmap``), ``covered`` (P,) bool predicted coverage, ``gain``
        (K,) newly covered area (m^2) of each press, ``uncovered`` (K + 1,) uncovered points
        before each press and at the end, ``unreachable`` (int) points given up on.
    """
    if not 0.0 <= yaw_tolerance < 1.0:
        raise ConfigError(f"policy.sponge_yaw_tolerance must lie in [0, 1), got {yaw_tolerance}")
    if yaw_tolerance > 0 and uvmap is None:
        raise CppRLError("plan_presses: a yaw tolerance needs the object's uvmap")
    rng = np.random.default_rng(seed)
    P = len(cloud)
    covered = np.zeros(P, bool)
    yaws = -np.pi / 2 + np.pi * np.arange(n_yaws) / n_yaws
    out_uv, out_yaw, out_gamma, gains, history, unreachable = [], [], [], [], [int(P)], 0
    held = None  # the tool yaw gamma of the last kept press
    while (~covered).sum() >= min_uncovered and len(out_uv) < max_presses:
        free = np.flatnonzero(~covered)
        cand = rng.choice(free, size=min(n_candidates, len(free)), replace=False)
        per = n_yaws + (held is not None)
        poses = np.array([[*uv[c], y] for c in cand for y in yaws]).reshape(len(cand),
                                                                            n_yaws, 3)
        if held is not None:
            hold = heading_for_yaw(uvmap, uv[cand], np.full(len(cand), held))
            poses = np.concatenate([poses, np.c_[uv[cand], hold][:, None]], axis=1)
        poses = poses.reshape(-1, 3)
        local = cloud.local(poses, predictor.radius)
        prob = predictor.probabilities([f for _, f, _ in local],
                                       np.stack([c for _, _, c in local]))
        hits = [q >= (predictor.threshold if threshold is None else threshold) for q in prob]
        news = [idx[hit & ~covered[idx]] for (idx, _, _), hit in zip(local, hits)]
        gain = np.array([float(cloud.area[n].sum()) for n in news])
        best = int(np.argmax(gain))
        if gain[best] <= 0.0:
            covered[cand] = True  # no predicted patch covers these points: give up on them
            unreachable += len(cand)
            history.append(int((~covered).sum()))
            continue
        gamma = (world_yaw(uvmap, poses[:, :2], poses[:, 2]) if uvmap is not None
                 else np.full(len(poses), np.nan))
        if yaw_tolerance > 0 and held is not None:
            best = choose_press(gain, gamma, held, yaw_tolerance)
        covered[news[best]] = True
        covered[cand[best // per]] = True
        out_uv.append(poses[best, :2])
        out_yaw.append(poses[best, 2])
        out_gamma.append(gamma[best])
        gains.append(gain[best])
        if yaw_tolerance > 0:
            held = float(gamma[best])
        history.append(int((~covered).sum()))
    return {"uv": np.asarray(out_uv, np.float64).reshape(-1, 2),
            "yaw": np.asarray(out_yaw, np.float64), "gamma": np.asarray(out_gamma, np.float64),
            "covered": covered, "gain": np.asarray(gains), "uncovered": np.asarray(history),
            "unreachable": unreachable}


def _turn(poses: list, uv: np.ndarray, target: float, turn_step: float) -> None:
    """Append in-place turns at ``uv`` from the last pose's heading to ``target`` (radians),
    at most ``turn_step`` each."""
    prev = poses[-1][2]
    dh = float(wrap_angles(target - prev))
    k = math.ceil(abs(dh) / turn_step - 1e-9)
    for j in range(1, k + 1):
        poses.append([uv[0], uv[1], float(wrap_angles(prev + dh * j / k))])


def _nearest_equivalent(yaw: float, heading: float) -> float:
    """``yaw`` or ``yaw + pi`` (the same press of the symmetric rectangle), whichever is
    nearer to ``heading``."""
    a, b = float(wrap_angles(yaw)), float(wrap_angles(yaw + np.pi))
    return a if abs(wrap_angles(a - heading)) <= abs(wrap_angles(b - heading)) else b


def tour_poses(centres: np.ndarray, yaws: np.ndarray, step: float, turn_step: float,
               turn_at_centres: bool = True, uvmap=None, holes=None) -> np.ndarray:
    """The pose sequence through the press centres in order.

    Parameters
    ----------
    centres : (K, 2) float
        UV press points, in visiting order.
    yaws : (K,) float
        Planned yaw of each press (radians).
    step : float
        Pose spacing along the moves (UV units, or metres with ``uvmap``).
    turn_step : float
        Largest in-place heading change a step (radians).
    turn_at_centres : bool
        Turn to each press's yaw at its centre (else only to the next move's heading).
    uvmap : UVMap or None
        Measure ``step`` on the surface.
    holes : cpp_rl.policies.holes.HoleMap or None
        Route each move around the holes (:meth:`~cpp_rl.policies.holes.HoleMap.route`: the
        straight move where it is free), turning in place at the route's corners.

    Returns
    -------
    (T, 3) float
        ``(u, v, heading)``; the first pose is the first centre at its yaw.
    """
    centres = np.asarray(centres, np.float64).reshape(-1, 2)
    if len(centres) == 0:
        raise CppRLError("the SPONGE plan has no press; check the predictor and the ROI")
    poses = [[centres[0, 0], centres[0, 1], float(wrap_angles(yaws[0]))]]
    for k in range(len(centres) - 1):
        a, b = centres[k], centres[k + 1]
        if k > 0 and turn_at_centres:
            _turn(poses, a, _nearest_equivalent(yaws[k], poses[-1][2]), turn_step)
        if np.linalg.norm(b - a) < 1e-12:
            continue
        route = holes.route(a, b) if holes is not None else np.stack([a, b])
        for p, q in zip(route[:-1], route[1:]):
            d = q - p
            if np.linalg.norm(d) < 1e-12:
                continue
            heading = float(np.arctan2(d[1], d[0]))
            pts = resample(np.stack([p, q]), step, uvmap)
            # turn towards the move in place, the last increment coming with the first move
            prev = poses[-1][2]
            dh = float(wrap_angles(heading - prev))
            n = max(1, math.ceil(abs(dh) / turn_step - 1e-9))
            for j in range(1, n):
                poses.append([p[0], p[1], float(wrap_angles(prev + dh * j / n))])
            poses += [[x[0], x[1], heading] for x in pts[1:]]
    if len(centres) > 1 and turn_at_centres:
        _turn(poses, centres[-1], _nearest_equivalent(yaws[-1], poses[-1][2]), turn_step)
    return np.asarray(poses, np.float64)


def turn_matrix(gamma: np.ndarray) -> np.ndarray:
    """(K, K) turns |half_turn(gamma_i - gamma_j)| between presses of tool yaws ``gamma`` (K,):
    the turning a held-yaw move between them needs (radians, symmetric, a metric)."""
    g = np.asarray(gamma, np.float64)
    return np.abs(half_turn(g[:, None] - g[None, :]))


def distinct_yaws(gamma: np.ndarray, tol: float = math.radians(1.0)) -> int:
    """How many different tool yaws (modulo pi, within ``tol``) the presses ``gamma`` use."""
    seen: list[float] = []
    for g in np.asarray(gamma, np.float64):
        if not any(abs(float(half_turn(g - x))) <= tol for x in seen):
            seen.append(float(g))
    return len(seen)


def hold_tour_poses(centres: np.ndarray, yaws: np.ndarray, uvmap, step: float,
                    turn_step: float, step_uvmap=None, holes=None,
                    steep_deg: float | None = None) -> np.ndarray:
    """The pose sequence through the press centres in order, the tool's yaw held.

    The tool's yaw gamma (:func:`world_yaw`) changes only from one press's to the next: along
    each move it goes linearly (in 3D arc length) from the last press's gamma to the next
    press's equivalent nearest to it (gamma or gamma + pi: the rectangle is symmetric), the
    heading at each pose solved by :func:`heading_for_yaw`; the tool does not face its motion
    (the pose's heading is free in every backend). A turn larger than the move's steps allow at
    ``turn_step`` each is begun in place at the move's start. The turning of the whole tour is
    so the sum of ``|half_turn(gamma_{k+1} - gamma_k)|`` (what each press needs) and nothing
    else, and gamma changes by at most ``turn_step`` a step.

    The bound is on the tool's yaw, not on the UV heading: the map is linear on each mesh face,
    so where neighbouring faces stretch differently (near the ROI's border) the same tool yaw
    needs UV headings tens of degrees apart on either side of an edge; a UV heading turned in
    place there would swing the tool's yaw away and back.

    Parameters
    ----------
    centres : (K, 2) float
        UV press points, in visiting order.
    yaws : (K,) float
        Planned UV yaw of each press (radians).
    uvmap : UVMap
        The object's map (the tool's yaw, and 3D arc length along the moves).
    step : float
        Pose spacing along the moves (UV units, or metres with ``step_uvmap``).
    turn_step : float
        Largest heading change a step (radians).
    step_uvmap : UVMap or None
        Measure ``step`` on the surface.
    holes : cpp_rl.policies.holes.HoleMap or None
        Route each move around the holes (:meth:`~cpp_rl.policies.holes.HoleMap.route`).
    steep_deg : float or None
        A straight move that would slide the sponge along its long edge (more than 45 degrees
        off the tool's y) where the surface is tilted more than this from level faces its
        motion instead (long edge across it; turned in place at both ends, by the nearer of
        the two equivalent headings): lengthwise up a steep wall the sponge's leading end digs
        in. None: every move holds the yaw.

    Returns
    -------
    (T, 3) float
        ``(u, v, heading)``; the first pose is the first centre at its yaw.
    """
    centres = np.asarray(centres, np.float64).reshape(-1, 2)
    if len(centres) == 0:
        raise CppRLError("the SPONGE plan has no press; check the predictor and the ROI")
    gamma = world_yaw(uvmap, centres, np.asarray(yaws, np.float64))
    poses = [np.array([[centres[0, 0], centres[0, 1], float(wrap_angles(yaws[0]))]])]
    cur = float(gamma[0])
    for k in range(len(centres) - 1):
        a, b = centres[k], centres[k + 1]
        target = cur + float(half_turn(gamma[k + 1] - cur))
        route = holes.route(a, b) if holes is not None else np.stack([a, b])
        pts = [a[None]]
        for p, q in zip(route[:-1], route[1:]):
            if np.linalg.norm(q - p) > 1e-12:
                pts.append(resample(np.stack([p, q]), step, step_uvmap)[1:])
        pts = np.vstack(pts)
        if len(pts) == 1:
            pts = np.vstack([a, b])  # coincident centres: the turn in place
        xyz = uvmap.point(pts)
        s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(xyz, axis=0), axis=1))]
        s = s / s[-1] if s[-1] > 0 else np.linspace(0.0, 1.0, len(pts))
        g = cur + (target - cur) * s
        if (steep_deg is not None and len(route) == 2 and s[-1] > 0
                and _climbs_lengthwise(uvmap, pts, g, steep_deg)):
            # the long edge would slide up or down a steep wall: face the move instead (the
            # tool's y along the 3D chord, its yaw chained through the nearer equivalents)
            face = _facing_yaw(uvmap, pts, xyz[-1] - xyz[0])
            face = cur + np.cumsum(np.r_[half_turn(face[0] - cur), half_turn(np.diff(face))])
            _turn_held(poses, uvmap, a, cur, float(face[0]), turn_step)
            poses.append(np.c_[pts[1:], heading_for_yaw(uvmap, pts[1:], face[1:])])
            cur = float(face[-1]) + float(half_turn(gamma[k + 1] - face[-1]))
            _turn_held(poses, uvmap, b, float(face[-1]), cur, turn_step)
            continue
        # what the move's steps cannot turn at turn_step each is turned in place first
        extra = max(0, math.ceil(abs(target - cur) / turn_step - 1e-9) - (len(pts) - 1))
        if extra:
            pts = np.vstack([np.repeat(a[None], extra, axis=0), pts])
            g = cur + (target - cur) * np.arange(len(pts)) / (len(pts) - 1)
        poses.append(np.c_[pts[1:], heading_for_yaw(uvmap, pts[1:], g[1:])])
        cur = target
    return np.vstack(poses)


def _turn_held(poses: list, uvmap, uv: np.ndarray, g0: float, g1: float,
               turn_step: float) -> None:
    """Append in-place turns at ``uv`` taking the tool's yaw from ``g0`` to ``g1`` (radians)
    by at most ``turn_step`` each."""
    n = math.ceil(abs(g1 - g0) / turn_step - 1e-9)
    if n:
        at = np.repeat(uv[None], n, axis=0)
        g = g0 + (g1 - g0) * np.arange(1, n + 1) / n
        poses.append(np.c_[at, heading_for_yaw(uvmap, at, g)])


def _facing_yaw(uvmap, pts: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """The tool's yaw (M,) at ``pts`` (M, 2) with its y along the 3D ``direction`` (3,)
    projected on each point's tangent plane (the long edge across it)."""
    n = uvmap.normal(pts)
    y = direction[None, :] - np.einsum("ki,i->k", n, direction)[:, None] * n
    y /= np.maximum(np.linalg.norm(y, axis=1, keepdims=True), 1e-300)
    x = np.cross(y, -n)
    return np.arctan2(-y[:, 0], x[:, 0])


def _climbs_lengthwise(uvmap, pts: np.ndarray, gamma: np.ndarray, steep_deg: float) -> bool:
    """Whether a held-yaw move through ``pts`` (M, 2) at tool yaws ``gamma`` (M,) slides the
    sponge along its long edge (motion more than 45 degrees off the tool's y) anywhere the
    surface is tilted more than ``steep_deg`` from level (world z up)."""
    n = uvmap.normal(pts)
    steep = n[:, 2] < math.cos(math.radians(steep_deg))
    if not steep[:-1].any():
        return False
    T = tool_frames(uvmap, pts, heading_for_yaw(uvmap, pts, gamma))
    m = np.diff(uvmap.point(pts), axis=0)
    m /= np.maximum(np.linalg.norm(m, axis=1, keepdims=True), 1e-300)
    along_y = np.abs(np.einsum("ki,ki->k", m, T[:-1, :, 1]))
    return bool((steep[:-1] & (along_y < math.cos(math.radians(45.0)))).any())


class SpongePolicy(PlannedPolicy):
    """SPONGE: PointNet contact patches, a TSP tour through their centres (module docstring).

    Attributes
    ----------
    info : dict
        After :meth:`reset`: ``presses``, ``predicted_coverage`` (area fraction of the cloud),
        ``tour_length_m`` (3D, between centres), ``tour_turn_rad`` (the presses' yaw changes
        along the tour: the held-yaw tour's whole turning), ``distinct_yaws``,
        ``plan_seconds``, ``tsp_seconds``, ``unreachable_points``.
    plan_result : dict
        :func:`plan_presses`'s output, the ``order`` of the tour added.
    """

    name = "sponge"

    def __init__(self, cfg, predictor=None) -> None:
        super().__init__(cfg)
        p = cfg.policy
        self.yaws, source = resolve_tuned(cfg, "sponge_yaws", DEFAULT_YAWS)
        if source != "default":
            log.info("sponge on %s: %d yaws a press from %s", cfg.object.name, self.yaws, source)
        for key in ("sponge_points", "sponge_min_uncovered", "sponge_candidates",
                    "sponge_max_presses"):
            if int(getattr(p, key)) < 1:
                raise ConfigError(f"policy.{key} must be a positive integer, got "
                                  f"{getattr(p, key)}")
        if int(self.yaws) < 1:
            raise ConfigError(f"policy.sponge_yaws must be a positive integer, got {self.yaws}")
        if p.sponge_tsp not in ("lkh", "local"):
            raise ConfigError(f"policy.sponge_tsp must be lkh or local, got {p.sponge_tsp}")
        if p.sponge_heading not in ("hold", "motion"):
            raise ConfigError(f"policy.sponge_heading must be hold (keep the tool's yaw between "
                              f"presses) or motion (face each move), got {p.sponge_heading}")
        if not 0.0 <= float(p.sponge_yaw_tolerance) < 1.0:
            raise ConfigError(f"policy.sponge_yaw_tolerance must lie in [0, 1) (0: the largest "
                              f"gain alone), got {p.sponge_yaw_tolerance}")
        if p.sponge_plan_threshold is not None and not 0.0 < float(p.sponge_plan_threshold) < 1.0:
            raise ConfigError(f"policy.sponge_plan_threshold must lie in (0, 1) (or null: the "
                              f"model's threshold), got {p.sponge_plan_threshold}")
        if p.sponge_steep_deg is not None and not 0.0 < float(p.sponge_steep_deg) < 90.0:
            raise ConfigError(f"policy.sponge_steep_deg must lie in (0, 90) degrees (or null: "
                              f"every move holds the yaw), got {p.sponge_steep_deg}")
        if not (math.isfinite(float(p.sponge_turn_cost)) and float(p.sponge_turn_cost) >= 0):
            raise ConfigError(f"policy.sponge_turn_cost must be >= 0 metres per radian (0: the "
                              f"shortest tour), got {p.sponge_turn_cost}")
        self._predictor = predictor
        self.info: dict = {}
        self.plan_result: dict = {}

    def model_path(self) -> Path:
        """``policy.model_path``, else ``$CPP_RL_CACHE/sponge/pointnet.pt``."""
        from cpp_rl.policies.sponge.train import default_model_path

        p = self.cfg.policy.model_path
        return Path(p).expanduser() if p else default_model_path(self.cfg.cache_dir)

    @property
    def predictor(self):
        """The contact predictor (loaded on first use)."""
        if self._predictor is None:
            from cpp_rl.policies.sponge.pointnet import ContactPredictor

            path = self.model_path()
            if not path.is_file():
                raise CppRLError(
                    f"the sponge policy needs its trained contact model, not found at {path}; "
                    f"create it with: python -m cpp_rl.policies.sponge generate && python -m "
                    f"cpp_rl.policies.sponge train --out {path} (MuJoCo presses, a few minutes), "
                    f"or set policy.model_path")
            self._predictor = ContactPredictor.load(path)
        return self._predictor

    def sample_cloud(self, geometry, seed: int):
        """The ROI cloud: ``policy.sponge_points`` valid, non-hole pixels drawn uniformly."""
        from cpp_rl.policies.sponge.dataset import ObjectCloud

        r = geometry.raster
        ok = np.flatnonzero((r.valid & ~r.hole).ravel())
        n = min(int(self.cfg.policy.sponge_points), len(ok))
        if n == 0:
            raise CppRLError(f"object '{geometry.name}' has no valid pixel to cover")
        pick = np.sort(np.random.default_rng([seed, 7]).choice(ok, size=n, replace=False))
        return ObjectCloud(geometry, pick)

    def plan(self, ctx: PolicyContext) -> np.ndarray:
        p = self.cfg.policy
        t0 = time.perf_counter()
        cloud = self.sample_cloud(ctx.geometry, ctx.seed)
        uv = pixel_centers(ctx.geometry.raster.resolution).reshape(-1, 2)[cloud.pixels]
        uvmap_g = ctx.geometry.uvmap
        res = plan_presses(cloud, self.predictor, uv, int(self.yaws),
                           int(p.sponge_candidates), int(p.sponge_min_uncovered),
                           int(p.sponge_max_presses), ctx.seed,
                           float(p.sponge_yaw_tolerance), uvmap_g,
                           None if p.sponge_plan_threshold is None
                           else float(p.sponge_plan_threshold))
        t1 = time.perf_counter()
        if len(res["uv"]) == 0:
            raise CppRLError(f"the SPONGE predictor covers nothing on '{ctx.geometry.name}'; "
                             f"retrain it (python -m cpp_rl.policies.sponge train)")
        points = uvmap_g.point(res["uv"])
        dist = distance_matrix(points)
        cost = dist
        if p.sponge_heading == "hold" and float(p.sponge_turn_cost) > 0:
            cost = dist + float(p.sponge_turn_cost) * turn_matrix(res["gamma"])
        order = solve_tsp(cost, closed=False, method=p.sponge_tsp)
        t2 = time.perf_counter()
        res["order"] = order
        self.plan_result = res
        step = float(p.step or self.cfg.env.speed)
        uvmap = ctx.geometry.uvmap if self.cfg.env.speed_unit == "metres" else None
        holes = None
        if ctx.geometry.raster.hole.any():  # moves between presses go round the holes
            from cpp_rl.policies.holes import HoleMap

            r = ctx.geometry.raster
            holes = HoleMap(r.hole, r.valid, 0.0)  # (a press centre is never on a hole pixel)
        if p.sponge_heading == "hold":
            steep = p.sponge_steep_deg
            poses = hold_tour_poses(res["uv"][order], res["yaw"][order], uvmap_g, step,
                                    self.turn_step(), uvmap, holes,
                                    None if steep is None else float(steep))
        else:
            poses = tour_poses(res["uv"][order], res["yaw"][order], step, self.turn_step(),
                               bool(p.sponge_turn_at_centres), uvmap, holes)
        self.info = {
            "presses": len(order),
            "predicted_coverage": float(cloud.area[res["covered"]].sum() / cloud.area.sum()),
            "tour_length_m": tour_length(order, dist),
            "tour_turn_rad": tour_length(order, turn_matrix(res["gamma"])),
            "distinct_yaws": distinct_yaws(res["gamma"]),
            "unreachable_points": int(res["unreachable"]),
            "plan_seconds": t1 - t0, "tsp_seconds": t2 - t1,
        }
        return poses


__all__: Sequence[str] = ["SpongePolicy", "plan_presses", "tour_poses", "hold_tour_poses",
                           "world_yaw", "heading_for_yaw", "half_turn", "turn_matrix",
                           "distinct_yaws"]
