"""The batched coverage environment: kinematics, reward terms, termination, specs, contract."""

from __future__ import annotations

import math
import os
from pathlib import Path

import pytest
import torch
from torchrl.envs import ParallelEnv, SerialEnv, TransformedEnv
from torchrl.envs.utils import check_env_specs

from cpp_rl import kernels
from cpp_rl.config import EnvConfig, RewardConfig
from cpp_rl.contact.footprint import FootprintContact
from cpp_rl.envs.coverage import CoverageEnv
from cpp_rl.transforms import EgocentricMaps, total_variation
from tests.conftest import env_rollout, geometry


def plate_env(num_envs: int = 1, reward: RewardConfig | None = None, **env_kwargs) -> CoverageEnv:
    g = geometry("plate")
    backend = FootprintContact([g.raster], [g.uvmap])
    cfg = EnvConfig(num_envs=num_envs, **env_kwargs)
    jac = g.uvmap.face_jacobians[g.raster.face.clip(0)]
    return CoverageEnv([g.raster], backend, cfg, reward or RewardConfig(), jacobians=[jac])


def make_plate_env() -> TransformedEnv:  # module level: picklable for ParallelEnv
    return TransformedEnv(plate_env(1, start="random"), EgocentricMaps(n_scales=2, size=16))


def test_reward_of_a_hand_made_step():
    r = RewardConfig(coverage=2.0, tv=0.5, const=-0.1, collision=-10.0)
    env = plate_env(1, r, start="fixed", start_uv=[0.0, 0.0], speed=0.1)
    td = env.reset()
    before = td["coverage"].clone()
    out = env.step(td.set("action", torch.zeros(1, 1)))["next"]
    # by hand: the footprint at the new pose (u = 0.1), minus what was covered
    touched = env.backend.touched(torch.tensor([0]), torch.tensor([[0.1, 0.0, 0.0]]))
    new = touched & ~before
    expected_tv = total_variation(before | touched) - total_variation(before)
    assert int(new.sum()) > 0
    torch.testing.assert_close(out["reward_coverage"], 2.0 * new.sum().float().view(1, 1))
    torch.testing.assert_close(out["reward_tv"], -0.5 * expected_tv.view(1, 1))
    torch.testing.assert_close(out["reward_const"], torch.tensor([[-0.1]]))
    torch.testing.assert_close(out["reward_collision"], torch.tensor([[0.0]]))
    total = out["reward_coverage"] + out["reward_tv"] + out["reward_const"]
    torch.testing.assert_close(out["reward"], total)
    torch.testing.assert_close(out["uv"], torch.tensor([[0.1, 0.0]]))


def test_turning_and_the_border_is_a_collision():
    env = plate_env(1, start="fixed", start_uv=[0.95, 0.0], speed=0.1)
    td = env.reset()
    out = env.step(td.set("action", torch.zeros(1, 1)))["next"]  # heading +u: would leave
    assert bool(out["collision"]) and float(out["reward_collision"]) == -10.0
    torch.testing.assert_close(out["uv"], torch.tensor([[0.95, 0.0]]))
    # turning by the maximum (45 degrees) twice points it along +v: the step is taken
    td = out.set("action", torch.full((1, 1), math.radians(45)))
    td = env.step(td)["next"]
    out = env.step(td.set("action", torch.full((1, 1), math.radians(45))))["next"]
    assert not bool(out["collision"])
    assert float(out["heading"]) == pytest.approx(math.pi / 2, abs=1e-6)
    # actions beyond the bound are clipped to it
    out = env.step(out.set("action", torch.full((1, 1), 3.0)))["next"]
    assert float(out["heading"]) == pytest.approx(math.pi / 2 + math.radians(45), abs=1e-6)


def test_speed_in_metres():
    env = plate_env(1, start="fixed", start_uv=[0.0, 0.0], speed=0.01, speed_unit="metres")
    td = env.reset()
    out = env.step(td.set("action", torch.zeros(1, 1)))["next"]
    torch.testing.assert_close(out["uv"], torch.tensor([[0.1, 0.0]]))  # plate: 0.1 m per UV


