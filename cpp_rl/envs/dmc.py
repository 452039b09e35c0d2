"""The composer wiping task as a TorchRL environment.

torchrl's ``DMControlWrapper`` accepts only ``dm_control.rl.control.Environment`` (suite tasks)
and seeds through ``task._random``; a composer environment draws all its randomness from its own
``random_state``. :class:`ComposerWrapper` fixes both and keeps everything else (spec
conversion, reset/step, done/terminated/truncated from the dm_env discount).
"""

from __future__ import annotations

import numpy as np
from torchrl.envs.libs.dm_control import DMControlWrapper

from cpp_rl.config import Config


class ComposerWrapper(DMControlWrapper):
    """TorchRL wrapper of a ``dm_control.composer.Environment``.

    Args:
        env: the composer environment.

    >>> env = ComposerWrapper(make_environment(cfg))   # doctest: +SKIP
    >>> td = env.rollout(3)                            # doctest: +SKIP
    """

    def _check_kwargs(self, kwargs: dict) -> None:
        from dm_control import composer

        if "env" not in kwargs:
            raise TypeError("Could not find environment key 'env' in kwargs.")
        if not isinstance(kwargs["env"], composer.Environment):
            raise TypeError(f"env must be a dm_control.composer.Environment, got "
                            f"{type(kwargs['env']).__name__}")

    def _set_seed(self, _seed: int | None) -> None:
        if _seed is None:
            return None
        self._env._random_state = np.random.RandomState(_seed)
        self.reset()


def make_mujoco_env(cfg: Config, geometry=None, start=(0.0, 0.0, 0.0),
                    time_limit: float = float("inf"), **kwargs) -> ComposerWrapper:
    """The simulation of record as a TorchRL env. Actions: the next UV pose (u, v, heading)."""
    from cpp_rl.sim.build import make_environment

    return ComposerWrapper(make_environment(cfg, geometry, start, time_limit), **kwargs)
