"""End-effector export: tool frames, Euler/quaternions, Eqs. 5-6, metrics, CSV, input errors.

Hand-checkable cases on the flat plate (uv = (x, y) / 0.1, normal +z). With z_tool = (0, 0, -1)
and y_tool = (cos h, sin h, 0), x_tool = y_tool x z_tool = (-sin h, cos h, 0), so
T = Rx(pi) Rz(gamma) with gamma = -pi/2 - h: a counter-clockwise UV turn is a rotation about
world +z (the tool's -z), which lowers gamma.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cpp_rl.errors import CppRLError
from cpp_rl.export import (
    CSV_COLUMNS,
    end_effector_path,
    heading_from_path,
    path_length,
    read_path_csv,
    s_dgamma,
    write_path_csv,
)
from cpp_rl.geometry.frames import seated_normals, tool_frames
from tests.conftest import geometry

ATOL = 1e-12


@pytest.fixture(scope="module")
def plate():
    return geometry("plate").uvmap


def wrap(a):
    return np.pi - np.mod(np.pi - np.asarray(a), 2 * np.pi)


def test_plate_frame_heading_zero_by_hand(plate):
    uv = np.array([[-0.5, 0.0], [0.0, 0.0], [0.5, 0.2]])
    ee = end_effector_path(plate, uv, heading=np.zeros(3), delta=0.005)
    np.testing.assert_allclose(ee.contact, [[-0.05, 0, 0], [0, 0, 0], [0.05, 0.02, 0]],
                               atol=ATOL)
    # columns x = (0, 1, 0), y = (1, 0, 0), z = (0, 0, -1)
    T = np.array([[0.0, 1, 0], [1, 0, 0], [0, 0, -1]])
    np.testing.assert_allclose(ee.rotation, np.broadcast_to(T, (3, 3, 3)), atol=ATOL)
    np.testing.assert_allclose(ee.position[:, 2], -0.005, atol=ATOL)
    np.testing.assert_allclose(ee.position[:, :2], ee.contact[:, :2], atol=ATOL)
    np.testing.assert_allclose(wrap(ee.euler[:, 0] - np.pi), 0, atol=1e-9)   # alpha = pi
    np.testing.assert_allclose(ee.euler[:, 1], 0, atol=1e-9)
    np.testing.assert_allclose(wrap(ee.euler[:, 2] + np.pi / 2), 0, atol=1e-9)
    # T is a half turn about (1, 1, 0) / sqrt(2): q = +-(0, 1, 1, 0) / sqrt(2)
    s = np.sqrt(0.5)
    np.testing.assert_allclose(np.abs(ee.quat), np.broadcast_to([0, s, s, 0], (3, 4)), atol=1e-9)


def test_plate_heading_quarter_turn_changes_gamma(plate):
    uv = np.array([[0.1, -0.3]])
    T = tool_frames(plate, uv, np.array([np.pi / 2]))[0]
    np.testing.assert_allclose(T, [[-1, 0, 0], [0, 1, 0], [0, 0, -1]], atol=ATOL)
    g0 = end_effector_path(plate, uv, heading=np.array([0.0])).euler[0, 2]
    g1 = end_effector_path(plate, uv, heading=np.array([np.pi / 2])).euler[0, 2]
    assert abs(abs(wrap(g1 - g0)) - np.pi / 2) < 1e-9
    assert abs(wrap(g1 - g0) + np.pi / 2) < 1e-9    # gamma = -pi/2 - h


def test_straight_path(plate):
    uv = np.stack([np.linspace(-0.5, 0.5, 11), np.zeros(11)], axis=1)
    ee = end_effector_path(plate, uv, dt=0.1)
    np.testing.assert_allclose(ee.heading, 0, atol=0)
    assert ee.path_length == pytest.approx(0.1, abs=1e-12)
    assert ee.s_dgamma == pytest.approx(0, abs=1e-12)
    assert ee.linear_velocity.shape == ee.angular_velocity.shape == (10, 3)
    np.testing.assert_allclose(ee.linear_velocity, np.broadcast_to([0.1, 0, 0], (10, 3)),
                               atol=1e-10)
    np.testing.assert_allclose(ee.angular_velocity, 0, atol=1e-10)


def test_one_left_turn(plate):
    uv = np.array([[-0.5, 0], [-0.25, 0], [0, 0], [0, 0.25], [0, 0.5]])
    ee = end_effector_path(plate, uv, dt=0.2)
    np.testing.assert_allclose(ee.heading, [0, 0, np.pi / 2, np.pi / 2, np.pi / 2])
    assert ee.s_dgamma == pytest.approx(np.pi / 2, abs=1e-9)
    # counter-clockwise seen from +z: both x_tool and y_tool turn about world +z
    expected = np.zeros((4, 3))
    expected[1] = [0, 0, (np.pi / 2) / 0.2]
    np.testing.assert_allclose(ee.angular_velocity, expected, atol=1e-9)
    np.testing.assert_allclose(np.diff(ee.euler[:, 2]), [0, -np.pi / 2, 0, 0], atol=1e-9)


def test_closed_square_loop(plate):
    corners = np.array([[-0.5, -0.5], [0.5, -0.5], [0.5, 0.5], [-0.5, 0.5], [-0.5, -0.5]])
    uv = np.concatenate([np.linspace(a, b, 5)[:-1] for a, b in zip(corners, corners[1:])]
                        + [corners[-1:]])
    ee = end_effector_path(plate, uv)
    assert ee.s_dgamma == pytest.approx(3 * np.pi / 2, abs=1e-9)
    assert ee.path_length == pytest.approx(0.4, abs=1e-12)
    assert np.abs(np.diff(ee.euler[:, 2])).max() < np.pi / 2 + 1e-9   # unwrapped


def test_s_dgamma_wraps_and_path_length():
    assert s_dgamma(np.array([3.1, -3.1])) == pytest.approx(2 * np.pi - 6.2, abs=1e-12)
    assert s_dgamma(np.array([0.0, 1.0, -0.5])) == pytest.approx(2.5)
    assert s_dgamma(np.array([0.3])) == 0.0
    assert path_length(np.array([[0, 0, 0], [3, 4, 0], [3, 4, 1.0]])) == pytest.approx(6.0)
    assert path_length(np.zeros((1, 3))) == 0.0


def test_heading_from_path():
    assert heading_from_path(np.array([[0.2, 0.1]])).tolist() == [0.0]
    h = heading_from_path(np.array([[0, 0], [0, 0], [0, 1], [0, 1], [-1, 1.0]]))
    np.testing.assert_allclose(h, [np.pi / 2, np.pi / 2, np.pi / 2, np.pi, np.pi])


def test_offset_term_of_eq5_on_bowl():
    uvmap = geometry("bowl_procedural").uvmap
    a = np.linspace(0, 1.5 * np.pi, 30)
    uv = 0.5 * np.stack([np.cos(a), np.sin(a)], axis=1)
    dt = 0.05
    e0 = end_effector_path(uvmap, uv, delta=0.0, dt=dt)
    e1 = end_effector_path(uvmap, uv, delta=0.01, dt=dt)
    d = np.array([0, 0, 0.01])
    Td = e0.rotation @ d
    np.testing.assert_allclose(e1.linear_velocity - e0.linear_velocity,
                               (Td[1:] - Td[:-1]) / dt, atol=1e-12)
    np.testing.assert_allclose(e0.linear_velocity, np.diff(e0.contact, axis=0) / dt, atol=1e-12)
    np.testing.assert_allclose(e1.angular_velocity, e0.angular_velocity, atol=1e-12)
    assert np.abs(Td[1:] - Td[:-1]).max() > 1e-5                     # the bowl is curved


def test_frames_euler_quat_consistent_on_bowl():
    uvmap = geometry("bowl_procedural").uvmap
    rng = np.random.default_rng(0)
    uv = rng.uniform(-0.8, 0.8, (40, 2))
    ee = end_effector_path(uvmap, uv, heading=rng.uniform(-np.pi, np.pi, 40))
    T = ee.rotation
    np.testing.assert_allclose(T @ np.swapaxes(T, 1, 2), np.broadcast_to(np.eye(3), T.shape),
                               atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(T), 1, atol=1e-12)
    np.testing.assert_allclose(T[:, :, 2], -uvmap.normal(uv), atol=1e-12)
    np.testing.assert_allclose(Rotation.from_euler("XYZ", ee.euler).as_matrix(), T, atol=1e-9)
    np.testing.assert_allclose(Rotation.from_quat(ee.quat, scalar_first=True).as_matrix(), T,
                               atol=1e-9)
    assert (np.sum(ee.quat[1:] * ee.quat[:-1], axis=1) >= 0).all()
    for k in range(39):   # Eq. 6: exp(omega dt) T_t = T_{t+1}
        R = Rotation.from_rotvec(ee.angular_velocity[k] * ee.dt).as_matrix()
        np.testing.assert_allclose(R @ T[k], T[k + 1], atol=1e-9)


def test_seated_frames_on_a_plate_are_the_point_frames(plate):
    uv = np.array([[0.0, 0.0], [0.5, -0.3], [-0.95, 0.9]])
    h = np.array([0.0, 1.0, -2.0])
    np.testing.assert_allclose(seated_normals(plate, uv, 0.04), plate.normal(uv), atol=ATOL)
    np.testing.assert_allclose(tool_frames(plate, uv, h, normal_radius=0.04),
                               tool_frames(plate, uv, h), atol=ATOL)


def test_seated_normal_on_the_spherical_bowl():
    """The spherical cap (radius 9 cm, depth 6 cm: sphere radius R = 9.75 cm). Where the 4 cm
    ball around S stays inside the cap, the mean normal of the sphere patch is the sphere's
    normal at S (symmetry about the radius through S); near the rim the patch is cut on its
    outer side, so the mean normal leans towards the bowl's axis (less tilted than at S)."""
    uvmap = geometry("bowl_procedural").uvmap
    rng = np.random.default_rng(1)
    uv = rng.uniform(-0.9, 0.9, (200, 2))
    S, point = uvmap.point(uv), uvmap.normal(uv)
    seat = seated_normals(uvmap, uv, 0.04)
    np.testing.assert_allclose(np.linalg.norm(seat, axis=1), 1.0, atol=1e-12)
    rim = np.linalg.norm(S[:, None] - uvmap.vertices[uvmap.boundary][None], axis=2).min(axis=1)
    inner, outer = rim > 0.045, rim < 0.02
    assert inner.sum() > 20 and outer.sum() > 20
    angle = np.degrees(np.arccos(np.clip(np.sum(seat * point, axis=1), -1, 1)))
    assert angle[inner].max() < 1.0
    assert np.median(angle[outer]) > 3.0
    assert (seat[outer, 2] > point[outer, 2]).all()  # closer to the vertical axis


