"""The object catalog and the geometry pipeline with its on-disk cache.

``build_geometry(object_cfg, uv_cfg)`` turns any catalog entry (a SPONGE mesh, a procedural
shape or a user mesh) into a :class:`Geometry`: the cleaned mesh, the region of interest as a
disk, its harmonic UV map and the UV raster. Maps and rasters are cached on disk under a hash of
the mesh bytes and every config value that changes them.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from cpp_rl import data
from cpp_rl.config import ObjectConfig, UVConfig, known_objects, to_container
from cpp_rl.errors import ConfigError, ROIError
from cpp_rl.geometry.mesh import (
    Mesh,
    check_finite,
    clean_mesh,
    load_mesh,
    region_of_interest,
    up_axis_rotation,
)
from cpp_rl.geometry.procedural import build_procedural
from cpp_rl.geometry.raster import UVRaster
from cpp_rl.geometry.uv import UVMap, harmonic_map
from cpp_rl.io import cache_root, digest, save_npz_atomic

log = logging.getLogger(__name__)

CACHE_VERSION = 1  # bump when the pipeline's output changes


@dataclass
class Geometry:
    """Everything the rest of the pipeline needs to know about one object.

    Attributes
    ----------
    name : str
    mesh : Mesh
        The whole cleaned object (metres, +Z up), faces wound towards the ROI's viewer.
    uvmap : UVMap
        The ROI disk (holes filled) and its UV coordinates.
    mesh_face : (m,) int
        For each UV map face, the index of the :attr:`mesh` face it lies in (-1: hole filling).
    raster : UVRaster
    info : dict
        Summary figures (``uv.json``).
    """

    name: str
    mesh: Mesh
    uvmap: UVMap
    mesh_face: np.ndarray
    raster: UVRaster
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def roi_mask(self) -> np.ndarray:
        """(faces of :attr:`mesh`,) bool: the faces in the region of interest."""
        mask = np.zeros(len(self.mesh.faces), bool)
        mask[self.mesh_face[self.mesh_face >= 0]] = True
        return mask


def load_object_mesh(cfg: ObjectConfig, data_dir: str | None = None
                     ) -> tuple[np.ndarray, np.ndarray]:
    """The object's raw triangles in metres, +Z up (before cleaning). (n, 3), (m, 3)."""
    source = getattr(cfg.source, "value", cfg.source)
    if source == "sponge":
        V, F = load_mesh(data.data_file(cfg.name, data_dir))
    elif source == "procedural":
        if not cfg.shape:
            raise ConfigError(f"object '{cfg.name}' is procedural but has no object.shape")
        V, F = build_procedural(cfg.shape, dict(cfg.params))
    elif source == "mesh":
        if not cfg.path:
            raise ConfigError("object=mesh needs the mesh file: add object.path=FILE "
                              "(OBJ, STL, PLY or OFF)")
        V, F = load_mesh(cfg.path)
    else:  # the enum makes this unreachable from a composed config
        raise ConfigError(f"unknown object source '{source}'; use sponge, procedural or mesh")
    if not (np.isfinite(cfg.scale) and cfg.scale > 0):
        raise ConfigError(f"object.scale must be a positive number, got {cfg.scale}")
    V = (V * float(cfg.scale)) @ up_axis_rotation(cfg.up_axis).T
    if cfg.recenter:
        lo, hi = V.min(axis=0), V.max(axis=0)
        V = V - np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2]])
    check_finite(V, f"object '{cfg.name}'")
    return V, F


def _face_mask(cfg: ObjectConfig) -> np.ndarray | None:
    if cfg.roi.mask_path is None:
        return None
    p = Path(cfg.roi.mask_path).expanduser()
    if not p.is_file():
        raise ROIError(f"ROI mask file not found: {p}; check object.roi.mask_path")
    return np.load(p)


