"""The spiral baseline (paper Sec. IV-B): an Archimedean spiral out from the centre of the UV
disk.

The region of interest is mapped to the unit disk (``uv=disk``; the policy raises a
:class:`~cpp_rl.errors.ConfigError` naming that fix on any other map, rather than silently
building a second geometry: ``conf/policy/spiral.yaml`` selects ``uv: disk`` by default). The
spiral ``r = a theta`` starts at the centre; its spacing ``2 pi a`` between consecutive turns
equals the lane spacing of the zigzag (the sponge's swept width x ``1 - overlap``, or
``policy.lane_spacing``; the overlap from :func:`cpp_rl.policies.base.resolve_overlap`:
``policy.overlap``, else the object's tuned ``object.baselines.spiral.overlap``, else 0.1),
converted to UV through the ``policy.scale_quantile`` quantile of the
map's radial stretch ``|dS/dr|``. The spiral stops at ``r_max = 1 - s_uv / 2`` (half a spacing
inside the border, like the zigzag's outer lanes) and closes with one full circle at
``r_max``, so the outermost band is swept at every angle. Poses are sampled at equal arc length
(``policy.step`` or ``env.speed``, in ``env.speed_unit``); near the centre, where the spiral
turns faster than ``policy.turn_step_deg`` a step, the tool turns in place first.
"""

from __future__ import annotations

import math

import numpy as np

from cpp_rl.errors import ConfigError
from cpp_rl.policies.base import PolicyContext
from cpp_rl.policies.zigzag import PlannedPolicy, local_scale_quantile


def spiral_length_uv(a: float, theta_max: float, r_max: float) -> float:
    """Analytic UV length of the spiral ``r = a theta`` on ``[0, theta_max]`` plus the closing
    circle of radius ``r_max``: ``a/2 (t sqrt(1 + t^2) + asinh t) + 2 pi r_max``."""
    t = theta_max
    return 0.5 * a * (t * math.sqrt(1 + t * t) + math.asinh(t)) + 2 * math.pi * r_max


class SpiralPolicy(PlannedPolicy):
    """Archimedean spiral from the centre of the UV disk (see the module docstring)."""

    name = "spiral"
    boundary = "disk"  # the UV domain it plans on

    def layout(self, ctx: PolicyContext) -> dict:
        """``a`` (UV per radian), ``theta_max``, ``r_max``, ``interval_uv``, ``scale_r``."""
        g, p = ctx.geometry, self.cfg.policy
        if g.uvmap.shape != "disk":
            raise ConfigError(f"the spiral plans on the UV disk but '{g.name}' is mapped to the "
                              f"{g.uvmap.shape}; use uv=disk")
        scale_r = local_scale_quantile(g, "radial", p.scale_quantile)
        s_uv = self.spacing_m() / scale_r
        a = s_uv / (2 * math.pi)
        r_max = max(0.0, 1.0 - s_uv / 2)
        return {"a": a, "theta_max": r_max / a, "r_max": r_max, "interval_uv": s_uv,
                "scale_r": scale_r}

    def plan(self, ctx: PolicyContext) -> np.ndarray:
        self.log_overlap(ctx)
        lay = self.layout(ctx)
        a, t_max, r_max = lay["a"], lay["theta_max"], lay["r_max"]
        if r_max <= 0:  # the sponge covers the disk from its centre: one press
            return np.zeros((1, 3))
        # Dense polyline (arc-length resampled by _assemble): ~0.5 mm of UV per vertex.
        n1 = max(16, int(math.ceil(0.5 * a * t_max * t_max / 5e-4)))
        t = np.sqrt(np.linspace(0.0, 1.0, n1)) * t_max  # denser in theta where r is large
        spiral = a * t[:, None] * np.column_stack([np.cos(t), np.sin(t)])
        n2 = max(16, int(math.ceil(2 * math.pi * r_max / 5e-4)))
        t2 = t_max + np.linspace(0.0, 2 * math.pi, n2)
        circle = r_max * np.column_stack([np.cos(t2), np.sin(t2)])
        if ctx.geometry.raster.hole.any():  # start and run outside the holes, routed around
            from cpp_rl.policies.holes import HoleMap

            margin = 0.5 * float(self.cfg.sponge.size[1]) * (1.0 - self.overlap)
            pieces = HoleMap.of(ctx.geometry, margin).avoid(np.vstack([spiral, circle[1:]]))
            if not pieces:
                raise ConfigError(f"the spiral on '{ctx.geometry.name}' lies inside its holes; "
                                  f"lower policy.overlap or the sponge size")
            return self._assemble(ctx, pieces)
        return self._assemble(ctx, [spiral, circle])
