"""Structured configs: the schema behind ``conf/``.

Every YAML file in ``conf/`` is merged into these dataclasses when Hydra composes the config, so
an unknown key or a value of the wrong type or outside an enum fails at once, before any work.
Units: metres and radians inside the code; degrees only where a key says ``_deg``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING

CONF_DIR = Path(__file__).resolve().parents[1] / "conf"


class _Choice(str, Enum):
    """A config choice; ``str()`` and interpolations give its value (``square``, not
    ``Boundary.square``)."""

    def __str__(self) -> str:
        return self.value


class Source(_Choice):
    sponge = "sponge"  # a SPONGE dataset mesh (Objects 1-10), read from the data directory
    procedural = "procedural"  # generated in code (cpp_rl.geometry.procedural)
    mesh = "mesh"  # any user mesh file, object.path


class ROIMode(_Choice):
    view = "view"
    bbox = "bbox"
    mask = "mask"
    all = "all"


class ROIMethod(_Choice):
    auto = "auto"
    faces = "faces"
    heightfield = "heightfield"


class Boundary(_Choice):
    square = "square"
    disk = "disk"


class Weights(_Choice):
    cotangent = "cotangent"
    uniform = "uniform"


@dataclass
class ROIConfig:
    """How the region of interest is selected (see :func:`cpp_rl.geometry.mesh.select_roi`)."""

    mode: ROIMode = ROIMode.view
    method: ROIMethod = ROIMethod.auto
    view_dir: List[float] = field(default_factory=lambda: [0.0, 0.0, 1.0])
    cone_deg: float = 75.0
    bbox_min: Optional[List[float]] = None
    bbox_max: Optional[List[float]] = None
    mask_path: Optional[str] = None  # .npy: bool per face of the file, or face indices


@dataclass
class ObjectConfig:
    """One target object: where its mesh comes from and how it is prepared."""

    name: str = MISSING
    source: Source = MISSING
    description: str = ""
    path: Optional[str] = None  # source=mesh: the mesh file (OBJ, STL, PLY, OFF)
    shape: Optional[str] = None  # source=procedural: generator name
    params: Dict[str, Any] = field(default_factory=dict)  # source=procedural: its parameters
    up_axis: str = "+z"  # the file's up axis; rotated to +Z (SPONGE meshes: +y)
    scale: float = 1.0  # multiply coordinates to get metres
    recenter: bool = True  # bounding box centred in x, y; lowest point at z = 0
    max_edge_length: float = 0.008  # metres; longer edges are split
    roi: ROIConfig = field(default_factory=ROIConfig)
    # Policy keys tuned on this object, per policy, used where the policy's own key is null
    # (written by benchmarks/paper/tune_baselines.py): {zigzag: {overlap: 0.3}, ...}
    baselines: Dict[str, Dict[str, Any]] = field(default_factory=dict)
    # Pre-cover the pixels the arm (robot.* defaults) cannot reach from reach_base (auto: the
    # searched base), so that every planner and the agent plan where it can go (cpp_rl.reach)
    reach_mask: bool = False
    reach_base: Any = "auto"

    def __post_init__(self) -> None:
        from cpp_rl.errors import ConfigError

        try:
            robot_base(self.reach_base)
        except ConfigError as err:
            raise ConfigError(str(err).replace("robot.base", "object.reach_base", 1)) from None
        for policy, keys in self.baselines.items():
            for key, value in keys.items():
                check_baseline_key(policy, key, value)


# The policy keys an object may tune (``object.baselines.<policy>.<key>``): what each must be.
BASELINE_KEYS = {"overlap": "a number in [0, 1) (the fraction of the swept width two lanes "
                            "share), e.g. 0.3",
                 "sponge_yaws": "a positive integer (the yaws SPONGE tries per press), e.g. 12"}


def check_baseline_key(policy: str, key: str, value: Any) -> float | int:
    """``object.baselines.<policy>.<key>`` as a number, or a :class:`ConfigError` naming it."""
    from cpp_rl.errors import ConfigError

    name = f"object.baselines.{policy}.{key}"
    if key not in BASELINE_KEYS:
        raise ConfigError(f"{name}: '{key}' is not a key an object tunes; use "
                          f"{', '.join(BASELINE_KEYS)}")
    number = not isinstance(value, bool) and isinstance(value, (int, float))
    ok = (number and 0.0 <= float(value) < 1.0 if key == "overlap"
          else number and float(value) == int(value) and int(value) >= 1)
    if not ok:
        raise ConfigError(f"{name}={value!r} must be {BASELINE_KEYS[key]}")
    return float(value) if key == "overlap" else int(value)


@dataclass
class UVConfig:
    """The UV map and its raster."""

    boundary: Boundary = Boundary.square
    resolution: int = 128
    supersample: int = 4
    snap_corners: bool = False
    weights: Weights = Weights.cotangent

    def __post_init__(self) -> None:
        from cpp_rl.errors import ConfigError

        if not self.resolution >= 1:
            raise ConfigError(f"uv.resolution={self.resolution} is not a raster size; give the "
                              f"pixels per side, an integer >= 1 (e.g. uv.resolution=128)")
        if not self.supersample >= 1:
            raise ConfigError(f"uv.supersample={self.supersample} must be an integer >= 1 "
                              f"(sub-pixels per pixel side; 1: none), e.g. uv.supersample=4")


@dataclass
class SpongeConfig:
    """Physical parameters of the spring-mass sponge (``conf/sponge/``).

    Attributes
    ----------
    size : (3,) float, metres: long edge (x), short edge (y), height (z).
    count : (3,) int: flex grid vertices along x, y, z (the collision points).
    young, poisson, damping : elasticity (Pa, -, s).
    mass : float, kg (whole sponge).
    friction : float, sliding friction coefficient (also set on the target: MuJoCo takes the max).
    radius : float, metres: collision radius of the flex vertices.
    handle_mass, handle_inertia : the free body the top layer is pinned to (kg, kg m^2).
    """

    size: List[float] = field(default_factory=lambda: [0.105, 0.065, 0.020])
    count: List[int] = field(default_factory=lambda: [7, 5, 3])
    young: float = 5e4
    poisson: float = 0.2
    damping: float = 0.01
    mass: float = 0.02
    friction: float = 0.5
    radius: float = 0.002
    handle_mass: float = 0.5
    handle_inertia: float = 2e-3
    pinned_length: float = 0.6  # fraction of the long edge held by the handle (ends can bend)
    pinned_width: float = 1.0  # fraction of the short edge held by the handle
    pinned_depth: float = 0.0  # fraction of the height held below the top (0: the top layer only)
    contact_timeconst: float = 0.005  # s, MuJoCo solref time constant of the sponge's contacts
    touch_margin: float = 0.002  # contacts this close (m) count as touching, without force
    dof: str = "quadratic"  # flexcomp dof: full (every vertex), quadratic, trilinear (interpolated)
    name: str = "default"

    def __post_init__(self) -> None:
        from cpp_rl.errors import ConfigError

        if len(self.size) != 3 or min(self.size) <= 0:
            raise ConfigError(f"sponge.size must be three positive lengths in metres, got "
                              f"{list(self.size)}")
        if len(self.count) != 3 or min(self.count) < 2:
            raise ConfigError(f"sponge.count must be three vertex counts >= 2, got "
                              f"{list(self.count)}")
        if self.dof not in ("full", "quadratic", "trilinear"):
            raise ConfigError(f"sponge.dof must be full, quadratic or trilinear, got {self.dof}")
        if not 0 <= self.poisson < 0.5 or self.young <= 0 or self.mass <= 0:
            raise ConfigError("sponge needs young > 0, 0 <= poisson < 0.5 and mass > 0")
        for key in ("pinned_length", "pinned_width", "pinned_depth"):
            if not 0 <= getattr(self, key) <= 1:
                raise ConfigError(f"sponge.{key} is a fraction in [0, 1], got "
                                  f"{getattr(self, key)}")

    @property
    def thickness(self) -> float:
        """Distance from the pinned top to the bottom collision surface (height + radius)."""
        return float(self.size[2] + self.radius)

    @property
    def bottom_area(self) -> float:
        return float(self.size[0] * self.size[1])


@dataclass
class FlexConfig:
    """The flex backends' own keys (``contact.flex``; :mod:`cpp_rl.contact.flex`):
    ``contact=flex`` reads outline tables of the quasi-static solve, ``contact=flex_solve``
    runs the solve every step."""

    # the reduced basis of the quasi-static solve: "shipped" (cpp_rl/contact/flex/basis.npz),
    # a path, or null (all node coordinates, solved in torch: flex_solve only, slow)
    basis: Optional[str] = "shipped"
    iterations: int = 3  # flex_solve: Newton steps a control step from the slot's last state
    table_stride: int = 2  # flex: table points on every table_stride-th pixel centre in u, v
    table_headings: int = 64  # flex: ... and this many headings, interpolated trilinearly
    table_outline: int = 16  # flex: each still press kept as its contacts' support points (>= 8)

    def __post_init__(self) -> None:
        from cpp_rl.errors import ConfigError

        if self.basis is not None and not isinstance(self.basis, str):
            raise ConfigError(f"contact.flex.basis must be null, 'shipped' or the path of a "
                              f"basis (.npz), got {self.basis!r}")
        if not (isinstance(self.iterations, int) and self.iterations >= 1):
            raise ConfigError(f"contact.flex.iterations must be an integer >= 1 (Newton steps "
                              f"a control step), got {self.iterations!r}")
        if not (isinstance(self.table_stride, int) and self.table_stride >= 1):
            raise ConfigError(f"contact.flex.table_stride must be an integer >= 1 (pixels "
                              f"between table points), got {self.table_stride!r}")
        if not (isinstance(self.table_headings, int) and self.table_headings >= 4):
            raise ConfigError(f"contact.flex.table_headings must be an integer >= 4, got "
                              f"{self.table_headings!r}")
        if not (isinstance(self.table_outline, int) and self.table_outline >= 8):
            raise ConfigError(f"contact.flex.table_outline must be an integer >= 8 (support "
                              f"directions of the contact outline), got {self.table_outline!r}")


@dataclass
class ContactConfig:
    """The contact backend (``conf/contact/``, :func:`cpp_rl.contact.make_backend`): its name
    and the simulation of record's parameters, which every model reads as the simulation does
    (press depth, press limit, seated tool, approach, contact band; the flex models also the
    hulls and the sponge's contacts); lengths in metres, times in seconds."""

    backend: str = "mujoco"  # mujoco | footprint | flex | flex_solve (cpp_rl.contact)

    physics_step: float = 0.002
    control_step: float = 0.02
    press: str = "force"  # force (plunger on a force actuator) | position (Eq. 5, press_depth)
    press_force: float = 12.0  # N along the tool z (press=force)
    press_stroke: float = 0.03  # m, the plunger's travel either way of the surface point
    press_damping: float = 100.0  # N s/m, the plunger's viscous damping
    press_depth: float = 0.003  # delta of Eq. 5 (press=position)
    normal_radius: float = 0.04  # tool z from the mean normal within this radius (0: point)
    max_compression: float = 0.012  # press limit: deepest press of any sponge point (0: off)
    coacd_threshold: float = 0.05
    solid_thickness: float = 0.015  # thickness given to single-layer surfaces for collision
    approach_height: float = 0.02  # start this far above the surface, then press
    settle_time: float = 0.3
    contact_every: int = 10  # physics steps between contact reads
    contact_band: float = 0.004  # pixels within this of the contact layer (tool z) count
    max_penetration: float = 0.01
    max_inverted_fraction: float = 0.02  # guard: more inverted tetrahedra fail the episode
    max_inversion: float = 0.5  # guard: a tetrahedron below -0.5 x its rest volume fails it
    max_tracking_error: float = 0.02
    max_tracking_angle_deg: float = 30.0
    max_turn_per_control_deg: float = 15.0  # larger turns between poses: several control steps
    solver_iterations: int = 100
    flex: FlexConfig = field(default_factory=FlexConfig)  # the flex backends' own keys
    # set by a deprecated config name (conf/contact/sponge*.yaml): make_backend warns once
    deprecated_name: Optional[str] = None

    def __post_init__(self) -> None:
        from cpp_rl.contact import known_backends
        from cpp_rl.errors import ConfigError

        if self.backend not in known_backends():
            raise ConfigError(f"contact.backend={self.backend!r} is not a contact backend; use "
                              f"one of {', '.join(known_backends())}")
        if self.backend == "flex" and self.flex.basis is None:
            raise ConfigError("contact=flex builds its outline tables with the reduced solve: "
                              "set contact.flex.basis (e.g. 'shipped') or use contact=flex_solve")

        # No upper bound on press_depth: an absurd press is the stability guard's to report.
        if self.press not in ("force", "position"):
            raise ConfigError(f"contact.press={self.press!r} is not a press; use force (a "
                              f"force-controlled plunger) or position (the paper's Eq. 5)")
        for key in ("press_force", "press_stroke", "press_damping"):
            value = getattr(self, key)
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f"contact.{key} must be a positive finite number, got {value}")
        if not self.normal_radius >= 0:
            raise ConfigError(f"contact.normal_radius must be >= 0 metres (0 seats the tool on "
                              f"the point normal), got {self.normal_radius}")
        if not self.max_compression >= 0:
            raise ConfigError(f"contact.max_compression must be >= 0 metres (0 turns the press "
                              f"limit off), got {self.max_compression}")
        n = self.control_step / self.physics_step
        if self.physics_step <= 0 or abs(n - round(n)) > 1e-6 or round(n) < 1:
            raise ConfigError(f"contact.control_step ({self.control_step}) must be a whole "
                              f"multiple of contact.physics_step ({self.physics_step})")

    @property
    def substeps(self) -> int:
        return int(round(self.control_step / self.physics_step))


