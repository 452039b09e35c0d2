"""Mesh loading, cleaning, ROI selection and disk extraction on hand-made meshes."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from cpp_rl.errors import MeshError, ROIError
from cpp_rl.geometry import mesh as M
from cpp_rl.geometry.procedural import build_procedural
from tests.conftest import needs_sponge, sponge_dir

SQUARE = (np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float),
          np.array([[0, 1, 2], [0, 2, 3]]))


def grid(n: int, size: float = 1.0, hole: tuple[int, int] | None = None):
    """An n x n grid of unit cells (2 triangles each) on z = 0, optionally without the cells
    hole[0] <= i, j < hole[1]."""
    x = np.linspace(0, size, n + 1)
    X, Y = np.meshgrid(x, x)
    V = np.stack([X.ravel(), Y.ravel(), np.zeros(X.size)], 1)
    faces = []
    for i in range(n):
        for j in range(n):
            if hole and hole[0] <= i < hole[1] and hole[0] <= j < hole[1]:
                continue
            a = i * (n + 1) + j
            faces += [[a, a + 1, a + n + 2], [a, a + n + 2, a + n + 1]]
    return V, np.array(faces)


def test_clean_merges_vertices_and_drops_double_and_degenerate_faces():
    V, F = SQUARE
    # duplicate every vertex, store each face twice (both windings), add a degenerate face
    V2 = np.vstack([V, V + 1e-12])
    F2 = np.vstack([F, F[:, ::-1] + 4, [[0, 1, 1]], [[0, 1, 4]]])
    m = M.clean_mesh(V2, F2)
    assert len(m.vertices) == 4 and len(m.faces) == 2
    np.testing.assert_array_equal(m.face_origin, [0, 1])
    assert M.face_areas(m.vertices, m.faces).sum() == pytest.approx(1.0)


def test_split_edges_is_conforming_and_keeps_area():
    V, F = grid(3)
    split = np.zeros(F.shape, bool)
    split[0, 0] = split[4, :2] = split[7, :] = True  # one, two and three edges of some faces
    V2, F2, parent = M.split_edges(V, F, split)
    assert M.face_areas(V2, F2).sum() == pytest.approx(9.0 / 9)
    import igl
    assert igl.is_edge_manifold(F2)[0] and igl.is_vertex_manifold(F2).all()
    assert len(igl.boundary_loop_all(F2)) == 1
    np.testing.assert_array_less(0, M.face_normals(V2, F2)[:, 2])  # winding kept
    assert set(parent) == set(range(len(F)))


def test_refine_to_max_edge():
    V, F = SQUARE
    V2, F2, parent = M.refine_to_max_edge(V, F, 0.1)
    assert M.edge_lengths(V2, F2).max() <= 0.1
    assert M.face_areas(V2, F2).sum() == pytest.approx(1.0)
    assert set(parent) == {0, 1}


def test_up_axis_rotation():
    np.testing.assert_allclose(M.up_axis_rotation("+y") @ [0, 1, 0], [0, 0, 1])
    np.testing.assert_allclose(M.up_axis_rotation("-x") @ [-1, 0, 0], [0, 0, 1])
    assert np.linalg.det(M.up_axis_rotation("+y")) == pytest.approx(1)
    with pytest.raises(MeshError, match="up axis"):
        M.up_axis_rotation("w")


def test_roi_of_a_flipped_plate_faces_the_viewer():
    V, F = grid(4)
    mesh, roi = M.select_roi(M.clean_mesh(V, F[:, ::-1]))
    assert roi.all()
    np.testing.assert_allclose(mesh.face_normals[:, 2], 1.0)


def test_roi_cone_and_visibility_on_a_sphere():
    s = trimesh.creation.icosphere(subdivisions=3, radius=0.1)
    mesh, roi = M.select_roi(M.clean_mesh(s.vertices, s.faces), cone_deg=60)
    nz = mesh.face_normals[roi, 2]
    assert nz.min() >= np.cos(np.radians(60)) - 1e-12
    disk = M.extract_disk(mesh, roi)
    assert disk.n_holes == 0 and len(disk.boundary) > 10
    # the cap of a sphere of radius r within 60 degrees: 2 pi r^2 (1 - cos 60)
    assert disk.real_area == pytest.approx(2 * np.pi * 0.01 * 0.5, rel=0.05)


def test_holes_are_filled_with_virtual_faces():
    V, F = grid(6, hole=(2, 4))
    mesh, roi = M.select_roi(M.clean_mesh(V, F), mode="all")
    disk = M.extract_disk(mesh, roi)
    assert disk.n_holes == 1 and disk.n_boundary_loops == 2
    import igl
    assert len(igl.boundary_loop_all(disk.faces)) == 1  # now a disk
    assert disk.real_area == pytest.approx(1 - 4 / 36)
    assert M.face_areas(disk.vertices, disk.faces)[disk.virtual].sum() == pytest.approx(4 / 36)
    np.testing.assert_array_less(0, M.face_normals(disk.vertices, disk.faces)[:, 2])


def test_closed_nonmanifold_and_empty_roi_errors():
    s = trimesh.creation.icosphere(subdivisions=2)
    mesh, roi = M.select_roi(M.clean_mesh(s.vertices, s.faces), mode="all")
    with pytest.raises(ROIError, match="closed surface"):
        M.extract_disk(mesh, roi)
    V, F = grid(2)
    fin_v = np.vstack([V, [[0.5, 0.5, 1.0]]])
    diagonal = [F[0][0], F[0][2]]  # the first cell's diagonal, already shared by two faces
    fin_f = np.vstack([F, [[diagonal[0], diagonal[1], 9]]])  # a third face on it: a fin
    mesh, roi = M.select_roi(M.clean_mesh(fin_v, fin_f), mode="all")
    with pytest.raises(ROIError, match="not manifold"):
        M.extract_disk(mesh, roi)
    with pytest.raises(ROIError, match="empty"):
        M.select_roi(M.clean_mesh(V, F), mode="bbox", bbox_min=[5, 5, 5], bbox_max=[6, 6, 6])


def test_boundary_chords_are_split():
    # A fan of 3 triangles whose interior edges all join boundary vertices.
    V = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [-0.5, 0.5, 0]], float)
    F = np.array([[0, 1, 2], [0, 2, 3], [0, 3, 4]])
    disk = M.extract_disk(M.Mesh(V, F, np.arange(3)), np.ones(3, bool))
    bnd = np.zeros(len(disk.vertices), bool)
    bnd[disk.boundary] = True
    assert not bnd[disk.faces].all(axis=1).any()
    assert (disk.mesh_face >= 0).all() and set(disk.mesh_face) == {0, 1, 2}


def test_load_mesh_formats(tmp_path):
    V, F = build_procedural("plate", {"size": 0.1, "resolution": 0.05})
    for ext in ("obj", "stl", "ply", "off"):
        p = tmp_path / f"plate.{ext}"
        trimesh.Trimesh(V, F, process=False).export(p)
        V2, F2 = M.load_mesh(p)
        m = M.clean_mesh(V2, F2)
        assert len(m.faces) == len(F)
        assert M.face_areas(m.vertices, m.faces).sum() == pytest.approx(0.01)


@needs_sponge
def test_sponge_mesh_cleaning():
    V, F = M.load_mesh(sponge_dir() / "bowl_d_shapenet.obj")
    assert len(F) == 408  # every face stored twice in the file
    m = M.clean_mesh(V, F)
    assert len(m.faces) == 204
    fine = M.clean_mesh(V, F, max_edge_length=0.008)
    assert M.edge_lengths(fine.vertices, fine.faces).max() <= 0.008
    assert M.face_areas(fine.vertices, fine.faces).sum() == pytest.approx(
        M.face_areas(m.vertices, m.faces).sum(), rel=1e-9)


def test_roi_by_bbox_and_by_face_mask(tmp_path):
    V, F = grid(4)  # 4 x 4 cells on the unit square, 32 faces
    mesh = M.clean_mesh(V, F)
    _, roi = M.select_roi(mesh, mode="bbox", bbox_min=[0, 0, -1], bbox_max=[0.5, 1, 1])
    assert roi.sum() == 16  # the left half
    # a mask over the faces of the *file*: it follows the faces through refinement
    fine = M.clean_mesh(V, F, max_edge_length=0.1)
    file_mask = np.zeros(len(F), bool)
    file_mask[:8] = True  # the first row of cells
    _, roi = M.select_roi(fine, mode="mask", face_mask=file_mask)
    assert M.face_areas(fine.vertices, fine.faces)[roi].sum() == pytest.approx(0.25)
    _, roi_idx = M.select_roi(fine, mode="mask", face_mask=np.arange(8))
    np.testing.assert_array_equal(roi, roi_idx)
    with pytest.raises(ROIError, match="one boolean per face"):
        M.select_roi(fine, mode="mask", face_mask=np.ones(3, bool))
