"""Fused CPU kernels (numba) for the hot loops of a batched coverage step
(:mod:`cpp_rl.kernels.press` holds them all)."""

from cpp_rl.kernels.press import *  # noqa: F401,F403
from cpp_rl.kernels.press import (NONFINITE_POSES, _frame_one, _hits_scratch,  # noqa: F401
                                  _mark_scratch, _update_one, prange, surface_profile)
