"""The simulation of record behind the contact-backend interface.

One composer environment per environment slot (a MuJoCo state cannot be shared): ``reset``
presses each slot's sponge at its start pose, ``touched`` steps every slot to its next pose and
returns the pixels its contact patch covered during that control step.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
import torch

from cpp_rl.config import Config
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

    def _mask(self, i: int) -> np.ndarray:
        return self.envs[i].task.touched.copy()

    def reset(self, env_ids: torch.Tensor, object_index: torch.Tensor, poses: torch.Tensor
              ) -> torch.Tensor:
        """Press the sponge of slots ``env_ids`` (M,) at ``poses`` (M, 3). (M, R, R) bool."""
        out = []
        for i, pose in zip(env_ids.tolist(), poses.detach().cpu().numpy()):
            env = self.envs[i]
            env.task.start = pose.astype(np.float64)
            env.reset()
            env.step(pose.astype(np.float32))  # the still press at the start pose
            out.append(self._mask(i))
        return torch.as_tensor(np.stack(out)) if out else torch.zeros(
            0, self.resolution, self.resolution, dtype=torch.bool)

    def touched(self, object_index: torch.Tensor, poses: torch.Tensor) -> torch.Tensor:
        """Step every slot to its pose (N, 3). (N, R, R) bool; a failed slot touches nothing."""
        out = []
        for i, pose in enumerate(poses.detach().cpu().numpy()):
            task = self.envs[i].task
            if task.failure is None:
                self.envs[i].step(pose.astype(np.float32))
                out.append(self._mask(i))
            else:
                out.append(np.zeros((self.resolution, self.resolution), bool))
        return torch.as_tensor(np.stack(out))

    def failures(self, n: int) -> torch.Tensor:
        """(N,) bool: slots whose stability guard fired."""
        return torch.tensor([e.task.failure is not None for e in self.envs[:n]])
