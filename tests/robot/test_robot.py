"""The robot model: eq. (1) against the frames, the unicycle arcs, projection, the camera,
and eq. (3)-(4) against finite differences of the exact motion."""

from __future__ import annotations

import math

import numpy as np
import pytest

import robot
from robot.geometry import PAPER_SIM_GEOMETRY, RobotGeometry

from tests.helpers import GEOMETRIES, random_case, random_state

THETAS = np.linspace(-math.pi, math.pi, 37)
GEOMETRY_LIST = [
    PAPER_SIM_GEOMETRY,
    RobotGeometry(Dx=0.2, Cx=-0.03, Cy=0.04),
    RobotGeometry(Dx=-0.15, Cx=0.0, Cy=0.0),
    RobotGeometry(Dx=1e-3, Cx=0.3, Cy=-0.2),
]


# -- eq. (1): the reduced Jacobian ---------------------------------------------------


@pytest.mark.parametrize("geometry", GEOMETRY_LIST, ids=lambda g: f"Dx={g.Dx},Cx={g.Cx},Cy={g.Cy}")
def test_reduced_jacobian_inverse_is_the_inverse(geometry):
    J = robot.reduced_jacobian(THETAS, geometry)
    Jinv = robot.reduced_jacobian_inverse(THETAS, geometry)
    assert J.shape == Jinv.shape == (THETAS.size, 3, 3)
    # Entries are O(1/Dx) at most; 1e-12 relative to that leaves room for a few
    # roundings of the closed-form cofactors and nothing more.
    scale = max(1.0, 1.0 / abs(geometry.Dx))
    np.testing.assert_allclose(J @ Jinv, np.broadcast_to(np.eye(3), J.shape), rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(Jinv @ J, np.broadcast_to(np.eye(3), J.shape), rtol=0, atol=1e-12 * scale)
    # ... and agrees with a numerical inverse
    np.testing.assert_allclose(Jinv, np.linalg.inv(J), rtol=1e-10, atol=1e-12 * scale)


@pytest.mark.parametrize("geometry", GEOMETRY_LIST, ids=lambda g: f"Dx={g.Dx},Cx={g.Cx},Cy={g.Cy}")
def test_det_reduced_jacobian_is_Dx(geometry):
    det = np.linalg.det(robot.reduced_jacobian(THETAS, geometry))
    # LU determinant of a 3x3 with O(1) entries: a few ulps.
    np.testing.assert_allclose(det, geometry.Dx, rtol=0, atol=1e-13)


def test_reduced_jacobian_scalar_theta_and_entries():
    g = RobotGeometry(Dx=0.2, Cx=-0.03, Cy=0.04)
    th = 0.7
    J = robot.reduced_jacobian(th, g)
    c, s = math.cos(th), math.sin(th)
    want = np.array([[-s, g.Dx * c + g.Cx, g.Cx], [c, g.Dx * s - g.Cy, -g.Cy], [0.0, -1.0, -1.0]])
    assert J.shape == (3, 3)
    # eq. (1) printed entry by entry: the same arithmetic, so equal to 1 ulp.
    np.testing.assert_allclose(J, want, rtol=0, atol=1e-15)


def test_reduced_jacobian_inverse_with_Dx_zero_raises():
    g = RobotGeometry(Dx=0.0, Cx=0.05, Cy=0.02)
    with pytest.raises(ValueError, match="Dx"):
        robot.reduced_jacobian_inverse(0.3, g)


def test_reduced_jacobian_rejects_nan_theta():
    with pytest.raises(ValueError, match="theta"):
        robot.reduced_jacobian(np.array([0.0, np.nan]))


@pytest.mark.parametrize("name", ["paper", "other"])
def test_reduced_jacobian_matches_camera_velocity_by_finite_differences(name, rng):
    """(V_yC, V_zC, Omega_xC) = J_r(theta) qdot, eq. (1), from the camera pose alone."""
    geometry, _ = GEOMETRIES[name]
    tau = 1e-5
    for _ in range(25):
        pose = np.array([rng.uniform(-2, 2), rng.uniform(-2, 2), rng.uniform(-math.pi, math.pi)])
        theta = rng.uniform(-math.pi / 2, math.pi / 2)
        qdot = np.array([rng.uniform(-0.5, 0.5), rng.uniform(-1, 1), rng.uniform(-1, 1)])
        centre0, z_c, y_c = robot.camera_frame(pose, theta, geometry)
        (p_plus, th_plus), (p_minus, th_minus) = (robot.move(pose, theta, qdot, s * tau) for s in (1, -1))
        c_plus = robot.camera_frame(p_plus, th_plus, geometry)[0]
        c_minus = robot.camera_frame(p_minus, th_minus, geometry)[0]
        vel = (c_plus - c_minus) / (2 * tau)  # central difference: O(tau^2) = 1e-10
        heading_rate = ((p_plus[2] + th_plus) - (p_minus[2] + th_minus)) / (2 * tau)
        assert vel[2] == pytest.approx(0.0, abs=1e-12)  # the camera moves horizontally
        screw = np.array([vel[:2] @ y_c, vel[:2] @ z_c, -heading_rate])
        # 1e-6: truncation ~1e-10 plus round-off eps / tau ~ 1e-11, with a wide margin.
        np.testing.assert_allclose(robot.reduced_jacobian(theta, geometry) @ qdot, screw, rtol=0, atol=1e-6)


# -- kinematics: the unicycle arcs ---------------------------------------------------


def test_unicycle_arc_straight_line_at_omega_zero(rng):
    for _ in range(10):
        pose = rng.uniform(-1, 1, 3)
        v, tau = rng.uniform(-0.5, 0.5), rng.uniform(0.0, 2.0)
        got = robot.unicycle_arc(pose, v, 0.0, tau)
        want = [pose[0] + v * tau * math.cos(pose[2]), pose[1] + v * tau * math.sin(pose[2]), pose[2]]
        # the same products: equal to a few ulps
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-15)


