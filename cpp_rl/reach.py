"""Can a robot arm execute a planned path? Inverse kinematics of the end-effector poses.

    python -m cpp_rl.reach path=DIR [robot.base=auto | robot.base=[x,y,z,yaw_deg]]
    python -m cpp_rl.plan object=bowl3 policy=zigzag reach=true

The arm is dm_control's Kinova Jaco (``dm_control.entities.manipulators.kinova.JacoArm``: six
hinge joints, joints 2 and 3 limited, velocity limits, read from its velocity actuators, 36
deg/s for joints 1-3 and 48 deg/s for 4-6). The sponge hangs off its wrist flange (the ``wristsite``, whose +z is the approach axis):
the flange sits ``robot.flange_offset`` metres behind the path's control point along the tool's
z (into the surface), with the flange frame equal to the tool frame of :mod:`cpp_rl.export`
(tool z into the surface, x along the sponge's long edge).

Per pose (a plan's ``path.csv``), the flange pose is solved by damped least squares
(``dm_control.utils.inverse_kinematics.qpos_from_site_pose``), warm-started from the previous
solution; a pose the warm start misses is retried from the arm's home configuration and a few
seeded random ones. A pose is **reachable** when the solution is within ``robot.pos_tol`` (m) and
``robot.rot_tol_deg`` of the target, inside the joint limits (a limited joint's angle is taken
modulo 2 pi into its range when it fits there), and no joint moves more than the tool's own
turn (the wrist follows it) plus ``robot.max_joint_step_deg`` from the last reachable pose:
more is a jump to another IK branch, which the arm cannot make between two poses. Joint velocities are the finite
differences at the plan's control step (``contact.control_step``), checked against the arm's
limits; ``time_scale_for_velocity_limits`` says how many times slower than the control step the
path must be played for the arm to follow it.

``robot.base=auto`` searches base placements on the table plane (z = 0, the objects' lowest
point) on rings around the path's centre, the base facing it (joint 1 turns without limit, so the
yaw hardly matters): the most poses reachable out of ``robot.search_poses`` spread along the path,
ties broken by the median manipulability ``sqrt(det(J J^T))`` of the wrist's 6x6 Jacobian;
when that base misses a pose, the next ``robot.search_finalists`` candidates are solved on the
whole path and the one reaching most is kept.

Outputs in the plan's directory: ``reach.json`` (the figures, the base used, the settings,
seconds) and ``joints.csv`` (``t, q1..q6, reachable, pos_err_m, rot_err_deg``), written
atomically. ``object.reach_mask=true`` (:func:`apply_reach_mask`) pre-covers the UV pixels the
arm cannot reach from its base, so that every planner and the agent plan only where it can go.
"""

from __future__ import annotations

import json
import logging
import math
import time
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import numpy as np
from scipy import ndimage
from scipy.spatial.transform import Rotation

from omegaconf import DictConfig

from cpp_rl.cli import hydra_entry
from cpp_rl.config import RobotConfig, robot_base
from cpp_rl.errors import ConfigError, CppRLError

log = logging.getLogger("cpp_rl.reach")

JOINTS_COLUMNS = ("t", "q1", "q2", "q3", "q4", "q5", "q6", "reachable", "pos_err_m",
                  "rot_err_deg")
SITE = "wristsite"
HOME = np.array([0.0, math.pi, math.pi, 0.0, 0.0, 0.0])  # mid-range of joints 2 and 3


def base_pose(base: Any) -> np.ndarray | None:
    """``robot.base`` as ``(x, y, z, yaw_deg)``, or None for ``auto``."""
    pose = robot_base(base)
    return None if pose is None else np.array(pose, np.float64)


