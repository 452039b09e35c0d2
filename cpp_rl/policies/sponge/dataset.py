"""Contact-patch data for the SPONGE predictor, generated with the MuJoCo sponge.

A *press* is one still press of the simulation of record (:class:`cpp_rl.sim.wiping.WipingTask`:
the sponge approaches, settles ``contact.settle_time`` and is held one control step) at a UV pose
``(u, v, yaw)``; its label is the set of raster pixels the sponge touched. Press points are
uniform over the ROI's valid (non-hole) pixels, yaws uniform in [-90, 90) degrees (SPONGE's
range; the rectangle is symmetric under a half turn). Presses whose stability guard fired
(``task.failure``) are kept in the file with their cause but never used.

A *sample* is the press seen as SPONGE's network sees it: the ROI's point cloud (raster pixel
centres, their 3D points and normals) within ``radius`` of the press point S, expressed in the
press's tool frame (x along the long edge, y along the heading, z into the surface; origin S;
:func:`cpp_rl.geometry.frames.tool_frames`), plus a per-press condition vector (gravity's
direction in the tool frame and SPONGE's sin / cos of the yaw). The crop makes the problem
local (the sponge touches nothing farther than ~7 cm from S); :attr:`Samples.inside` reports how
much of each patch lies inside it.

Files: ``<cache>/sponge/presses-<object>-<key>.npz``, ``key`` hashing the object and UV configs,
the seed and the press's physics (the sponge and contact configs, :func:`physics_settings`: a
force press and a position press, or two sponges, never share a file); written atomically every
``save_every`` presses, so an interrupted run resumes where it stopped. The hash of the
simulation's sources (:func:`sim_version`) is stored in the file, not in the key (a re-run costs
minutes and most source edits leave a still press as it is): a file made by other sources is
used with a warning; ``generate --fresh`` re-simulates.
"""

from __future__ import annotations

import json
import logging
import time
import zlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from cpp_rl.errors import CppRLError
from cpp_rl.geometry.frames import tool_frames
from cpp_rl.geometry.objects import Geometry, build_geometry
from cpp_rl.geometry.raster import pixel_centers
from cpp_rl.io import cache_root, digest, save_npz_atomic

log = logging.getLogger(__name__)

# SPONGE objects whose still presses are stable in our simulation (the sponge folds in the
# floor-to-wall crease of bowl1, 4 and 6).
TRAIN_OBJECTS = ("bowl2", "bowl3", "bowl5", "bowl7", "bowl10")
HELD_OUT_OBJECTS = ("bowl8",)
CROP_RADIUS = 0.08  # m: the local cloud around the press point (the sponge reaches ~6.5 cm)
XYZ_SCALE = 0.05  # m: tool-frame coordinates are divided by this for the network
NUM_FEATURES = 6  # per point: xyz (tool frame, scaled), normal (tool frame)
NUM_COND = 5  # per press: gravity direction in the tool frame (3), sin and cos of the yaw


def sponge_cache(cache_dir: str | Path | None = None) -> Path:
    """The folder of the SPONGE data and model: ``<cache>/sponge``."""
    return cache_root(cache_dir) / "sponge"


def sim_version() -> str:
    """Hash of the simulation's sources (a changed simulation invalidates the presses)."""
    import cpp_rl.sim

    folder = Path(cpp_rl.sim.__file__).parent
    return digest(*[p.read_bytes() for p in sorted(folder.glob("*.py"))])


def press_poses(geometry: Geometry, n: int, seed: int, block: int = 0) -> np.ndarray:
    """``n`` random press poses (n, 3) ``(u, v, yaw)``: a uniform valid, non-hole pixel, a
    uniform point inside it, a yaw uniform in [-pi/2, pi/2). Deterministic in ``seed``, the
    object's name and ``block`` (the index of the first pose when a cached set is extended:
    an independent stream, so that extending never changes the poses already pressed)."""
    r = geometry.raster
    R = r.resolution
    key = [seed, zlib.crc32(geometry.name.encode())] + ([block] if block else [])
    rng = np.random.default_rng(key)
    ok = np.flatnonzero((r.valid & ~r.hole).ravel())
    if len(ok) == 0:
        raise CppRLError(f"object '{geometry.name}' has no valid pixel to press; check its ROI")
    pick = rng.choice(ok, size=n)
    uv = pixel_centers(R).reshape(-1, 2)[pick] + rng.uniform(-1.0, 1.0, (n, 2)) / R
    yaw = rng.uniform(-np.pi / 2, np.pi / 2, n)
    return np.c_[np.clip(uv, -1.0, 1.0), yaw]


