"""Triangle meshes: loading, cleaning, region-of-interest selection and disk extraction.

The pipeline is ``load_mesh -> clean_mesh -> select_roi -> extract_disk``; the result is a
:class:`Disk`, one connected, manifold surface with a single boundary loop, ready for the
harmonic UV map. Inner boundary loops (holes) are closed with *virtual* faces that the UV raster
marks as pre-covered, as in the paper (Sec. III-C).

Conventions: units are metres, the up axis is +Z. Faces are wound so that their normals point
towards the viewer of the region of interest (into the bowl's opening).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path

import igl
import numpy as np

from cpp_rl.errors import MeshError, ROIError

log = logging.getLogger(__name__)

SUPPORTED_FORMATS = (".obj", ".stl", ".ply", ".off")

_UP_AXES = {
    "+z": np.eye(3),
    "-z": np.diag([1.0, -1.0, -1.0]),
    "+y": np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]]),  # rotate +90 deg about x: y -> z
    "-y": np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]]),
    "+x": np.array([[0, 0, -1.0], [0, 1, 0], [1, 0, 0]]),  # rotate -90 deg about y: x -> z
    "-x": np.array([[0, 0, 1.0], [0, 1, 0], [-1, 0, 0]]),
}


@dataclass
class Mesh:
    """A cleaned triangle mesh.

    Attributes
    ----------
    vertices : (n, 3) float
        Positions in metres, +Z up.
    faces : (m, 3) int
        Triangles, consistently wound within each connected component.
    face_origin : (m,) int
        For each face, the index of the face of the loaded file it comes from (subdivision keeps
        the parent's index), so a user's face mask on the original file still applies.
    """

    vertices: np.ndarray
    faces: np.ndarray
    face_origin: np.ndarray

    @property
    def face_normals(self) -> np.ndarray:
        return face_normals(self.vertices, self.faces)

    @property
    def face_areas(self) -> np.ndarray:
        return face_areas(self.vertices, self.faces)


@dataclass
class Disk:
    """The region of interest as a topological disk.

    Attributes
    ----------
    vertices : (n, 3) float
        Real vertices first, then the virtual vertices of the hole fillings.
    faces : (m, 3) int
        ROI faces, then virtual faces; wound towards the viewer.
    mesh_face : (m,) int
        For each face, the index of the cleaned :class:`Mesh` face it lies in; -1 for the
        virtual faces that fill a hole (pre-covered, zero area weight).
    boundary : (b,) int
        The outer boundary loop, in the winding order of the faces.
    n_holes : int
        Number of inner boundary loops that were filled.
    """

    vertices: np.ndarray
    faces: np.ndarray
    mesh_face: np.ndarray
    boundary: np.ndarray
    n_holes: int
    hole_loops: list[np.ndarray] = field(default_factory=list)

    @property
    def virtual(self) -> np.ndarray:
        """(m,) bool: faces that fill a hole."""
        return self.mesh_face < 0

    @property
    def n_boundary_loops(self) -> int:
        return 1 + self.n_holes

    @property
    def real_area(self) -> float:
        return float(face_areas(self.vertices, self.faces)[~self.virtual].sum())


# --------------------------------------------------------------------------- small helpers


def face_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Unit normals (right-hand rule) of ``faces``; zero for degenerate faces. (m, 3) float."""
    tri = vertices[faces]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    norm = np.linalg.norm(n, axis=1, keepdims=True)
    return np.divide(n, norm, out=np.zeros_like(n), where=norm > 0)


def face_areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Areas of ``faces`` (m,) float, in the units of ``vertices`` squared."""
    tri = vertices[faces]
    return 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)


def up_axis_rotation(up_axis: str) -> np.ndarray:
    """The rotation (3, 3) that takes ``up_axis`` (``"+y"``, ``"-z"``, ...) to +Z."""
    key = up_axis.strip().lower()
    if key in ("x", "y", "z"):
        key = "+" + key
    if key not in _UP_AXES:
        raise MeshError(f"unknown up axis '{up_axis}'; use one of {', '.join(_UP_AXES)}")
    return _UP_AXES[key]


def _remove_unreferenced(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    used, inverse = np.unique(faces, return_inverse=True)
    return vertices[used], inverse.reshape(faces.shape).astype(np.int64)


# --------------------------------------------------------------------------- loading


def load_mesh(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Read a triangle mesh (OBJ, STL, PLY or OFF) with trimesh, without processing it.

    Returns
    -------
    vertices : (n, 3) float64
    faces : (m, 3) int64

    Raises
    ------
    MeshError
        Missing, empty or unreadable file, unknown format, no triangles, NaN/inf vertices.
    """
    import trimesh

    p = Path(path).expanduser()
    if not p.is_file():
        raise MeshError(f"mesh file not found: {p}; check object.path (absolute, or relative to "
                        f"the directory you run from)")
    if p.suffix.lower() not in SUPPORTED_FORMATS:
        raise MeshError(f"unknown mesh format '{p.suffix or p.name}' of {p}; convert it to one of "
                        f"{', '.join(SUPPORTED_FORMATS)}")
    if p.stat().st_size == 0:
        raise MeshError(f"mesh file is empty: {p}; re-export the mesh")
    try:
        mesh = trimesh.load(p, force="mesh", process=False)
        vertices = np.asarray(mesh.vertices, dtype=np.float64).reshape(-1, 3)
        faces = np.asarray(mesh.faces, dtype=np.int64).reshape(-1, 3)
    except Exception as err:  # trimesh raises many types for malformed files
        raise MeshError(f"cannot read mesh {p} ({type(err).__name__}: {err}); check that it is "
                        f"a valid {p.suffix[1:].upper()} triangle mesh") from None
    if len(faces) == 0 or len(vertices) == 0:
        raise MeshError(f"mesh {p} holds no triangles; check that it is a valid "
                        f"{p.suffix[1:].upper()} triangle mesh")
    bad = ~np.isfinite(vertices).all(axis=1)
    if bad.any():
        raise MeshError(f"mesh {p} has {int(bad.sum())} vertices with NaN or inf coordinates "
                        f"(first: vertex {int(np.flatnonzero(bad)[0])}); repair or re-export it")
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise MeshError(f"mesh {p} has faces that index missing vertices; re-export it")
    return vertices, faces


def check_finite(vertices: np.ndarray, what: str) -> None:
    """Raise a :class:`MeshError` naming ``what`` if ``vertices`` holds NaN or inf."""
    bad = ~np.isfinite(vertices).all(axis=1)
    if bad.any():
        raise MeshError(f"{what} has {int(bad.sum())} vertices with NaN or inf coordinates; "
                        f"fix the mesh or its parameters")


# --------------------------------------------------------------------------- cleaning


def split_edges(vertices: np.ndarray, faces: np.ndarray, split: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Split the marked edges at their midpoints, keeping the mesh conforming.

    Written by hand because trimesh's ``subdivide_to_size`` returns a triangle soup with
    T-junctions and ``igl.upsample`` refines uniformly; a conforming edge split serves both the
    adaptive refinement and the splitting of boundary chords.

    Parameters
    ----------
    vertices : (n, 3) float
    faces : (m, 3) int
    split : (m, 3) bool
        ``split[f, i]`` marks edge ``(faces[f, i], faces[f, (i+1) % 3])``; an edge shared by two
        faces is split if either marks it.

    Returns
    -------
    vertices : (n + k, 3) float
    faces : (m', 3) int
        Each face with j split edges becomes j + 1 faces, wound like its parent.
    parent : (m',) int
        Index of the parent face of each new face.
    """
    m = len(faces)
    edges = np.sort(np.stack([faces, np.roll(faces, -1, axis=1)], axis=2).reshape(-1, 2), axis=1)
    uniq, inv = np.unique(edges, axis=0, return_inverse=True)
    marked = np.zeros(len(uniq), bool)
    marked[inv[split.reshape(-1)]] = True
    mid_id = np.full(len(uniq), -1, np.int64)
    mid_id[marked] = len(vertices) + np.arange(marked.sum())
    new_vertices = np.vstack([vertices, vertices[uniq[marked]].mean(axis=1)])
    mids = mid_id[inv].reshape(m, 3)  # mids[f, i] = midpoint of edge i of face f, or -1
    count = (mids >= 0).sum(axis=1)

    # Roll each face so that its pattern is canonical: one split edge at position 0; two split
    # edges at positions 0 and 1 (the unsplit one last).
    shift = np.zeros(m, np.int64)
    one = count == 1
    shift[one] = np.argmax(mids[one] >= 0, axis=1)
    two = count == 2
    shift[two] = (np.argmax(mids[two] < 0, axis=1) + 1) % 3
    idx = (shift[:, None] + np.arange(3)) % 3
    f = np.take_along_axis(faces, idx, axis=1)
    mm = np.take_along_axis(mids, idx, axis=1)
    a, b, c = f[:, 0], f[:, 1], f[:, 2]
    mab, mbc, mca = mm[:, 0], mm[:, 1], mm[:, 2]

    out, parent = [faces[count == 0]], [np.flatnonzero(count == 0)]
    sel = np.flatnonzero(one)
    out += [np.stack([a[sel], mab[sel], c[sel]], 1), np.stack([mab[sel], b[sel], c[sel]], 1)]
    parent += [sel, sel]
    sel = np.flatnonzero(two)
    # Corner b is cut off; the remaining quad (a, mab, mbc, c) is split along its shorter diagonal.
    d1 = np.linalg.norm(new_vertices[a[sel]] - new_vertices[mbc[sel]], axis=1)
    d2 = np.linalg.norm(new_vertices[mab[sel]] - new_vertices[c[sel]], axis=1)
    use1 = d1 <= d2
    out.append(np.stack([mab[sel], b[sel], mbc[sel]], 1))
    out.append(np.where(use1[:, None], np.stack([a[sel], mab[sel], mbc[sel]], 1),
                        np.stack([a[sel], mab[sel], c[sel]], 1)))
    out.append(np.where(use1[:, None], np.stack([a[sel], mbc[sel], c[sel]], 1),
                        np.stack([mab[sel], mbc[sel], c[sel]], 1)))
    parent += [sel, sel, sel]
    sel = np.flatnonzero(count == 3)
    out += [np.stack([a[sel], mab[sel], mca[sel]], 1), np.stack([mab[sel], b[sel], mbc[sel]], 1),
            np.stack([mca[sel], mbc[sel], c[sel]], 1), np.stack([mab[sel], mbc[sel], mca[sel]], 1)]
    parent += [sel] * 4
    return new_vertices, np.vstack(out).astype(np.int64), np.concatenate(parent)


def edge_lengths(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Length of edge ``(faces[f, i], faces[f, (i+1) % 3])`` for every face, (m, 3) float."""
    return np.linalg.norm(vertices[np.roll(faces, -1, axis=1)] - vertices[faces], axis=2)


def refine_to_max_edge(vertices: np.ndarray, faces: np.ndarray, max_edge: float,
                       max_faces: int = 300_000) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Split every edge longer than ``max_edge`` (metres) until none is left.

    Returns ``(vertices, faces, parent)`` with ``parent`` the index of the original face.
    """
    parent = np.arange(len(faces))
    while True:
        long_edges = edge_lengths(vertices, faces) > max_edge
        if not long_edges.any():
            return vertices, faces, parent
        if len(faces) > max_faces:
            raise MeshError(f"refining to max_edge_length={max_edge} m would exceed {max_faces} "
                            f"faces; raise object.max_edge_length, or check object.scale (the "
                            f"mesh must be in metres)")
        vertices, faces, p = split_edges(vertices, faces, long_edges)
        parent = parent[p]


def clean_mesh(vertices: np.ndarray, faces: np.ndarray, max_edge_length: float | None = None,
               merge_tolerance: float = 1e-7) -> Mesh:
    """Merge duplicate vertices, drop duplicate and degenerate faces, orient, refine.

    Parameters
    ----------
    vertices : (n, 3) float
    faces : (m, 3) int
    max_edge_length : float or None
        Split edges until none is longer (metres); None keeps the resolution.
    merge_tolerance : float
        Vertices closer than this (relative to the bounding-box diagonal) are merged.
    """
    vertices = np.asarray(vertices, np.float64)
    faces = np.asarray(faces, np.int64)
    check_finite(vertices, "the mesh")
    origin = np.arange(len(faces))
    diag = float(np.linalg.norm(np.ptp(vertices, axis=0))) or 1.0

    # Merge vertices that coincide up to the tolerance.
    keys = np.round(vertices / (merge_tolerance * diag)).astype(np.int64)
    _, first, inverse = np.unique(keys, axis=0, return_index=True, return_inverse=True)
    vertices, faces = vertices[first], inverse.reshape(-1)[faces]

    # Degenerate faces: repeated vertex or (numerically) zero area.
    ok = (faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 2] != faces[:, 0])
    ok &= face_areas(vertices, faces) > (1e-10 * diag) ** 2
    # Faces stored twice (same vertices, either winding): keep the first.
    _, first_face = np.unique(np.sort(faces, axis=1), axis=0, return_index=True)
    unique = np.zeros(len(faces), bool)
    unique[first_face] = True
    keep = ok & unique
    faces, origin = faces[keep], origin[keep]
    if len(faces) == 0:
        raise MeshError("the mesh has no non-degenerate faces; check the file's units and faces")
    faces, _ = igl.bfs_orient(faces)
    vertices, faces = _remove_unreferenced(vertices, faces)
    if max_edge_length is not None and max_edge_length > 0:
        vertices, faces, parent = refine_to_max_edge(vertices, faces, float(max_edge_length))
        origin = origin[parent]
    return Mesh(vertices, faces, origin)


# --------------------------------------------------------------------------- region of interest


def _unit(v: np.ndarray | list[float]) -> np.ndarray:
    v = np.asarray(v, np.float64)
    n = np.linalg.norm(v)
    if not np.isfinite(v).all() or n == 0:
        raise ROIError(f"the view direction {list(v)} is not a valid direction; give three "
                       f"finite numbers, not all zero, e.g. object.roi.view_dir=[0,0,1]")
    return v / n


def visible_faces(mesh: Mesh, view_dir: np.ndarray) -> np.ndarray:
    """Faces whose centroid sees the viewer: a ray from the centroid towards ``view_dir`` hits
    no other face (orthographic view from far away). (m,) bool."""
    d = _unit(view_dir)
    V, F = mesh.vertices, mesh.faces
    centroids = V[F].mean(axis=1)
    diag = float(np.linalg.norm(np.ptp(V, axis=0)))
    tree = igl.AABB()
    tree.init(V, F)
    origins = centroids + 1e-6 * diag * d
    hit, _, _ = tree.intersect_ray_first(V, F, origins, np.broadcast_to(d, origins.shape).copy())
    return (hit < 0) | (hit == np.arange(len(F)))


def orient_towards(mesh: Mesh, view_dir: np.ndarray, visible: np.ndarray) -> Mesh:
    """Flip each connected component whose visible faces face away from ``view_dir``."""
    d = _unit(view_dir)
    _, comp = igl.facet_components(mesh.faces)
    facing = mesh.face_areas * (mesh.face_normals @ d) * visible
    score = np.bincount(comp, weights=facing, minlength=comp.max() + 1)
    flip = score[comp] < 0
    faces = mesh.faces.copy()
    faces[flip] = faces[flip][:, ::-1]
    return Mesh(mesh.vertices, faces, mesh.face_origin)


def largest_component(faces: np.ndarray, mask: np.ndarray, areas: np.ndarray) -> np.ndarray:
    """The largest (by area) edge-connected component of ``faces[mask]``, as a face mask."""
    idx = np.flatnonzero(mask)
    if len(idx) == 0:
        return mask.copy()
    _, comp = igl.facet_components(faces[idx])
    best = np.argmax(np.bincount(comp, weights=areas[idx]))
    out = np.zeros(len(faces), bool)
    out[idx[comp == best]] = True
    return out


def _absorb_enclosed(faces: np.ndarray, roi: np.ndarray, areas: np.ndarray,
                     max_fraction: float) -> np.ndarray:
    """Add to the ROI small islands of unselected faces that the ROI encloses (a few steep
    faces inside the region are part of the surface to wipe, not holes)."""
    rest = np.flatnonzero(~roi)
    if len(rest) == 0:
        return roi
    _, comp = igl.facet_components(faces[rest])
    # An island is enclosed if none of its boundary edges is a boundary edge of the mesh and
    # every neighbour outside it is in the ROI; cheaply: its edges all have two faces and the
    # island is small. Open islands touch the mesh boundary.
    mesh_boundary = np.zeros(len(faces), bool)
    mesh_boundary[np.unique(igl.boundary_facets(faces)[1])] = True
    touches = np.bincount(comp, weights=mesh_boundary[rest], minlength=comp.max() + 1) > 0
    island_area = np.bincount(comp, weights=areas[rest], minlength=comp.max() + 1)
    small = island_area <= max_fraction * areas[roi].sum()
    out = roi.copy()
    out[rest[(small & ~touches)[comp]]] = True
    return out


def select_roi(mesh: Mesh, mode: str = "view", view_dir=(0.0, 0.0, 1.0), cone_deg: float = 75.0,
               bbox_min=None, bbox_max=None, face_mask: np.ndarray | None = None,
               absorb_fraction: float = 0.05) -> tuple[Mesh, np.ndarray]:
    """Select the region of interest and orient the mesh towards its viewer.

    Parameters
    ----------
    mode : {"view", "bbox", "mask", "all"}
        ``view``: faces visible from ``view_dir`` whose normals lie within ``cone_deg`` of it;
        ``bbox``: faces whose centroid lies in ``[bbox_min, bbox_max]``; ``mask``: a boolean or
        index mask over the faces of the *loaded file*; ``all``: every face.
    Returns
    -------
    mesh : Mesh
        The mesh, each component wound towards the viewer.
    roi : (m,) bool
        The largest connected component of the selection.
    """
    d = _unit(view_dir)
    visible = visible_faces(mesh, d)
    mesh = orient_towards(mesh, d, visible)
    m = len(mesh.faces)
    if mode == "view":
        sel = visible & (mesh.face_normals @ d >= np.cos(np.radians(cone_deg)))
    elif mode == "bbox":
        if bbox_min is None or bbox_max is None:
            raise ROIError("roi mode 'bbox' needs object.roi.bbox_min and object.roi.bbox_max "
                           "(three numbers each, metres, after the up-axis rotation)")
        c = mesh.vertices[mesh.faces].mean(axis=1)
        sel = np.all((c >= np.asarray(bbox_min)) & (c <= np.asarray(bbox_max)), axis=1)
    elif mode == "mask":
        if face_mask is None:
            raise ROIError("roi mode 'mask' needs object.roi.mask_path: a .npy file with a boolean "
                           "mask or the indices of the selected faces of the mesh file")
        src = np.asarray(face_mask)
        n_src = int(mesh.face_origin.max()) + 1
        if src.dtype == bool:
            if len(src) < n_src:
                raise ROIError(f"the face mask has {len(src)} entries but the mesh file has at "
                               f"least {n_src} faces; give one boolean per face of the file")
            sel = src[mesh.face_origin]
        else:
            sel = np.isin(mesh.face_origin, src.astype(np.int64))
    elif mode == "all":
        sel = np.ones(m, bool)
    else:
        raise ROIError(f"unknown roi mode '{mode}'; use one of view, bbox, mask, all")
    if not sel.any():
        raise ROIError(f"the region of interest is empty (roi mode '{mode}'); widen "
                       f"object.roi.cone_deg, change object.roi.view_dir, or the bbox/mask")
    areas = mesh.face_areas
    roi = largest_component(mesh.faces, sel, areas)
    if mode == "view":
        roi = _absorb_enclosed(mesh.faces, roi, areas, absorb_fraction)
    return mesh, roi


# --------------------------------------------------------------------------- disk extraction


def _fill_hole(vertices: np.ndarray, loop: np.ndarray, ring_spacing: float
               ) -> tuple[np.ndarray, np.ndarray]:
    """Close a boundary loop with concentric rings shrinking to its centroid.

    ``loop`` is an inner boundary loop in the winding order of the surrounding faces. Returns the
    new vertices (k, 3) and faces indexing ``[vertices; new vertices]``, wound consistently.
    """
    n0 = len(vertices)
    p = vertices[loop]
    c = p.mean(axis=0)
    radius = float(np.linalg.norm(p - c, axis=1).mean())
    n_rings = int(np.clip(np.ceil(radius / max(ring_spacing, 1e-12)) - 1, 0, 20))
    # ring r (1..n_rings) at scale 1 - r/(n_rings+1); centre last.
    scales = 1.0 - np.arange(1, n_rings + 1) / (n_rings + 1)
    rings = c + scales[:, None, None] * (p - c)[None]
    new_vertices = np.vstack([rings.reshape(-1, 3), c[None]])
    k = len(loop)
    ids = [loop] + [n0 + r * k + np.arange(k) for r in range(n_rings)]
    centre = n0 + n_rings * k
    faces = []
    # The loop runs along the boundary edges of the surrounding faces; the filling uses each
    # boundary edge in the opposite direction, so a face (b, a, inner) keeps the winding.
    for outer, inner in zip(ids[:-1], ids[1:]):
        a, b = outer, np.roll(outer, -1)
        ia, ib = inner, np.roll(inner, -1)
        faces += [np.stack([b, a, ia], 1), np.stack([b, ia, ib], 1)]
    a, b = ids[-1], np.roll(ids[-1], -1)
    faces.append(np.stack([b, a, np.full(k, centre)], 1))
    return new_vertices, np.vstack(faces).astype(np.int64)


def _split_boundary_chords(vertices, faces, mesh_face):
    """Split interior edges whose both ends lie on the outer boundary (a face with three boundary
    vertices would get zero UV area on one side of the square)."""
    for _ in range(8):
        boundary_vertex = np.zeros(len(vertices), bool)
        boundary_vertex[igl.boundary_loop(faces)] = True
        e0, e1 = faces, np.roll(faces, -1, axis=1)
        both = boundary_vertex[e0] & boundary_vertex[e1]
        # boundary edges are used by one face only
        keys = np.sort(np.stack([e0, e1], 2).reshape(-1, 2), axis=1)
        _, inv, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
        chord = both & (counts[inv].reshape(faces.shape) == 2)
        if not chord.any():
            return vertices, faces, mesh_face
        vertices, faces, parent = split_edges(vertices, faces, chord)
        mesh_face = mesh_face[parent]
    return vertices, faces, mesh_face


def extract_disk(mesh: Mesh, roi: np.ndarray, hole_ring_spacing: float | None = None) -> Disk:
    """Cut the ROI out of the mesh, check it is a manifold disk (holes allowed), fill its holes.

    Raises
    ------
    ROIError
        Non-manifold ROI, ROI without a boundary (closed surface), ROI with handles.
    """
    roi_faces = np.flatnonzero(roi)
    vertices, faces = _remove_unreferenced(mesh.vertices, mesh.faces[roi_faces])
    if not igl.is_edge_manifold(faces)[0]:
        raise ROIError("the region of interest is not manifold (an edge is shared by more than "
                       "two faces); repair the mesh (e.g. remove internal faces) or select a "
                       "smaller region with object.roi")
    if not np.all(igl.is_vertex_manifold(faces)):
        bad = int((~igl.is_vertex_manifold(faces)).sum())
        raise ROIError(f"the region of interest is not manifold ({bad} vertices join separate "
                       f"fans of faces); repair the mesh or select the region with object.roi")
    loops = [np.asarray(lp, np.int64) for lp in igl.boundary_loop_all(faces) if len(lp) > 0]
    if not loops:
        raise ROIError("the region of interest is a closed surface without a boundary; select an "
                       "open region, e.g. object.roi.mode=view with object.roi.view_dir and "
                       "object.roi.cone_deg, or object.roi.mode=bbox")
    n_e = len(np.unique(np.sort(igl.edges(faces), axis=1), axis=0))
    genus2 = 2 - len(loops) - (len(vertices) - n_e + len(faces))  # chi = 2 - 2g - b
    if genus2 != 0:
        raise ROIError(f"the region of interest is not a disk with holes (it has "
                       f"{genus2 // 2} handles); select a smaller region with object.roi")
    lengths = [np.linalg.norm(vertices[lp] - vertices[np.roll(lp, -1)], axis=1).sum()
               for lp in loops]
    order = np.argsort(lengths)[::-1]
    holes = [loops[i] for i in order[1:]]  # the longest loop is the outer boundary
    mesh_face = roi_faces.copy()
    spacing = hole_ring_spacing or float(np.median(edge_lengths(vertices, faces)))
    for loop in holes:
        v_new, f_new = _fill_hole(vertices, loop, spacing)
        vertices = np.vstack([vertices, v_new])
        faces = np.vstack([faces, f_new])
        mesh_face = np.concatenate([mesh_face, np.full(len(f_new), -1)])
    vertices, faces, mesh_face = _split_boundary_chords(vertices, faces, mesh_face)
    boundary = np.asarray(igl.boundary_loop(faces), np.int64)
    return Disk(vertices, faces, mesh_face, boundary, len(holes), holes)


# --------------------------------------------------------------------------- height-field ROI


def view_frame(view_dir) -> np.ndarray:
    """An orthonormal frame (3, 3) whose rows are (e1, e2, d): d = ``view_dir``, e1 the projection
    of +X (or +Y when d is parallel to X) onto the view plane."""
    d = _unit(view_dir)
    ref = np.array([1.0, 0, 0]) if abs(d[0]) < 0.9 else np.array([0, 1.0, 0])
    e1 = ref - (ref @ d) * d
    e1 /= np.linalg.norm(e1)
    return np.stack([e1, np.cross(d, e1), d])


def heightfield_roi(mesh: Mesh, view_dir=(0.0, 0.0, 1.0), cone_deg: float = 75.0,
                    spacing: float = 0.004, max_gap: int = 6) -> Mesh:
    """Rebuild the visible part of the surface as a height field seen from ``view_dir``.

    For meshes whose visible surface is made of many unconnected patches, overlapping layers or
    cracks (ShapeNet's plate_a is 111 separate patches), selecting faces cannot give one disk.
    Every point visible from far away along ``view_dir`` is the first hit of a ray cast against
    it, so a regular grid of such rays samples the region of interest as a height field: valid
    samples (hit face within ``cone_deg``) are triangulated cell by cell, cracks narrower than
    ``max_gap`` samples are closed, and the result is a clean mesh whose vertices lie on the
    surface. Returns a :class:`Mesh` whose ``face_origin`` is, per face, the face of ``mesh``
    under it.
    """
    from scipy import ndimage

    frame = view_frame(view_dir)
    V, F = mesh.vertices, mesh.faces
    local = V @ frame.T
    lo, hi = local.min(axis=0), local.max(axis=0)
    n1 = int(np.ceil((hi[0] - lo[0]) / spacing)) + 1
    n2 = int(np.ceil((hi[1] - lo[1]) / spacing)) + 1
    a = lo[0] + spacing * np.arange(n1)
    b = lo[1] + spacing * np.arange(n2)
    A, B = np.meshgrid(a, b)  # (n2, n1): row = e2, column = e1
    top = hi[2] + spacing
    origins = (np.stack([A.ravel(), B.ravel(), np.full(A.size, top)], 1)) @ frame
    tree = igl.AABB()
    tree.init(V, F)
    down = np.broadcast_to(-frame[2], origins.shape).copy()
    hit, t, _ = tree.intersect_ray_first(V, F, origins, down)
    cos_n = np.abs(face_normals(V, F) @ frame[2])
    ok = (hit >= 0) & (cos_n[np.maximum(hit, 0)] >= np.cos(np.radians(cone_deg)))
    ok = ok.reshape(A.shape)
    height = np.where(ok.ravel(), top - t, np.nan).reshape(A.shape)
    face = np.where(ok.ravel(), hit, -1).reshape(A.shape)
    # Close cracks: small invalid islands inside the valid region take the nearest sample.
    labels, n_lab = ndimage.label(~ok)
    if n_lab:
        sizes = np.bincount(labels.ravel())
        border = np.unique(np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]]))
        small = sizes <= max_gap
        small[0] = False
        small[border] = False
        fill = small[labels]
        _, (ri, ci) = ndimage.distance_transform_edt(~ok, return_indices=True)
        height[fill] = height[ri[fill], ci[fill]]
        face[fill] = face[ri[fill], ci[fill]]
        ok = ok | fill
    # Remove one-sample spurs and bridges: they make slivers on the boundary.
    ok = ndimage.binary_opening(ok, structure=np.ones((3, 3), bool))
    # Triangulate cells; a triangle is kept if its three samples are valid and it is no steeper
    # than the cone (a jump between layers is a cliff, not surface).
    idx = np.arange(A.size).reshape(A.shape)
    v00, v10, v01, v11 = idx[:-1, :-1], idx[:-1, 1:], idx[1:, :-1], idx[1:, 1:]
    tris = np.concatenate([np.stack([v00, v10, v11], -1).reshape(-1, 3),
                           np.stack([v00, v11, v01], -1).reshape(-1, 3),
                           np.stack([v00, v10, v01], -1).reshape(-1, 3),
                           np.stack([v10, v11, v01], -1).reshape(-1, 3)])
    # Prefer the (00-11) diagonal; use the other split only where a corner is missing.
    n_cells = v00.size
    flat_ok = ok.ravel()
    full = flat_ok[v00.ravel()] & flat_ok[v10.ravel()] & flat_ok[v01.ravel()] & flat_ok[v11.ravel()]
    use = np.concatenate([full, full, ~full, ~full])
    tris = tris[use & flat_ok[tris].all(axis=1)]
    if n_cells == 0 or len(tris) == 0:
        raise ROIError("no part of the mesh is visible within the cone from the view direction; "
                       "change object.roi.view_dir or widen object.roi.cone_deg")
    pts = np.stack([A.ravel(), B.ravel(), np.nan_to_num(height.ravel())], 1) @ frame
    tri_n = face_normals(pts, tris)
    steep = (tri_n @ frame[2]) < np.cos(np.radians(cone_deg))
    tris = tris[~steep]
    origin = face.ravel()[tris[:, 0]]
    vertices, faces = _remove_unreferenced(pts, tris)
    faces, origin = _drop_bowties(faces, origin)
    vertices, faces = _remove_unreferenced(vertices, faces)
    return Mesh(vertices, faces, origin)


def _drop_bowties(faces: np.ndarray, origin: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Remove the faces around vertices where two fans of faces touch (grid corners that meet
    diagonally), keeping the largest connected part, until the mesh is vertex-manifold."""
    for _ in range(10):
        bad = ~igl.is_vertex_manifold(faces)
        bad[np.setdiff1d(np.arange(len(bad)), faces)] = False  # unreferenced
        keep = ~bad[faces].any(axis=1)
        faces, origin = faces[keep], origin[keep]
        _, comp = igl.facet_components(faces)
        main = comp == np.argmax(np.bincount(comp))
        faces, origin = faces[main], origin[main]
        if keep.all():
            break
    return faces, origin


def region_of_interest(mesh: Mesh, mode: str = "view", view_dir=(0.0, 0.0, 1.0),
                       cone_deg: float = 75.0, method: str = "auto",
                       max_edge_length: float | None = None, **select_kwargs
                       ) -> tuple[Mesh, Disk, str]:
    """Select the ROI and turn it into a :class:`Disk`.

    ``method`` (view mode only): ``faces`` keeps the mesh's own faces; ``heightfield`` resamples
    the visible surface (:func:`heightfield_roi`); ``auto`` uses the faces when they form one
    disk holding at least half of the selected area and falls back to the height field otherwise
    (fragmented, cracked or non-manifold meshes). Returns the mesh oriented towards the viewer,
    the disk (whose ``mesh_face`` indexes that mesh's faces) and the method used.
    """
    if method not in ("auto", "faces", "heightfield"):
        raise ROIError(f"unknown roi method '{method}'; use one of auto, faces, heightfield")
    if mode != "view" and method == "heightfield":
        raise ROIError("object.roi.method=heightfield needs object.roi.mode=view")
    oriented, roi = select_roi(mesh, mode, view_dir, cone_deg, **select_kwargs)
    if method in ("auto", "faces") or mode != "view":
        try:
            disk = extract_disk(oriented, roi)
            selected = oriented.face_areas[_selection(oriented, view_dir, cone_deg)].sum()
            if mode != "view" or method == "faces" or disk.real_area >= 0.5 * selected:
                return oriented, disk, "faces"
            log.info("ROI faces hold %.0f%% of the selected area: resampling as a height field",
                     100 * disk.real_area / selected)
        except ROIError as err:
            if mode != "view" or method == "faces":
                raise
            log.info("ROI faces are not a disk (%s): resampling as a height field", err)
    spacing = 0.5 * max_edge_length if max_edge_length else 0.004
    hf = heightfield_roi(oriented, view_dir, cone_deg, spacing=spacing)
    if max_edge_length:
        # Split vertices stay on the chords: on 15 mm edges of a 10 cm bowl the sagitta is
        # 0.3 mm, while projecting them back onto a cracked mesh can land on another layer.
        v, f, parent = refine_to_max_edge(hf.vertices, hf.faces, max_edge_length)
        hf = Mesh(v, f, hf.face_origin[parent])
    disk = extract_disk(hf, np.ones(len(hf.faces), bool))
    disk.mesh_face = np.where(disk.mesh_face >= 0, hf.face_origin[disk.mesh_face], -1)
    return oriented, disk, "heightfield"


def _selection(mesh: Mesh, view_dir, cone_deg: float) -> np.ndarray:
    d = _unit(view_dir)
    return visible_faces(mesh, d) & (mesh.face_normals @ d >= np.cos(np.radians(cone_deg)))