class Arm:
    """The Jaco arm alone (base at the origin), for kinematics: FK, IK, Jacobian."""

    def __init__(self) -> None:
        from absl import logging as absl_logging
        from dm_control import mjcf
        from dm_control.entities.manipulators.kinova import JacoArm

        absl_logging.set_verbosity(absl_logging.ERROR)  # an IK miss is judged here, not logged
        self.entity = JacoArm()
        self.physics = mjcf.Physics.from_mjcf_model(self.entity.mjcf_model)
        joints = self.physics.bind(self.entity.joints)
        self.joint_names = [j.full_identifier for j in self.entity.joints]
        self.qpos_index = np.asarray(self.physics.model.jnt_qposadr[joints.element_id])
        self.dof_index = np.asarray(self.physics.model.jnt_dofadr[joints.element_id])
        # the arm's velocity limits: its velocity actuators' control range (deg/s)
        self.velocity_limits = np.degrees(np.abs(np.asarray(
            self.physics.bind(self.entity.actuators).ctrlrange)[:, 1]))
        limited = np.asarray(self.physics.model.jnt_limited[joints.element_id], bool)
        rng = np.asarray(joints.range, np.float64).reshape(-1, 2)
        self.limited = limited
        self.lower = np.where(limited, rng[:, 0], -np.inf)
        self.upper = np.where(limited, rng[:, 1], np.inf)
        self.site_id = self.physics.model.name2id(SITE, "site")

    def fk(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The wrist site's position (3,) and rotation (3, 3) at joint angles ``q`` (6,)."""
        self.physics.data.qpos[self.qpos_index] = q
        self.physics.forward()
        d = self.physics.data
        return d.site_xpos[self.site_id].copy(), d.site_xmat[self.site_id].reshape(3, 3).copy()

    def manipulability(self, q: np.ndarray) -> float:
        """Yoshikawa's measure ``sqrt(det(J J^T))`` of the wrist's 6x6 Jacobian at ``q``."""
        import mujoco

        self.fk(q)
        m, d = self.physics.model.ptr, self.physics.data.ptr
        jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
        mujoco.mj_jacSite(m, d, jacp, jacr, self.site_id)
        jac = np.vstack([jacp, jacr])[:, self.dof_index]
        return float(math.sqrt(max(np.linalg.det(jac @ jac.T), 0.0)))

    def into_limits(self, q: np.ndarray) -> np.ndarray:
        """``q`` with each limited joint moved by a multiple of 2 pi into its range where it
        fits (the same pose)."""
        q = q.copy()
        for j in np.flatnonzero(self.limited):
            k = math.ceil((self.lower[j] - q[j]) / (2 * math.pi))
            if q[j] + 2 * math.pi * k <= self.upper[j]:
                q[j] += 2 * math.pi * k
        return q

    def limit_margin(self, q: np.ndarray) -> float:
        """Radians to the nearest joint limit (limited joints only; negative: outside)."""
        j = self.limited
        return float(np.min(np.minimum(q[j] - self.lower[j], self.upper[j] - q[j])))

    def solve(self, pos: np.ndarray, rot: np.ndarray, q0: np.ndarray, steps: int
              ) -> tuple[np.ndarray, float, float]:
        """Damped least squares from ``q0`` to the wrist pose (``pos``, ``rot``) in the base
        frame. Returns the joint angles (limited joints moved into range where they fit) and
        the position (m) and orientation (degrees) errors of that solution."""
        from dm_control.utils.inverse_kinematics import qpos_from_site_pose

        self.physics.data.qpos[self.qpos_index] = q0
        quat = Rotation.from_matrix(rot).as_quat(scalar_first=True)
        res = qpos_from_site_pose(self.physics, SITE, target_pos=pos, target_quat=quat,
                                  joint_names=self.joint_names, tol=1e-12, max_steps=steps,
                                  inplace=True)
        q = self.into_limits(np.asarray(res.qpos)[self.qpos_index])
        p, r = self.fk(q)
        cos = np.clip((np.trace(r.T @ rot) - 1.0) / 2.0, -1.0, 1.0)
        return q, float(np.linalg.norm(p - pos)), float(math.degrees(math.acos(cos)))


def flange_targets(position: np.ndarray, rotation: np.ndarray, offset: float
                   ) -> tuple[np.ndarray, np.ndarray]:
    """World wrist-flange poses of tool poses: ``offset`` metres back along each tool z."""
    return position - offset * rotation[:, :, 2], rotation


def to_base(base: np.ndarray, position: np.ndarray, rotation: np.ndarray
            ) -> tuple[np.ndarray, np.ndarray]:
    """World poses into the frame of a base at ``(x, y, z, yaw_deg)``."""
    r_base = Rotation.from_euler("z", base[3], degrees=True).as_matrix()
    return (position - base[:3]) @ r_base, np.einsum("ji,njk->nik", r_base, rotation)


def _wrap_near(q: np.ndarray, ref: np.ndarray, arm: Arm) -> np.ndarray:
    """Unlimited joints moved by multiples of 2 pi next to ``ref`` (the same pose)."""
    q = q.copy()
    free = ~arm.limited
    q[free] = ref[free] + (q[free] - ref[free] + math.pi) % (2 * math.pi) - math.pi
    return q


def solve_poses(arm: Arm, base: np.ndarray, position: np.ndarray, rotation: np.ndarray,
                robot: RobotConfig, check_steps: bool = True, manipulability: bool = True,
                restarts: int | None = None) -> dict[str, np.ndarray]:
    """IK of the flange poses (world ``position`` (N, 3), ``rotation`` (N, 3, 3)) pose by pose,
    warm-started. Returns per pose ``q`` (N, 6), ``pos_err`` (m), ``rot_err`` (deg),
    ``within`` (tolerances and limits), ``step_ok`` (no joint moved more than the tool's own
    turn plus ``robot.max_joint_step_deg`` from the last reachable pose), ``reachable``, ``margin`` (rad), ``manip``, ``step`` (rad, max joint move).
    ``restarts``: random starts after the warm start and home (default ``robot.restarts``)."""
    restarts = robot.restarts if restarts is None else restarts
    pos_b, rot_b = to_base(base, position, rotation)
    n = len(pos_b)
    out = {k: np.zeros(n) for k in ("pos_err", "rot_err", "margin", "manip", "step")}
    out["q"] = np.zeros((n, 6))
    out["within"], out["step_ok"] = np.zeros(n, bool), np.ones(n, bool)
    rng = np.random.default_rng(0)
    lo, hi = np.where(arm.limited, arm.lower, -math.pi), np.where(arm.limited, arm.upper, math.pi)
    starts = [HOME] + [rng.uniform(lo, hi) for _ in range(restarts)]
    last = HOME.copy()  # the last reachable solution (the warm start)
    last_rot = None  # its flange frame
    bound = math.radians(robot.max_joint_step_deg)
    rot_tol = robot.rot_tol_deg
    for i in range(n):
        # the wrist follows the tool's own turn: a joint may move that much plus the bound
        turn = 0.0 if last_rot is None else float(Rotation.from_matrix(
            last_rot.T @ rot_b[i]).magnitude())
        max_step = bound + turn
        best = None
        for k, q0 in enumerate([last, *starts]):
            q, pe, re = arm.solve(pos_b[i], rot_b[i], q0, robot.ik_steps)
            q = _wrap_near(q, last, arm)
            ok = pe <= robot.pos_tol and re <= rot_tol and arm.limit_margin(q) >= 0
            jump = float(np.max(np.abs(q - last)))
            # the warm start's answer when it is good; else the good answer nearest `last`
            if ok and (best is None or not best[3] or jump < best[4]):
                best = (q, pe, re, ok, jump)
                if k == 0 or jump <= max_step:
                    break
            elif best is None or (not best[3] and pe < best[1]):
                best = (q, pe, re, ok, jump)
        q, pe, re, ok, jump = best
        out["q"][i], out["pos_err"][i], out["rot_err"][i], out["within"][i] = q, pe, re, ok
        out["margin"][i] = arm.limit_margin(q)
        out["step"][i] = jump if i else 0.0
        if ok:
            out["step_ok"][i] = not check_steps or last_rot is None or jump <= max_step
            last, last_rot = q, rot_b[i]
        if manipulability:
            out["manip"][i] = arm.manipulability(q)
    out["reachable"] = out["within"] & out["step_ok"]
    return out


def search_base(arm: Arm, position: np.ndarray, rotation: np.ndarray, robot: RobotConfig
                ) -> tuple[np.ndarray, list[dict]]:
    """``robot.base=auto``: the candidate base (rings of ``robot.search_radii`` around the poses'
    centre, ``robot.search_angles`` each, on z = 0, facing the centre) reaching the most of
    ``robot.search_poses`` poses spread along the path, then the best median manipulability.
    Returns the base and every candidate's score."""
    idx = np.unique(np.linspace(0, len(position) - 1, min(robot.search_poses, len(position)))
                    .round().astype(int))
    centre = 0.5 * (position[:, :2].min(axis=0) + position[:, :2].max(axis=0))
    scores, best, best_key = [], None, None
    for r in robot.search_radii:
        for a in np.arange(robot.search_angles) * 2 * math.pi / robot.search_angles:
            xy = centre + r * np.array([math.cos(a), math.sin(a)])
            yaw = math.degrees(math.atan2(*(centre - xy)[::-1]))
            base = np.array([xy[0], xy[1], 0.0, yaw])
            sol = solve_poses(arm, base, position[idx], rotation[idx], robot, check_steps=False,
                              restarts=0)
            frac = float(sol["within"].mean())
            manip = float(np.median(sol["manip"][sol["within"]])) if sol["within"].any() else 0.0
            scores.append({"base": [float(b) for b in base], "reachable": frac,
                           "manipulability_median": manip})
            if best_key is None or (frac, manip) > best_key:
                best, best_key = base, (frac, manip)
    return best, scores


def path_poses(path_csv: Path) -> tuple[np.ndarray, np.ndarray]:
    """The tool poses of a plan's ``path.csv``: control points (N, 3), rotations (N, 3, 3)."""
    from cpp_rl.export import read_path_csv

    cols = read_path_csv(path_csv)
    quat = np.stack([cols["qw"], cols["qx"], cols["qy"], cols["qz"]], axis=1)
    pos = np.stack([cols["x"], cols["y"], cols["z"]], axis=1)
    if not (np.isfinite(pos).all() and np.isfinite(quat).all()):
        raise CppRLError(f"{path_csv} holds NaN or inf poses; plan the path again")
    return pos, Rotation.from_quat(quat, scalar_first=True).as_matrix()


def reach_report(position: np.ndarray, rotation: np.ndarray, robot: RobotConfig, dt: float,
                 arm: Arm | None = None) -> tuple[dict, np.ndarray]:
    """Solve a path's tool poses for the arm; returns the ``reach.json`` figures and the
    ``joints.csv`` table (N, 10)."""
    t0 = time.perf_counter()
    arm = arm or Arm()
    flange_p, flange_r = flange_targets(position, rotation, robot.flange_offset)
    base = base_pose(robot.base)
    scores = None
    if base is None:
        base, scores = search_base(arm, flange_p, flange_r, robot)
    sol = solve_poses(arm, base, flange_p, flange_r, robot)
    if scores is not None and not sol["reachable"].all():
        # the search saw a sample of the poses: the next candidates, solved whole, may do better
        ranked = sorted(scores, key=lambda c: (c["reachable"], c["manipulability_median"]),
                        reverse=True)
        for cand in ranked[1:1 + robot.search_finalists]:
            other = solve_poses(arm, np.array(cand["base"]), flange_p, flange_r, robot)
            if other["reachable"].mean() > sol["reachable"].mean():
                base, sol = np.array(cand["base"]), other
            if sol["reachable"].all():
                break
    reach = sol["reachable"]
    # joint velocities by finite differences at the control step, between consecutive poses
    qdot = np.degrees(np.abs(np.diff(sol["q"], axis=0))) / dt
    both = reach[1:] & reach[:-1]
    ratio = qdot / arm.velocity_limits
    ratio_max = float(ratio[both].max()) if both.any() else None
    margin = np.degrees(sol["margin"][reach]) if reach.any() else np.zeros(0)
    manip = sol["manip"][reach] if reach.any() else np.zeros(0)

    def stat(x, fn):
        return float(fn(x)) if len(x) else None

    report = {
        "n_poses": int(len(reach)), "reachable_fraction": float(reach.mean()),
        "n_unreachable": int((~reach).sum()),
        "n_out_of_tolerance_or_limits": int((~sol["within"]).sum()),
        "n_joint_jumps": int((sol["within"] & ~sol["step_ok"]).sum()),
        "joint_limit_margin_deg": {"min": stat(margin, np.min), "median": stat(margin, np.median)},
        "manipulability": {"min": stat(manip, np.min), "median": stat(manip, np.median)},
        "max_joint_step_deg": float(np.degrees(sol["step"][reach]).max()) if reach.any() else None,
        "position_error_m_max": stat(sol["pos_err"][reach], np.max),
        "orientation_error_deg_max": stat(sol["rot_err"][reach], np.max),
        "joint_velocity": {
            "control_step_s": dt,
            "max_deg_s": [round(float(v), 3) for v in
                          (qdot[both].max(axis=0) if both.any() else np.zeros(6))],
            "limit_deg_s": arm.velocity_limits.round(6).tolist(),
            "max_ratio_to_limit": ratio_max,
            "steps_over_limit_fraction": float((ratio[both].max(axis=1) > 1).mean())
            if both.any() else None,
            "time_scale_for_velocity_limits": max(ratio_max, 1.0) if ratio_max else None},
        "base": {"x": float(base[0]), "y": float(base[1]), "z": float(base[2]),
                 "yaw_deg": float(base[3]), "searched": scores is not None},
        "robot": {"arm": "dm_control kinova JacoArm (6 joints)", **asdict(robot)},
        "seconds": round(time.perf_counter() - t0, 3),
    }
    if scores is not None:
        report["base"]["candidates"] = scores
    table = np.column_stack([np.arange(len(reach)) * dt, sol["q"], reach.astype(float),
                             sol["pos_err"], sol["rot_err"]])
    return report, table


def write_joints_csv(path: Path, table: np.ndarray) -> None:
    from cpp_rl.io import write_csv

    write_csv(path, table, JOINTS_COLUMNS, fmt="%.10g")


def read_joints_csv(path: Path) -> dict[str, np.ndarray]:
    """``joints.csv`` (:func:`reach_path`): column name -> (N,) array."""
    from cpp_rl.io import read_csv

    return read_csv(path, JOINTS_COLUMNS, f"run python -m cpp_rl.reach "
                    f"path={Path(path).parent} first")


def plan_control_step(path_dir: Path, default: float) -> float:
    """The control step the plan in ``path_dir`` was run at (its metrics.json), else
    ``default``."""
    metrics = path_dir / "metrics.json"
    if metrics.is_file():
        step = json.loads(metrics.read_text()).get("config", {}).get("contact", {}).get(
            "control_step")
        if step:
            return float(step)
    return float(default)


def reach_path(path_dir: str | Path, robot: RobotConfig, default_dt: float = 0.02) -> dict:
    """Solve the plan in ``path_dir`` (its ``path.csv``) and write ``reach.json`` and
    ``joints.csv`` there, all or nothing. Returns the report."""
    from cpp_rl.io import atomic_file

    path_dir = Path(path_dir)
    if not path_dir.is_dir():
        raise CppRLError(f"path={path_dir} is not a folder; give the out= folder of a "
                         f"python -m cpp_rl.plan run")
    position, rotation = path_poses(path_dir / "path.csv")
    dt = plan_control_step(path_dir, default_dt)
    report, table = reach_report(position, rotation, robot, dt)
    with atomic_file(path_dir / "reach.json") as tmp:
        tmp.write_text(json.dumps(report, indent=2) + "\n")
        write_joints_csv(path_dir / "joints.csv", table)
    return report


def summary_line(report: dict) -> str:
    b, v = report["base"], report["joint_velocity"]
    return (f"{100 * report['reachable_fraction']:.1f} % of {report['n_poses']} poses reachable "
            f"({report['n_out_of_tolerance_or_limits']} out of tolerance or limits, "
            f"{report['n_joint_jumps']} joint jumps) from the base at ({b['x']:.2f}, "
            f"{b['y']:.2f}, {b['z']:.2f}) m, yaw {b['yaw_deg']:.0f} deg; joint velocities up "
            f"to {v['max_ratio_to_limit'] or 0:.1f}x the limits at the {v['control_step_s']} s "
            f"control step")


# -- reachability-aware planning -------------------------------------------------------------

def pixel_poses(raster, pixels: np.ndarray, yaws: np.ndarray, press_depth: float
                ) -> tuple[np.ndarray, np.ndarray]:
    """Tool poses at the centres of ``pixels`` (M, 2) (row, col), one per yaw about the normal
    (tool y = the +u tangent turned by the yaw, tool z = - normal, control point ``press_depth``
    into the surface). Returns positions (M*Y, 3) and rotations (M*Y, 3, 3), pixel-major."""
    frame = raster.frame[pixels[:, 0], pixels[:, 1]]  # rows: t_u, t_v, n
    point = raster.position[pixels[:, 0], pixels[:, 1]]
    t_u, t_v, n = frame[:, 0], frame[:, 1], frame[:, 2]
    c, s = np.cos(yaws)[None, :, None], np.sin(yaws)[None, :, None]
    y = c * t_u[:, None] + s * t_v[:, None]
    z = np.broadcast_to(-n[:, None], y.shape)
    x = np.cross(y, z)
    rot = np.stack([x, y, z], axis=-1).reshape(-1, 3, 3)
    pos = np.repeat(point - press_depth * n, len(yaws), axis=0)
    return pos, rot


def reach_mask(geometry, robot: RobotConfig, press_depth: float = 0.003, n_yaws: int = 4,
               stride: int = 4) -> tuple[np.ndarray, dict]:
    """The ROI pixels (R, R) the arm cannot reach from its base (``robot.base``, or searched
    over the ROI's poses): a pixel is reachable when the tool pose at its centre is, at any of
    ``n_yaws`` yaws about the normal (the planners choose the heading). One pose sample per
    ``stride`` x ``stride`` block of pixels (its first ROI pixel), the block taking its answer;
    a pose tries the warm start, home and one random start.
    Returns the mask and a summary (base, removed area fraction, samples)."""
    r = geometry.raster
    roi = r.valid & ~r.hole
    R = r.resolution
    rows, cols = np.nonzero(roi)
    block = (rows // stride) * R + cols // stride
    _, first = np.unique(block, return_index=True)
    samples = np.stack([rows[first], cols[first]], axis=1)
    yaws = np.arange(n_yaws) * 2 * math.pi / n_yaws
    pos, rot = pixel_poses(r, samples, yaws, press_depth)
    fp, fr = flange_targets(pos, rot, robot.flange_offset)
    arm = Arm()
    base = base_pose(robot.base)
    if base is None:
        base, _ = search_base(arm, fp[::n_yaws], fr[::n_yaws], robot)
    sol = solve_poses(arm, base, fp, fr, robot, check_steps=False, manipulability=False,
                      restarts=min(robot.restarts, 1))
    ok_sample = sol["within"].reshape(len(samples), n_yaws).any(axis=1)
    ok_block = dict(zip(block[first], ok_sample))
    unreachable = np.zeros((R, R), bool)
    unreachable[rows, cols] = ~np.array([ok_block[b] for b in block])
    removed = float(r.area[unreachable].sum() / r.roi_area)
    info = {"base": [float(b) for b in base], "removed_fraction": removed,
            "samples": int(len(samples)),
            "yaws": n_yaws, "stride": stride, "unreachable_pixels": int(unreachable.sum())}
    return unreachable, info


def _masked(geometry, unreachable: np.ndarray):
    r = geometry.raster
    raster = replace(r, hole=r.hole | unreachable, area=np.where(unreachable, 0.0, r.area),
                     roi_area=float(r.roi_area - r.area[unreachable & ~r.hole].sum()))
    return replace(geometry, raster=raster)


def apply_reach_mask(geometry, robot: RobotConfig, margin_m: float | None = None, **kwargs):
    """``geometry`` with the pixels the arm cannot reach (:func:`reach_mask`) pre-covered like
    a hole (``raster.hole``, no area, out of the ROI's area), so that the planners route round
    them and the coverage counts the reachable ROI only. The planners keep the tool's centre
    ``margin_m`` (default half the default sponge's short edge, their hole margin) from a hole:
    where that splits the region the tool may drive in, the parts apart from the largest are
    masked too (a planner needs one connected region). ``geometry.info['reach_mask']`` says how
    much of the ROI that removed."""
    from cpp_rl.config import SpongeConfig
    from cpp_rl.policies.holes import HoleMap

    margin_m = 0.5 * float(SpongeConfig().size[1]) if margin_m is None else margin_m
    unreachable, info = reach_mask(geometry, robot, **kwargs)
    r = geometry.raster
    roi = r.valid & ~r.hole
    masked = _masked(geometry, unreachable)
    holes = HoleMap.of(masked, margin_m)
    free = ~holes.forbidden
    labels, n = ndimage.label(free)
    cut = 0.0
    if n > 1:  # what the tool's centre in the largest free part reaches, the rest masked
        keep = labels == 1 + int(np.argmax(np.bincount(labels.ravel())[1:]))
        k = int(np.ceil(holes.radius_px))
        y, x = np.mgrid[-k:k + 1, -k:k + 1]
        zone = ndimage.binary_dilation(keep, structure=(x * x + y * y) <= k * k)
        apart = roi & ~unreachable & ~zone
        cut = float(r.area[apart].sum() / r.roi_area)
        unreachable = unreachable | apart
        masked = _masked(geometry, unreachable)
    info = {**info, "removed_fraction": float(r.area[unreachable].sum() / r.roi_area),
            "disconnected_removed_fraction": cut, "unreachable_pixels": int(unreachable.sum())}
    if masked.raster.roi_area <= 0 or not free.any():
        raise CppRLError(f"{geometry.name}: the arm reaches none of the region of interest "
                         f"from the base {info['base']}; give object.reach_base nearer the "
                         f"object")
    log.info("%s: the reach mask removes %.1f %% of the ROI (base at (%.2f, %.2f, %.2f) m, "
             "yaw %.0f deg)", geometry.name, 100 * info["removed_fraction"], *info["base"])
    return replace(masked, info={**geometry.info, "reach_mask": info})


@hydra_entry("config")
def main(cfg: DictConfig) -> None:
    from omegaconf import OmegaConf

    c = OmegaConf.to_object(cfg)
    if not c.path:
        raise ConfigError("give path=DIR, the out= folder of a python -m cpp_rl.plan run "
                          "(its path.csv)")
    report = reach_path(c.path, c.robot, c.contact.control_step)
    log.info("%s, %.1f s", summary_line(report), report["seconds"])
    log.info("wrote %s/{reach.json, joints.csv}", c.path)


if __name__ == "__main__":
    main()
