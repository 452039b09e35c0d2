"""The simulation of record behind the contact-backend interface.

One composer environment per environment slot (a MuJoCo state cannot be shared): ``reset``
presses each slot's sponge at its start pose, ``touched`` steps every slot to its next pose and
returns the pixels its contact patch covered on the way. A heading change larger than
``contact.max_turn_per_control_deg`` of the tool between two poses (the agent may turn 45 degrees
a step, and near a stretched rim a small turn in UV is a large one in 3D) is split over several
control steps, the pose interpolated: turning a held sponge 45 degrees in one 20 ms control step
is beyond what the weld tracks (the 30-degree tracking guard fires) and beyond a real wrist. The
path, and every metric of it, is unchanged; only simulated time grows.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
import torch
from scipy.spatial.transform import Rotation, Slerp

from cpp_rl.config import Config
from cpp_rl.errors import ConfigError, CppRLError
from cpp_rl.geometry.objects import Geometry


class MujocoContact:
    """Contact backend running :class:`cpp_rl.sim.wiping.WipingTask` (one per env slot).

    Args:
        cfgs: one config per object (its ``object``, ``sponge`` and ``contact`` groups are used).
        geometries: the objects' geometry, same order as ``cfgs``.
        object_index: the object of each env slot.
    """

    def __init__(self, cfgs: Sequence[Config], geometries: Sequence[Geometry],
                 object_index: Sequence[int]) -> None:
        from cpp_rl.sim.build import make_environment

        self.resolution = geometries[0].raster.resolution
        self.object_index = list(object_index)
        self.envs = [make_environment(cfgs[k], geometries[k]) for k in self.object_index]
        self.max_turn = [np.radians(cfgs[k].contact.max_turn_per_control_deg)
                         for k in self.object_index]
        self.last = [None] * len(self.envs)  # each slot's last pose

    def _mask(self, i: int) -> np.ndarray:
        return self.envs[i].task.touched.copy()

    def reset(self, env_ids: torch.Tensor, object_index: torch.Tensor, poses: torch.Tensor
              ) -> torch.Tensor:
        """Press the sponge of slots ``env_ids`` (M,) at ``poses`` (M, 3). (M, R, R) bool."""
        out = []
        for i, pose in zip(env_ids.tolist(), _finite(poses)):
            env = self.envs[i]
            env.task.start = pose.astype(np.float64)
            env.reset()
            env.step(pose.astype(np.float32))  # the still press at the start pose
            self.last[i] = pose.astype(np.float64)
            out.append(self._mask(i))
        return torch.as_tensor(np.stack(out)) if out else torch.zeros(
            0, self.resolution, self.resolution, dtype=torch.bool)

    def touched(self, object_index: torch.Tensor, poses: torch.Tensor) -> torch.Tensor:
        """Step every slot to its pose (N, 3). (N, R, R) bool; a failed slot touches nothing."""
        out = []
        for i, pose in enumerate(_finite(poses)):
            task = self.envs[i].task
            if task.failure is None:
                mask = np.zeros((self.resolution, self.resolution), bool)
                for sub, rot in self._targets(i, pose.astype(np.float64)):
                    task.rotation_override = rot
                    self.envs[i].step(sub.astype(np.float32))
                    mask |= self._mask(i)
                    if task.failure is not None:
                        break
                out.append(mask)
            else:
                out.append(np.zeros((self.resolution, self.resolution), bool))
        return torch.as_tensor(np.stack(out))

    def _substeps(self, i: int, pose: np.ndarray) -> list[np.ndarray]:
        """The control-step targets from slot ``i``'s last pose to ``pose`` (3,): ``pose``
        itself, or poses interpolated in (u, v, heading) so that the tool turns at most the
        bound between two of them. The bound is on the tool's 3D frame, not on the UV heading:
        where the map stretches one way far more than the other (near a bowl's rim |dS/dv| can
        be 10x |dS/du|), a 15-degree turn of the UV heading turns the tool by up to 150."""
        last, self.last[i] = self.last[i], pose
        if last is None or self.max_turn[i] <= 0:
            return [pose]
        task = self.envs[i].task
        turn = (pose[2] - last[2] + np.pi) % (2 * np.pi) - np.pi
        # halve every step the tool turns too far in (an even split of the UV heading would
        # swing the tool where the map stretches: a large heading turn can be a small 3D one)
        s = np.array([0.0, 1.0])
        for _ in range(MAX_HALVINGS):
            frames = task.tool_rotations(_interpolate(last, pose, turn, s))
            angle = Rotation.from_matrix(np.einsum("kji,kjl->kil", frames[:-1], frames[1:])
                                         ).magnitude()
            wide = angle > self.max_turn[i] + 1e-9
            if not wide.any():
                break
            s = np.sort(np.r_[s, (s[:-1][wide] + s[1:][wide]) / 2])
        if len(s) <= 2:
            return [pose]
        subs = _interpolate(last, pose, turn, s[1:])
        subs[-1] = pose
        return list(subs)

    def _targets(self, i: int, pose: np.ndarray) -> list[tuple[np.ndarray, np.ndarray | None]]:
        """The control steps from slot ``i``'s last pose to ``pose`` (3,): each a UV pose and
        the tool frame to hold there (None: the pose's own, :meth:`_substeps`'s targets).
        Halving cannot shrink a jump of the frame itself: the UV map's Jacobian is constant
        per face, and at a stretched rim the heading's 3D direction can flip between two faces
        (a 33-81 degree jump on bowl3), which the handle cannot follow within one control
        step. Such a jump, wider than the bound after the halvings, is spread over extra
        control steps at the pose beyond it, the tool turning in place at most the bound a
        step (slerp between the frames on either side), as a robot's wrist would."""
        last = self.last[i]
        subs = self._substeps(i, pose)
        if last is None or self.max_turn[i] <= 0:
            return [(p, None) for p in subs]
        frames = self.envs[i].task.tool_rotations(np.vstack([last[None], *subs]))
        angle = Rotation.from_matrix(np.einsum("kji,kjl->kil", frames[:-1], frames[1:])
                                     ).magnitude()
        out: list[tuple[np.ndarray, np.ndarray | None]] = []
        for k, p in enumerate(subs):
            n = int(np.ceil(angle[k] / self.max_turn[i] - 1e-9))
            if n > 1:
                turn = Slerp([0.0, 1.0], Rotation.from_matrix(frames[k:k + 2]))
                out += [(p, turn([j / n]).as_matrix()[0]) for j in range(1, n)]
            out.append((p, None))
        return out

    def failures(self, n: int) -> torch.Tensor:
        """(N,) bool: slots whose stability guard fired."""
        return torch.tensor([e.task.failure is not None for e in self.envs[:n]])