@dataclass
class RewardConfig:
    """Reward weights (``conf/reward/``) and the reward's unit.

    The terms are the paper's (Sec. III-E): ``coverage * N_new - tv * (V(t) - V(t-1)) + const``
    (+ ``collision`` when a step would leave the domain), with N_new and V in pixels; with
    ``area_weighted`` N_new counts area-weighted pixels (each pixel weighs its 3D area over the
    mean pixel's), so every term stays in pixels.
    ``scale`` divides the whole reward by what one step of the sponge over fresh ground covers on
    this object (``sweep``: its long edge times the step, in the terms' unit), by the sponge's
    footprint (``footprint``: its bottom area), or by nothing (``none``: the paper's raw pixel
    reward), so that one object's reward means what another's does (see
    :func:`cpp_rl.envs.coverage.reward_scales`).
    """

    name: str = "paper"
    coverage: float = 1.0  # lambda_c, per newly covered pixel (or per ROI fraction)
    tv: float = 0.5  # lambda_TV, per unit of total variation
    const: float = -0.1  # r_const, every step
    collision: float = -10.0  # added when a step would leave the domain
    turn: float = 0.0  # beyond the paper: - turn |omega| (per radian, in the reward's unit)
    area_weighted: bool = False  # N_new in area-weighted pixels (3D-faithful on distorted maps)
    scale: str = "sweep"  # sweep | footprint | none: the unit the reward is divided by

    def __post_init__(self) -> None:
        from cpp_rl.errors import ConfigError

        if not (math.isfinite(self.turn) and self.turn >= 0):
            raise ConfigError(f"reward.turn must be a finite cost >= 0 (per radian of turn), "
                              f"got {self.turn!r}")
        if self.scale not in ("sweep", "footprint", "none"):
            raise ConfigError(f"reward.scale must be sweep, footprint or none, got "
                              f"{self.scale!r}")


