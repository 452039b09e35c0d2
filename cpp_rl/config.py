"""Structured configs: the schema behind ``conf/``.

Every YAML file in ``conf/`` is merged into these dataclasses when Hydra composes the config, so
an unknown key or a value of the wrong type or outside an enum fails at once, before any work.
Units: metres and radians inside the code; degrees only where a key says ``_deg``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path
from typing import Any, Dict, List, Optional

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


@dataclass
class UVConfig:
    """The UV map and its raster."""

    boundary: Boundary = Boundary.square
    resolution: int = 128
    supersample: int = 4
    snap_corners: bool = False
    weights: Weights = Weights.cotangent


@dataclass
class Config:
    object: ObjectConfig = MISSING
    uv: UVConfig = field(default_factory=UVConfig)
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


def to_container(node: Any) -> Any:
    """A plain, JSON-able copy of a config node (enums as their values)."""
    import dataclasses

    from omegaconf import OmegaConf

    if dataclasses.is_dataclass(node):
        node = OmegaConf.structured(node)
    return OmegaConf.to_container(node, resolve=True, enum_to_str=True)