MAX_HALVINGS = 8  # a move is split into at most 2^8 control steps


def _interpolate(last: np.ndarray, pose: np.ndarray, turn: float, s: np.ndarray) -> np.ndarray:
    """Poses (len(s), 3) at fractions ``s`` of the way from ``last`` to ``pose``, the heading
    turning by ``turn`` (radians, the short way), wrapped to [-pi, pi)."""
    s = np.asarray(s, np.float64)[:, None]
    heading = (last[2] + s * turn + np.pi) % (2 * np.pi) - np.pi
    return np.hstack([last[:2] + s * (pose[:2] - last[:2]), heading])


def _finite(poses: torch.Tensor) -> np.ndarray:
    """``poses`` (N, 3) as numpy, or :class:`~cpp_rl.errors.CppRLError` if one is not finite
    (before any slot moves)."""
    p = torch.as_tensor(poses).detach().cpu().numpy().reshape(-1, 3)
    if not np.isfinite(p).all():
        raise CppRLError("poses contain NaN or inf; pass finite (u, v, heading) poses")
    return p


def make_mujoco(cfg, geometries: Sequence[Geometry], object_index: Sequence[int],
                device: str = "cpu") -> MujocoContact:
    """The backend of ``contact=mujoco`` (the registry's factory): one simulation per env slot
    of the one object in ``geometries`` (CPU; ``device`` is not used)."""
    if len(geometries) > 1:
        raise ConfigError("the MuJoCo backend takes one object per env; build one env per "
                          "object or use contact=footprint")
    return MujocoContact([cfg], geometries, object_index)
