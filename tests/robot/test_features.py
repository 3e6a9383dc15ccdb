"""robot.features: the point and line interaction matrices against Corke's Machine Vision Toolbox (stored and,
where installed, live) and against finite differences of the rigid motion; the plane's rule; the state layout."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from robot import features
from robot.features import Lines, Points, image_line, interpretation_normal
from robot.platforms.rigid_motion import mvtb_delta, plane_motion, point_motion

MVTB = json.loads((Path(__file__).resolve().parents[1] / "data" / "mvtb_interaction.json").read_text())


def test_point_matrix_equals_mvtb_visjac_p_stored():
    # MVTB's CentralCamera(f, rho=1, pp=0) has pixels (f x, f y) = (X, Y): the same matrix, one rounding apart
    for case in MVTB["points"]:
        L = Points().interaction(np.array(case["s"]), np.array(case["z"]), case["f"])
        np.testing.assert_allclose(L, np.array(case["L"]), rtol=1e-14, atol=1e-15)


def test_line_matrix_equals_mvtb_visjac_l_stored():
    # MVTB orders a line (theta, rho) and its rows theta then rho; ours are (rho, theta)
    for case in MVTB["lines"]:
        L = Lines().interaction(np.array([[case["rho"], case["theta"]]]), np.array([case["plane"]]))
        np.testing.assert_allclose(L, np.array(case["L_theta_rho"])[::-1], rtol=1e-14, atol=1e-15)


def test_matrices_equal_mvtb_live(rng):
    mvtb = pytest.importorskip("machinevisiontoolbox")
    f = 1.7
    s, z = rng.uniform(-0.6, 0.6, (5, 2)) * f, rng.uniform(0.5, 3.0, 5)
    camera = mvtb.CentralCamera(f=f, rho=1, pp=(0, 0))
    np.testing.assert_allclose(Points().interaction(s, z, f), camera.visjac_p(s.T, z), rtol=1e-14, atol=1e-15)
    rho, theta, plane = 0.3, -2.1, np.array([0.2, -0.5, 1.0, -2.0])
    np.testing.assert_allclose(Lines().interaction(np.array([[rho, theta]]), plane[None]),
                               camera.visjac_l(np.array([[theta], [rho]]), plane)[::-1], rtol=1e-14, atol=1e-15)


def _random_twist(rng):
    return np.concatenate([rng.uniform(-0.5, 0.5, 3), rng.uniform(-1.0, 1.0, 3)])


@pytest.mark.parametrize("f", [1.0, 2.3])
def test_point_rates_are_the_derivative_of_the_rigid_motion(rng, f):
    # central differences of the exact screw motion: truncation O(h^2) ~ 1e-10 with h = 1e-5
    P = np.column_stack([rng.uniform(-1, 1, (4, 2)), rng.uniform(1, 3, 4)])
    twist, h = _random_twist(rng), 1e-5
    sz = []
    for t in (-h, h):
        R, p = point_motion(twist, t)
        sz.append(np.concatenate(Points.from_camera_points(P @ R.T + p, f), axis=-1))
    numeric = (sz[1] - sz[0]) / (2 * h)
    s, z = Points.from_camera_points(P, f)
    s_dot, z_dot = Points().rates(s, z, twist[None], f)
    np.testing.assert_allclose(np.concatenate([s_dot, z_dot], axis=-1), numeric, atol=1e-8)
    np.testing.assert_allclose((Points().interaction(s, z, f) @ twist).reshape(-1, 2), s_dot, rtol=1e-13, atol=1e-14)


@pytest.mark.parametrize("f", [1.0, 0.8])
def test_line_rates_are_the_derivative_of_the_rigid_motion(rng, f):
    # a 3-D line through two points of a plane; its image line and plane moved by the exact screw motion
    plane = np.array([0.3, -0.4, 1.0, -2.5])
    A = np.array([0.4, -0.2, (2.5 - 0.3 * 0.4 - 0.4 * 0.2) / 1.0])
    B = np.array([-0.3, 0.5, (2.5 + 0.3 * 0.3 + 0.4 * 0.5) / 1.0])
    assert abs(plane[:3] @ A + plane[3]) < 1e-15 and abs(plane[:3] @ B + plane[3]) < 1e-15
    s = image_line(A, B, f)
    twist, h = _random_twist(rng), 1e-5
    lines, planes = [], []
    for t in (-h, h):
        R, p = point_motion(twist, t)
        lines.append(image_line(R @ A + p, R @ B + p, f, near=s[1]))
        n, d = plane_motion(plane[:3], plane[3], twist, t)
        planes.append(np.append(n, d))
    s_dot, plane_dot = Lines().rates(s[None], plane[None], twist[None], f)
    np.testing.assert_allclose(s_dot[0], (lines[1] - lines[0]) / (2 * h), atol=1e-8)
    np.testing.assert_allclose(plane_dot[0], (planes[1] - planes[0]) / (2 * h), atol=1e-8)
    np.testing.assert_allclose(Lines().interaction(s[None], plane[None], f) @ twist, s_dot[0], rtol=1e-13, atol=1e-14)


def test_line_matrix_does_not_depend_on_the_plane_chosen(rng):
    # any plane through the 3-D line: add a multiple of the interpretation plane (through the camera centre)
    f, s, plane = 1.4, np.array([[0.25, 0.9]]), np.array([[0.2, 0.1, -1.0, 3.0]])
    other = plane + np.append(2.7 * interpretation_normal(s, f), 0.0)
    np.testing.assert_allclose(Lines().interaction(s, other, f), Lines().interaction(s, plane, f), rtol=1e-13, atol=1e-14)


def test_layout_split_join_and_errors():
    pts = features.get("points")
    psi = np.array([0.1, 0.2, 0.3, 0.4, 2.0, 3.0])
    s, z = pts.split(psi)
    assert s.shape == (2, 2) and z.shape == (2, 1)
    np.testing.assert_array_equal(pts.join(s, z), psi)
    ln = features.get("lines")
    assert ln.count(np.zeros((3, 12))) == 2
    with pytest.raises(ValueError, match=r"psi must have shape \(\.\.\., 6 n\) for lines"):
        ln.split(np.zeros(7))
    with pytest.raises(ValueError, match=r"depth z must be > 0, got z\[1, 0\] = -1.0"):
        pts.check_depth(np.array([[2.0], [-1.0]]))
    with pytest.raises(ValueError, match=r"plane offset d must be nonzero.*d\[0\]"):
        ln.interaction(np.array([[0.1, 0.2]]), np.array([[0.0, 0.0, 1.0, 0.0]]))
    with pytest.raises(ValueError, match="unknown features 'ellipses'; valid names: lines, points"):
        features.get("ellipses")
    with pytest.raises(ValueError, match=r"twist must have shape \(\.\.\., 6\)"):
        pts.psi_dot(psi, np.zeros(3))


def test_point_ibvs_repeats_mvtb_simulation():
    # MVTB's IBVS (tests/data/mvtb_ibvs.json): v = -lambda pinv(L) e, then pose = pose @ SE3.Delta(v); with our
    # point matrix and that step the run is MVTB's to round-off accumulated over 40 steps (1e-12)
    run = json.loads((Path(__file__).resolve().parents[1] / "data" / "mvtb_ibvs.json").read_text())
    f, gain = run["f"], run["lambda"]
    world = np.array(run["points_world"])
    p_star = np.array(run["p_star"])
    pose = np.array(run["pose_0"])
    for uv_ref, vel_ref, pose_ref in zip(run["uv"], run["velocity"], run["pose"]):
        inv = np.linalg.inv(pose)
        P = world @ inv[:3, :3].T + inv[:3, 3]
        s, z = Points.from_camera_points(P, f)
        np.testing.assert_allclose(s, uv_ref, rtol=1e-12, atol=1e-12)
        e = (s - p_star).ravel()  # point after point: MVTB's column-wise flattening of its 2 x N array
        v = -gain * np.linalg.pinv(Points().interaction(s, z, f)) @ e
        step = mvtb_delta(v)
        # MVTB records the step's tr2delta: its translation and vex(R - I)
        R = step[:3, :3] - np.eye(3)
        np.testing.assert_allclose(np.r_[step[:3, 3], 0.5 * (R[2, 1] - R[1, 2]), 0.5 * (R[0, 2] - R[2, 0]),
                                         0.5 * (R[1, 0] - R[0, 1])], vel_ref, rtol=1e-10, atol=1e-12)
        pose = pose @ step
        np.testing.assert_allclose(pose, pose_ref, rtol=1e-12, atol=1e-12)
    assert np.abs(s - p_star).max() < 0.05  # the run converges toward the goal's image