def test_seated_tool_frames_follow_the_seated_normal():
    uvmap = geometry("bowl_procedural").uvmap
    rng = np.random.default_rng(2)
    uv, h = rng.uniform(-0.9, 0.9, (50, 2)), rng.uniform(-np.pi, np.pi, 50)
    T = tool_frames(uvmap, uv, h, normal_radius=0.04)
    np.testing.assert_allclose(T @ np.swapaxes(T, 1, 2), np.broadcast_to(np.eye(3), T.shape),
                               atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(T), 1, atol=1e-12)
    np.testing.assert_allclose(T[:, :, 2], -seated_normals(uvmap, uv, 0.04), atol=1e-12)
    # y: the point frame's heading direction, projected onto the seated plane
    y0 = tool_frames(uvmap, uv, h)[:, :, 1]
    z = T[:, :, 2]
    y = y0 - np.sum(y0 * z, axis=1, keepdims=True) * z
    np.testing.assert_allclose(T[:, :, 1], y / np.linalg.norm(y, axis=1, keepdims=True),
                               atol=1e-12)
    ee = end_effector_path(uvmap, uv, h, delta=0.003, normal_radius=0.04)
    np.testing.assert_allclose(ee.rotation, T, atol=1e-12)
    np.testing.assert_allclose(ee.position, ee.contact + 0.003 * T[:, :, 2], atol=1e-12)


