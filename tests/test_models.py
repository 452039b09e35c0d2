"""SGCNN, the shared-trunk SAC agent and the compact replay storage."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from cpp_rl.config import MapsConfig, ModelConfig
from cpp_rl.errors import ConfigError
from cpp_rl.models.actor_critic import make_agent
from cpp_rl.models.sgcnn import SGCNN
from cpp_rl.replay import CompactReplay, pack_bits, unpack_bits
from cpp_rl.transforms.maps import egocentric_maps


def test_sgcnn_shapes_and_layout():
    net = SGCNN(n_scales=4, size=32, channels=[32, 64, 64, 64], features=256)
    convs = [m for m in net.convs if isinstance(m, torch.nn.Conv2d)]
    assert [c.groups for c in convs] == [4, 4, 4, 4]
    assert convs[0].kernel_size == (2, 2) and convs[0].stride == (2, 2)
    assert all(c.kernel_size == (3, 3) for c in convs[1:])
    assert net.fc[1].in_features == 64 * 10 * 10  # 32 -> 16 -> 14 -> 12 -> 10
    out = net(torch.rand(5, 12, 32, 32))
    assert out.shape == (5, 256) and bool((out >= 0).all())
    assert net(torch.rand(2, 3, 12, 32, 32)).shape == (2, 3, 256)


def test_sgcnn_groups_keep_scales_apart():
    """Convolution group g sees scale g only: changing scale 1's maps leaves the channels of
    group 0 unchanged at the last convolution and changes those of group 1."""
    torch.manual_seed(0)
    net = SGCNN(n_scales=4, size=16, channels=[8, 8, 8, 8], features=16)
    x = torch.rand(3, 12, 16, 16)
    y = x.clone()
    y[:, 3:6] = torch.rand(3, 3, 16, 16)  # scale 1
    with torch.no_grad():
        a, b = net.convs(x), net.convs(y)
    assert torch.equal(a[:, 0:2], b[:, 0:2])  # group 0: channels 0, 1
    assert not torch.allclose(a[:, 2:4], b[:, 2:4])


def test_channels_last_same_result():
    torch.manual_seed(0)
    a = SGCNN(channels_last=True)
    b = SGCNN(channels_last=False)
    b.load_state_dict(a.state_dict())
    x = torch.rand(4, 12, 32, 32)
    with torch.no_grad():
        assert torch.allclose(a(x), b(x), atol=1e-5)


def test_sgcnn_bad_layout():
    with pytest.raises(ConfigError, match="multiples"):
        SGCNN(n_scales=4, channels=[30, 64])
    with pytest.raises(ConfigError, match="too small"):
        SGCNN(n_scales=4, size=8, channels=[8, 8, 8, 8])


def test_pack_bits_roundtrip_matches_numpy():
    g = torch.Generator().manual_seed(1)
    m = torch.rand(3, 2, 13, 13, generator=g) > 0.5  # 169 bits: a padded last byte
    packed = pack_bits(m)
    assert packed.shape == (3, 2, 22) and packed.dtype == torch.uint8
    ref = np.packbits(m.numpy().reshape(3, 2, -1), axis=-1, bitorder="little")
    assert np.array_equal(packed.numpy(), ref)
    assert torch.equal(unpack_bits(packed, 13), m)


def _fake_batch(n_env: int, t: int, r: int, valid: torch.Tensor, seed: int = 0) -> TensorDict:
    g = torch.Generator().manual_seed(seed)

    def state():
        return {"coverage": (torch.rand(n_env, t, r, r, generator=g) > 0.7) & valid,
                "uv": torch.rand(n_env, t, 2, generator=g) * 1.6 - 0.8,
                "heading": torch.rand(n_env, t, 1, generator=g) * 6 - 3}

    nxt = {**state(), "reward": torch.rand(n_env, t, 1, generator=g),
           "done": torch.zeros(n_env, t, 1, dtype=torch.bool),
           "terminated": torch.zeros(n_env, t, 1, dtype=torch.bool)}
    return TensorDict({**state(), "action": torch.rand(n_env, t, 1, generator=g),
                       "next": TensorDict(nxt, batch_size=[n_env, t])}, batch_size=[n_env, t])


@pytest.mark.parametrize("storage", ["packed", "maps"])
def test_replay_rebuilds_the_maps(storage):
    """Both storages give back the egocentric maps of the stored state (uint8 maps within
    half a quantisation step), with the valid mask of each env's object."""
    r, layout = 32, (2, 2.0, 8)
    valid = torch.ones(2, r, r, dtype=torch.bool)
    valid[1, :, : r // 2] = False  # object 1: only the right half
    batch = _fake_batch(2, 3, r, valid[:, None])
    obj = torch.tensor([0, 1])
    rb = CompactReplay(100, storage, valid, layout, batch_size=6)
    rb.extend(batch, obj)
    assert len(rb) == 6
    stored = rb.buffer.storage[torch.arange(6)]
    out = rb.expand(stored)
    flat = batch.reshape(-1)
    vflat = valid[obj].repeat_interleave(3, dim=0)
    ref = egocentric_maps(flat["coverage"], vflat, flat["uv"], flat["heading"], *layout)
    nref = egocentric_maps(flat["next", "coverage"], vflat, flat["next", "uv"],
                           flat["next", "heading"], *layout)
    tol = 0.5 / 255 + 1e-6 if storage == "maps" else 1e-6
    assert (out["maps"] - ref).abs().max() <= tol
    assert (out["next", "maps"] - nref).abs().max() <= tol
    assert torch.equal(out["next", "reward"], flat["next", "reward"])
    per = rb.nbytes_per_transition()
    if storage == "packed":  # 2 x (128 bytes + 3 floats) + obj + action + reward + 2 flags
        assert per == 2 * (r * r // 8 + 12) + 2 + 4 + 4 + 2
    else:
        assert per == 2 * 6 * 8 * 8 + 4 + 4 + 2


def _tiny_model() -> ModelConfig:
    return ModelConfig(maps=MapsConfig(n_scales=2, factor=2.0, size=16), channels=[4, 8, 8, 8],
                       features=16, heads=[16])


def test_agent_policy_bounds_and_determinism():
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    torch.manual_seed(0)
    agent = make_agent(_tiny_model(), 0.5)
    r = 32
    td = TensorDict(coverage=torch.zeros(7, r, r, dtype=torch.bool),
                    valid=torch.ones(7, r, r, dtype=torch.bool), uv=torch.rand(7, 2) - 0.5,
                    heading=torch.rand(7, 1), batch_size=[7])
    with set_exploration_type(ExplorationType.RANDOM):
        a = agent.policy(td.clone())["action"]
    assert a.shape == (7, 1) and bool((a.abs() <= 0.5).all())
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        d1 = agent.policy(td.clone())["action"]
        d2 = agent.policy(td.clone())["action"]
    assert torch.equal(d1, d2)
    assert agent.policy(td.clone())["features"].shape == (7, 16)
