"""SPONGE's contact predictor: a PointNet segmentation network (Qi et al., 2017).

Per point the input is its position and normal in the press's tool frame
(:mod:`cpp_rl.policies.sponge.dataset`), joined with the press's condition vector (gravity's
direction in the tool frame, sin and cos of the yaw: SPONGE's yaw input). A shared per-point MLP
gives local features; a second MLP and a max over the points (masked, so clouds of different
sizes batch together) give the global feature; the segmentation head sees
``[local, global, condition]`` per point and outputs the logit of "this point is touched". No
input/feature transform nets (T-Nets): the tool frame already fixes the pose.
"""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import torch
from torch import nn

from cpp_rl.errors import CppRLError
from cpp_rl.policies.sponge.dataset import CROP_RADIUS, NUM_COND, NUM_FEATURES, XYZ_SCALE


def _mlp(sizes: list[int], last_act: bool = True) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(itertools.pairwise(sizes)):
        layers.append(nn.Linear(a, b))
        if last_act or i < len(sizes) - 2:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


class PointNetSeg(nn.Module):
    """PointNet segmentation of contact.

    Parameters
    ----------
    hidden : int
        Width h: local features h, global feature 4h.
    """

    def __init__(self, hidden: int = 64) -> None:
        super().__init__()
        h = int(hidden)
        self.hidden = h
        self.local = _mlp([NUM_FEATURES + NUM_COND, h, h])
        self.glob = _mlp([h, 2 * h, 4 * h])
        self.head = _mlp([h + 4 * h + NUM_COND, 2 * h, h, 1], last_act=False)

    def forward(self, features: torch.Tensor, cond: torch.Tensor,
                mask: torch.Tensor | None = None) -> torch.Tensor:
        """Contact logits.

        Parameters
        ----------
        features : (B, N, 6) float
        cond : (B, 5) float
        mask : (B, N) bool, optional
            Real points (False: padding, ignored by the max).

        Returns
        -------
        (B, N) float
            Logits (padding positions are meaningless).
        """
        B, N, _ = features.shape
        c = cond[:, None, :].expand(B, N, cond.shape[-1])
        local = self.local(torch.cat([features, c], dim=-1))
        g = self.glob(local)
        if mask is not None:
            g = g.masked_fill(~mask[..., None], float("-inf"))
        g = g.amax(dim=1, keepdim=True).expand(B, N, g.shape[-1])
        return self.head(torch.cat([local, g, c], dim=-1)).squeeze(-1)


def pad_batch(features: list[np.ndarray], cond: np.ndarray
              ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Stack clouds of different sizes: features (B, N, 6), cond (B, 5), mask (B, N)."""
    B = len(features)
    N = max((len(f) for f in features), default=0)
    x = np.zeros((B, max(N, 1), NUM_FEATURES), np.float32)
    m = np.zeros((B, max(N, 1)), bool)
    for i, f in enumerate(features):
        x[i, :len(f)], m[i, :len(f)] = f, True
    return torch.from_numpy(x), torch.as_tensor(np.asarray(cond, np.float32)), torch.from_numpy(m)


class ContactPredictor:
    """A trained :class:`PointNetSeg` with its decision threshold.

    Parameters
    ----------
    net : PointNetSeg
    threshold : float
        Probability above which a point counts as touched.
    radius : float
        Crop radius (m) the network was trained with.
    """

    def __init__(self, net: PointNetSeg, threshold: float = 0.5, radius: float = CROP_RADIUS,
                 meta: dict | None = None) -> None:
        self.net = net.eval()
        self.threshold = float(threshold)
        self.radius = float(radius)
        self.meta = dict(meta or {})

    @torch.no_grad()
    def probabilities(self, features: list[np.ndarray], cond: np.ndarray,
                      batch: int = 32) -> list[np.ndarray]:
        """Contact probability of every point of each cloud: list of (k_i,) float."""
        out = []
        for s in range(0, len(features), batch):
            x, c, m = pad_batch(features[s:s + batch], cond[s:s + batch])
            p = torch.sigmoid(self.net(x, c, m)).numpy()
            out += [p[i, :len(f)] for i, f in enumerate(features[s:s + batch])]
        return out

    def predict(self, features: list[np.ndarray], cond: np.ndarray) -> list[np.ndarray]:
        """Touched points of each cloud: list of (k_i,) bool."""
        return [p >= self.threshold for p in self.probabilities(features, cond)]

    def save(self, path: str | Path) -> None:
        """Write the weights and settings (``torch.save``, atomically, mode 0666 less the
        umask: :func:`cpp_rl.io.atomic_file`)."""
        from cpp_rl.io import atomic_file

        with atomic_file(path) as tmp:
            torch.save({"state_dict": self.net.state_dict(), "hidden": self.net.hidden,
                        "threshold": self.threshold, "radius": self.radius,
                        "xyz_scale": XYZ_SCALE, "meta": self.meta}, tmp)

    @classmethod
    def load(cls, path: str | Path) -> ContactPredictor:
        path = Path(path)
        if not path.is_file():
            raise CppRLError(f"no SPONGE contact model at {path}; generate data and train it: "
                             f"python -m cpp_rl.policies.sponge generate && "
                             f"python -m cpp_rl.policies.sponge train")
        blob = torch.load(path, map_location="cpu", weights_only=True)
        if abs(float(blob.get("xyz_scale", XYZ_SCALE)) - XYZ_SCALE) > 1e-12:
            raise CppRLError(f"{path} was trained with another feature scale; retrain it")
        net = PointNetSeg(int(blob["hidden"]))
        net.load_state_dict(blob["state_dict"])
        return cls(net, blob["threshold"], blob["radius"], blob.get("meta"))