@dataclass
class PressSet:
    """The presses of one object.

    Attributes
    ----------
    name : str
        The object.
    poses : (M, 3) float
        ``(u, v, yaw)`` of each press (radians).
    touched : (M, R, R) bool
        Pixels the sponge touched (row = v, column = u).
    failure : (M,) str
        The stability guard's cause, ``""`` for a sane press.
    seconds : float
        Simulation time spent on these presses (wall clock, all runs).
    """

    name: str
    poses: np.ndarray
    touched: np.ndarray
    failure: np.ndarray
    seconds: float = 0.0
    sim: str = ""
    config: str = "{}"  # JSON: the sponge and contact configs the presses were made with
    planned: np.ndarray | None = None  # (P, 3) every pose planned so far (P >= M); None: poses

    @property
    def ok(self) -> np.ndarray:
        """(M,) bool: presses without a stability failure."""
        return self.failure == ""

    def save(self, path: Path) -> None:
        M, R = len(self.poses), self.touched.shape[-1] if len(self.touched) else 0
        save_npz_atomic(path, name=np.array(self.name), poses=self.poses,
                        touched=np.packbits(self.touched.reshape(M, -1), axis=1),
                        resolution=np.array(R), failure=self.failure.astype(str),
                        seconds=np.array(self.seconds), sim=np.array(self.sim),
                        config=np.array(self.config),
                        planned=self.poses if self.planned is None else self.planned)

    @classmethod
    def load(cls, path: Path) -> PressSet:
        z = np.load(path)
        M, R = len(z["poses"]), int(z["resolution"])
        touched = np.unpackbits(z["touched"], axis=1, count=R * R).astype(bool).reshape(M, R, R)
        return cls(str(z["name"]), z["poses"], touched, z["failure"].astype(str),
                   float(z["seconds"]), str(z["sim"]) if "sim" in z else "",
                   str(z["config"]) if "config" in z else "{}",
                   z.get("planned", None))


def physics_settings(cfg) -> str:
    """JSON of the flattened sponge and contact configs (``sponge.young``, ...) that a MuJoCo
    press reads (the backend's name, the flex backends' node and a config's deprecated name do
    not change it: the presses are always MuJoCo's)."""
    from cpp_rl.config import to_container

    flat = {f"sponge.{k}": v for k, v in to_container(cfg.sponge).items()}
    flat.update({f"contact.{k}": v for k, v in to_container(cfg.contact).items()
                 if k not in ("backend", "flex", "deprecated_name")})
    return json.dumps(flat, sort_keys=True)


def press_file(cfg, seed: int, cache_dir: str | Path | None = None) -> Path:
    """Where the presses of ``cfg.object`` with ``seed`` and ``cfg``'s press physics
    (:func:`physics_settings`) are cached (the object's ``baselines`` settings, which only the
    lane planners read, are not in the key)."""
    from cpp_rl.config import to_container

    obj = {k: v for k, v in to_container(cfg.object).items() if k != "baselines"}
    key = digest(seed, obj, to_container(cfg.uv), cfg.seed, physics_settings(cfg))
    return sponge_cache(cache_dir) / f"presses-{cfg.object.name}-{key}.npz"


def load_object(name: str, overrides: Sequence[str] = ()) -> tuple:
    """``(cfg, geometry)`` of object ``name``: the typed config with the Hydra ``overrides``
    (:func:`cpp_rl.config.compose`) and the object's geometry."""
    from cpp_rl.config import compose

    cfg = compose([f"object={name}", *overrides])
    return cfg, build_geometry(cfg.object, cfg.uv, cfg.data_dir, cfg.cache_dir, cfg.use_cache)