@dataclass
class EnvConfig:
    """Kinematics, episode and start settings (``conf/env/``)."""

    num_envs: int = 16
    speed: float = 0.02
    speed_unit: str = "uv"  # uv | metres
    max_turn_deg: float = 45.0
    target_coverage: float = 0.95
    max_steps: int = 1000
    start: str = "random"  # random | fixed
    start_uv: List[float] = field(default_factory=lambda: [0.0, 0.0])
    start_heading_deg: float = 0.0

    def __post_init__(self) -> None:
        from cpp_rl.errors import ConfigError

        if self.speed_unit not in ("uv", "metres"):
            raise ConfigError(f"env.speed_unit must be uv or metres, got {self.speed_unit}")
        if not 0.0 < self.target_coverage <= 1.0:
            raise ConfigError(f"env.target_coverage must lie in (0, 1], got "
                              f"{self.target_coverage}")
        if self.start not in ("random", "fixed"):
            raise ConfigError(f"env.start must be random or fixed, got {self.start}")
        if not self.speed > 0:
            raise ConfigError(f"env.speed={self.speed} must be positive (the step length, in "
                              f"{'UV units' if self.speed_unit == 'uv' else 'metres'}), e.g. "
                              f"env.speed=0.02")
        if not self.max_steps >= 1:
            raise ConfigError(f"env.max_steps={self.max_steps} must be an integer >= 1 (steps "
                              f"an episode may take), e.g. env.max_steps=1000")
        if not self.num_envs >= 1:
            raise ConfigError(f"env.num_envs={self.num_envs} must be an integer >= 1 (envs "
                              f"stepping together), e.g. env.num_envs=16")