def test_termination_at_the_target_and_truncation():
    env = plate_env(1, start="fixed", start_uv=[-0.9, 0.0], speed=0.05, target_coverage=0.3,
                    max_steps=200)
    td = env.reset()
    ratios, terminated = [], []
    for _ in range(200):  # a straight stroke along +u
        td = env.step(td.set("action", torch.zeros(1, 1)))["next"]
        ratios.append(float(td["coverage_ratio"]))
        terminated.append(bool(td["terminated"]))
        if terminated[-1]:
            break
    first = next(i for i, r in enumerate(ratios) if r >= 0.3)
    assert terminated[first] and not any(terminated[:first])
    env = plate_env(1, start="fixed", start_uv=[0.0, 0.0], speed=0.001, max_steps=3)
    td = env.reset()
    for i in range(3):
        td = env.step(td.set("action", torch.zeros(1, 1)))["next"]
    assert bool(td["truncated"]) and not bool(td["terminated"]) and bool(td["done"])


def test_same_seed_same_trajectory():
    def rollout(seed: int):
        env = plate_env(4)
        env.set_seed(seed)
        torch.manual_seed(seed)
        return env.rollout(20, break_when_any_done=False)

    a, b, c = rollout(3), rollout(3), rollout(4)
    torch.testing.assert_close(a["next", "uv"], b["next", "uv"])
    torch.testing.assert_close(a["next", "coverage"], b["next", "coverage"])
    assert not torch.equal(a["next", "uv"], c["next", "uv"])


def test_holes_are_precovered_and_specs_pass():
    g = geometry("car_door")
    env = CoverageEnv([g.raster], FootprintContact([g.raster], [g.uvmap]), EnvConfig(num_envs=2))
    td = env.reset()
    hole = torch.as_tensor(g.raster.hole)
    assert bool(td["coverage"][:, hole].all())
    check_env_specs(env)


def test_transform_contract_on_the_real_env():
    check_env_specs(make_plate_env())
    check_env_specs(SerialEnv(2, make_plate_env))
    penv = ParallelEnv(2, make_plate_env, mp_start_method="fork")
    try:
        check_env_specs(penv)
    finally:
        penv.close()
    td = make_plate_env().rollout(3)
    assert td["next", "maps"].shape == (1, 3, 6, 16, 16)  # (num_envs, time, 2 scales x 3, H, W)


def test_builder_picks_the_backend_from_the_config():
    from cpp_rl.envs.coverage import make_coverage_env
    from tests.conftest import compose_cfg

    env = make_coverage_env(compose_cfg("object=plate", "contact=footprint", "env.num_envs=3"))
    assert type(env.backend).__name__ == "FootprintContact" and env.batch_size == (3,)
    td = env.rollout(2)
    assert td["next", "coverage"].shape == (3, 2, 128, 128)


def test_one_policy_runs_on_both_backends():
    """Same observation keys and specs with the MuJoCo simulation of record behind the env."""
    from cpp_rl.envs.coverage import make_coverage_env
    from tests.conftest import compose_cfg

    fast = make_coverage_env(compose_cfg("object=plate", "contact=footprint", "env.num_envs=1"))
    slow = make_coverage_env(compose_cfg("object=plate", "contact=mujoco", "env.num_envs=1",
                                         "env.start=fixed"))
    assert fast.observation_spec == slow.observation_spec
    assert fast.action_spec == slow.action_spec
    check_env_specs(slow)
    td = slow.rollout(3)
    assert float(td["next", "coverage_ratio"][0, -1]) > float(td["coverage_ratio"][0, 0])


class _FullMaskBackend:
    """The footprint model behind the plain ``touched`` interface only (like MuJoCo's)."""

    def __init__(self, fc: FootprintContact):
        self.fc, self.resolution = fc, fc.resolution

    def touched(self, object_index, poses):
        return self.fc.touched(object_index, poses)


class _BlocksBackend(_FullMaskBackend):
    """A backend's block evaluation without its fused press into the env's state
    (``press_into``): the env cuts its blocks' pixels into its state itself."""

    has_blocks = True

    def touched_blocks(self, object_index, poses, skip=None):
        return self.fc.touched_blocks(object_index, poses, skip=skip)


