"""SGCNN: scaled grouped convolutions over egocentric multi-scale maps (Jonnarth et al., 2024).

Input: the maps of :func:`cpp_rl.transforms.maps.egocentric_maps`, ``(B, 3 * S, H, W)`` with the
channels stacked scale-major (channel ``3 * s + k`` is layer k of scale s). Every convolution is
grouped with ``groups = S``, so each scale keeps its own filters until the linear layer mixes
them (Jonnarth et al.'s layout, FACTS.md "Anchors")::

    Conv2d(3S -> c0, k=2, s=2, groups=S) -> ReLU
    Conv2d(c0 -> c1, k=3, groups=S) -> ReLU      (x 3: c1, c2, c3, no padding)
    Flatten -> Linear(features) -> ReLU

``channels`` are totals over the scales (each must be a multiple of S). At 4 x 3 maps of 32 x 32
and channels (32, 64, 64, 64) the output of the last convolution is 64 x 10 x 10.

CPU speed (FACTS.md "Learning cost"): convolutions in ``channels_last`` memory format are 2-10x
faster than NCHW on this CPU's oneDNN kernels, so the module converts its weights and its input
to ``channels_last`` when ``channels_last=True`` (a no-op for the result, and harmless on CUDA).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence

import torch
from torch import nn

from cpp_rl.errors import ConfigError

__all__ = ["SGCNN", "conv_output_side"]


def conv_output_side(size: int, n_convs: int) -> int:
    """Side of the last feature map: one k=2 s=2 convolution, then ``n_convs`` k=3 ones."""
    side = size // 2
    for _ in range(n_convs):
        side -= 2
    return side


class SGCNN(nn.Module):
    """Scaled grouped CNN feature extractor (see the module docstring).

    Args:
        n_scales: number of scales S (convolution groups).
        size: map side H = W in pixels.
        channels: output channels of the convolutions (totals over scales; the first is the
            k=2 s=2 one), each a multiple of ``n_scales``.
        features: width of the output feature vector.
        layers_per_scale: input maps per scale (3: coverage, border, frontier).
        channels_last: run the convolutions in ``channels_last`` memory format.

    Shapes: ``forward(maps (B, 3 S, H, W) float) -> (B, features) float``.
    """

    def __init__(self, n_scales: int = 4, size: int = 32,
                 channels: Sequence[int] = (32, 64, 64, 64), features: int = 256,
                 layers_per_scale: int = 3, channels_last: bool = True) -> None:
        super().__init__()
        channels = list(channels)
        if not channels or any(c % n_scales for c in channels):
            raise ConfigError(f"model.channels {channels} must be non-empty multiples of "
                              f"model.maps.n_scales ({n_scales}): one group per scale")
        side = conv_output_side(size, len(channels) - 1)
        if side < 1:
            raise ConfigError(f"model.maps.size={size} is too small for {len(channels)} "
                              f"convolutions (needs size >= {2 * (2 * len(channels) - 1)})")
        self.n_scales, self.size, self.in_channels = n_scales, size, n_scales * layers_per_scale
        convs: list[nn.Module] = [nn.Conv2d(self.in_channels, channels[0], 2, stride=2,
                                            groups=n_scales), nn.ReLU(inplace=True)]
        for c_in, c_out in itertools.pairwise(channels):
            convs += [nn.Conv2d(c_in, c_out, 3, groups=n_scales), nn.ReLU(inplace=True)]
        self.convs = nn.Sequential(*convs)
        self.fc = nn.Sequential(nn.Flatten(), nn.Linear(channels[-1] * side * side, features),
                                nn.ReLU(inplace=True))
        self.out_features = features
        self.channels_last = channels_last
        if channels_last:
            self.convs.to(memory_format=torch.channels_last)

    def forward(self, maps: torch.Tensor) -> torch.Tensor:
        batch = maps.shape[:-3]
        x = maps.reshape(-1, *maps.shape[-3:])
        if self.channels_last:
            x = x.contiguous(memory_format=torch.channels_last)
        x = self.fc(self.convs(x))
        return x.reshape(*batch, self.out_features)

    def extra_repr(self) -> str:
        n = sum(p.numel() for p in self.parameters())
        return f"n_scales={self.n_scales}, size={self.size}, params={n} ({n / 1e6:.2f} M)"


def n_params(module: nn.Module) -> int:
    """Number of parameters of ``module``."""
    return int(sum(math.prod(p.shape) for p in module.parameters()))