def test_unicycle_arc_tiny_omega_matches_straight_line_and_circle(rng):
    pose = np.array([0.3, -0.2, 0.9])
    v, tau = 0.4, 1.5
    straight = robot.unicycle_arc(pose, v, 0.0, tau)
    for omega in (1e-12, -1e-9, 1e-7):
        got = robot.unicycle_arc(pose, v, omega, tau)
        # The arc leaves the line by v tau^2 omega / 2 (<= 5e-8 here): bound it by that.
        dev = abs(v) * tau**2 * abs(omega)
        np.testing.assert_allclose(got[:2], straight[:2], rtol=0, atol=dev + 1e-15)
        assert got[2] == pose[2] + omega * tau
    # Away from 0 the chord must equal the textbook circle x = (v/omega)(sin(phi') - sin(phi)) ...;
    # that form loses ~eps v / omega to cancellation (5e-13 at omega = 1e-3).
    for omega in (1e-3, 0.4, -1.0, 3.0):
        phi1 = pose[2] + omega * tau
        circle = [
            pose[0] + v / omega * (math.sin(phi1) - math.sin(pose[2])),
            pose[1] - v / omega * (math.cos(phi1) - math.cos(pose[2])),
            phi1,
        ]
        np.testing.assert_allclose(robot.unicycle_arc(pose, v, omega, tau), circle, rtol=0, atol=1e-12)


def test_unicycle_arc_composes(rng):
    for _ in range(20):
        pose = rng.uniform(-1, 1, 3)
        v, omega = rng.uniform(-0.5, 0.5), rng.choice([0.0, 1e-9, rng.uniform(-1, 1)])
        t1, t2 = rng.uniform(0, 1, 2)
        two = robot.unicycle_arc(robot.unicycle_arc(pose, v, omega, t1), v, omega, t2)
        one = robot.unicycle_arc(pose, v, omega, t1 + t2)
        # exact motion composes; round-off of two evaluations of O(1) values
        np.testing.assert_allclose(two, one, rtol=0, atol=1e-14)


def test_unicycle_arc_batched_and_move():
    poses = np.array([[0.0, 0.0, 0.0], [1.0, 2.0, 0.5]])
    out = robot.unicycle_arc(poses, np.array([0.5, -0.2]), np.array([0.0, 1.0]), 0.3)
    assert out.shape == (2, 3)
    for i in range(2):
        np.testing.assert_array_equal(out[i], robot.unicycle_arc(poses[i], [0.5, -0.2][i], [0.0, 1.0][i], 0.3))
    pose1, theta1 = robot.move(poses[1], 0.2, np.array([0.5, 1.0, -0.7]), 0.3)
    np.testing.assert_array_equal(pose1, robot.unicycle_arc(poses[1], 0.5, 1.0, 0.3))
    assert theta1 == pytest.approx(0.2 - 0.7 * 0.3, abs=1e-16)


def test_unicycle_arc_bad_pose():
    with pytest.raises(ValueError, match="pose"):
        robot.unicycle_arc(np.zeros(2), 0.1, 0.1, 0.1)
    with pytest.raises(ValueError, match="omega"):
        robot.unicycle_arc(np.zeros(3), 0.1, np.nan, 0.1)