# ---------------------------------------------------------------- learning (train.py)
@dataclass
class MapsConfig:
    """Egocentric multi-scale maps (:class:`cpp_rl.transforms.EgocentricMaps`)."""

    n_scales: int = 4
    factor: float = 4.0
    size: int = 32
    # side of the smallest window in UV units (the domain is 2 wide); None: one raster pixel
    # per map pixel (size * 2 / R)
    base_extent: Optional[float] = None


@dataclass
class ModelConfig:
    """The SGCNN feature extractor and SAC heads (``conf/model/``)."""

    name: str = "cpu32"
    maps: MapsConfig = field(default_factory=MapsConfig)
    channels: List[int] = field(default_factory=lambda: [32, 64, 64, 64])
    features: int = 256
    heads: List[int] = field(default_factory=lambda: [256, 256])
    channels_last: bool = True
    compile: bool = False


@dataclass
class PPOConfig:
    """PPO hyper-parameters (``algo.method=ppo``, ``conf/algo/ppo.yaml``; :mod:`cpp_rl.ppo`).
    ``algo.lr``, ``algo.gamma``, ``algo.total_frames`` and ``algo.frames_per_batch`` (the
    rollout: ``frames_per_batch / num_envs`` steps of every env) are shared with SAC."""

    num_envs: int = 0  # envs stepping together; replaces env.num_envs (0: keep env.num_envs)
    epochs: int = 4  # passes over each collected batch
    minibatch_size: int = 256
    clip_epsilon: float = 0.2
    gae_lambda: float = 0.95
    entropy_coef: float = 0.01  # weight of the entropy bonus (Monte Carlo, TanhNormal)
    critic_coef: float = 0.5  # weight of the value loss (it trains the shared trunk too)
    critic_loss: str = "smooth_l1"  # value regression: smooth_l1 | l2 | l1
    normalize_advantage: bool = True  # advantages standardised per minibatch
    max_grad_norm: float = 0.5  # clip the gradient norm of every parameter together; 0: none
    # cap of pi / pi_old in the surrogate: a TanhNormal action sampled at the bound has a
    # log-probability of order -1e6, whose ratio would otherwise overflow; 0: no cap
    max_ratio: float = 10.0
    value_heads: Optional[List[int]] = None  # hidden sizes of the value MLP; None: model.heads

    def __post_init__(self) -> None:
        from cpp_rl.errors import ConfigError

        if self.num_envs < 0 or self.epochs < 1 or self.minibatch_size < 1:
            raise ConfigError(f"algo.ppo.num_envs must be >= 0 (0: env.num_envs), epochs and "
                              f"minibatch_size >= 1; got {self.num_envs}, {self.epochs}, "
                              f"{self.minibatch_size}")
        if not 0.0 < self.clip_epsilon < 1.0 or not 0.0 <= self.gae_lambda <= 1.0:
            raise ConfigError(f"algo.ppo.clip_epsilon must lie in (0, 1) and gae_lambda in "
                              f"[0, 1]; got {self.clip_epsilon}, {self.gae_lambda}")
        if self.critic_loss not in ("l2", "smooth_l1", "l1"):
            raise ConfigError(f"algo.ppo.critic_loss must be l2, smooth_l1 or l1, got "
                              f"{self.critic_loss!r}")
        if self.max_grad_norm < 0 or self.max_ratio < 0:
            raise ConfigError(f"algo.ppo.max_grad_norm and max_ratio must be >= 0 (0: off); "
                              f"got {self.max_grad_norm}, {self.max_ratio}")


