"""A learned depth of the pressed sponge's lowest contact, for the footprint model.

The MuJoCo task marks the pixels inside the contacts' outline whose depth along the tool z lies
within ``contact.contact_band`` of the contacts' depth range (``WipingTask.touched_pixels``).
The range's lower edge, the deepest contact, sets most of the patch
(``benchmarks/footprint_slab.py``: knowing it, a plain rectangle scores 0.834 against the task's
masks, the fitted curl model 0.65). It moves by millimetres from pose to pose as the sponge bends
and tilts about its held line, so no fixed offset from the pressed bottom predicts it; a small
network on the surface under the sponge does better.

:class:`DepthHead` is that network: one hidden layer (tanh) on :data:`FEATURES` per pose,

- the surface profile under the sponge's nominal rectangle: in each of the ``GRID`` cells (7
  along the long edge x 3 along the motion), the deepest and the highest surface point relative
  to the model's pressed bottom (``press_depth - retreat`` along the tool z), taken over the
  pixels with an even row and column (a quarter of them: the same cells, a quarter of the cost)
  that lie within ``SPAN`` of the bottom (``-SPAN`` / ``+SPAN`` where a cell has none);
- the press limit's back-off ``retreat`` and gravity's direction along the tool x,

and it predicts how far below the pressed bottom the deepest contact lies (metres, clamped to
the range seen in training). The footprint model then puts its pressed bottom there
(:class:`cpp_rl.contact.footprint.FootprintContact` with ``head``). The profile is computed by
:func:`profile_reference` (torch) or the fused numba kernel
(:func:`cpp_rl.kernels.surface_profile`), with the same result.
``benchmarks/footprint_slab.py --save-head`` trains it on MuJoCo presses.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from cpp_rl.errors import CppRLError

GRID = (7, 3)  # cells of the profile: along the tool x (long edge), along the tool y
SPAN = 0.03  # metres: surface points farther than this from the pressed bottom are left out
FEATURES = 2 * GRID[0] * GRID[1] + 2  # the profile's deepest and highest, retreat, down_x
SHIPPED = Path(__file__).with_name("depth_head.npz")


def profile_reference(pos: torch.Tensor, valid: torch.Tensor, s: torch.Tensor, T: torch.Tensor,
                      bottom: torch.Tensor, half: tuple[float, float]) -> torch.Tensor:
    """The surface profile of each pose (see the module), float64.

    Parameters
    ----------
    pos : (N, M, 3) float
        The profile pixels' positions (the even-row, even-column pixels of each pose's object).
    valid : (N, M) bool
    s : (N, 3) float64
        Contact points.
    T : (N, 3, 3) float64
        Tool frames (columns x, y, z; z into the surface).
    bottom : (N,) float64
        The pressed bottom's depth along the tool z (m).
    half : (hx, hy)
        Half sides of the sponge's nominal rectangle (m).

    Returns
    -------
    (N, 2 * cells) float64: the deepest per cell, then the highest.
    """
    gx, gy = GRID
    hx, hy = half
    q = torch.bmm(pos.to(torch.float64) - s[:, None, :], T)  # (N, M, 3)
    x, y, h = q[..., 0], q[..., 1], q[..., 2] - bottom[:, None]
    inside = valid & (x.abs() <= hx) & (y.abs() <= hy) & (h.abs() < SPAN)
    cx = ((x + hx) / (2 * hx) * gx).floor().clamp(0, gx - 1).long()
    cy = ((y + hy) / (2 * hy) * gy).floor().clamp(0, gy - 1).long()
    cells = gx * gy
    cell = torch.where(inside, cx * gy + cy, cells)  # outside: a spare cell, dropped
    n = len(q)
    deep = torch.full((n, cells + 1), -SPAN, dtype=torch.float64, device=q.device)
    high = torch.full((n, cells + 1), SPAN, dtype=torch.float64, device=q.device)
    deep.scatter_reduce_(1, cell, torch.where(inside, h, -SPAN), "amax")
    high.scatter_reduce_(1, cell, torch.where(inside, h, SPAN), "amin")
    return torch.cat([deep[:, :cells], high[:, :cells]], 1)


@dataclass(frozen=True, eq=False)  # arrays: compared by identity
class DepthHead:
    """The trained network (see the module). Arrays float64.

    Attributes
    ----------
    mean, scale : (F,)
        Input standardisation.
    w1 : (F, H), b1 : (H,), w2 : (H,), b2 : float
        The layers; the output is metres.
    low, high : float
        The output's clamp (metres below the pressed bottom; the training targets' range).
    info : dict
        Provenance (presses, seed, held-out error), saved along.
    """

    mean: np.ndarray
    scale: np.ndarray
    w1: np.ndarray
    b1: np.ndarray
    w2: np.ndarray
    b2: float
    low: float
    high: float
    info: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        f, h = np.shape(self.w1)
        shapes = {"mean": (f,), "scale": (f,), "b1": (h,), "w2": (h,)}
        for name, shape in shapes.items():
            if np.shape(getattr(self, name)) != shape:
                raise CppRLError(f"DepthHead: {name} has shape {np.shape(getattr(self, name))}, "
                                 f"expected {shape} for w1 {f} x {h}; retrain the head "
                                 f"(benchmarks/footprint_slab.py --save-head)")
        if f != FEATURES:
            raise CppRLError(f"DepthHead takes {f} features, this code computes {FEATURES}; "
                             f"retrain the head (benchmarks/footprint_slab.py --save-head)")
        arrays = [self.mean, self.scale, self.w1, self.b1, self.w2, [self.b2, self.low,
                                                                      self.high]]
        if not all(np.isfinite(a).all() for a in arrays) or not self.low <= self.high:
            raise CppRLError("DepthHead holds NaN, inf or an empty clamp; retrain the head")
        # the layers as float64 tensors, per device (predict runs on every contact call)
        object.__setattr__(self, "_tensors", {})

    def predict(self, features: torch.Tensor) -> torch.Tensor:
        """(N, F) -> (N,) float64: how far below the pressed bottom the deepest contact lies."""
        x = features.to(torch.float64)
        t = self._tensors.get(x.device)
        if t is None:
            t = self._tensors[x.device] = {
                k: torch.as_tensor(np.asarray(getattr(self, k)), dtype=torch.float64,
                                   device=x.device) for k in ("mean", "scale", "w1", "b1", "w2")}
        hidden = torch.tanh((x - t["mean"]) / t["scale"] @ t["w1"] + t["b1"])
        return (hidden @ t["w2"] + self.b2).clamp(self.low, self.high)

    def save(self, path: str | Path) -> None:
        """Write the head to ``path`` (.npz), whole or not at all."""
        import json
        import os

        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp.npz")
        np.savez(tmp, mean=self.mean, scale=self.scale, w1=self.w1, b1=self.b1, w2=self.w2,
                 scalars=np.array([self.b2, self.low, self.high]),
                 info=np.array(json.dumps(self.info)))
        os.replace(tmp, path)

    @classmethod
    def load(cls, path: str | Path = SHIPPED) -> DepthHead:
        """Read a head written by :meth:`save` (default: the shipped one)."""
        import json

        path = Path(path)
        if not path.is_file():
            raise CppRLError(f"no depth head at {path}; use contact.depth_head=shipped for "
                             f"the shipped one, train one with python "
                             f"benchmarks/footprint_slab.py --save-head {path}, or set "
                             f"contact.depth_head=null")
        try:
            z = np.load(path)
            b2, low, high = (float(v) for v in z["scalars"])
            return cls(z["mean"], z["scale"], z["w1"], z["b1"], z["w2"], b2, low, high,
                       json.loads(str(z["info"])))
        except (KeyError, ValueError, OSError) as err:
            raise CppRLError(f"{path} is not a depth head ({err}); write one with python "
                             f"benchmarks/footprint_slab.py --save-head FILE") from err
