"""Egocentric maps: TV, frontier, map geometry, and the torchrl transform contract."""

from __future__ import annotations

import math

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Binary, Bounded, Composite, LazyTensorStorage, ReplayBuffer, Unbounded
from torchrl.envs import Compose, EnvBase, ParallelEnv, SerialEnv, TransformedEnv
from torchrl.envs.transforms import RenameTransform
from torchrl.envs.utils import check_env_specs

from cpp_rl import kernels
from cpp_rl.transforms import EgocentricMaps, egocentric_maps, frontier, total_variation
from cpp_rl.transforms import maps as maps_module
from cpp_rl.transforms.maps import tv_counts, tv_from_counts


def pixel_centre(i: int, r: int) -> float:
    return -1.0 + (i + 0.5) * 2.0 / r


# ---------------------------------------------------------------- total variation


def test_tv_single_pixel():
    x = torch.zeros(5, 5)
    x[2, 2] = 1.0
    # Forward differences at (i, j), i, j < 4: (2, 2) sees -1 down and -1 right -> sqrt(2);
    # (1, 2) sees +1 down only -> 1; (2, 1) sees +1 right only -> 1. Total 2 + sqrt(2).
    assert total_variation(x).item() == pytest.approx(2.0 + math.sqrt(2.0))


def test_tv_vertical_edge_and_zeros():
    x = torch.zeros(5, 5)
    x[:, :2] = 1.0  # the edge between columns 1 and 2 crosses rows 0..3 in the sum: R - 1
    assert total_variation(x).item() == pytest.approx(4.0)
    assert total_variation(torch.zeros(5, 5)).item() == 0.0
    batch = torch.stack([x, x.T, torch.zeros(5, 5)]).bool().view(3, 1, 5, 5)
    assert torch.allclose(total_variation(batch), torch.tensor([[4.0], [4.0], [0.0]]))


# ---------------------------------------------------------------- frontier


def test_frontier_hand_made():
    cov = torch.zeros(5, 5, dtype=torch.bool)
    cov[0, 0] = cov[2, 3] = True
    valid = torch.ones(5, 5, dtype=torch.bool)
    valid[:, 4] = False
    valid[1, 1] = False
    expected = torch.tensor([[0, 1, 0, 0, 0],
                             [1, 0, 1, 1, 0],
                             [0, 0, 1, 0, 0],
                             [0, 0, 1, 1, 0],
                             [0, 0, 0, 0, 0]], dtype=torch.bool)
    assert torch.equal(frontier(cov, valid), expected)


def test_frontier_invariants():
    g = torch.Generator().manual_seed(0)
    cov = torch.rand(4, 3, 16, 16, generator=g) < 0.2
    valid = torch.rand(4, 3, 16, 16, generator=g) < 0.8
    f = frontier(cov, valid)
    assert f.shape == cov.shape and f.dtype == torch.bool
    assert not (f & ~valid).any() and not (f & cov).any()
    assert f.any()


# ---------------------------------------------------------------- egocentric maps


@pytest.fixture(params=["plain", "fast", "kernel"])
def path(request, monkeypatch):
    """Run a test on the plain, the torch fast and the numba kernel implementation of the
    maps."""
    if request.param == "kernel" and not kernels.ENABLED:
        pytest.skip("numba kernels disabled")
    monkeypatch.setattr(maps_module, "FAST_MIN_PIXELS", 0 if request.param == "fast" else 1 << 60)
    monkeypatch.setattr(maps_module, "_KERNEL", request.param == "kernel")
    return request.param


def one_state(r: int, uv: tuple[float, float], heading: float, cov: torch.Tensor | None = None,
              valid: torch.Tensor | None = None):
    cov = torch.zeros(r, r, dtype=torch.bool) if cov is None else cov
    valid = torch.ones(r, r, dtype=torch.bool) if valid is None else valid
    return cov, valid, torch.tensor(uv), torch.tensor([heading])


