"""Object catalog, up-axis handling, and the on-disk cache."""

from __future__ import annotations

import numpy as np
import pytest

from cpp_rl import data
from cpp_rl.config import known_objects
from cpp_rl.errors import ConfigError, DataMissingError
from cpp_rl.geometry.objects import build_geometry, check_object_name, load_object_mesh
from tests.conftest import compose_cfg, needs_sponge, sponge_dir


def test_catalog_lists_sponge_and_procedural_objects():
    names = known_objects()
    assert [f"bowl{i}" for i in range(1, 11)] == sorted(
        (n for n in names if n[4:].isdigit()), key=lambda n: int(n[4:]))
    for n in ("bowl_procedural", "plate", "saddle", "wavy", "car_door", "window", "torso_back",
              "mesh"):
        assert n in names
    with pytest.raises(ConfigError, match="known objects: bowl1"):
        check_object_name("bowl0")


def test_sponge_objects_follow_the_readme_order():
    readme = (sponge_dir() or data.default_data_dir()) / "README.md"
    if not readme.is_file():
        pytest.skip("SPONGE README not available")
    rows = [line.split("|") for line in readme.read_text().splitlines()
            if line.startswith("| ") and line.split("|")[1].strip().isdigit()]
    order = {int(r[1]): r[2].strip() for r in rows}
    for entry in data.SPONGE_FILES:
        if entry.index is not None:
            assert order[entry.index] == entry.file
            assert compose_cfg(f"object={entry.name}").object.up_axis == "+y"


@needs_sponge
def test_sponge_mesh_is_rotated_to_z_up_and_recentred():
    cfg = compose_cfg("object=bowl1")
    V, _ = load_object_mesh(cfg.object, cfg.data_dir)
    ext = np.ptp(V, axis=0)
    np.testing.assert_allclose(ext, [0.161, 0.161, 0.055], atol=2e-3)  # README: x, y(up), z
    assert V[:, 2].min() == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose((V.min(0) + V.max(0))[:2] / 2, 0, atol=1e-12)


def test_missing_data_names_path_and_command(tmp_path):
    cfg = compose_cfg("object=bowl5", f"data_dir={tmp_path}")
    with pytest.raises(DataMissingError) as err:
        load_object_mesh(cfg.object, cfg.data_dir)
    msg = str(err.value)
    assert str(tmp_path / "bowl_b_shapenet.obj") in msg
    assert "python -m cpp_rl.data download" in msg and "\n" not in msg


def test_geometry_cache_hits_and_keys(tmp_path):
    cfg = compose_cfg("object=wavy", "uv.resolution=64")
    first = build_geometry(cfg.object, cfg.uv, cache_dir=str(tmp_path))
    second = build_geometry(cfg.object, cfg.uv, cache_dir=str(tmp_path))
    assert not first.info["cached"] and second.info["cached"]
    np.testing.assert_array_equal(first.uvmap.uv, second.uvmap.uv)
    np.testing.assert_array_equal(first.raster.area, second.raster.area)
    np.testing.assert_array_equal(first.mesh_face, second.mesh_face)
    assert len(list((tmp_path / "geometry").glob("map-*.npz"))) == 1
    # a different boundary or parameter is a different entry
    other = compose_cfg("object=wavy", "uv.resolution=64", "uv=disk")
    assert not build_geometry(other.object, other.uv, cache_dir=str(tmp_path)).info["cached"]
    changed = compose_cfg("object=wavy", "uv.resolution=64", "object.params.amplitude=0.02")
    assert not build_geometry(changed.object, changed.uv, cache_dir=str(tmp_path)).info["cached"]
    assert len(list((tmp_path / "geometry").glob("map-*.npz"))) == 3


def test_build_is_deterministic():
    cfg = compose_cfg("object=torso_back", "uv.resolution=64")
    a = build_geometry(cfg.object, cfg.uv, use_cache=False)
    b = build_geometry(cfg.object, cfg.uv, use_cache=False)
    np.testing.assert_array_equal(a.uvmap.uv, b.uvmap.uv)
    np.testing.assert_array_equal(a.raster.position, b.raster.position)