def build_geometry(obj: ObjectConfig, uv: UVConfig, data_dir: str | None = None,
                   cache_dir: str | None = None, use_cache: bool = True) -> Geometry:
    """Build (or load from the cache) the geometry of one object. See the module docstring."""
    t0 = time.perf_counter()
    V, F = load_object_mesh(obj, data_dir)
    mask = _face_mask(obj)
    obj_c, uv_c = to_container(obj), to_container(uv)
    # what does not shape the mesh or its map: names, and the baselines' tuned settings
    geometry_keys = {k: v for k, v in obj_c.items()
                     if k not in ("name", "description", "path", "baselines", "reach_mask",
                                  "reach_base")}
    map_key = digest(CACHE_VERSION, V, F, mask if mask is not None else 0, geometry_keys,
                     {k: uv_c[k] for k in ("boundary", "snap_corners", "weights")})
    raster_key = digest(map_key, uv_c["resolution"], uv_c["supersample"])
    folder = cache_root(cache_dir) / "geometry"
    map_file, raster_file = folder / f"map-{map_key}.npz", folder / f"raster-{raster_key}.npz"
    cached = use_cache and map_file.is_file()
    timings: dict[str, float] = {}
    if cached:
        z = np.load(map_file, allow_pickle=False)
        mesh = Mesh(z["mesh_vertices"], z["mesh_faces"], z["mesh_origin"])
        uvmap = UVMap.load(map_file)
        mesh_face, roi_method = z["mesh_face"], str(z["roi_method"])
    else:
        t = time.perf_counter()
        mesh = clean_mesh(V, F, obj.max_edge_length)
        timings["clean_s"] = time.perf_counter() - t
        t = time.perf_counter()
        mesh, disk, roi_method = region_of_interest(
            mesh, mode=obj.roi.mode.value, view_dir=list(obj.roi.view_dir),
            cone_deg=obj.roi.cone_deg, method=obj.roi.method.value,
            max_edge_length=obj.max_edge_length, face_mask=mask,
            bbox_min=None if obj.roi.bbox_min is None else list(obj.roi.bbox_min),
            bbox_max=None if obj.roi.bbox_max is None else list(obj.roi.bbox_max))
        timings["roi_s"] = time.perf_counter() - t
        t = time.perf_counter()
        uvmap = harmonic_map(disk, uv.boundary.value, uv.weights.value, uv.snap_corners,
                             view_dir=list(obj.roi.view_dir))
        timings["map_s"] = time.perf_counter() - t
        mesh_face = disk.mesh_face
        if use_cache:
            save_npz_atomic(map_file, **uvmap.arrays(), mesh_vertices=mesh.vertices, mesh_faces=mesh.faces,
                            mesh_origin=mesh.face_origin, mesh_face=mesh_face,
                            roi_method=np.array(roi_method))
    t = time.perf_counter()
    if use_cache and raster_file.is_file():
        raster = UVRaster.load(raster_file)
    else:
        raster = UVRaster.build(uvmap, uv.resolution, uv.supersample)
        timings["raster_s"] = time.perf_counter() - t
        if use_cache:
            save_npz_atomic(raster_file, **raster.arrays())
    ratio = uvmap.area_ratio()
    n_holes = _count_holes(uvmap)
    info = {
        "object": obj.name,
        "source": obj_c["source"],
        "boundary": uvmap.shape,
        "resolution": raster.resolution,
        "n_vertices": int(len(mesh.vertices)),
        "n_faces": int(len(mesh.faces)),
        "roi_faces": int((mesh_face >= 0).sum()),
        "roi_method": roi_method,
        "roi_area_m2": uvmap.roi_area,
        "n_boundary_loops": 1 + n_holes,
        "n_holes": n_holes,
        "n_flipped": int(uvmap.n_flipped),
        "area_ratio_min": float(ratio.min()),
        "area_ratio_median": float(np.median(ratio)),
        "area_ratio_max": float(ratio.max()),
        "weights": uvmap.weights,
        "cotangent_flips": int(uvmap.cotangent_flips),
        "raster_area_m2": float(raster.area.sum()),
        "hole_pixels": int(raster.hole.sum()),
        "valid_pixels": int(raster.valid.sum()),
        "cached": bool(cached),
        **{k: round(v, 4) for k, v in timings.items()},
        "build_seconds": time.perf_counter() - t0,
    }
    geometry = Geometry(obj.name, mesh, uvmap, mesh_face, raster, info)
    if obj.reach_mask:  # beyond the map: the pixels the arm cannot reach, pre-covered
        from cpp_rl.config import RobotConfig
        from cpp_rl.reach import apply_reach_mask

        geometry = apply_reach_mask(geometry, RobotConfig(base=obj.reach_base))
    return geometry


def _count_holes(uvmap: UVMap) -> int:
    """Number of filled holes: connected components of the virtual faces."""
    import igl

    if not uvmap.virtual.any():
        return 0
    n, _ = igl.facet_components(uvmap.faces[uvmap.virtual])
    return int(n)


def check_object_name(name: str) -> None:
    """Raise a :class:`ConfigError` listing the known objects if ``name`` is not one."""
    names = known_objects()
    if name not in names:
        raise ConfigError(f"unknown object '{name}'; known objects: {', '.join(names)} "
                          f"(or object=mesh object.path=FILE for your own mesh)")