def test_incremental_updates_equal_the_full_raster_ones():
    """The block updates (coverage, new pixels and area, total variation) equal the plain
    full-raster computation, through resets, on two objects (one with holes)."""
    gs = [geometry("bowl_procedural"), geometry("car_door")]
    fc = FootprintContact([g.raster for g in gs], [g.uvmap for g in gs])
    cfg = EnvConfig(num_envs=4, speed=0.05, max_steps=10)
    reward = RewardConfig()

    def check_tv(env):
        assert torch.equal(env.tv, total_variation(env.coverage))  # bit for bit

    def rollout(backend, blocked: bool, kernel: bool = False):
        env = CoverageEnv([g.raster for g in gs], backend, cfg, reward, seed=1)
        env._blocked, env.kernel = blocked, kernel
        getattr(backend, "fc", backend).kernel = kernel
        return env_rollout(env, 22, 5, check_tv)

    pressed = []  # the fused presses that ran (press_into returns None where it cannot)
    press_into = fc.press_into
    fc.press_into = lambda *a: pressed.append(press_into(*a)) or pressed[-1]
    full = rollout(fc, False)  # the torch contact paths, the full-raster update
    assert bool(full["truncated"].any())  # resets happened
    runs = [rollout(fc, True), rollout(_FullMaskBackend(fc), True)]
    if kernels.ENABLED:  # the fused numba kernels (contact model and block update), and
        # the footprint's press straight into the env's state (FootprintContact.press_into)
        runs += [rollout(fc, True, kernel=True), rollout(_FullMaskBackend(fc), True, kernel=True),
                 rollout(_BlocksBackend(fc), True, kernel=True)]
    assert any(p is not None for p in pressed) == kernels.ENABLED
    for got in runs:
        for key in full.keys(True, True):
            if key == "coverage_ratio":  # area sums in another order: float32 rounding
                torch.testing.assert_close(got[key], full[key], rtol=1e-6, atol=1e-6)
            else:
                assert torch.equal(got[key], full[key]), key


@pytest.mark.skipif(not kernels.ENABLED, reason="numba kernels disabled")
def test_fused_press_equals_the_block_path_with_the_press_limit():
    """The footprint model of the config (press limit on, seated frame) pressed straight into
    the env's state (FootprintContact.press_into) gives the same steps, bit for bit, as its
    blocks cut into the state by the env, on two objects, through resets."""
    from tests.conftest import compose_cfg

    gs = [geometry("bowl_procedural"), geometry("car_door")]
    cfg = compose_cfg("object=bowl_procedural", "contact=footprint")
    assert cfg.contact.max_compression > 0
    fc = FootprintContact.from_config(cfg, gs)
    env_cfg = EnvConfig(num_envs=6, speed=0.04, max_steps=12)

    def rollout(backend):
        env = CoverageEnv([g.raster for g in gs], backend, env_cfg, RewardConfig(), seed=2)
        return env_rollout(env, 30, 3), env

    fused, env = rollout(fc)
    assert fc.press_into(env.object_index, torch.zeros(6, 3), env.block_state()) is not None
    cut, _ = rollout(_BlocksBackend(fc))
    assert bool(fused["truncated"].any())
    for key in fused.keys(True, True):
        assert torch.equal(fused[key], cut[key]), key


def test_numba_switch_off_runs_the_torch_code(tmp_path):
    """CPP_RL_NUMBA=0 (a fresh process): the kernels are off everywhere and a batched step with
    maps gives the same observations as with them on."""
    import subprocess
    import sys

    script = tmp_path / "run.py"
    script.write_text(
        "import os, sys, torch\n"
        "from torchrl.envs import TransformedEnv\n"
        "from cpp_rl import kernels\n"
        "from cpp_rl.transforms import EgocentricMaps\n"
        "from tests.conftest import compose_cfg, geometry\n"
        "from cpp_rl.envs.coverage import make_coverage_env\n"
        "cfg = compose_cfg('object=bowl_procedural', 'contact=footprint', 'env.num_envs=8')\n"
        "env = TransformedEnv(make_coverage_env(cfg, [geometry('bowl_procedural')]),\n"
        "                     EgocentricMaps())\n"
        "assert kernels.ENABLED == (os.environ['CPP_RL_NUMBA'] != '0')\n"
        "assert env.base_env.kernel == env.base_env.backend.kernel == kernels.ENABLED\n"
        "torch.manual_seed(0)\n"
        "td = env.reset()\n"
        "for _ in range(5):\n"
        "    td = env.step(td.set('action', torch.rand(8, 1) - 0.5))['next']\n"
        "torch.save({k: td[k] for k in ('coverage', 'maps', 'reward')}, sys.argv[1])\n")
    root = Path(__file__).resolve().parents[1]
    out = {}
    for flag in ("0", "1"):
        env = {**os.environ, "CPP_RL_NUMBA": flag, "PYTHONPATH": str(root)}
        subprocess.run([sys.executable, str(script), str(tmp_path / f"{flag}.pt")], env=env,
                       check=True, cwd=root, capture_output=True)
        out[flag] = torch.load(tmp_path / f"{flag}.pt")
    assert torch.equal(out["0"]["coverage"], out["1"]["coverage"])
    torch.testing.assert_close(out["0"]["maps"], out["1"]["maps"], rtol=0, atol=1e-5)
    torch.testing.assert_close(out["0"]["reward"], out["1"]["reward"])