@dataclass
class AlgoConfig:
    """SAC hyper-parameters and the collection schedule (``conf/algo/``)."""

    name: str = "sac_cpu"
    lr: float = 3e-4
    batch_size: int = 256
    buffer_size: int = 1_000_000
    gamma: float = 0.99
    tau: float = 0.005
    init_alpha: float = 1.0
    total_frames: int = 2_000_000
    init_random_frames: int = 5_000
    frames_per_batch: int = 64
    utd_ratio: float = 1.0  # gradient updates per collected frame
    storage: str = "maps"  # replay storage: maps (uint8 egocentric maps) | packed (bit rasters)
    loss_function: str = "l2"  # Q regression loss of SACLoss: l2 | smooth_l1 | l1
    target_entropy: Optional[float] = None  # None: auto (-action dims)
    grad_clip: float = 0.0  # max gradient norm per optimiser; 0: none
    method: str = "sac"  # the learner: sac (cpp_rl.train.Trainer) | ppo (cpp_rl.ppo)
    # Sample efficiency (SAC). Prior data (RLPD, Ball et al. 2023): episodes of these registered
    # policies (zigzag, spiral, frontier), run in the training env before learning starts, in a
    # buffer of their own; each batch draws prior_ratio of its rows from it.
    prior: list[str] = field(default_factory=list)
    prior_frames: int = 0  # transitions of prior data in all (split evenly over ``prior``)
    prior_ratio: float = 0.5  # share of each batch drawn from the prior buffer (RLPD: 0.5)
    critic_layer_norm: bool = False  # LayerNorm after every hidden layer of the Q heads
    num_qvalue_nets: int = 2  # Q ensemble size (the target is the min over all of them)
    n_step: int = 1  # n-step returns (discounted sums of n rewards, bootstrapped gamma^n)
    ppo: PPOConfig = field(default_factory=lambda: PPOConfig())


@dataclass
class LoggerConfig:
    """Where metrics go (``conf/logger/``): csv | wandb | none. wandb is offline unless
    ``logger.mode=online``."""

    backend: str = "csv"
    project: str = "cpp_rl"
    mode: str = "offline"
    log_every_frames: int = 2_000  # training scalars at most this often


@dataclass
class TrainConfig:
    """Evaluation, checkpointing and resume of ``python -m cpp_rl.train``."""

    eval_every_frames: int = 50_000  # 0: only at the end
    eval_every_min: float = 0.0  # also evaluate every this many training minutes; 0: off
    eval_episodes: int = 4  # deterministic episodes from fixed starts (seeds seed + 10_000 + i)
    eval_max_steps: int = 0  # step limit of an evaluation episode; 0: env.max_steps
    checkpoint_every_min: float = 10.0
    checkpoint_every_frames: int = 0  # also checkpoint every this many frames; 0: off
    checkpoint_buffer: bool = True  # include the replay buffer (exact resume; large)
    resume: bool = True  # continue from <run dir>/checkpoint.pt when it exists
    # a fresh run whose networks start from another run's checkpoint.pt (same algo.method and
    # model; e.g. a fine-tune on another object or contact backend); optimisers, counters,
    # buffer and RNG start afresh. A run dir that holds a checkpoint resumes instead.
    init_from: Optional[str] = None
    # conf/object presets trained together in one batch (round robin over the envs), e.g. a
    # generalist: train.objects=[bowl1,bowl2,...]; empty: `object` alone. Evaluations run
    # train.eval_episodes starts on each of them.
    objects: List[str] = field(default_factory=list)
    max_minutes: float = 0.0  # stop (with a checkpoint) after this wall time; 0: no limit
    stop_at_frames: int = 0  # stop (with a checkpoint) at this frame count; 0: total_frames
    # torch intra-op threads; 0 (default): measured at the start of each run (an update's
    # forward and backward timed at 1 thread and at every core, the faster kept: on a shared
    # 2-core machine 2 threads were 0.6-0.8x the time of 1 when it was quiet and 2x when it was
    # loaded, so the machine's state decides); N: exactly N (1 for runs that must give the same
    # floats on any machine)
    threads: int = 0
    # threads of the env's numba kernels (cpp_rl/kernels/: maps, press, step); 0: the
    # default (CPP_RL_NUMBA_THREADS when set, else all cores). They run between the torch
    # updates, not alongside them.
    kernel_threads: int = 0
    progress: bool = True