def test_sinc():
    u = np.array([0.0, 1e-12, 1e-6, 0.5, -2.0, math.pi])
    want = [1.0, 1.0, 1.0 - 1e-12 / 6, math.sin(0.5) / 0.5, math.sin(-2.0) / -2.0, 0.0]
    np.testing.assert_allclose(robot.sinc(u), want, rtol=1e-15, atol=1e-16)


# -- landmark: projection and back-projection ----------------------------------------


@pytest.mark.parametrize("name", ["paper", "other"])
def test_project_backproject_round_trip(name, rng):
    geometry, f = GEOMETRIES[name]
    pose = np.array([0.4, -1.0, 0.6])
    theta = -0.3
    for n in (1, 4, 9):
        psi = random_state(rng, n)
        s, z = robot.split_psi(psi)
        points = robot.backproject(s, z, pose, theta, geometry, f)
        assert points.shape == (n, 3)
        s2, z2 = robot.project(points, pose, theta, geometry, f)
        # two rigid transforms of O(1) coordinates, a division by z >= 0.8: ~1e-15
        np.testing.assert_allclose(s2, s, rtol=0, atol=1e-12)
        np.testing.assert_allclose(z2, z, rtol=0, atol=1e-12)
        np.testing.assert_allclose(robot.backproject(s2, z2, pose, theta, geometry, f), points, rtol=0, atol=1e-12)
        np.testing.assert_allclose(robot.join_psi(s2, z2), psi, rtol=0, atol=1e-12)


def test_camera_coordinates_of_a_point_straight_ahead():
    g = PAPER_SIM_GEOMETRY
    pose, theta = np.array([1.0, 2.0, 0.3]), 0.4
    centre, z_c, y_c = robot.camera_frame(pose, theta, g)
    # the frame: z_C along phi + theta, y_C to its left, centre at the camera height
    np.testing.assert_allclose(z_c, [math.cos(0.7), math.sin(0.7)], atol=1e-15)
    np.testing.assert_allclose(y_c, [-math.sin(0.7), math.cos(0.7)], atol=1e-15)
    assert centre[2] == g.camera_height
    point = np.concatenate([centre[:2] + 2.0 * z_c + 0.5 * y_c, [g.camera_height - 0.25]])
    cam = robot.camera_coordinates(point[None], pose, theta, g)[0]
    np.testing.assert_allclose(cam, [0.25, 0.5, 2.0], atol=1e-14)  # x_C points down
    s, z = robot.project(point[None], pose, theta, g, f=2.0)
    np.testing.assert_allclose(s, [2.0 * 0.25 / 2.0, 2.0 * 0.5 / 2.0], atol=1e-14)
    np.testing.assert_allclose(z, [2.0], atol=1e-14)


def test_project_point_behind_raises():
    g = PAPER_SIM_GEOMETRY
    behind = np.array([[-3.0, 0.0, 0.5]])
    with pytest.raises(ValueError, match="z"):
        robot.project(behind, np.zeros(3), 0.0, g)


def test_split_join_psi():
    psi = np.arange(12.0).reshape(2, 6)
    s, z = robot.split_psi(psi)
    np.testing.assert_array_equal(s, [[0, 1, 2, 3], [6, 7, 8, 9]])
    np.testing.assert_array_equal(z, [[4, 5], [10, 11]])
    np.testing.assert_array_equal(robot.join_psi(s, z), psi)


# -- the pinhole camera --------------------------------------------------------------


def test_pinhole_pixels_round_trip(rng):
    cam = robot.PinholeCamera(f=1.5)
    s = rng.uniform(-0.6, 0.6, (5, 8))
    px = cam.to_pixels(s)
    assert px.shape == (5, 4, 2)
    # affine map and its inverse, pixel values ~1e3: round-off ~1e-13 in units of f
    np.testing.assert_allclose(cam.from_pixels(px), s, rtol=0, atol=1e-12)
    # the centre of the image is the optical axis; X grows with the row, Y shrinks the column
    np.testing.assert_allclose(cam.to_pixels(np.zeros(2)), [[320.0, 240.0]], atol=1e-12)
    px1 = cam.to_pixels(np.array([0.1, 0.2]))[0]
    assert px1[1] > 240.0 and px1[0] < 320.0
    np.testing.assert_allclose(px1, [320.0 - 0.2 * cam.pixels_per_unit, 240.0 + 0.1 * cam.pixels_per_unit])


