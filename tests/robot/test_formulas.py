"""One formula per rule (:mod:`robot.formulas` and the shared functions of the model): every path
that evaluates a rule, floats, numpy, numba and JAX, gives the shared formula's bits; the two library
evaluations kept on purpose (numpy's ``np.sinc`` for the simulated truth, ``jnp.sinc`` for JAX's
derivatives) are within 2 ulps of it where the arcs and flows use it (``|u| <= 1``)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from estimators import exact
from robot import formulas, kinematics
from robot.camera import PinholeCamera
from robot.geometry import PAPER_SIM_GEOMETRY, RobotGeometry
from robot.landmark import Landmark, camera_frame, image_features, project
from robot.obstacle_tracking import ObstacleTrack, advance
from robot.sim.vision import CameraSensor
from robot.sim.world import World

RNG_SEED = 20251221


def _arguments(size: int = 4000) -> np.ndarray:
    """Arguments of every scale, signs, zeros, subnormals and the arcs' typical range."""
    rng = np.random.default_rng(RNG_SEED)
    u = rng.normal(size=size) * np.logspace(-310, 3, size)
    return np.concatenate([u, rng.uniform(-4.0, 4.0, size), [0.0, -0.0, 5e-324, -5e-324, 1e-300, math.pi]])


def _within_two_ulps(library, shared) -> bool:
    """Both rescale ``u`` by ``pi`` and back, which costs an ulp of ``u``; a value just under 1 has
    half the spacing of 1, so that ulp reads as 2."""
    return bool(np.all(np.abs(library - shared) <= 2 * np.spacing(np.abs(shared))))


def _same_bits(a, b) -> bool:
    return np.array_equal(np.asarray(a, dtype=float), np.asarray(b, dtype=float))


def test_sinc_is_sin_over_u_with_limit_one():
    u = _arguments()
    got = formulas.sinc(u, np.sin, np.where)
    nonzero = u != 0.0
    assert _same_bits(got[nonzero], np.sin(u[nonzero]) / u[nonzero])
    assert np.all(got[~nonzero] == 1.0)
    assert formulas.sinc(0.0) == 1.0 and formulas.sinc(-0.0) == 1.0


