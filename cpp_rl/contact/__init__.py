"""Contact backends: which raster pixels a pressed sponge touches at a batch of UV poses.

Three backends share :class:`ContactBackend`: the MuJoCo simulation of record, the batched
geometric footprint model (:mod:`cpp_rl.contact.footprint`, the fastest) and the batched
quasi-static flex sponge (:mod:`cpp_rl.contact.sponge`, the one within the calibration's
bounds), both calibrated against it. The stateful ones (MuJoCo, sponge) also have
``reset(env_ids, object_index, poses)``, which presses a slot's sponge at its start pose.

Two optional methods serve the coverage env's incremental update
(:mod:`cpp_rl.envs.coverage`): ``touched_blocks(object_index, poses, skip)`` (the touched
pixels as 8 x 8 blocks, finished blocks skipped) and ``press_into(object_index, poses,
state)`` (the press written straight into the env's block state by one fused kernel; None
where the backend cannot, e.g. without numba: the env then uses the blocks). The footprint
model has both; the sponge backend has both on outline tables.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import torch


@runtime_checkable
class ContactBackend(Protocol):
    """Touched pixels of a still-pressed sponge, batched over poses.

    Attributes
    ----------
    resolution : int
        R, the side of the UV rasters (pixels).
    """

    resolution: int

    def touched(self, object_index: torch.Tensor, poses: torch.Tensor) -> torch.Tensor:
        """Pixels touched by the sponge pressed at each pose.

        Parameters
        ----------
        object_index : (N,) long
            Index into the backend's objects.
        poses : (N, 3) float32
            ``(u, v, heading)``; heading in radians, 0 = +u, pi/2 = +v.

        Returns
        -------
        (N, R, R) bool
            Touched pixels (row = v, column = u), valid pixels only.
        """
        ...
