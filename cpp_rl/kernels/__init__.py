"""Fused CPU kernels (numba) for the hot loops of a batched coverage step.

A step of N = 64 environments touches a few thousand raster pixels per env and samples ~4,000
map pixels per env; torch expresses either as hundreds of small batched ops whose fixed cost
(dispatch, intermediates, gathers) dominates a step on 2 cores. One compiled loop over the
environments does the same arithmetic without intermediates (the throughput benchmark times
both in one run); no library offers these loops. By what they compute:

- :mod:`cpp_rl.kernels.maps`: the egocentric maps (:func:`egocentric_maps`);
- :mod:`cpp_rl.kernels.press`: the footprint contact model's press (:func:`tool_frames`,
  :func:`press_rise`, :func:`operators`, :func:`press_operators`, :func:`touched_blocks`), the
  env's block update (:func:`update_blocks`), and both in one pass (:func:`press_blocks`);
- :mod:`cpp_rl.kernels.step`: the step's kinematics and reward terms (:func:`turn`,
  :func:`move`, :func:`inside`, :func:`step_terms`);
- :mod:`cpp_rl.kernels.base`: numba's setup, the threads, the compile options
  (:func:`~cpp_rl.kernels.base.jit`) and the scratch arrays that several kernels share.

The torch implementations are the reference (and the path for other devices): each kernel
gives their results, bit for bit where the tests check it. Callers check :func:`available`
and run the torch code otherwise. ``CPP_RL_NUMBA=0`` switches the kernels off
(:data:`ENABLED`). The loops over environments run in parallel through numba's TBB threading
layer (:data:`PARALLEL`; serial without it): :func:`set_threads`, ``CPP_RL_NUMBA_THREADS``
(1: serial kernels) or ``NUMBA_NUM_THREADS`` set the threads. Compiled code is cached on disk
(numba's ``cache=True``), so only the first run compiles.
"""

from cpp_rl.kernels.base import ENABLED, PARALLEL, available, prange, set_threads, threads
from cpp_rl.kernels.maps import NONFINITE_POSES, egocentric_maps, maps_supported
from cpp_rl.kernels.press import (operators, press_blocks, press_operators, press_rise,
                                  tool_frames, touched_blocks, update_blocks)
from cpp_rl.kernels.step import inside, move, step_terms, turn

__all__ = ["ENABLED", "NONFINITE_POSES", "PARALLEL", "available", "egocentric_maps", "inside",
           "maps_supported", "move", "operators", "prange", "press_blocks", "press_operators",
           "press_rise", "set_threads", "step_terms", "threads", "tool_frames", "touched_blocks",
           "turn", "update_blocks"]
