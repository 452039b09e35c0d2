"""TorchRL transforms: egocentric multi-scale maps (coverage, border, frontier)."""

from cpp_rl.transforms.maps import (
    EgocentricMaps,
    dilate,
    egocentric_maps,
    frontier,
    total_variation,
)

__all__ = ["EgocentricMaps", "dilate", "egocentric_maps", "frontier", "total_variation"]