def test_csv_round_trip(plate, tmp_path):
    uv = np.array([[-0.5, 0], [0, 0], [0, 0.5], [0.3, 0.5]])
    ee = end_effector_path(plate, uv)
    out = tmp_path / "sub" / "path.csv"
    write_path_csv(out, ee)
    assert out.read_text().splitlines()[0] == ",".join(CSV_COLUMNS)
    assert [p.name for p in out.parent.iterdir()] == ["path.csv"]     # no temporary left
    table = read_path_csv(out)
    assert list(table) == list(CSV_COLUMNS)
    np.testing.assert_array_equal(np.stack([table[c] for c in "xyz"], 1), ee.position)
    np.testing.assert_array_equal(np.stack([table[c] for c in ("alpha", "beta", "gamma")], 1),
                                  ee.euler)
    np.testing.assert_array_equal(np.stack([table["u"], table["v"]], 1), ee.uv)
    np.testing.assert_array_equal(np.stack([table[c] for c in ("qw", "qx", "qy", "qz")], 1),
                                  ee.quat)
    one = end_effector_path(plate, uv[:1])
    write_path_csv(out, one)
    assert read_path_csv(out)["u"].shape == (1,)


@pytest.mark.parametrize("kwargs, word", [
    (dict(uv=np.array([[0.0, 0.0], [np.nan, 0.1]])), "NaN"),
    (dict(uv=np.array([[0.0, 0.0], [np.inf, 0.1]])), "inf"),
    (dict(uv=np.zeros((3, 3))), "(N, 2)"),
    (dict(heading=np.zeros(3)), "heading"),
    (dict(heading=np.array([0.0, np.nan])), "heading"),
    (dict(dt=0.0), "dt"),
    (dict(dt=-0.1), "dt"),
    (dict(delta=np.nan), "delta"),
])
def test_bad_input_is_one_line_error(plate, kwargs, word):
    args = dict(uv=np.array([[0.0, 0.0], [0.1, 0.0]])) | kwargs
    with pytest.raises(CppRLError) as err:
        end_effector_path(plate, **args)
    assert word in str(err.value) and "\n" not in str(err.value)


def test_read_missing_csv(tmp_path):
    with pytest.raises(CppRLError, match="not found"):
        read_path_csv(tmp_path / "nope.csv")
