"""Contact backends: which raster pixels a pressed sponge touches at a batch of UV poses.

Every backend answers the same question, behind :class:`ContactBackend`: pressed still at each
UV pose ``(u, v, heading)`` of a batch, which pixels of the object's UV raster does the
sponge touch? The products, by name (``contact=<name>``, ``conf/contact/<name>.yaml``):

- ``mujoco`` (:mod:`cpp_rl.contact.mujoco`): the simulation of record, one MuJoCo sponge per
  env slot; every reported figure is measured with it.
- ``footprint`` (:mod:`cpp_rl.contact.footprint`): a batched geometric model of the pressed
  sponge's footprint, calibrated against MuJoCo; the fastest, the training default.
- ``flex`` (:mod:`cpp_rl.contact.flex`): the simulation's flex sponge solved quasi-statically
  and read from outline tables (built once per object); within the calibration bounds.
- ``flex_solve``: the same flex model solved every step from each slot's last state; no table
  to build, slower.

:func:`make_backend` builds the backend ``cfg.contact.backend`` names: the one registry of
backends (:func:`register_backend`, :func:`known_backends`). Its entries are factories named
by module, imported only when used, so importing this package imports neither MuJoCo nor the
numba kernels.
"""

from __future__ import annotations

import importlib
import logging
from collections.abc import Callable, Sequence
from typing import NamedTuple, Protocol, runtime_checkable

import torch

from cpp_rl.errors import ConfigError

log = logging.getLogger(__name__)


@runtime_checkable
class ContactBackend(Protocol):
    """Touched pixels of a still-pressed sponge, batched over poses.

    Required: :attr:`resolution` and :meth:`touched`. Optional (the env looks them up with
    ``getattr``):

    - ``reset(env_ids (M,), object_index (M,), poses (M, 3)) -> (M, R, R) bool``: a stateful
      backend (``mujoco``, ``flex_solve``) presses the sponge of slots ``env_ids`` at their
      start poses; ``touched`` then moves every slot on from its last state. Slots not in
      ``env_ids`` keep their state. Without it the env calls ``touched`` at the start poses.
    - ``failures(n) -> (n,) bool``: the slots whose simulation failed (the MuJoCo stability
      guard); such a slot touches nothing more until it is reset.
    - ``touched_blocks(object_index, poses, skip=None) -> (env (P,), block (P,), hit (P, 64))``
      with ``has_blocks`` true: the touched pixels as the 8 x 8 blocks that hold one (block
      ``bi * R / 8 + bj``, pixels row-major), the ``skip`` (N, (R / 8)^2) blocks left out (the
      env's finished ones); R a multiple of 8.
    - ``press_into(object_index, poses, state: BlockState) -> (new_area (N,), new_count (N,))
      | None``: the press written straight into the coverage env's block state by one fused
      kernel, the same result bit for bit as ``touched_blocks`` and the env's own update;
      None where the backend cannot (e.g. without numba), and the env then takes the blocks.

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
            ``(u, v, heading)``; heading in radians, 0 = +u, pi/2 = +v. A pose that is not
            finite raises :class:`~cpp_rl.errors.CppRLError` before any state is written.

        Returns
        -------
        (N, R, R) bool
            Touched pixels (row = v, column = u), valid pixels only.
        """
        ...


class BlockState(NamedTuple):
    """The coverage env's state on 8 x 8 pixel blocks, as ``press_into`` writes it in place
    and :func:`cpp_rl.kernels.update_blocks` takes it (:meth:`cpp_rl.envs.coverage.CoverageEnv.
    block_state`). N envs, K objects, NB = (R / 8)^2 blocks a raster."""

    coverage: torch.Tensor  # (N, R, R) bool: each env's covered pixels
    valid: torch.Tensor  # (K, R, R) bool: each object's valid pixels
    done: torch.Tensor  # (N NB,) int64: covered or invalid pixels per env and block
    tv_blk: torch.Tensor  # (N NB, 2) int64: the TV terms' counts per env and block
    tv_e: torch.Tensor  # (N,) int64: the TV's unit terms per env
    tv_b: torch.Tensor  # (N,) int64: the TV's sqrt(2) terms per env
    area_b: torch.Tensor  # (K NB, 64) float32: each object's pixel areas by block


# name -> "module:function", or the factory itself: (cfg, geometries, object_index, device)
_BACKENDS: dict[str, str | Callable] = {
    "mujoco": "cpp_rl.contact.mujoco:make_mujoco",
    "footprint": "cpp_rl.contact.footprint:make_footprint",
    "flex": "cpp_rl.contact.flex.tables:make_flex",
    "flex_solve": "cpp_rl.contact.flex.backend:make_flex_solve",
}
_WARNED: set[str] = set()  # deprecated names already warned about


def register_backend(name: str, factory: str | Callable | None = None):
    """Register the backend ``name``: ``factory(cfg, geometries, object_index, device)``
    returns a :class:`ContactBackend`; given as ``"module:function"`` it is imported on first
    use. Without ``factory``, a decorator: ``@register_backend("mine") def make(...)``."""
    if factory is None:
        def decorate(fn: Callable) -> Callable:
            _BACKENDS[name] = fn
            return fn
        return decorate
    _BACKENDS[name] = factory
    return factory


def known_backends() -> list[str]:
    """The registered backend names (``contact.backend``), sorted."""
    return sorted(_BACKENDS)


def make_backend(cfg, geometries: Sequence, object_index: Sequence[int] | None = None,
                 device: str = "cpu") -> ContactBackend:
    """The contact backend ``cfg.contact.backend`` for ``geometries`` (objects with
    ``raster`` and ``uvmap``), one env slot per entry of ``object_index`` (default: one slot
    on the first object). An unknown name raises :class:`~cpp_rl.errors.ConfigError` listing
    the known ones; a deprecated config name (``cfg.contact.deprecated_name``) logs one
    warning naming its replacement."""
    name = cfg.contact.backend
    factory = _BACKENDS.get(name)
    if factory is None:
        raise ConfigError(f"unknown contact.backend '{name}'; use one of "
                          f"{', '.join(known_backends())}")
    old = getattr(cfg.contact, "deprecated_name", None)
    if old and old not in _WARNED:
        _WARNED.add(old)
        log.warning("contact=%s is deprecated; use contact=%s", old, name)
    if isinstance(factory, str):
        module, _, attr = factory.partition(":")
        factory = getattr(importlib.import_module(module), attr)
    index = [0] if object_index is None else list(object_index)
    return factory(cfg, list(geometries), index, device)


__all__ = ["BlockState", "ContactBackend", "known_backends", "make_backend", "register_backend"]