def test_parallel_kernels_equal_serial_and_survive_fork(tmp_path):
    """With TBB (a dependency on x86_64) the kernels run their env loops on several threads:
    the same observations as on one thread, and a process forked after using them (TorchRL's
    ParallelEnv) runs them too. CPP_RL_NUMBA_THREADS=1 makes them serial."""
    import subprocess
    import sys

    if not kernels.ENABLED:
        pytest.skip("numba kernels disabled")
    script = tmp_path / "run.py"
    script.write_text(
        "import os, sys, numba, torch\n"
        "torch.set_num_threads(1)  # torch's own OpenMP pool hangs a forked child\n"
        "from torchrl.envs import TransformedEnv\n"
        "from cpp_rl import kernels\n"
        "from cpp_rl.transforms import EgocentricMaps\n"
        "from tests.conftest import compose_cfg, geometry\n"
        "from cpp_rl.envs.coverage import make_coverage_env\n"
        "if os.environ.get('CPP_RL_NUMBA_THREADS') == '1':\n"
        "    assert not kernels.PARALLEL and kernels.threads() == 1\n"
        "    sys.exit(0)\n"
        "assert kernels.PARALLEL, 'TBB threading layer not loaded'\n"
        "kernels.set_threads(0)\n"
        "assert kernels.threads() == numba.config.NUMBA_NUM_THREADS\n"
        "try:\n"
        "    kernels.set_threads(-1)\n"
        "    raise SystemExit('negative threads accepted')\n"
        "except ValueError:\n"
        "    pass\n"
        "cfg = compose_cfg('object=bowl_procedural', 'contact=footprint', 'env.num_envs=8')\n"
        "out = []\n"
        "for n in (1, 2):\n"
        "    kernels.set_threads(n)\n"
        "    assert kernels.threads() == n\n"
        "    env = TransformedEnv(make_coverage_env(cfg, [geometry('bowl_procedural')]),\n"
        "                         EgocentricMaps())\n"
        "    env.set_seed(0)\n"
        "    torch.manual_seed(0)\n"
        "    td = env.reset()\n"
        "    for _ in range(5):\n"
        "        td = env.step(td.set('action', torch.rand(8, 1) - 0.5))['next']\n"
        "    out.append(td)\n"
        "for k in ('coverage', 'maps', 'reward', 'uv'):\n"
        "    assert torch.equal(out[0][k], out[1][k]), k\n"
        "pid = os.fork()\n"
        "if pid == 0:\n"
        "    td = env.step(td.set('action', torch.zeros(8, 1)))['next']\n"
        "    os._exit(0 if td['maps'].isfinite().all() else 3)\n"
        "_, status = os.waitpid(pid, 0)\n"
        "assert os.waitstatus_to_exitcode(status) == 0, status\n")
    root = Path(__file__).resolve().parents[1]
    for threads in ("", "1", "0"):
        env = {**os.environ, "PYTHONPATH": str(root), "CPP_RL_NUMBA_THREADS": threads}
        env.pop("NUMBA_NUM_THREADS", None)
        res = subprocess.run([sys.executable, str(script)], env=env, cwd=root,
                             capture_output=True, text=True, timeout=300)
        if threads == "0":  # not a thread count: a clear error at import
            assert res.returncode != 0 and "CPP_RL_NUMBA_THREADS='0'" in res.stderr
        else:
            assert res.returncode == 0, res.stderr[-2000:]


