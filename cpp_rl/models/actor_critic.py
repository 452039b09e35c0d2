"""The SAC agent: egocentric maps -> shared SGCNN trunk -> TanhNormal actor on omega, twin Q.

Weight sharing (paper Sec. IV-B: "weight sharing between the actor and critic networks"), as in
SAC-AE / DrQ and Stable-Baselines3's ``share_features_extractor``: one SGCNN trunk computes
``features`` from the maps; **the critic's loss trains the trunk, the actor reads detached
features**, so the policy gradient never moves the representation the Q functions are fitted on.

Why the trunk lives outside :class:`torchrl.objectives.SACLoss`: the loss turns its Q network
into functional parameters stacked once per twin (``num_qvalue_nets=2``) and vmaps over them. A
trunk inside the Q network would be duplicated (two trunks, no sharing) and run twice per
batch; inside the actor it would be trained by the policy gradient. So the trunk is a separate
:class:`~tensordict.nn.TensorDictModule` (``"maps" -> "features"``) that the training step runs
once on the observations (with gradients) and once on the next observations (its Polyak target
copy, no gradients), and the loss sees only ``features``:

* actor: ``features -> MLP -> (loc, scale) -> TanhNormal on [-max_turn, max_turn]``;
* Q: ``cat(features, action) -> MLP -> state_action_value``, twinned by SACLoss.

For acting (collector, evaluation, :class:`cpp_rl.policies.sac.SACPolicy`) :attr:`Agent.policy`
chains ``maps`` (built from the compact env state by
:func:`cpp_rl.transforms.maps.egocentric_maps`), the trunk and the actor.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import torch
from tensordict.nn import NormalParamExtractor, TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.data import Bounded
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal

from cpp_rl.models.sgcnn import SGCNN
from cpp_rl.transforms.maps import egocentric_maps

__all__ = ["Agent", "MapsBuilder", "QNet", "make_agent"]

MAP_KEYS = ["coverage", "valid", "uv", "heading"]


class MapsBuilder(nn.Module):
    """``(coverage (B, R, R) bool, valid (B, R, R) bool, uv (B, 2), heading (B, 1)) ->
    maps (B, 3 S, H, W) float``: :func:`egocentric_maps` as a module (no parameters)."""

    def __init__(self, n_scales: int, factor: float, size: int,
                 base_extent: float | None = None) -> None:
        super().__init__()
        self.n_scales, self.factor, self.size = n_scales, float(factor), size
        self.base_extent = base_extent

    def forward(self, coverage, valid, uv, heading) -> torch.Tensor:
        return egocentric_maps(coverage, valid, uv, heading, self.n_scales, self.factor,
                               self.size, self.base_extent)


class QNet(nn.Module):
    """``Q(features (B, F), action (B, 1)) -> (B, 1)``: an MLP on the concatenation;
    ``layer_norm``: a LayerNorm after every hidden layer (before its ReLU), as RLPD's critic
    (Ball et al. 2023), which keeps the Q values from running away when prior data or a high
    update ratio pushes them off the data."""

    def __init__(self, features: int, heads: list[int], action_dim: int = 1,
                 layer_norm: bool = False) -> None:
        super().__init__()
        norm = ({"norm_class": nn.LayerNorm,
                 "norm_kwargs": [{"normalized_shape": h} for h in heads]} if layer_norm else {})
        self.mlp = MLP(in_features=features + action_dim, out_features=1, num_cells=list(heads),
                       activation_class=nn.ReLU, **norm)

    def forward(self, features: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.mlp(torch.cat([features, action], dim=-1))


@dataclass
class Agent:
    """The modules of the agent (see the module docstring)."""

    maps: TensorDictModule  # coverage, valid, uv, heading -> maps
    trunk: TensorDictModule  # maps -> features (trained by the critic)
    target_trunk: TensorDictModule  # Polyak copy for the next observations
    actor: ProbabilisticActor  # features -> loc, scale, action
    qvalue: TensorDictModule  # features, action -> state_action_value
    policy: TensorDictSequential  # maps -> trunk -> actor, for acting
    max_turn: float

    def modules(self) -> dict[str, nn.Module]:
        return {"trunk": self.trunk, "target_trunk": self.target_trunk, "actor": self.actor,
                "qvalue": self.qvalue}

    @torch.no_grad()
    def update_target_trunk(self, tau: float) -> None:
        """``target <- (1 - tau) target + tau online`` (the same tau as SoftUpdate's Q
        targets)."""
        tgt = list(self.target_trunk.parameters())
        src = list(self.trunk.parameters())
        torch._foreach_lerp_(tgt, src, tau)


def make_agent(model, max_turn: float, device: torch.device | str = "cpu",
               critic_layer_norm: bool = False) -> Agent:
    """Build the agent of ``model`` (:class:`cpp_rl.config.ModelConfig`) for actions in
    ``[-max_turn, max_turn]`` (radians a step); ``critic_layer_norm``: see :class:`QNet`."""
    m = model.maps
    maps = TensorDictModule(MapsBuilder(m.n_scales, m.factor, m.size, m.base_extent), in_keys=MAP_KEYS,
                            out_keys=["maps"])
    net = SGCNN(m.n_scales, m.size, list(model.channels), model.features,
                channels_last=model.channels_last).to(device)
    trunk = TensorDictModule(net, in_keys=["maps"], out_keys=["features"])
    target_trunk = copy.deepcopy(trunk).requires_grad_(False)
    actor_net = nn.Sequential(
        MLP(in_features=model.features, out_features=2, num_cells=list(model.heads),
            activation_class=nn.ReLU),
        NormalParamExtractor(scale_mapping="biased_softplus_1.0", scale_lb=1e-4))
    spec = Bounded(-max_turn, max_turn, shape=(1,), dtype=torch.float32, device=device)
    actor = ProbabilisticActor(
        TensorDictModule(actor_net.to(device), in_keys=["features"], out_keys=["loc", "scale"]),
        in_keys=["loc", "scale"], spec=spec, distribution_class=TanhNormal,
        distribution_kwargs={"low": spec.space.low, "high": spec.space.high},
        return_log_prob=False)
    qvalue = TensorDictModule(QNet(model.features, list(model.heads),
                                   layer_norm=critic_layer_norm).to(device),
                              in_keys=["features", "action"], out_keys=["state_action_value"])
    policy = TensorDictSequential(maps, trunk, actor)
    if model.compile:
        # Optional: compiles the trunk's forward (convolutions + linear). Measured in
        # benchmarks/speed/train_speed.py; off by default because on 2 CPU cores it does not pay.
        net.forward = torch.compile(net.forward, dynamic=False)
    return Agent(maps, trunk, target_trunk, actor, qvalue, policy, float(max_turn))


def max_turn_of(cfg) -> float:
    """The turn bound (radians a step) of ``cfg.env``."""
    return math.radians(cfg.env.max_turn_deg)