def test_block_ahead_at_heading_zero(path):
    r, size = 32, 16
    cov = torch.zeros(r, r, dtype=torch.bool)
    cov[14:19, 20:24] = True  # rows (v) around the agent, columns (u) 4..7 pixels on its +u side
    agent = (pixel_centre(16, r), pixel_centre(16, r))
    m = egocentric_maps(*one_state(r, agent, 0.0, cov), n_scales=1, size=size)[0]
    assert m.shape == (size, size)
    assert m[: size // 2].max() == 0  # behind: nothing
    assert m[size // 2:].sum().item() == pytest.approx(20.0)  # the 4x5 block, mass kept
    rows, cols = torch.meshgrid(torch.arange(size * 1.0), torch.arange(size * 1.0),
                                indexing="ij")
    centre = (size - 1) / 2
    # forward: 4..7 pixels ahead (mean 5.5); sideways centred
    assert ((rows - centre) * m).sum() / m.sum() == pytest.approx(5.5, abs=1e-4)
    assert ((cols - centre) * m).sum() / m.sum() == pytest.approx(0.0, abs=1e-4)


def test_heading_up_is_axis_aligned_crop(path):
    """At heading pi/2 the frame is the raster's: row = v, column = u."""
    r, size = 32, 16
    g = torch.Generator().manual_seed(1)
    cov = torch.rand(r, r, generator=g) < 0.5
    m = egocentric_maps(*one_state(r, (0.0, 0.0), math.pi / 2, cov), n_scales=1, size=size)
    assert torch.allclose(m[0], cov[8:24, 8:24].float(), atol=1e-5)


@pytest.mark.parametrize("h0", [0.0, 0.7])
def test_turning_90_degrees_turns_the_maps(h0, path):
    r = 64
    g = torch.Generator().manual_seed(2)
    cov = torch.rand(r, r, generator=g) < 0.3
    valid = torch.rand(r, r, generator=g) < 0.9
    agent = (pixel_centre(40, r), pixel_centre(21, r))
    a = egocentric_maps(*one_state(r, agent, h0, cov, valid), n_scales=3, size=16)
    b = egocentric_maps(*one_state(r, agent, h0 + math.pi / 2, cov, valid), n_scales=3, size=16)
    # float32 headings cannot be exactly 90 degrees apart: equal up to rounding, every scale
    assert torch.allclose(torch.rot90(a, 1, dims=(-2, -1)), b, atol=1e-5)
    if h0 == 0.0:  # 0 vs pi/2, agent at a pixel centre: the cos(pi/2) ~ -4e-8 residue is below
        # the sample coordinates' float32 resolution, so the smallest scale turns bitwise
        assert torch.equal(torch.rot90(a[:3], 1, dims=(-2, -1)), b[:3])
    assert not torch.allclose(a, b, atol=1e-2)


def test_border_near_the_edge(path):
    r, size = 128, 32
    # scale 1: window 2 UV units, output pixel 1/16 (the pooled level's pixel)
    m = egocentric_maps(*one_state(r, (0.9, 0.0), 0.0))[3 + 1]
    forward = (torch.arange(size) + 0.5 - size / 2) / 16  # offset of each row ahead
    ahead_u = 0.9 + forward
    assert (m[ahead_u > 1.0 + 1 / 32] == 0).all()
    inside = (ahead_u < 1.0 - 1 / 32)
    assert (m[inside] == 1).all() and inside.sum() >= size // 2
    assert egocentric_maps(*one_state(r, (0.9, 0.0), 0.0))[[0, 2]].max() == 0


def test_coarsest_scale_holds_the_whole_domain(path):
    r, size = 128, 32
    c = torch.tensor([pixel_centre(i, r) for i in range(r)])
    disk = c.view(-1, 1) ** 2 + c.view(1, -1) ** 2 <= 1.0
    cov = disk & (c.view(1, -1) > 0.0)  # the +u half of the disk covered
    area = disk.sum().item() * (2.0 / r) ** 2
    for heading, rel in ((0.0, 1e-5), (0.3, 1e-2)):  # turned: bilinear keeps area to ~0.5%
        m = egocentric_maps(*one_state(r, (0.0, 0.0), heading, cov, disk))  # 4 scales, factor 4
        for s in (1, 2, 3):  # windows 2, 8, 32 UV units: the whole domain in view, area kept
            px = 0.5 * 4**s / size
            assert m[3 * s + 1].sum().item() * px**2 == pytest.approx(area, rel=rel)
            assert m[3 * s].sum().item() * px**2 == pytest.approx(area / 2, rel=rel)
        border = m[3 * 3 + 1]  # output pixel 1 UV unit: the domain is the central 2x2 (+ blur)
        assert border[:14].max() == border[18:].max() == 0
        assert border[:, :14].max() == border[:, 18:].max() == 0


def test_shapes_batch_dims_and_defaults():
    g = torch.Generator().manual_seed(3)
    cov = torch.rand(2, 3, 32, 32, generator=g) < 0.5
    valid = torch.ones(32, 32, dtype=torch.bool)  # broadcast against the batch
    uv, h = torch.rand(2, 3, 2, generator=g) * 2 - 1, torch.rand(2, 3, 1, generator=g)
    m = egocentric_maps(cov, valid, uv, h, n_scales=2, factor=2.0, size=8)
    assert m.shape == (2, 3, 6, 8, 8) and m.dtype == torch.float32
    assert m.min() >= 0 and m.max() <= 1
    flat = egocentric_maps(cov.flatten(0, 1), valid, uv.flatten(0, 1), h.flatten(0, 1),
                           n_scales=2, factor=2.0, size=8)
    assert torch.equal(flat.view_as(m), m)
    with pytest.raises(ValueError):
        egocentric_maps(cov, valid, uv[0], h)


# ---------------------------------------------------------------- transform contract


class WipeEnv(EnvBase):
    """A tiny wiping env: a disk domain on an R x R raster, fixed speed, action = turn rate."""

    def __init__(self, resolution: int = 32, speed: float = 0.1, radius: float = 0.12,
                 max_turn: float = math.pi / 4):
        super().__init__(batch_size=torch.Size([]))
        c = -1.0 + (torch.arange(resolution) + 0.5) * 2.0 / resolution
        v, u = torch.meshgrid(c, c, indexing="ij")
        self._centres = torch.stack([u, v], -1)
        self._valid = u**2 + v**2 <= 1.0
        self.speed, self.radius, self.max_turn = speed, radius, max_turn
        self._rng = torch.Generator()
        r = (resolution, resolution)
        self.observation_spec = Composite(
            coverage=Binary(shape=r, dtype=torch.bool), valid=Binary(shape=r, dtype=torch.bool),
            uv=Bounded(-1.0, 1.0, (2,), dtype=torch.float32),
            heading=Bounded(-math.pi, math.pi, (1,), dtype=torch.float32))
        self.action_spec = Bounded(-1.0, 1.0, (1,), dtype=torch.float32)
        self.reward_spec = Unbounded((1,), dtype=torch.float32)

    def _wipe(self) -> torch.Tensor:
        touched = ((self._centres - self._uv).norm(dim=-1) <= self.radius) & self._valid
        new = (touched & ~self._coverage).sum()
        self._coverage = self._coverage | touched
        return new.float().view(1) / self._valid.sum()

    def _obs(self, **extra) -> TensorDict:
        return TensorDict(coverage=self._coverage.clone(), valid=self._valid.clone(),
                          uv=self._uv.clone(), heading=self._heading.clone(), **extra)

    def _reset(self, tensordict: TensorDict | None = None, **kwargs) -> TensorDict:
        self._uv = (torch.rand(2, generator=self._rng) - 0.5)
        self._heading = (torch.rand(1, generator=self._rng) * 2 - 1) * math.pi
        self._coverage = torch.zeros_like(self._valid)
        self._wipe()
        return self._obs()

    def _step(self, tensordict: TensorDict) -> TensorDict:
        turn = tensordict["action"].clamp(-1, 1) * self.max_turn
        h = self._heading + turn
        self._heading = h = torch.atan2(torch.sin(h), torch.cos(h))
        nxt = self._uv + self.speed * torch.cat([torch.cos(h), torch.sin(h)])
        if nxt.norm() < 0.95:
            self._uv = nxt
        reward = self._wipe()
        done = torch.zeros(1, dtype=torch.bool)
        return self._obs(reward=reward, done=done, terminated=done.clone())

    def _set_seed(self, seed: int | None) -> None:
        self._rng.manual_seed(seed if seed is not None else 0)


def make_env() -> WipeEnv:
    return WipeEnv()


def small_maps(**kwargs) -> EgocentricMaps:
    return EgocentricMaps(n_scales=3, factor=2.0, size=16, **kwargs)


def test_transformed_env():
    env = TransformedEnv(make_env(), small_maps())
    check_env_specs(env, seed=0)
    assert env.observation_spec["maps"].shape == (9, 16, 16)
    td = env.rollout(5)
    assert td["maps"].shape == td["next", "maps"].shape == (5, 9, 16, 16)
    assert "coverage" in td
    env.close()


def test_transformed_env_del_keys():
    env = TransformedEnv(make_env(), small_maps(del_keys=True))
    check_env_specs(env, seed=0)
    assert "coverage" not in env.observation_spec and "maps" in env.reset()


def test_serial_env():
    env = TransformedEnv(SerialEnv(2, make_env), small_maps())
    check_env_specs(env, seed=0)
    assert env.rollout(3)["next", "maps"].shape == (2, 3, 9, 16, 16)
    env.close()


def test_parallel_env():
    env = TransformedEnv(ParallelEnv(2, make_env, mp_start_method="fork"), small_maps())
    try:
        check_env_specs(env, seed=0)
        assert env.rollout(3)["next", "maps"].shape == (2, 3, 9, 16, 16)
    finally:
        env.close()


def test_without_env_and_in_compose():
    env = make_env()
    env.set_seed(0)
    td = env.rollout(4)  # (4,) raw transitions
    out = small_maps()(td.clone())
    assert out["maps"].shape == (4, 9, 16, 16)
    expected = egocentric_maps(td["coverage"], td["valid"], td["uv"], td["heading"],
                               n_scales=3, factor=2.0, size=16)
    assert torch.equal(out["maps"], expected)
    t = Compose(small_maps(),
                small_maps(in_keys=[("next", k) for k in ("coverage", "valid", "uv", "heading")],
                           out_key=("next", "maps")),
                RenameTransform(["maps"], ["obs"]))
    out = t(td.clone())
    assert out["obs"].shape == out["next", "maps"].shape == (4, 9, 16, 16)
    with pytest.raises(KeyError):
        small_maps()(td.exclude("uv"))


def test_replay_buffer():
    env = make_env()
    env.set_seed(0)
    rb = ReplayBuffer(storage=LazyTensorStorage(100), transform=small_maps(), batch_size=8)
    rb.extend(env.rollout(20))
    assert "maps" not in rb.storage[:]  # stored raw
    sample = rb.sample()
    assert sample["maps"].shape == (8, 9, 16, 16)
    assert torch.equal(sample["maps"], egocentric_maps(
        sample["coverage"], sample["valid"], sample["uv"], sample["heading"],
        n_scales=3, factor=2.0, size=16))


# ---------------------------------------------------------------- the fast path


def test_tv_counts_and_from_counts():
    g = torch.Generator().manual_seed(4)
    x = torch.rand(3, 20, 20, generator=g) < 0.4
    either, both = tv_counts(x)
    assert either.dtype == both.dtype == torch.int64
    assert torch.equal(tv_from_counts(either, both), total_variation(x))
    torch.testing.assert_close(total_variation(x), total_variation(x.float()))


@pytest.mark.parametrize("impl", ["fast", "kernel"])
@pytest.mark.parametrize(("r", "kwargs"), [(128, {}), (64, {"n_scales": 3, "size": 16}),
                                           (256, {"size": 32}), (64, {"n_scales": 2})])
def test_fast_maps_equal_the_reference(r, kwargs, impl, monkeypatch):
    """The fast path (crop, packed bits, sub-windows) gives the plain implementation's maps:
    bit for bit on the pooled scales, to float32 rounding on the raster-resolution one; the
    numba kernel to float32 rounding on every scale."""
    from cpp_rl.transforms.maps import _level_k, _maps_reference

    if impl == "kernel" and not kernels.ENABLED:
        pytest.skip("numba kernels disabled")
    monkeypatch.setattr(maps_module, "FAST_MIN_PIXELS", 0)
    monkeypatch.setattr(maps_module, "_KERNEL", impl == "kernel")
    g = torch.Generator().manual_seed(r)
    n = 12
    cov = torch.rand(n, r, r, generator=g) < 0.1
    cov |= torch.nn.functional.max_pool2d(
        (torch.rand(n, 1, r, r, generator=g) < 0.01).float(), 9, 1, 4)[:, 0].bool()
    valid = torch.rand(n, r, r, generator=g) < 0.97
    valid[:, :, : r // 5] = False  # a border
    uv = torch.rand(n, 2, generator=g) * 2.6 - 1.3  # some outside the domain
    uv[0] = torch.tensor([pixel_centre(r // 2, r), pixel_centre(3, r)])
    heading = (torch.rand(n, 1, generator=g) * 2 - 1) * math.pi
    s, size, factor = kwargs.get("n_scales", 4), kwargs.get("size", 32), 4.0
    got = egocentric_maps(cov, valid, uv, heading, **kwargs)
    want = _maps_reference(cov, valid, uv, heading, torch.empty_like(got), s, factor, size,
                           size * 2.0 / r).clamp_(0.0, 1.0)
    for scale in range(s):
        a, b = got[:, 3 * scale:3 * scale + 3], want[:, 3 * scale:3 * scale + 3]
        if impl == "kernel" or _level_k(size * 2.0 / r, factor, size, r, scale) == 1:
            torch.testing.assert_close(a, b, rtol=0, atol=1e-5)
        else:
            assert torch.equal(a, b), scale
    assert got[:, 2::3].amax() > 0  # frontier present


def test_non_finite_or_far_agents(path):
    """NaN / inf positions or headings are a clear error on every implementation; an agent far
    outside the domain sees empty maps (no overflow in the kernel's sample spans)."""
    r = 64
    cov = torch.ones(2, r, r, dtype=torch.bool)
    valid = torch.ones(2, r, r, dtype=torch.bool)
    h = torch.zeros(2, 1)
    for bad in (float("nan"), float("inf")):
        with pytest.raises(ValueError, match="NaN or inf"):
            egocentric_maps(cov, valid, torch.tensor([[0.0, 0.0], [bad, 0.0]]), h)
        with pytest.raises(ValueError, match="NaN or inf"):
            egocentric_maps(cov, valid, torch.zeros(2, 2), torch.tensor([[0.0], [bad]]))
    far = egocentric_maps(cov, valid, torch.tensor([[1e30, -1e30], [0.0, 0.0]]), h)
    assert float(far[0].abs().max()) == 0.0 and float(far[1].max()) > 0.0


@pytest.mark.skipif(not kernels.ENABLED, reason="numba kernels disabled")
def test_kernel_keeps_the_valid_layer_only_while_it_is_the_same():
    """The maps kernel keeps the valid layer's work between calls with the same valid tensor:
    the maps equal those of a fresh one; an in-place write into the mask, or another mask, is
    seen (the maps follow the new mask)."""
    g = torch.Generator().manual_seed(11)
    n, r = 6, 128
    cov = torch.rand(n, r, r, generator=g) < 0.3
    valid = torch.rand(n, r, r, generator=g) < 0.8
    uv, heading = torch.rand(n, 2, generator=g) * 1.6 - 0.8, torch.rand(n, 1, generator=g) * 6

    def maps(v):
        return egocentric_maps(cov, v, uv, heading, n_scales=4, factor=4.0, size=32)

    first = maps(valid)
    assert torch.equal(maps(valid), first)  # kept: the same maps
    valid[:, 40:90, 30:100] = False  # in place, after a call that kept its layer
    moved = maps(valid)
    assert not torch.equal(moved, first)
    assert torch.equal(moved, maps(valid.clone()))  # another tensor: built again
    other = ~valid
    assert torch.equal(maps(other), maps(other.clone()))
    assert torch.equal(maps(valid), moved)
    # a call that fails on a NaN pose writes nothing and keeps nothing
    assert torch.equal(maps(valid), moved)
    with pytest.raises(ValueError, match="NaN or inf"):
        egocentric_maps(cov, other, uv.index_fill(0, torch.tensor([2]), float("nan")), heading,
                        n_scales=4, factor=4.0, size=32)
    assert torch.equal(maps(other), maps(other.clone()))  # (other's layer was not kept)
    assert torch.equal(maps(valid), moved)


def test_partial_reset_maps_only_the_reset_rows():
    """On a partial reset the transform maps the reset rows only (zeros elsewhere, which
    TorchRL's reset replaces by the input's rows): through the env, the reset rows hold the
    maps of their new observation and the others keep the input's."""
    from cpp_rl.config import EnvConfig
    from cpp_rl.contact.footprint import FootprintContact
    from cpp_rl.envs.coverage import CoverageEnv
    from tests.conftest import geometry

    g = geometry("plate")
    base = CoverageEnv([g.raster], FootprintContact([g.raster], [g.uvmap]),
                       EnvConfig(num_envs=4, start="random", speed=0.05))
    t = EgocentricMaps(n_scales=2, factor=4.0, size=16)
    env = TransformedEnv(base, t)
    td = env.reset()
    for _ in range(3):
        td = env.step(td.set("action", torch.full((4, 1), 0.2)))["next"]
    reset = torch.tensor([[False], [True], [False], [True]])

    def want(obs):
        return egocentric_maps(obs["coverage"], obs["valid"], obs["uv"], obs["heading"],
                               n_scales=2, factor=4.0, size=16)

    out = env.reset(td.clone().set("_reset", reset))
    torch.testing.assert_close(out["maps"][1::2], want(out)[1::2], rtol=0, atol=1e-5)
    assert torch.equal(out["maps"][0::2], td["maps"][0::2])
    assert not torch.equal(out["maps"][1::2], td["maps"][1::2])
    obs = base.reset()  # the transform alone: zeros in the rows not reset
    part = t._reset(TensorDict({"_reset": reset}, batch_size=[4]), obs.clone())
    torch.testing.assert_close(part["maps"][1::2], want(obs)[1::2], rtol=0, atol=1e-5)
    assert float(part["maps"][0::2].abs().max()) == 0.0
    for mask in (torch.ones(4, 1, dtype=torch.bool), None):  # a whole reset: every row
        src = TensorDict({} if mask is None else {"_reset": mask}, batch_size=[4])
        assert torch.equal(t._reset(src, obs.clone())["maps"], want(obs))