# ---------------------------------------------------------------- planning (plan.py)
@dataclass
class PolicyConfig:
    """A registered policy and its options (``conf/policy/``; :mod:`cpp_rl.policies`)."""

    name: str = "zigzag"
    checkpoint: Optional[str] = None  # sac: the training checkpoint to load
    # sac: a shipped agent by name (cpp_rl/agents/manifest.json, `python -m cpp_rl.agents`
    # lists them: bowl1 ... bowl10, generalist); instead of policy.checkpoint
    agent: Optional[str] = None
    deterministic: bool = True  # sac: the mean action instead of a sample
    lane_spacing: Optional[float] = None  # zigzag / spiral: metres; None: from the sponge
    # zigzag / spiral: fraction of the swept width shared by two lanes; None: the object's
    # tuned value (object.baselines.<policy>.overlap), else 0.1 (cpp_rl.policies.base)
    overlap: Optional[float] = None
    step: Optional[float] = None  # between poses, in env.speed_unit; None: env.speed
    # zigzag / spiral: metres -> UV through this quantile of the map's local scale (metres per
    # UV unit) across the lanes, over the valid pixels: 0.5 median, 1.0 max (densest lanes)
    scale_quantile: float = 0.5
    end_margin: Optional[float] = None  # zigzag: lane ends' inset from the border (m); None:
    #   half the sponge's short edge x (1 - overlap)
    turns: str = "sharp"  # zigzag: sharp (turn in place at the corners) | arc (half circles)
    turn_step_deg: Optional[float] = None  # in-place turns (random: the omega bound), degrees a
    #   step; None: env.max_turn_deg
    # evaluation (cpp_rl.evaluate): stop at this coverage (1.0: baselines run their whole
    # plan), or after max_steps (None: env.max_steps, or the whole plan if it is longer)
    stop_coverage: float = 1.0
    max_steps: Optional[int] = None
    # sponge (SPONGE, Le et al. 2023; cpp_rl.policies.sponge), checked by SpongePolicy
    model_path: Optional[str] = None  # the PointNet file; None: $CPP_RL_CACHE/sponge/pointnet.pt
    sponge_points: int = 2048  # points of the ROI cloud to cover (pixels drawn uniformly)
    sponge_min_uncovered: int = 10  # stop predicting patches when fewer points remain
    # yaws tried per press point, evenly over [-90, 90) degrees; None: the object's tuned
    # value (object.baselines.sponge.sponge_yaws), else 6
    sponge_yaws: Optional[int] = None
    sponge_candidates: int = 4  # uncovered points tried per press (the largest gain is kept)
    sponge_max_presses: int = 200  # at most this many presses
    sponge_tsp: str = "lkh"  # the tour: lkh (LKH-3 via elkai) | local (2-opt + or-opt)
    sponge_turn_at_centres: bool = True  # heading=motion: turn in place to each press's yaw
    sponge_heading: str = "hold"  # hold (keep the tool's yaw between presses) | motion (face
    #   each move); checked by SpongePolicy
    sponge_yaw_tolerance: float = 0.1  # keep the last press's yaw unless a turn adds > 10 %
    sponge_turn_cost: float = 0.02  # heading=hold: the tour's cost of a turn, metres per radian
    sponge_steep_deg: Optional[float] = 20.0  # hold: a move sliding the sponge lengthwise where
    #   the surface tilts more than this faces its motion instead; None: every move holds
    sponge_plan_threshold: Optional[float] = None  # a point counts as covered in the plan at
    #   this predicted probability; None: the model's threshold (higher: smaller patches)

    def __post_init__(self) -> None:
        from cpp_rl.errors import ConfigError

        if self.overlap is not None and not 0.0 <= self.overlap < 1.0:
            raise ConfigError(f"policy.overlap must lie in [0, 1) (or null: the object's tuned "
                              f"value), got {self.overlap}")
        if not 0.0 <= self.scale_quantile <= 1.0:
            raise ConfigError(f"policy.scale_quantile must lie in [0, 1], got "
                              f"{self.scale_quantile}")
        if self.turns not in ("sharp", "arc"):
            raise ConfigError(f"policy.turns must be sharp or arc, got {self.turns}")
        if not 0.0 < self.stop_coverage <= 1.0:
            raise ConfigError(f"policy.stop_coverage must lie in (0, 1], got "
                              f"{self.stop_coverage}")
        for key in ("lane_spacing", "step", "end_margin", "turn_step_deg", "max_steps"):
            value = getattr(self, key)
            if value is not None and not value > 0:
                raise ConfigError(f"policy.{key} must be positive (or null), got {value}")