@pytest.mark.skipif(not kernels.ENABLED, reason="numba kernels disabled")
def test_inside_kernel_by_hand():
    """The env's inside test in the kernel equals pixel_of's rule, on hand-picked points of a
    4 x 4 mask: the square's edges belong to the border pixels, anything past them or not
    finite is outside."""
    from cpp_rl.envs.kinematics import inside_valid

    valid = torch.zeros(2, 4, 4, dtype=torch.bool)
    valid[0, 0, 3] = True  # object 0: row 0 (v in [-1, -0.5)), column 3 (u in [0.5, 1])
    valid[1] = True
    uv = torch.tensor([[1.0, -1.0], [0.5, -0.5], [0.49, -0.9], [1.0001, -0.9], [0.75, -0.75],
                       [float("nan"), -0.9], [float("inf"), -0.9], [0.0, 0.0], [-1.0, 1.0]])
    obj = torch.tensor([0, 0, 0, 0, 0, 0, 0, 1, 1])
    want = torch.tensor([True, False, False, False, True, False, False, True, True])
    assert torch.equal(kernels.inside(valid, obj, uv), want)
    ref = torch.stack([inside_valid(valid[k], p[None])[0] for k, p in zip(obj, uv)])
    assert torch.equal(ref, want)


@pytest.mark.skipif(not kernels.ENABLED, reason="numba kernels disabled")
def test_turn_kernel_equals_the_torch_turn():
    """kernels.turn is the torch path's clamp, add and wrap_angle bit for bit (random angles,
    the wrap's edges, turns past the bound); with a NaN or inf it writes nothing."""
    from cpp_rl.envs.kinematics import wrap_angle

    g = torch.Generator().manual_seed(5)
    top = math.radians(45.0)
    for n in (1, 7, 64, 301):
        heading = (torch.rand(n, generator=g) * 2 - 1) * math.pi
        heading[: min(n, 4)] = torch.tensor([math.pi, -math.pi, 0.0, -3.1415925])[: min(n, 4)]
        omega = (torch.rand(n, generator=g) * 2 - 1) * 2.0  # some beyond the bound
        want = wrap_angle(heading + omega.clamp(-top, top))
        got = heading.clone()
        assert kernels.turn(got, omega, top) is True
        assert torch.equal(got, want)
        assert float(got.min()) >= -math.pi and float(got.max()) < math.pi
    for bad in (float("nan"), float("inf")):
        got = torch.zeros(3)
        assert kernels.turn(got, torch.tensor([0.1, bad, 0.2]), top) is False
        assert torch.equal(got, torch.zeros(3))


@pytest.mark.parametrize("kernel", [False, True] if kernels.ENABLED else [False])
def test_a_step_returns_copies_of_the_state(kernel):
    """The kernel step writes the env's state in place: the tensors a step returns are copies,
    unchanged by later steps, and writing into them leaves the env alone (as the torch path's
    clones do)."""
    env = plate_env(3, start="random", speed=0.05)
    env.kernel = kernel
    td = env.reset()
    keys = ("uv", "heading", "coverage", "coverage_ratio", "step_count")
    first = env.step(td.set("action", torch.full((3, 1), 0.3)))["next"]
    kept = {k: first[k].clone() for k in keys}
    state = (env.uv.clone(), env.heading.clone(), env.ratio.clone(), env.steps.clone())
    for k in keys:  # a careless caller writes into the outputs
        first[k].zero_() if first[k].dtype != torch.bool else first[k].fill_(True)
    assert torch.equal(env.uv, state[0]) and torch.equal(env.heading, state[1])
    assert torch.equal(env.ratio, state[2]) and torch.equal(env.steps, state[3])
    second = env.step(first.set("action", torch.full((3, 1), -0.2)))["next"]
    assert torch.equal(second["step_count"], torch.full((3, 1), 2))
    assert not torch.equal(second["uv"], kept["uv"])
    torch.testing.assert_close(second["uv"], env.uv)
    torch.testing.assert_close(second["heading"], env.heading.unsqueeze(-1))
    third = env.step(second.clone().set("action", torch.zeros(3, 1)))["next"]
    assert torch.equal(second["step_count"], torch.full((3, 1), 2))  # unchanged by the step
    assert torch.equal(third["step_count"], torch.full((3, 1), 3))


@pytest.mark.parametrize("kernel", [False, True] if kernels.ENABLED else [False])
def test_a_nan_action_is_a_clear_error_and_moves_nothing(kernel):
    from cpp_rl.errors import ConfigError

    env = plate_env(2, start="random")
    env.kernel = kernel
    td = env.reset()
    before = (env.uv.clone(), env.heading.clone(), env.steps.clone())
    with pytest.raises(ConfigError, match="NaN or inf; check the policy"):
        env.step(td.set("action", torch.tensor([[0.1], [float("nan")]])))
    assert torch.equal(env.uv, before[0]) and torch.equal(env.heading, before[1])
    assert torch.equal(env.steps, before[2])
