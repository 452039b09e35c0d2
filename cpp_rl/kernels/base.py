"""Numba for the kernels: whether they run, their threading layer and threads, the compile
options they share, and the scratch arrays that more than one kernel fills.

The loops over environments run on all cores through numba's TBB threading layer (the
``tbb`` wheel from PyPI), the only one that survives TorchRL's ``ParallelEnv`` forking a process
that already used it: the GNU OpenMP layer of pip's numba aborts it, and the workqueue layer is
not thread-safe. Without TBB the kernels run serially (:data:`PARALLEL` is False). Set the
threads with :func:`set_threads`, ``CPP_RL_NUMBA_THREADS`` (1: serial kernels) or
``NUMBA_NUM_THREADS``; more cores can also go to more ``ParallelEnv`` processes. (torch's own
OpenMP pool, unlike TBB, hangs a forked child once it has run on several threads: TorchRL's
workers, and this project's defaults, keep torch on one thread.) The kernels, like the env, are
not meant to be called from several Python threads at once (they share scratch arrays).

``CPP_RL_NUMBA=0`` switches the kernels off (:data:`ENABLED`; the callers then run their torch
code). Every kernel is compiled with :func:`jit`, cached on disk (numba's ``cache=True``: in
the ``__pycache__`` folder beside the kernel's module, or under ``NUMBA_CACHE_DIR`` when set),
so only the first run compiles.
"""

from __future__ import annotations

import ctypes
import os
import sys
import warnings

import numpy as np
import torch

try:  # numba is a dependency; the torch paths remain usable without it (e.g. on a GPU)
    import numba
    from numba import njit
except ImportError:  # pragma: no cover - exercised only without numba
    numba = njit = None

__all__ = ["ENABLED", "PARALLEL", "available", "hits_scratch", "jit", "mark_scratch", "prange",
           "set_threads", "threads"]

ENABLED = numba is not None and os.environ.get("CPP_RL_NUMBA", "1") != "0"
_THREADS_ENV = os.environ.get("CPP_RL_NUMBA_THREADS", "").strip()
if _THREADS_ENV and not (_THREADS_ENV.isdigit() and int(_THREADS_ENV) >= 1):
    raise ValueError(f"CPP_RL_NUMBA_THREADS={_THREADS_ENV!r}: give a thread count >= 1 (1: serial "
                     f"kernels), or leave it unset for all cores")


def _load_tbb() -> bool:
    """Select numba's TBB threading layer; False (serial kernels) when TBB cannot be loaded.

    pip's ``tbb`` wheel puts ``libtbb.so.12`` in ``<prefix>/lib``, which the dynamic loader does
    not search from a virtual environment (a known limitation of numba's TBB lookup): load it by
    path first."""
    if not ENABLED or _THREADS_ENV == "1":
        return False
    lib = os.path.join(sys.prefix, "lib", "libtbb.so.12")
    if os.path.exists(lib):
        try:
            ctypes.CDLL(lib, mode=ctypes.RTLD_GLOBAL)
        except OSError:
            return False
    try:
        from numba.np.ufunc import tbbpool  # noqa: F401  (the layer's extension module)
    except ImportError:
        return False
    if os.environ.get("NUMBA_THREADING_LAYER") not in (None, "", "tbb", "safe", "forksafe"):
        return False  # the user chose another layer: keep to serial kernels, which need none
    numba.config.THREADING_LAYER = "tbb"
    try:  # start the pool now: numba rejects a TBB older than 2021.6 only at this point
        from numba.np.ufunc.parallel import _launch_threads
        _launch_threads()
    except (ImportError, ValueError) as err:
        warnings.warn(f"cpp_rl.kernels: numba's TBB threading layer did not start ({err}); "
                      f"the kernels run serially")
        return False
    return True


PARALLEL = _load_tbb()
prange = numba.prange if numba is not None else range  # the kernels' parallel loops


def set_threads(n: int) -> None:
    """Threads of the parallel kernels in this process: ``n``, or 0 for the default
    (``CPP_RL_NUMBA_THREADS`` when set, else all cores; numba's ``NUMBA_NUM_THREADS``, by
    default the number of cores, is the most); no effect on serial kernels."""
    if n < 0:
        raise ValueError(f"kernel threads must be >= 0 (0: the default, all cores), got {n}")
    if PARALLEL:
        top = numba.config.NUMBA_NUM_THREADS
        n = n or (int(_THREADS_ENV) if _THREADS_ENV else top)
        numba.set_num_threads(min(int(n), top))


set_threads(0)  # CPP_RL_NUMBA_THREADS, else all cores


def threads() -> int:
    """Threads the parallel kernels use in this process (1 when they are serial)."""
    return numba.get_num_threads() if PARALLEL else 1


def available(*tensors: torch.Tensor) -> bool:
    """Whether the kernels can run on these tensors (numba present and enabled, CPU)."""
    return ENABLED and all(t.device.type == "cpu" for t in tensors)


def jit(**options):
    """Decorator: numba's ``njit`` with the options every kernel has (cached on disk, numpy's
    error model: a division by zero gives inf or NaN, no exception), plus ``options``
    (``inline="always"``, ``parallel=PARALLEL``, ``fastmath=...``); the function itself
    without numba. A kernel that calls another must reach it as a module-level global of its
    own module (numba resolves it when it compiles), e.g. ``from cpp_rl.kernels.press import
    frame_one``."""
    def wrap(fn):
        return fn if njit is None else njit(cache=True, error_model="numpy", **options)(fn)
    return wrap


_HITS: dict[tuple, np.ndarray] = {}
_MARK: dict[tuple, np.ndarray] = {}


def hits_scratch(n: int, nb: int) -> np.ndarray:
    """Per env and candidate block, its 64 pixels' hit flags: (n, nb, 64) bool, kept between
    calls (the kernels write the rows they read)."""
    if (n, nb) not in _HITS:
        if len(_HITS) > 8:
            _HITS.clear()
        _HITS[(n, nb)] = np.empty((n, nb, 64), np.bool_)
    return _HITS[(n, nb)]


def mark_scratch(n: int, nb2: int) -> np.ndarray:
    """The block update's per-env block marks (n, nb2) bool, kept between calls; all False
    between calls (the update clears the marks it sets)."""
    if (n, nb2) not in _MARK:
        if len(_MARK) > 8:
            _MARK.clear()
        _MARK[(n, nb2)] = np.zeros((n, nb2), np.bool_)
    return _MARK[(n, nb2)]