def generate_presses(cfg, geometry: Geometry, n: int, seed: int = 0,
                     cache_dir: str | Path | None = None, save_every: int = 10,
                     progress: Callable[[int], None] | None = None,
                     fresh: bool = False, simulate: bool = True) -> PressSet:
    """Still-press the MuJoCo sponge at ``n`` poses of :func:`press_poses` (cached, resumable).

    Parameters
    ----------
    cfg : Config
        Composed config of the object (its ``object``, ``uv``, ``sponge``, ``contact``).
    geometry : Geometry
        ``build_geometry`` of ``cfg``.
    n : int
        Presses wanted (sane or not: failed ones are kept, flagged).
    progress : callable, optional
        Called with the number of presses just simulated (a progress bar's ``update``).
    fresh : bool
        Ignore (and overwrite) a cached file.
    simulate : bool
        False: only load; missing presses raise :class:`CppRLError` naming the command.
    """
    path = press_file(cfg, seed, cache_dir)
    R = geometry.raster.resolution
    version, settings = sim_version(), physics_settings(cfg)
    done = PressSet.load(path) if path.is_file() and not fresh else None
    if done is not None and done.sim != version:
        log.warning("%s was simulated with other cpp_rl/sim sources (%s, now %s); using it "
                    "anyway (generate --fresh re-simulates)", path, done.sim or "?", version)
        version = done.sim
    # The poses: those planned by the run that made the file (an interrupted run resumes on its
    # own list), extended by a new block if more are asked for.
    planned = press_poses(geometry, n, seed) if done is None else (
        done.poses if done.planned is None else done.planned)
    if len(planned) < n:
        planned = np.vstack([planned, press_poses(geometry, n - len(planned), seed,
                                                  block=len(planned))])
    poses = planned[:n]
    have = 0 if done is None else min(len(done.poses), n)
    if have < n and not simulate:
        raise CppRLError(f"{cfg.object.name}: {have} of {n} presses are cached in {path} for "
                         f"this config; simulate them first: python -m cpp_rl.policies.sponge "
                         f"generate --objects {cfg.object.name} --held-out --presses {n} "
                         f"--seed {seed} (with the same overrides)")
    touched = np.zeros((n, R, R), bool)
    failure = np.full(n, "", dtype=object)
    seconds = 0.0 if done is None else done.seconds
    if have:
        touched[:have], failure[:have] = done.touched[:have], done.failure[:have]
    env = None
    for i in range(have, n):
        if env is None:
            from cpp_rl.sim.build import make_environment, still_press

            env = make_environment(cfg, geometry, start=poses[i])

        t0 = time.perf_counter()
        touched[i], failure[i] = still_press(env, poses[i])
        seconds += time.perf_counter() - t0
        if progress is not None:
            progress(1)
        if (i + 1) % save_every == 0 or i + 1 == n:
            PressSet(cfg.object.name, poses[:i + 1], touched[:i + 1],
                     failure[:i + 1].astype(str), seconds, version, settings,
                     planned).save(path)
    return PressSet(cfg.object.name, poses, touched, failure.astype(str), seconds, version,
                    settings)


# --------------------------------------------------------------------------- point clouds