def test_sinc_floats_and_arrays_are_one_formula():
    u = _arguments()
    floats = [formulas.sinc(x) for x in u.tolist()]
    assert _same_bits(floats, exact.sinc_array(u))
    assert _same_bits([exact.sinc_scalar(x) for x in u.tolist()], floats)
    assert exact.sinc_array(u.reshape(2, -1)).shape == (2, u.size // 2)


def test_simulated_truth_sinc_is_numpys_library_within_two_ulps_of_the_model():
    u = _arguments()
    truth = kinematics.sinc(u)
    assert _same_bits(truth, np.sinc(u / np.pi))
    near = np.abs(u) <= 1.0
    assert _within_two_ulps(truth[near], formulas.sinc(u[near], np.sin, np.where))


def test_move_float_path_is_the_array_path_bit_for_bit():
    rng = np.random.default_rng(RNG_SEED)
    for _ in range(300):
        pose, qdot = rng.normal(size=3), rng.normal(size=3) * np.array([1.0, 2.0, 1.0])
        qdot[1] = 0.0 if rng.random() < 0.2 else qdot[1]
        theta, tau = float(rng.normal()), float(rng.uniform(1e-3, 0.2))
        one_pose, one_theta = kinematics.move(pose, theta, qdot, tau)  # the float path
        many_pose, many_theta = kinematics.move(pose[None], np.array([theta]), qdot[None], np.array([tau]))
        assert _same_bits(one_pose, many_pose[0]) and _same_bits(one_theta, many_theta[0])


def test_arc_floats_and_arrays_agree_and_match_the_circle():
    rng = np.random.default_rng(RNG_SEED)
    x, y, phi, v, omega, tau = (rng.normal(size=500) for _ in range(6))
    arrays = formulas.arc(x, y, phi, v, omega, tau, np.sin, np.cos, lambda u: formulas.sinc(u, np.sin, np.where))
    floats = [formulas.arc(*args) for args in zip(*(a.tolist() for a in (x, y, phi, v, omega, tau)))]
    assert _same_bits(np.array(floats).T, np.array(arrays))
    # the circle of radius v / omega about the centre of rotation
    cx, cy = x - v / omega * np.sin(phi), y + v / omega * np.cos(phi)
    tol = 1e-9 * (1 + np.abs(v / omega))
    assert np.all(np.abs(arrays[0] - (cx + v / omega * np.sin(arrays[2]))) <= tol)
    assert np.all(np.abs(arrays[1] - (cy - v / omega * np.cos(arrays[2]))) <= tol)


def test_obstacle_track_moves_by_the_shared_arc():
    points = np.array([[1.0, 0.5], [2.0, -0.25]])
    v, omega, dt = 0.3, 0.7, 0.05
    moved = advance(ObstacleTrack(points, 0.1, 1.0), v, omega, dt)
    dx, dy, turn = formulas.arc(0.0, 0.0, 0.0, v, omega, dt)
    c, s = math.cos(turn), math.sin(turn)
    expected = (points - [dx, dy]) @ np.array([[c, -s], [s, c]])
    np.testing.assert_allclose(moved.points, expected, rtol=0, atol=1e-15)
    assert moved.alpha == formulas.wrap_angle(0.1 - omega * dt)


def test_wrap_angle_floats_and_arrays_agree_and_land_in_range():
    a = np.concatenate([np.linspace(-50.0, 50.0, 2001), [math.pi, -math.pi, 0.0, 3 * math.pi]])
    wrapped = formulas.wrap_angle(a)
    assert _same_bits(wrapped, [formulas.wrap_angle(x) for x in a.tolist()])
    assert np.all((wrapped >= -math.pi) & (wrapped < math.pi))
    np.testing.assert_allclose(np.cos(wrapped), np.cos(a), atol=1e-12)


@pytest.mark.parametrize("geometry", [PAPER_SIM_GEOMETRY, RobotGeometry(Dx=0.2, Cx=-0.03, Cy=0.04)])
def test_camera_frame_float_path_is_the_array_path_bit_for_bit(geometry):
    rng = np.random.default_rng(RNG_SEED)
    for _ in range(200):
        pose, theta = rng.normal(size=3), float(rng.normal())
        one = camera_frame(pose, theta, geometry)  # the float path
        many = camera_frame(pose[None], np.array([theta]), geometry)
        assert all(_same_bits(a, b[0]) for a, b in zip(one, many))


def test_projection_is_one_formula_in_project_and_the_camera_sensor():
    landmark = Landmark.grid([3.0, 0.2, 0.5], 0.6, 0.4, 3, 3, math.pi)
    pose, theta = np.array([0.1, -0.2, 0.05]), 0.1
    s, z = project(landmark.points, pose, theta, PAPER_SIM_GEOMETRY)
    obs = CameraSensor().observe(World(), landmark, pose, theta, PAPER_SIM_GEOMETRY, 0, np.random.default_rng(0))
    assert _same_bits(obs.s_true, s) and _same_bits(obs.z_true, z)
    cam = np.array([[0.1, 0.2, 2.0], [-0.3, 0.4, 4.0]])
    assert _same_bits(image_features(cam, 2.0), [2.0 * 0.1 / 2.0, 2.0 * 0.2 / 2.0, 2.0 * -0.3 / 4.0, 2.0 * 0.4 / 4.0])


def test_points_behind_the_camera_have_no_features_in_the_sensor():
    landmark = Landmark(np.array([[2.0, 0.0, 0.5], [-2.0, 0.0, 0.5]]))  # one ahead, one behind
    obs = CameraSensor().observe(World(), landmark, np.zeros(3), 0.0, PAPER_SIM_GEOMETRY, 0, np.random.default_rng(0))
    assert np.isnan(obs.s_true[2:]).all() and np.isfinite(obs.s_true[:2]).all()
    assert obs.visible.tolist() == [True, False]


def test_pixels_and_in_image_are_one_formula():
    camera = PinholeCamera()
    rng = np.random.default_rng(RNG_SEED)
    s = rng.uniform(-0.9, 0.9, (50, 8))
    col, row = camera.pixel_coordinates(s)
    assert _same_bits(camera.to_pixels(s), np.stack([col, row], axis=-1))
    assert np.array_equal(camera.in_image(s), camera.contains(col, row))
    assert camera.contains(np.array([0.0, 640.0, -1e-9, np.nan]), np.array([0.0, 480.0, 1.0, 1.0])).tolist() == [
        True, True, False, False]
    np.testing.assert_allclose(camera.from_pixels(camera.to_pixels(s)), s, rtol=0, atol=1e-15)


def test_depth_slope_is_one_formula_for_floats_and_arrays():
    rng = np.random.default_rng(RNG_SEED)
    v, w, A, gnorm, dt, reach = (rng.normal(size=300) for _ in range(6))
    arrays = exact.depth_slope(v, w, A, gnorm, np.abs(dt), np.abs(reach), 0.1, -0.03)
    floats = [exact.depth_slope(*args, 0.1, -0.03) for args in zip(v.tolist(), w.tolist(), A.tolist(),
                                                                      gnorm.tolist(), np.abs(dt).tolist(),
                                                                      np.abs(reach).tolist())]
    assert _same_bits(arrays, floats)


def test_compiled_formulas_are_the_shared_ones_bit_for_bit():
    exact_numba = pytest.importorskip("estimators.exact_numba")
    u = _arguments(1000)
    assert _same_bits([exact_numba._sinc(x) for x in u.tolist()], exact.sinc_array(u))
    rng = np.random.default_rng(RNG_SEED)
    for args in rng.normal(size=(200, 6)).tolist():
        args[4], args[5] = abs(args[4]), abs(args[5])
        assert exact_numba._depth_slope(*args, 0.1, -0.03) == exact.depth_slope(*args, 0.1, -0.03)
    for v, w, p, theta, dt in rng.normal(size=(200, 5)).tolist():
        compiled = exact_numba._coefficients(v, w, p, theta, abs(dt), 0.1, -0.03, 0.04, exact_numba._sin,
                                             exact_numba._cos, exact_numba._sinc)
        shared = exact.flow_coefficients(v, w, p, theta, abs(dt), 0.1, -0.03, 0.04, math.sin, math.cos,
                                         exact.sinc_scalar)
        assert _same_bits(compiled, shared)


def test_jax_sinc_is_within_two_ulps_of_the_shared_formula():
    exact_jax = pytest.importorskip("estimators.exact_jax")
    jax, _ = exact_jax.jax_modules()
    u = _arguments(1000)
    u = u[np.abs(u) <= 1.0]
    with jax.enable_x64(True):
        got = np.asarray(exact_jax._sinc(u))
    assert _within_two_ulps(got, exact.sinc_array(u))


def test_ray_slopes_invert_the_pixels_of_a_ray():
    camera = PinholeCamera(f=0.5)
    cam = np.array([[0.2, -0.3, 2.0], [-0.1, 0.4, 3.0]])
    col, row = camera.pixel_coordinates(image_features(cam, camera.f))
    np.testing.assert_allclose(camera.column_slope(col), cam[:, 1] / cam[:, 2], rtol=0, atol=1e-15)
    np.testing.assert_allclose(camera.row_slope(row), cam[:, 0] / cam[:, 2], rtol=0, atol=1e-15)


def test_casadi_right_hand_side_is_the_shared_screw_and_point_rates():
    ca = pytest.importorskip("casadi")
    from robot.geometry import reduced_screw, screw_components
    from robot.interaction import point_rates, psi_dot

    g = RobotGeometry(Dx=0.2, Cx=-0.03, Cy=0.04)
    x = ca.SX.sym("x", 7)  # X, Y, z, v, omega, varpi, theta
    screw = screw_components(x[3], x[4], x[5], x[6], g.Dx, g.Cx, g.Cy, ca.sin, ca.cos)
    rhs = ca.Function("rhs", [x], [ca.vertcat(*point_rates(x[0], x[1], x[2], *screw, 0.5))])
    rng = np.random.default_rng(RNG_SEED)
    for X, Y, z, v, w, p, theta in rng.normal(size=(50, 7)).tolist():
        z = abs(z) + 0.5
        got = np.array(rhs([X, Y, z, v, w, p, theta])).ravel()
        expected = psi_dot(np.array([X, Y, z]), np.array([v, w, p]), theta, g, 0.5)
        np.testing.assert_allclose(got, expected, rtol=1e-14, atol=1e-14)
        np.testing.assert_allclose(np.array(ca.vertcat(*screw_components(v, w, p, theta, g.Dx, g.Cx, g.Cy, ca.sin,
                                                                          ca.cos))).ravel(),
                                   reduced_screw(theta, [v, w, p], g), rtol=1e-15, atol=1e-15)
