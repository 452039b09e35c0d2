"""Contact backends: which raster pixels a pressed sponge touches at a batch of UV poses.

Two backends share :class:`ContactBackend`: the MuJoCo simulation of record and the batched
geometric footprint model (:mod:`cpp_rl.contact.footprint`), calibrated against it.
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