class ObjectCloud:
    """The ROI of one object as a point cloud: its valid, non-hole raster pixels.

    Parameters
    ----------
    geometry : Geometry
    pixels : (P,) int, optional
        Flat raster indices to use (default: every valid, non-hole pixel).

    Attributes
    ----------
    pixels : (P,) int
        Flat raster index of each point.
    position, normal : (P, 3) float
        3D point (m) and unit normal.
    area : (P,) float
        The pixel's 3D area (m^2).
    """

    def __init__(self, geometry: Geometry, pixels: np.ndarray | None = None) -> None:
        r = geometry.raster
        self.geometry = geometry
        if pixels is None:
            pixels = np.flatnonzero((r.valid & ~r.hole).ravel())
        self.pixels = np.asarray(pixels, np.int64)
        self.position = r.position.reshape(-1, 3)[self.pixels]
        self.normal = r.normal.reshape(-1, 3)[self.pixels]
        self.area = r.area.ravel()[self.pixels]
        self.tree = cKDTree(self.position)

    def __len__(self) -> int:
        return len(self.pixels)

    def local(self, poses: np.ndarray, radius: float = CROP_RADIUS
              ) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """SPONGE's input for each press pose.

        Parameters
        ----------
        poses : (N, 3) float
            ``(u, v, yaw)``.
        radius : float
            Crop radius (m) around the press point S(u, v).

        Returns
        -------
        list of N ``(index, features, cond)``
            ``index`` (k,) int into this cloud's points (those within ``radius`` of S);
            ``features`` (k, 6) float32 (tool-frame xyz / XYZ_SCALE, tool-frame normal);
            ``cond`` (5,) float32 (gravity's direction in the tool frame, sin, cos of the yaw).
        """
        poses = np.asarray(poses, np.float64).reshape(-1, 3)
        uvmap = self.geometry.uvmap
        S = uvmap.point(poses[:, :2])
        T = tool_frames(uvmap, poses[:, :2], poses[:, 2])  # (N, 3, 3) columns x, y, z
        out = []
        for s, t, yaw, idx in zip(S, T, poses[:, 2], self.tree.query_ball_point(S, radius)):
            idx = np.asarray(sorted(idx), np.int64)
            xyz = (self.position[idx] - s) @ t / XYZ_SCALE
            nrm = self.normal[idx] @ t
            cond = np.r_[np.array([0.0, 0.0, -1.0]) @ t, np.sin(yaw), np.cos(yaw)]
            out.append((idx, np.hstack([xyz, nrm]).astype(np.float32), cond.astype(np.float32)))
        return out


@dataclass
class Samples:
    """Labelled local clouds of many presses (variable sizes), ready for training.

    Attributes
    ----------
    features : list of (k_i, 6) float32
    cond : (N, 5) float32
    labels : list of (k_i,) bool
        Whether the point's pixel was touched.
    area : list of (k_i,) float
        Pixel areas (m^2), for area-weighted IoU.
    objects : (N,) str
    inside : (N,) float
        Fraction of each patch's touched area inside the crop (1 when the crop holds it all).
    """

    features: list
    cond: np.ndarray
    labels: list
    area: list
    objects: np.ndarray
    inside: np.ndarray

    def __len__(self) -> int:
        return len(self.features)

    def subset(self, mask: np.ndarray) -> Samples:
        idx = np.flatnonzero(mask)
        return Samples([self.features[i] for i in idx], self.cond[idx],
                       [self.labels[i] for i in idx], [self.area[i] for i in idx],
                       self.objects[idx], self.inside[idx])

    @property
    def positive_fraction(self) -> float:
        """Fraction of all points labelled touched."""
        n = sum(len(lab) for lab in self.labels)
        return float(sum(lab.sum() for lab in self.labels) / max(n, 1))


def make_samples(geometry: Geometry, poses: np.ndarray, touched: np.ndarray,
                 radius: float = CROP_RADIUS) -> Samples:
    """Samples of presses at ``poses`` (N, 3) with touched masks ``touched`` (N, R, R) bool."""
    cloud = ObjectCloud(geometry)
    area_all = geometry.raster.area.ravel()
    feats, labels, areas, inside = [], [], [], []
    local = cloud.local(poses, radius)
    for (idx, f, _), mask in zip(local, touched.reshape(len(poses), -1)):
        lab = mask[cloud.pixels[idx]]
        feats.append(f)
        labels.append(lab)
        areas.append(cloud.area[idx])
        total = float(area_all[mask].sum())
        inside.append(float(cloud.area[idx][lab].sum()) / total if total > 0 else 1.0)
    cond = np.stack([c for _, _, c in local]) if local else np.zeros((0, NUM_COND), np.float32)
    return Samples(feats, cond, labels, areas, np.array([geometry.name] * len(poses)),
                   np.array(inside))


def concat_samples(parts: Sequence[Samples]) -> Samples:
    """One :class:`Samples` of several."""
    def chain(attr: str) -> list:
        return [x for p in parts for x in getattr(p, attr)]

    return Samples(chain("features"), np.concatenate([p.cond for p in parts]),
                   chain("labels"), chain("area"),
                   np.concatenate([p.objects for p in parts]),
                   np.concatenate([p.inside for p in parts]))
