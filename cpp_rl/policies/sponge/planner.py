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
   SPONGE is described only as picking uncovered points; the random draw with a best-of-a-few
   choice of point and yaw is ours.
3. The press centres S(u, v) are ordered by an open TSP path with a free start (3D Euclidean
   distances; :func:`cpp_rl.policies.sponge.tsp.solve_tsp`, LKH-3 by default; SPONGE: 2-opt).
4. Poses: straight UV moves between consecutive centres resampled at ``policy.step`` (default
   ``env.speed``), heading along the motion (long edge across it, as every policy); with
   ``policy.sponge_turn_at_centres`` the tool turns in place at each centre to the press's
   planned yaw (the equivalent of yaw or yaw + pi nearest to its heading: the rectangle is
   symmetric) before turning to the next move; in-place turns go by at most
   ``policy.turn_step_deg`` (default ``env.max_turn_deg``) a step.

The evaluation loop (:mod:`cpp_rl.evaluate`) presses the sponge at every pose and measures the
real coverage with its backend; the plan's predicted coverage is in :attr:`SpongePolicy.info`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from cpp_rl.errors import ConfigError, CppRLError
from cpp_rl.geometry.raster import pixel_centers
from cpp_rl.policies.base import PolicyContext
from cpp_rl.policies.sponge.tsp import distance_matrix, solve_tsp, tour_length
from cpp_rl.policies.zigzag import PlannedPolicy, wrap_angles, resample


def plan_presses(cloud, predictor, uv: np.ndarray, n_yaws: int = 6, n_candidates: int = 4,
                 min_uncovered: int = 10, max_presses: int = 200, seed: int = 0) -> dict:
    """SPONGE's greedy patch selection on a point cloud.

    Parameters
    ----------
    cloud : cpp_rl.policies.sponge.dataset.ObjectCloud
        The ROI's points (P of them).
    predictor : cpp_rl.policies.sponge.pointnet.ContactPredictor
    uv : (P, 2) float
        UV of each point (the press pose of a point).
    n_yaws, n_candidates, min_uncovered, max_presses, seed : see the module docstring.

    Returns
    -------
    dict
        ``uv`` (K, 2) and ``yaw`` (K,) of the presses in the order chosen, ``covered`` (P,) bool
        predicted coverage, ``gain`` (K,) newly covered area (m^2) of each press,
        ``uncovered`` (K + 1,) uncovered points before each press and at the end,
        ``unreachable`` (int) points given up on.
    """
    rng = np.random.default_rng(seed)
    P = len(cloud)
    covered = np.zeros(P, bool)
    yaws = -np.pi / 2 + np.pi * np.arange(n_yaws) / n_yaws
    out_uv, out_yaw, gains, history, unreachable = [], [], [], [int(P)], 0
    while (~covered).sum() >= min_uncovered and len(out_uv) < max_presses:
        free = np.flatnonzero(~covered)
        cand = rng.choice(free, size=min(n_candidates, len(free)), replace=False)
        poses = np.array([[*uv[c], y] for c in cand for y in yaws])
        local = cloud.local(poses, predictor.radius)
        hits = predictor.predict([f for _, f, _ in local], np.stack([c for _, _, c in local]))
        best, best_gain, best_idx = -1, 0.0, None
        for i, ((idx, _, _), hit) in enumerate(zip(local, hits)):
            new = idx[hit & ~covered[idx]]
            gain = float(cloud.area[new].sum())
            if gain > best_gain:
                best, best_gain, best_idx = i, gain, new
        if best < 0:
            covered[cand] = True  # no predicted patch covers these points: give up on them
            unreachable += len(cand)
        else:
            covered[best_idx] = True
            covered[cand[best // n_yaws]] = True
            out_uv.append(poses[best, :2])
            out_yaw.append(poses[best, 2])
            gains.append(best_gain)
        history.append(int((~covered).sum()))
    return {"uv": np.asarray(out_uv, np.float64).reshape(-1, 2),
            "yaw": np.asarray(out_yaw, np.float64), "covered": covered,
            "gain": np.asarray(gains), "uncovered": np.asarray(history),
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


class SpongePolicy(PlannedPolicy):
    """SPONGE: PointNet contact patches, a TSP tour through their centres (module docstring).

    Attributes
    ----------
    info : dict
        After :meth:`reset`: ``presses``, ``predicted_coverage`` (area fraction of the cloud),
        ``tour_length_m`` (3D, between centres), ``plan_seconds``, ``tsp_seconds``,
        ``unreachable_points``.
    plan_result : dict
        :func:`plan_presses`'s output, the ``order`` of the tour added.
    """

    name = "sponge"

    def __init__(self, cfg, predictor=None) -> None:
        super().__init__(cfg)
        p = cfg.policy
        for key in ("sponge_points", "sponge_min_uncovered", "sponge_yaws",
                    "sponge_candidates", "sponge_max_presses"):
            if int(getattr(p, key)) < 1:
                raise ConfigError(f"policy.{key} must be a positive integer, got "
                                  f"{getattr(p, key)}")
        if p.sponge_tsp not in ("lkh", "local"):
            raise ConfigError(f"policy.sponge_tsp must be lkh or local, got {p.sponge_tsp}")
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
        res = plan_presses(cloud, self.predictor, uv, int(p.sponge_yaws),
                           int(p.sponge_candidates), int(p.sponge_min_uncovered),
                           int(p.sponge_max_presses), ctx.seed)
        t1 = time.perf_counter()
        if len(res["uv"]) == 0:
            raise CppRLError(f"the SPONGE predictor covers nothing on '{ctx.geometry.name}'; "
                             f"retrain it (python -m cpp_rl.policies.sponge train)")
        points = ctx.geometry.uvmap.point(res["uv"])
        dist = distance_matrix(points)
        order = solve_tsp(dist, closed=False, method=p.sponge_tsp)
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
        poses = tour_poses(res["uv"][order], res["yaw"][order], step, self.turn_step(),
                           bool(p.sponge_turn_at_centres), uvmap, holes)
        self.info = {
            "presses": len(order),
            "predicted_coverage": float(cloud.area[res["covered"]].sum() / cloud.area.sum()),
            "tour_length_m": tour_length(order, dist),
            "unreachable_points": int(res["unreachable"]),
            "plan_seconds": t1 - t0, "tsp_seconds": t2 - t1,
        }
        return poses


__all__: Sequence[str] = ["SpongePolicy", "plan_presses", "tour_poses"]