def robot_base(base: Any) -> list[float] | None:
    """``robot.base`` as ``[x, y, z, yaw_deg]``, or None for ``auto``; a clear error else."""
    from cpp_rl.errors import ConfigError

    raw = base
    if isinstance(base, str):
        if base.strip().lower() == "auto":
            return None
        base = base.strip("[]() ").split(",")
    try:
        out = [float(b) for b in base]
    except (TypeError, ValueError):
        out = []
    if len(out) != 4 or not all(math.isfinite(b) for b in out):
        raise ConfigError(f"robot.base must be auto or x,y,z,yaw_deg (metres, degrees), e.g. "
                          f"robot.base=[0.5,0,0,180]; got {raw!r}")
    return out


@dataclass
class RobotConfig:
    """The arm that executes a plan and how a pose counts as reachable (``robot.*``,
    :mod:`cpp_rl.reach`): dm_control's Kinova Jaco."""

    base: Any = "auto"  # auto | [x, y, z, yaw_deg]: the arm's base in the object's frame
    flange_offset: float = 0.10  # m: control point to the wrist flange, along the tool's -z
    pos_tol: float = 0.005  # m
    rot_tol_deg: float = 2.0
    # a joint's move between consecutive reachable poses beyond the tool's own turn (the wrist
    # follows that): more is a switch of IK branch
    max_joint_step_deg: float = 30.0
    ik_steps: int = 100  # damped least-squares iterations per try
    restarts: int = 4  # seeded random starts after the warm start and home
    search_radii: List[float] = field(default_factory=lambda: [0.3, 0.4, 0.5, 0.6])
    search_angles: int = 12  # base positions per ring
    search_poses: int = 64  # path poses each candidate base solves
    search_finalists: int = 3  # next-best bases solved on the whole path when the best misses

    def __post_init__(self) -> None:
        from cpp_rl.errors import ConfigError

        robot_base(self.base)
        for key in ("flange_offset", "pos_tol", "rot_tol_deg", "max_joint_step_deg"):
            value = getattr(self, key)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ConfigError(f"robot.{key} must be a positive number, got {value!r}")
        for key, least in (("ik_steps", 1), ("restarts", 0), ("search_angles", 1),
                           ("search_poses", 1), ("search_finalists", 0)):
            value = getattr(self, key)
            if not (isinstance(value, int) and value >= least):
                raise ConfigError(f"robot.{key} must be an integer >= {least}, got {value!r}")
        if not self.search_radii or min(self.search_radii) <= 0:
            raise ConfigError(f"robot.search_radii must be positive distances in metres, got "
                              f"{list(self.search_radii)!r}")


