"""Tests for cpp_rl.geometry.procedural: mesh validity of every shape, exact geometry, bad input."""

from __future__ import annotations

from functools import cache

import igl
import numpy as np
import pytest
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from cpp_rl.errors import ConfigError
from cpp_rl.geometry.procedural import (
    PROCEDURAL_SHAPES,
    bowl,
    build_procedural,
    car_door_window,
    shape_parameters,
)

SHAPES = sorted(PROCEDURAL_SHAPES)


@cache
def mesh(shape: str, **params) -> tuple[np.ndarray, np.ndarray]:
    V, F = build_procedural(shape, params)
    V.flags.writeable = F.flags.writeable = False  # shared between tests
    return V, F


def edges(F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unique undirected edges (e, 2) and the number of faces on each."""
    return np.unique(np.sort(F[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1), axis=0, return_counts=True)


def normals(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    return np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])


def min_angles_deg(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    T = V[F]
    out = []
    for k in range(3):
        a, b = T[:, (k + 1) % 3] - T[:, k], T[:, (k + 2) % 3] - T[:, k]
        cos = np.sum(a * b, 1) / np.linalg.norm(a, axis=1) / np.linalg.norm(b, axis=1)
        out.append(np.degrees(np.arccos(np.clip(cos, -1, 1))))
    return np.min(out, axis=0)


def area(V: np.ndarray, F: np.ndarray) -> float:
    return 0.5 * np.linalg.norm(normals(V, F), axis=1).sum()


def inside_convex(points: np.ndarray, polygon: np.ndarray, eps: float = 1e-9) -> np.ndarray:
    """Strictly inside a counter-clockwise convex polygon."""
    a, b = polygon, np.roll(polygon, -1, axis=0)
    cross = (b[:, 0] - a[:, 0]) * (points[:, None, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (points[:, None, 0] - a[:, 0])
    return np.all(cross > eps, axis=1)


# ------------------------------------------------------------------ every shape
@pytest.mark.parametrize("shape", SHAPES)
def test_valid_mesh(shape: str) -> None:
    V, F = mesh(shape)
    assert V.dtype == np.float64 and V.ndim == 2 and V.shape[1] == 3 and np.isfinite(V).all()
    assert F.dtype == np.int64 and F.ndim == 2 and F.shape[1] == 3
    assert F.min() == 0 and F.max() == len(V) - 1 and len(np.unique(F)) == len(V)  # all vertices used
    assert len(np.unique(V, axis=0)) == len(V)
    assert len(np.unique(np.round(V[:, :2], 9), axis=0)) == len(V)  # one z per (x, y)
    assert np.all(np.sort(F, 1)[:, [0, 1]] != np.sort(F, 1)[:, [1, 2]])  # no repeated index
    assert 2_000 <= len(F) <= 15_000
    E, count = edges(F)
    assert count.max() <= 2
    n_comp, _ = connected_components(sp.coo_matrix((np.ones(len(E)), E.T), shape=(len(V),) * 2))
    assert n_comp == 1
    holes = 1 if shape == "car_door" else 0
    assert len(V) - len(E) + len(F) == 1 - holes
    loops = igl.boundary_loop_all(F)
    assert len(loops) == 1 + holes
    assert sum(len(loop) for loop in loops) == np.sum(count == 1)  # boundary loops are simple


@pytest.mark.parametrize("shape", SHAPES)
def test_faces_up_well_shaped_and_sized(shape: str) -> None:
    V, F = mesh(shape)
    n = normals(V, F)
    assert np.min(np.linalg.norm(n, axis=1)) > 1e-3 * shape_parameters(shape)["resolution"] ** 2  # no degenerates
    assert np.all(n[:, 2] / np.linalg.norm(n, axis=1) > np.cos(np.radians(70)))
    assert min_angles_deg(V, F).min() > 30
    h = shape_parameters(shape)["resolution"]
    lengths = np.linalg.norm(V[edges(F)[0][:, 0]] - V[edges(F)[0][:, 1]], axis=1)
    assert 0.9 * h < lengths.mean() < 1.3 * h and lengths.max() < 2 * h
    assert V[:, 2].min() == 0.0
    assert np.array_equal(build_procedural(shape)[0], V)  # deterministic


def test_shape_parameters_lists_defaults() -> None:
    assert shape_parameters("plate") == {"size": 0.20, "resolution": 0.005}
    assert shape_parameters("bowl") == {"radius": 0.09, "depth": 0.06, "profile": "spherical", "resolution": 0.005}
    for shape in SHAPES:
        assert "resolution" in shape_parameters(shape)


# ------------------------------------------------------------------ exact geometry
def test_plate_is_a_regular_grid() -> None:
    V, F = mesh("plate")
    assert len(V) == 41 * 41 and len(F) == 2 * 40 * 40
    for corner in [(-0.1, -0.1), (0.1, -0.1), (0.1, 0.1), (-0.1, 0.1)]:
        assert np.any(np.all(V == (*corner, 0.0), axis=1))
    assert np.all(V[:, 2] == 0.0)
    loop = np.asarray(igl.boundary_loop_all(F)[0])
    spacing = np.linalg.norm(V[loop] - V[np.roll(loop, 1)], axis=1)
    assert len(loop) == 160 and np.ptp(spacing) < 1e-12 and abs(spacing[0] - 0.005) < 1e-12
    assert abs(area(V, F) - 0.2**2) < 1e-12
    V, F = mesh("plate", size=0.3, resolution=0.01)
    assert len(V) == 31 * 31 and abs(V[:, 0].max() - 0.15) < 1e-15


@pytest.mark.parametrize("profile", ["spherical", "parabolic", "cosine"])
def test_bowl_rim_and_bottom(profile: str) -> None:
    V, F = mesh("bowl", profile=profile)
    rim = V[igl.boundary_loop_all(F)[0]]
    assert np.allclose(np.hypot(rim[:, 0], rim[:, 1]), 0.09, atol=1e-9, rtol=0)
    assert np.allclose(rim[:, 2], 0.06, atol=1e-9, rtol=0)
    assert np.array_equal(V[0], [0.0, 0.0, 0.0]) and V[:, 2].min() == 0.0
    assert np.hypot(V[:, 0], V[:, 1]).max() <= 0.09 + 1e-12


def test_spherical_bowl_area() -> None:
    V, F = mesh("bowl")
    sphere = (0.09**2 + 0.06**2) / (2 * 0.06)
    assert abs(area(V, F) / (2 * np.pi * sphere * 0.06) - 1) < 0.01
    assert np.allclose(np.linalg.norm(V - [0, 0, sphere], axis=1), sphere, atol=1e-12)  # on the sphere


def test_disk_plate_area_and_boundary() -> None:
    V, F = mesh("disk_plate")
    assert abs(area(V, F) / (np.pi * 0.1**2) - 1) < 0.01
    loop = np.asarray(igl.boundary_loop_all(F)[0])
    assert np.allclose(np.hypot(V[loop, 0], V[loop, 1]), 0.1, atol=1e-12)
    assert np.ptp(np.linalg.norm(V[loop] - V[np.roll(loop, 1)], axis=1)) < 1e-12
    assert np.all(V[:, 2] == 0.0)


def test_saddle_wavy_window_heights() -> None:
    V, _ = mesh("saddle")
    assert abs(np.ptp(V[:, 2]) - 1.0 * 0.25**2 / 2) < 1e-12 and np.allclose(np.ptp(V[:, :2], axis=0), 0.25)
    V, _ = mesh("wavy")
    assert 0.019 < np.ptp(V[:, 2]) <= 0.02 and np.allclose(np.ptp(V[:, :2], axis=0), 0.25)
    V, _ = mesh("window")
    assert 0.0399 < np.ptp(V[:, 2]) <= 0.04 and np.allclose(np.ptp(V[:, :2], axis=0), [0.6, 0.45])


def test_torso_back_shape() -> None:
    V, _ = mesh("torso_back")
    assert 0.05 <= np.ptp(V[:, 2]) <= 0.08
    assert np.allclose(np.ptp(V[:, :2], axis=0), [0.4, 0.5])
    waist, shoulders = V[np.isclose(V[:, 1], -0.25)], V[np.isclose(V[:, 1], 0.25)]
    assert np.isclose(np.ptp(waist[:, 0]), 0.32) and np.isclose(np.ptp(shoulders[:, 0]), 0.4)
    spine = V[(np.abs(V[:, 0]) < 1e-9) & (V[:, 1] > 0)]
    beside = V[(np.abs(V[:, 0] - 0.04) < 0.004) & (V[:, 1] > 0)]
    assert spine[:, 2].max() < beside[:, 2].max()  # a groove along the spine


def test_car_door_has_an_honest_window_hole() -> None:
    V, F = mesh("car_door")
    assert np.allclose(np.ptp(V[:, :2], axis=0), [1.0, 0.9]) and 0.02 < np.ptp(V[:, 2]) < 0.08
    window = car_door_window()
    bottom, top = window[1, 0] - window[0, 0], window[2, 0] - window[3, 0]
    assert abs(bottom - 0.8) < 1e-12 and 0.55 < top < 0.75 and abs(window[3, 1] - window[0, 1] - 0.351) < 1e-12
    assert window[3, 0] > window[0, 0] + 0.1 and window[2, 0] == window[1, 0]  # slanted front, upright rear
    loops = sorted(igl.boundary_loop_all(F), key=len)
    hole = V[loops[0], :2]
    assert np.ptp(hole, axis=0) == pytest.approx(np.ptp(window, axis=0), abs=1e-12)
    a, b = window, np.roll(window, -1, axis=0)  # every hole vertex lies on a window edge
    t = np.clip(np.einsum("vij,ij->vi", hole[:, None] - a, b - a) / np.sum((b - a) ** 2, 1), 0, 1)
    assert np.min(np.linalg.norm(a + t[..., None] * (b - a) - hole[:, None], axis=2), axis=1).max() < 1e-12
    centroids = V[F].mean(axis=1)[:, :2]
    assert not inside_convex(centroids, window).any()
    assert inside_convex(window.mean(axis=0, keepdims=True), window).all()  # the test's polygon is CCW


WIDE = {"window_front": 0.08, "window_rear": 0.92, "window_bottom": 0.40, "window_top": 0.91}


def test_car_door_window_corners_for_given_fractions() -> None:
    window = car_door_window(**WIDE)
    # the front edge leans back above the belt line (y = 0.36 m from the sill): at the window's
    # top (0.819 m) by 0.25 * (0.819 - 0.36) / (0.9 - 0.36) of the length, fading to 0 at the rear
    top_front = 0.08 + 0.25 * (0.459 / 0.54) * (1 - 0.08 / 0.92) - 0.5
    expected = [[-0.42, -0.09], [0.42, -0.09], [0.42, 0.369], [top_front, 0.369]]
    np.testing.assert_allclose(window, expected, rtol=0, atol=1e-12)
    np.testing.assert_allclose(car_door_window(2.0, 1.8, resolution=0.03, **WIDE), 2 * window,
                               rtol=0, atol=1e-12)  # fractions scale with the door
    assert np.array_equal(car_door_window(), car_door_window(**{  # the defaults
        "window_front": 0.10, "window_rear": 0.90, "window_bottom": 0.52, "window_top": 0.91}))


def test_car_door_wide_window_config_builds_a_door_with_that_hole() -> None:
    from omegaconf import OmegaConf

    from cpp_rl.config import CONF_DIR

    conf = OmegaConf.load(CONF_DIR / "object" / "car_door_wide_window.yaml")
    params = OmegaConf.to_container(conf.params)
    assert conf.shape == "car_door" and {k: params[k] for k in WIDE} == WIDE
    V, F = mesh("car_door", **params)
    window = car_door_window(**{k: v for k, v in params.items() if k != "bulge"})
    default = car_door_window()
    np.testing.assert_allclose(np.ptp(window, axis=0), [0.84, 0.459], rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.ptp(default, axis=0), [0.8, 0.351], rtol=0, atol=1e-12)
    assert np.allclose(np.ptp(V[:, :2], axis=0), [1.0, 0.9])
    E, count = edges(F)
    assert count.max() <= 2 and len(V) - len(E) + len(F) == 0  # a disk with one hole
    loops = sorted(igl.boundary_loop_all(F), key=len)
    assert len(loops) == 2
    hole = V[loops[0], :2]
    np.testing.assert_allclose([hole.min(0), hole.max(0)], [window.min(0), window.max(0)],
                               rtol=0, atol=1e-12)
    assert not inside_convex(V[F].mean(axis=1)[:, :2], window).any()
    assert min_angles_deg(V, F).min() > 30
    n = normals(V, F)
    assert np.all(n[:, 2] / np.linalg.norm(n, axis=1) > np.cos(np.radians(70)))
    panel = 0.5 - np.abs(window[:3, 0]).max(), 0.45 - window[2, 1]  # rear/front at the sill, top
    np.testing.assert_allclose(panel, [0.08, 0.081], rtol=0, atol=1e-12)


@pytest.mark.parametrize(
    ("params", "named", "valid"),
    [
        ({"window_front": 0.0}, "window_front=0.0", "[0.015, 0.885]"),
        ({"window_rear": 1.0}, "window_rear=1.0", "[0.5, 0.985]"),
        ({"window_rear": 0.3}, "window_rear=0.3", "[0.5, 0.985]"),  # the front would fold
        ({"window_bottom": -0.1}, "window_bottom=-0.1", "[0.01667, 0.8933]"),
        ({"window_top": 0.995}, "window_top=0.995", "[0.5367, 0.9833]"),
        ({"window_front": 0.5, "window_rear": 0.505}, "window_front=0.5", "[0.015, 0.49]"),
        ({"window_top": float("nan")}, "window_top=nan", "finite number"),
        ({"window_front": "wide"}, "window_front='wide'", "finite number"),
    ],
)
def test_car_door_window_leaving_no_panel_raises(params: dict, named: str, valid: str) -> None:
    for build in (lambda: build_procedural("car_door", params),
                  lambda: car_door_window(**params)):
        with pytest.raises(ConfigError) as info:
            build()
        message = str(info.value)
        assert "\n" not in message and named in message and valid in message, message


# ------------------------------------------------------------------ bad input
@pytest.mark.parametrize(
    ("shape", "params", "named"),
    [
        ("teapot", {}, "teapot"),
        ("plate", {"radius": 0.1}, "radius"),
        ("bowl", {"radius": -0.05}, "radius"),
        ("disk_plate", {"radius": float("nan")}, "radius"),
        ("plate", {"size": float("inf")}, "size"),
        ("plate", {"resolution": 0.0}, "resolution"),
        ("saddle", {"size": "big"}, "size"),
        ("bowl", {"depth": 0.08}, "depth"),
        ("bowl", {"profile": "conical"}, "conical"),
        ("saddle", {"curvature": 50.0}, "steep"),
    ],
)
def test_bad_input_raises_one_line_config_error(shape: str, params: dict, named: str) -> None:
    with pytest.raises(ConfigError) as info:
        build_procedural(shape, params)
    message = str(info.value)
    assert "\n" not in message and named in message


def test_error_messages_list_the_valid_choices() -> None:
    with pytest.raises(ConfigError, match="bowl, plate, disk_plate"):
        build_procedural("teapot")
    with pytest.raises(ConfigError, match=r"size=0\.2, resolution=0\.005"):
        build_procedural("plate", {"radius": 0.1})
    with pytest.raises(ConfigError, match=r"> 0"):
        build_procedural("bowl", {"radius": -0.05})
    with pytest.raises(ConfigError, match="radius"):
        bowl(radius=-1.0)  # the generators validate when called directly too
