"""The inspect command: outputs, and one clear line for every kind of bad input."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

from tests.conftest import REPO

REQUIRED = ["n_vertices", "n_faces", "roi_area_m2", "n_boundary_loops", "n_holes", "n_flipped",
            "area_ratio_min", "area_ratio_median", "area_ratio_max", "weights", "build_seconds"]


def inspect(*args: str, cwd: Path = REPO) -> subprocess.CompletedProcess:
    env = dict(os.environ, MPLBACKEND="Agg")
    return subprocess.run([sys.executable, "-m", "cpp_rl.inspect", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=300)


def test_inspect_writes_figure_and_summary(tmp_path):
    out = tmp_path / "run"
    res = inspect("object=car_door", "uv.boundary=disk", f"out={out}")
    assert res.returncode == 0, res.stderr
    info = json.loads((out / "uv.json").read_text())
    assert set(REQUIRED) <= set(info)
    assert info["n_holes"] == 1 and info["n_boundary_loops"] == 2 and info["n_flipped"] == 0
    assert info["weights"] in ("cotangent", "uniform") and info["boundary"] == "disk"
    png = (out / "uv.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 20_000
    assert sorted(p.name for p in out.iterdir()) == ["uv.json", "uv.png"]
    assert not list(tmp_path.rglob(".cpp_rl-tmp-*"))  # no temporary folder left behind


def test_user_mesh_in_millimetres_with_y_up(tmp_path):
    s = trimesh.creation.icosphere(subdivisions=3, radius=100.0)  # mm, a sphere
    s.vertices[:, [1, 2]] = s.vertices[:, [2, 1]]
    s.vertices[:, 2] *= -1  # now +y is "up" for the file
    path = tmp_path / "ball.stl"
    s.export(path)
    res = inspect("object=mesh", f"object.path={path}", "object.scale=0.001",
                  "object.up_axis=+y", "object.roi.cone_deg=60", f"out={tmp_path / 'o'}")
    assert res.returncode == 0, res.stderr
    info = json.loads((tmp_path / "o" / "uv.json").read_text())
    assert info["roi_area_m2"] == pytest.approx(np.pi * 0.01, rel=0.05)  # cap within 60 deg


@pytest.fixture(scope="module")
def bad_files(tmp_path_factory):
    d = tmp_path_factory.mktemp("bad")
    (d / "empty.obj").write_text("")
    (d / "garbage.obj").write_text("this is not a mesh\n")
    (d / "nan.obj").write_text("v 0 0 0\nv 1 0 0\nv nan 1 0\nf 1 2 3\n")
    (d / "mesh.xyz").write_text("0 0 0\n")
    trimesh.creation.icosphere(subdivisions=2, radius=0.1).export(d / "sphere.obj")
    V = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0.5, 0.5, 1]], float) * 0.1
    trimesh.Trimesh(V, [[0, 1, 2], [0, 2, 3], [0, 2, 4]], process=False).export(d / "fin.obj")
    return d


BAD = {
    "missing file": (["object=mesh", "object.path={d}/missing.obj"], "not found"),
    "empty file": (["object=mesh", "object.path={d}/empty.obj"], "empty"),
    "unreadable file": (["object=mesh", "object.path={d}/garbage.obj"], "no triangles"),
    "unknown format": (["object=mesh", "object.path={d}/mesh.xyz"], "unknown mesh format"),
    "nan vertices": (["object=mesh", "object.path={d}/nan.obj"], "NaN"),
    "empty roi": (["object=plate", "object.roi.mode=bbox", "object.roi.bbox_min=[5,5,5]",
                   "object.roi.bbox_max=[6,6,6]"], "empty"),
    "closed surface": (["object=mesh", "object.path={d}/sphere.obj", "object.roi.mode=all"],
                       "closed surface"),
    "non-manifold": (["object=mesh", "object.path={d}/fin.obj", "object.roi.mode=all"],
                     "not manifold"),
    "unknown object": (["object=bowl11"], "known objects: bowl1"),
    "unknown key": (["uv.resolutoin=64"], "unknown config key 'uv.resolutoin'"),
    "unknown nested key": (["object.roi.cone=30"], "unknown config key 'object.roi.cone'"),
    "bad enum": (["uv.boundary=circle"], "use one of square, disk"),
    "bad type": (["uv.resolution=big"], "uv.resolution"),
    "mesh without path": (["object=mesh"], "object.path=FILE"),
    "unknown shape parameter": (["object=bowl_procedural", "+object.params.radius_m=1"],
                                "radius_m"),
    "missing data": (["object=bowl3", "data_dir={d}"], "python -m cpp_rl.data download"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_input_gives_one_clear_line(case, bad_files, tmp_path):
    args, needle = BAD[case]
    out = tmp_path / "out"
    res = inspect(*[a.format(d=bad_files) for a in args], f"out={out}")
    assert res.returncode == 2, (res.returncode, res.stderr)
    errors = [line for line in res.stderr.splitlines() if line.startswith("error:")]
    assert len(errors) == 1, res.stderr
    assert needle in errors[0], errors[0]
    assert "Traceback" not in res.stderr and "Traceback" not in res.stdout
    assert not out.exists()  # nothing half-written
    assert not list(tmp_path.rglob(".cpp_rl-tmp-*"))