def test_pinhole_default_field_of_view():
    cam = robot.PinholeCamera()
    h, v = cam.field_of_view
    assert h == pytest.approx(math.radians(60.0), abs=1e-14)
    assert v == pytest.approx(2 * math.atan(240.0 * math.tan(math.radians(30.0)) / 320.0), abs=1e-14)
    assert cam.pixels_per_unit == pytest.approx(320.0 / math.tan(math.radians(30.0)), rel=1e-15)


def test_pinhole_in_image():
    cam = robot.PinholeCamera()
    half_w = math.tan(math.radians(30.0))  # Y at the left/right border, f = 1
    s = np.array([0.0, 0.0, 0.0, 0.99 * half_w, 0.0, 1.01 * half_w, 0.0, -1.01 * half_w, 2.0, 0.0])
    np.testing.assert_array_equal(cam.in_image(s), [True, True, False, False, False])
    np.testing.assert_array_equal(cam.in_image(s, z=np.array([1.0, -1.0, 1.0, 1.0, 1.0])), [True, False, False, False, False])


def test_pinhole_rejects_bad_parameters():
    with pytest.raises(ValueError, match="f"):
        robot.PinholeCamera(f=0.0)
    with pytest.raises(ValueError, match="focal_px"):
        robot.PinholeCamera(focal_px=-1.0)
    with pytest.raises(ValueError, match="width"):
        robot.PinholeCamera(width=0)


# -- eq. (3)-(5): interaction matrix and depth row -----------------------------------


@pytest.mark.parametrize("name", ["paper", "other"])
def test_psi_dot_is_the_time_derivative_of_the_exact_motion(name, rng):
    """d psi / dt at tau -> 0 of geometric_flow (which never uses eq. (4)) equals L_(psi) J_r qdot."""
    geometry, f = GEOMETRIES[name]
    tau = 1e-5
    text_sign_checked = 0
    for n in (1, 4, 9):
        for _ in range(4):
            psi, qdot, theta, _ = random_case(rng, n)
            fd = (
                robot.geometric_flow(psi, qdot, theta, tau, geometry, f)
                - robot.geometric_flow(psi, qdot, theta, -tau, geometry, f)
            ) / (2 * tau)
            s, z = robot.split_psi(psi)
            screw = robot.reduced_jacobian(theta, geometry) @ qdot
            Ls = robot.interaction_matrix(s, z, f)
            Lz = robot.depth_row(s[1::2], z, f)
            assert Ls.shape == (2 * n, 3) and Lz.shape == (n, 3)
            by_matrices = np.concatenate([Ls @ screw, Lz @ screw])
            pdot = robot.psi_dot(psi, qdot, theta, geometry, f)
            # central difference, second derivatives O(1): truncation ~1e-10, round-off ~1e-11
            np.testing.assert_allclose(pdot, fd, rtol=0, atol=1e-6)
            np.testing.assert_allclose(by_matrices, pdot, rtol=0, atol=1e-14)
            # the text's L(z) = (0, -1, +zY/f) gives the wrong depth rate
            Lz_text = Lz.copy()
            Lz_text[:, 2] *= -1
            wrong = Lz_text @ screw
            right = fd[2 * n :]
            # (it is off by 2 z Y Omega_xC / f, which is O(0.1) for most draws)
            gap = 2 * np.abs(z * s[1::2] / f * screw[2]).max()
            if gap > 1e-2:
                assert np.abs(wrong - right).max() == pytest.approx(gap, rel=1e-4)
                text_sign_checked += 1
    assert text_sign_checked >= 6


def test_depth_row_sign_and_point_interaction_matrix():
    Y, z, f = 0.3, 2.0, 1.5
    np.testing.assert_array_equal(robot.depth_row(Y, z, f), [0.0, -1.0, -z * Y / f])
    X = -0.2
    L = robot.point_interaction_matrix(X, Y, z, f)
    want = [[0.0, X / z, X * Y / f], [-f / z, Y / z, f + Y * Y / f]]  # eq. (3)
    np.testing.assert_allclose(L, want, rtol=0, atol=1e-16)


def test_psi_dot_batched():
    rng = np.random.default_rng(7)
    psi = np.stack([random_state(rng, 3) for _ in range(4)])
    qdot = rng.uniform(-1, 1, (4, 3))
    theta = rng.uniform(-1, 1, 4)
    out = robot.psi_dot(psi, qdot, theta)
    for b in range(4):
        np.testing.assert_allclose(out[b], robot.psi_dot(psi[b], qdot[b], theta[b]), rtol=0, atol=1e-15)