@dataclass
class Config:
    object: ObjectConfig = MISSING
    uv: UVConfig = field(default_factory=UVConfig)
    sponge: SpongeConfig = field(default_factory=SpongeConfig)
    contact: ContactConfig = field(default_factory=ContactConfig)
    env: EnvConfig = field(default_factory=EnvConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    algo: AlgoConfig = field(default_factory=AlgoConfig)
    logger: LoggerConfig = field(default_factory=LoggerConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    policy: PolicyConfig = field(default_factory=PolicyConfig)
    robot: RobotConfig = field(default_factory=RobotConfig)
    reach: bool = False  # cpp_rl.plan: also solve the path for the arm (cpp_rl.reach)
    path: Optional[str] = None  # cpp_rl.reach / cpp_rl.render video=: a plan's out= folder
    video: Optional[str] = None  # cpp_rl.render: play the plan in path= into this MP4 or GIF
    device: str = "auto"  # auto (CUDA when present) | cpu | cuda | cuda:N
    data_dir: Optional[str] = None  # SPONGE meshes; None: $CPP_RL_DATA or ~/.cache/cpp_rl/...
    cache_dir: Optional[str] = None  # None: $CPP_RL_CACHE or ~/.cache/cpp_rl/geometry
    use_cache: bool = True
    out: str = "outputs/inspect"
    seed: int = 0


def register_configs() -> None:
    """Register the schema with Hydra's ConfigStore (``conf/config.yaml`` extends it)."""
    cs = ConfigStore.instance()
    cs.store(name="base_config", node=Config)


register_configs()


def known_objects() -> list[str]:
    """Names of the objects in ``conf/object/``: bowl1 ... bowl10 in order, then the rest."""
    import re

    def key(name: str) -> tuple:
        m = re.fullmatch(r"bowl(\d+)", name)
        return (0, int(m.group(1)), "") if m else (1, 0, name)

    return sorted((p.stem for p in (CONF_DIR / "object").glob("*.yaml")), key=key)


def object_preset(name: str) -> ObjectConfig:
    """The object of ``conf/object/<name>.yaml`` (as ``object=<name>`` composes it), or a
    :class:`ConfigError` listing the known ones."""
    from omegaconf import OmegaConf

    from cpp_rl.errors import ConfigError

    path = CONF_DIR / "object" / f"{name}.yaml"
    if not path.is_file():
        raise ConfigError(f"unknown object '{name}'; known objects: {', '.join(known_objects())}")
    return OmegaConf.to_object(OmegaConf.merge(OmegaConf.structured(ObjectConfig),
                                               OmegaConf.load(path)))


def to_container(node: Any) -> Any:
    """A plain, JSON-able copy of a config node (enums as their values)."""
    import dataclasses

    from omegaconf import OmegaConf

    if dataclasses.is_dataclass(node):
        node = OmegaConf.structured(node)
    return OmegaConf.to_container(node, resolve=True, enum_to_str=True)


def explain_compose_error(err: BaseException, overrides: Sequence[str]) -> str:
    """One line for a Hydra/OmegaConf composition error: the unknown object, group option, key
    or value it names, and the fix."""
    import re

    text = " ".join(str(err).split())
    cause = err.__cause__ or err.__context__
    cause_text = " ".join(str(cause).split()) if cause else ""
    m = re.search(r"Could not find '([\w/]+)/(\S+?)'", text)
    if m and m.group(1) == "object":
        return (f"unknown object '{m.group(2)}'; known objects: {', '.join(known_objects())} "
                f"(or object=mesh object.path=FILE for your own mesh)")
    if m:
        group = CONF_DIR / m.group(1)
        options = sorted(p.stem for p in group.glob("*.yaml")) if group.is_dir() else []
        return f"unknown {m.group(1)} '{m.group(2)}'; known: {', '.join(options) or 'none'}"
    both = text + " " + cause_text
    m = re.search(r"Key '([^']+)' (?:is )?not in (?:struct|'(\w+)')", both)
    if m:
        full = re.search(r"full_key: (\S+)", both)
        key = full.group(1) if full else m.group(1)
        return (f"unknown config key '{key}'; check its spelling "
                f"(list every key with: --cfg job)")
    m = re.search(r"Invalid value '([^']*)', expected one of \[([^\]]*)\]", both)
    if m:
        full = re.search(r"full_key: (\S+)", both)
        return (f"invalid value '{m.group(1)}' for {full.group(1) if full else 'a key'}; "
                f"use one of {m.group(2)}")
    m = re.search(r"Value '([^']*)' (?:of type '[^']*' )?could not be converted to (\w+)", both)
    if m:
        full = re.search(r"full_key: (\S+)", both)
        return (f"invalid value '{m.group(1)}' for {full.group(1) if full else 'a key'}; "
                f"it must be of type {m.group(2)}")
    first = (text.split(". ")[0] or cause_text)[:300]
    return f"invalid configuration: {first}; check the overrides {' '.join(overrides)}"


def compose(overrides: Sequence[str] = (), config_name: str = "config") -> Config:
    """The typed config of ``conf/<config_name>.yaml`` with Hydra ``overrides``, composed as the
    command line composes it (the ``hydra`` node left out).

    Parameters
    ----------
    overrides : sequence of str
        Hydra overrides, e.g. ``["object=bowl3", "contact=mujoco", "env.num_envs=8"]``.
    config_name : str
        A primary config in ``conf/``: ``config`` (inspect, render), ``train`` or ``plan``.

    Returns
    -------
    Config
        The structured object (enums, lists, the schema's checks run).

    Raises
    ------
    ConfigError
        With one line naming the unknown object, group option, key or value and the fix, or the
        schema's own message for a value out of range.
    """
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra
    from omegaconf import OmegaConf

    from cpp_rl.errors import ConfigError, CppRLError

    overrides = list(overrides)
    gh = GlobalHydra.instance()
    outer = gh.hydra if gh.is_initialized() else None  # a running Hydra app: set it aside
    gh.clear()
    try:
        with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
            return OmegaConf.to_object(hydra_compose(config_name=config_name,
                                                     overrides=overrides))
    except CppRLError:
        raise
    except Exception as err:  # hydra and omegaconf raise many exception types
        raise ConfigError(explain_compose_error(err, overrides)) from err
    finally:
        if outer is not None:
            GlobalHydra.instance().clear()
            GlobalHydra.instance().initialize(outer)
