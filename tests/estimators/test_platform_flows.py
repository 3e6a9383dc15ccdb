"""estimators.platform_flows: the generic flow against the built-ins on the paper's pair, the screw-motion
closed form against a 40-digit rigid-motion truth, Runge-Kutta orders, and the estimator's interface."""

from __future__ import annotations

from decimal import Decimal, localcontext

import numpy as np
import pytest

import estimators
from estimators import DepthCrossingError
from estimators.platform_flows import PlatformEstimator, has_closed_form
from robot import platforms
from robot.features import Points, image_line, interpretation_normal
from robot.geometry import RobotGeometry

GEOMETRY = RobotGeometry(Dx=0.12, Cx=0.04, Cy=-0.03)
DIGITS = 50  # the truth is carried at 50 digits and so is right to far better than 40


# -- the truth: the rigid motion exp(-t nu^) summed as a power series in Decimal ------------------
def _dec(x) -> list[Decimal]:
    return [Decimal(float(v)) for v in np.ravel(x)]


def _exp_apply(twist, t, point, w) -> list[Decimal]:
    """``exp(M) (point, w)`` with ``M = -t [[omega]_x, v; 0, 0]`` (so ``dP/dt = -v - omega x P``), by its series."""
    vx, vy, vz, ox, oy, oz = _dec(twist)
    t = Decimal(float(t))
    term = list(point) + [w]
    total = list(term)
    for k in range(1, 400):
        x, y, z, h = term
        # M (x, y, z, h) = -t (omega x (x, y, z) + h v, 0)
        term = [-t * (oy * z - oz * y + h * vx) / k, -t * (oz * x - ox * z + h * vy) / k,
                -t * (ox * y - oy * x + h * vz) / k, Decimal(0)]
        total = [a + b for a, b in zip(total, term)]
        if max(abs(c) for c in term) < Decimal(10) ** -(DIGITS + 5):
            return total
    raise AssertionError("the series did not converge")


def _series(x: Decimal, start: int) -> Decimal:
    """``sum (-1)^k x^(2k + start) / (2k + start)!``: sine (start 1) and cosine (start 0)."""
    term = Decimal(1)
    for j in range(1, start + 1):
        term = term * x / j
    total, k = term, start
    while abs(term) > Decimal(10) ** -(DIGITS + 5):
        term = -term * x * x / ((k + 1) * (k + 2))
        total += term
        k += 2
    return total


def _true_points(psi, twist, t, f) -> np.ndarray:
    with localcontext() as ctx:
        ctx.prec = DIGITS
        n = len(psi) // 3
        s, z, F = _dec(psi[: 2 * n]), _dec(psi[2 * n :]), Decimal(float(f))
        out_s, out_z = [], []
        for i in range(n):
            P = [s[2 * i] * z[i] / F, s[2 * i + 1] * z[i] / F, z[i]]
            x, y, zz, _ = _exp_apply(twist, t, P, Decimal(1))
            out_s += [F * x / zz, F * y / zz]
            out_z.append(zz)
        return np.array([float(v) for v in out_s + out_z])


def _cross(a, b):
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


def _dot(a, b):
    return sum(x * y for x, y in zip(a, b))


def _true_line_normal_and_plane(line, plane, twist, t, f):
    """The moved line's interpretation normal (from two of its points moved rigidly) and the moved plane."""
    with localcontext() as ctx:
        ctx.prec = DIGITS
        rho, theta = _dec(line)
        F = Decimal(float(f))
        n1 = [F * _series(theta, 0), F * _series(theta, 1), -rho]  # the interpretation plane, d = 0
        n2, d2 = _dec(plane[:3]), Decimal(float(plane[3]))
        D = _cross(n1, n2)
        # the point of both planes nearest the origin, then a second one along the line
        c1, c2 = d2 * _dot(n1, n2), -d2 * _dot(n1, n1)
        A = [(c1 * a + c2 * b) / _dot(D, D) for a, b in zip(n1, n2)]
        B = [a + d for a, d in zip(A, D)]
        A2, B2 = (_exp_apply(twist, t, P, Decimal(1))[:3] for P in (A, B))
        origin = _exp_apply(twist, t, [Decimal(0)] * 3, Decimal(1))[:3]
        R_n = _exp_apply(twist, t, n2, Decimal(0))[:3]  # a direction (w = 0) turns without moving
        d_new = d2 - _dot(R_n, origin)
        m = _cross(A2, B2)
        return np.array([float(v) for v in m]), np.array([float(v) for v in R_n + [d_new]])


TWISTS = {
    "random": (0.3, -0.2, 0.4, 0.5, -0.7, 0.3),
    "omega 0 (pure translation)": (0.3, -0.2, 0.4, 0.0, 0.0, 0.0),
    "omega 1e-9": (0.3, -0.2, 0.4, 1e-9, -2e-9, 5e-10),
    "omega 1e-6": (0.3, -0.2, 0.4, 1e-6, 3e-7, -2e-6),
    "pure rotation": (0.0, 0.0, 0.0, 0.6, 0.5, -0.9),
    "theta^2 just below 1 (series side)": (0.1, 0.2, -0.1, 0.0, 0.0, 1.0 / 0.5 - 1e-9),
    "theta^2 just above 1": (0.1, 0.2, -0.1, 0.0, 0.0, 1.0 / 0.5 + 1e-9),
    "half a turn about the optical axis": (0.05, 0.0, 0.02, 0.0, 0.0, 2 * np.pi),
    "zero": (0.0,) * 6,
}


@pytest.mark.parametrize("name", list(TWISTS))
@pytest.mark.parametrize("f", [1.0, 1.9])
def test_free_camera_points_exact_flow_equals_the_40_digit_truth(rng, name, f):
    # 1e-13 relative: the screw motion's coefficients and one matrix product are each a few ulps
    twist, dt = np.array(TWISTS[name]), 0.5
    psi = np.concatenate([rng.uniform(-0.4, 0.4, 8) * f, rng.uniform(2.0, 4.0, 4)])
    out = PlatformEstimator("free-camera", method="exact", f=f).propagate(psi, twist, None, dt)
    truth = _true_points(psi, twist, dt, f)
    np.testing.assert_allclose(out, truth, rtol=1e-13, atol=1e-13 * f)


@pytest.mark.parametrize("name", ["random", "omega 0 (pure translation)", "omega 1e-9", "pure rotation", "zero"])
def test_free_camera_lines_exact_flow_equals_the_40_digit_truth(name):
    f, dt, twist = 1.3, 0.5, np.array(TWISTS[name])
    plane = np.array([0.2, -0.3, 1.0, -2.5])
    A, B = np.array([0.4, -0.2, 2.6]), np.array([-0.5, 0.6, 2.4])
    A[2] = -(plane[3] + plane[0] * A[0] + plane[1] * A[1]) / plane[2]
    B[2] = -(plane[3] + plane[0] * B[0] + plane[1] * B[1]) / plane[2]
    line = image_line(A, B, f)
    out = PlatformEstimator("free-camera", "lines", method="exact", f=f).propagate(np.concatenate([line, plane]), twist,
                                                                                   None, dt)
    m_true, plane_true = _true_line_normal_and_plane(line, plane, twist, dt, f)
    m = interpretation_normal(out[:2], f)
    # the same line: normals parallel (sine of their angle at round-off), pointing the same way
    sine = np.linalg.norm(np.cross(m, m_true)) / (np.linalg.norm(m) * np.linalg.norm(m_true))
    assert sine < 1e-13 and m @ m_true > 0
    np.testing.assert_allclose(out[2:], plane_true, rtol=1e-13, atol=1e-13)


def _errors(estimator_for, exact, psi, u, q, dt, substeps):
    return [np.abs(estimator_for(k).propagate(psi, u, q, dt) - exact).max() for k in substeps]


@pytest.mark.parametrize("method, order", [("euler", 1), ("rk4", 4)])
@pytest.mark.parametrize("feature", ["points", "lines"])
def test_runge_kutta_orders_on_the_free_camera(rng, method, order, feature):
    twist, dt = np.array(TWISTS["random"]), 0.4
    psi = (np.concatenate([rng.uniform(-0.3, 0.3, 6), rng.uniform(2.0, 3.0, 3)]) if feature == "points"
           else np.array([0.2, 0.4, 0.1, -0.2, 1.0, -2.5]))
    exact = PlatformEstimator("free-camera", feature, method="exact").propagate(psi, twist, None, dt)
    steps = [2, 4, 8, 16] if order == 4 else [8, 16, 32, 64]
    errors = _errors(lambda k: PlatformEstimator("free-camera", feature, method=method, substeps=k), exact, psi, twist,
                     None, dt, steps)
    slope = -np.polyfit(np.log(steps), np.log(errors), 1)[0]  # error ~ h^order: halving h divides it by 2^order
    assert abs(slope - order) < 0.25, (errors, slope)


def test_generic_flows_on_the_paper_pair_are_the_builtins(rng):
    # the same arithmetic in the same order as estimators.runge_kutta and estimators.exact: equal to round-off
    B = 16
    psi = np.concatenate([rng.uniform(-0.5, 0.5, (B, 8)), rng.uniform(0.8, 3.0, (B, 4))], axis=1)
    u, theta, dt = rng.uniform(-1, 1, (B, 3)), rng.uniform(-3, 3, B), rng.uniform(0.01, 0.3, B)
    for method in ("euler", "rk4", "exact"):
        ours = PlatformEstimator(platforms.CartPan(GEOMETRY), method=method, f=1.5).propagate(psi, u, theta[:, None], dt)
        ref = estimators.create(method, geometry=GEOMETRY, f=1.5).propagate(psi, u, theta, dt)
        np.testing.assert_allclose(ours, ref, rtol=1e-15, atol=1e-15)


def test_cart_fixed_screw_motion_equals_eq_6_with_varpi_zero(rng):
    # two closed forms of one motion (screw motion, eq. (6)): a few ulps apart
    mount = -0.6
    psi = np.concatenate([rng.uniform(-0.5, 0.5, (6, 6)), rng.uniform(1.0, 3.0, (6, 3))], axis=1)
    u = rng.uniform(-1, 1, (6, 2))
    ours = PlatformEstimator(platforms.CartFixed(GEOMETRY, theta=mount), method="exact").propagate(psi, u, None, 0.4)
    ref = estimators.create("exact", geometry=GEOMETRY).propagate(psi, np.column_stack([u, np.zeros(6)]),
                                                                   np.full(6, mount), 0.4)
    np.testing.assert_allclose(ours, ref, rtol=1e-13, atol=1e-13)


def test_which_pairs_have_a_closed_form():
    assert has_closed_form("cart-pan", "points") and has_closed_form("cart-pan", "lines")
    assert has_closed_form("cart-fixed", "lines") and has_closed_form("free-camera", "points")
    assert has_closed_form("panda", "points")  # answered from the class: no Robotics Toolbox needed

    class TwistOnly(platforms.FreeCamera):
        name = "twist-only"
        _camera_motion = platforms.Platform._camera_motion  # a plugin that gives its twist and nothing more

    assert not has_closed_form(TwistOnly, "points")
    with pytest.raises(ValueError, match="no closed form is known for platform 'twist-only' with features 'points'"):
        PlatformEstimator(TwistOnly(), method="exact")


def test_cart_pan_rigid_motion_equals_eq_6_and_its_lines_flow_equals_rk4(rng):
    # the arc-and-pan displacement against eq. (6) (two exact forms: 1e-13); lines against RK4 x256 and scipy
    cart = platforms.CartPan(GEOMETRY)
    psi = np.concatenate([rng.uniform(-0.5, 0.5, (8, 6)), rng.uniform(1.0, 3.0, (8, 3))], axis=1)
    u, theta = rng.uniform(-1, 1, (8, 3)), rng.uniform(-3, 3, (8, 1))
    from estimators.platform_flows import rigid_flow

    moved = rigid_flow(Points(), psi, *cart.camera_motion(u, theta, np.full(8, 0.4)))
    np.testing.assert_allclose(moved, estimators.create("exact", geometry=GEOMETRY).propagate(psi, u, theta[:, 0], 0.4),
                               rtol=1e-13, atol=1e-13)
    lines, q = np.array([0.2, 0.4, 0.1, -0.2, 1.0, -2.5]), np.array([0.2])
    exact = PlatformEstimator(cart, "lines", method="exact").propagate(lines, u[0], q, 0.5)
    np.testing.assert_allclose(PlatformEstimator(cart, "lines", substeps=256).propagate(lines, u[0], q, 0.5), exact,
                               atol=1e-12)
    np.testing.assert_allclose(PlatformEstimator(cart, "lines", method="scipy").propagate(lines, u[0], q, 0.5), exact,
                               atol=1e-10)


@pytest.mark.parametrize("feature", ["points", "lines"])
def test_scipy_reference_agrees_with_the_closed_forms(rng, feature):
    # DOP853 at rtol = atol = 1e-12 over one period: within 1e-10 of the exact maps
    psi = (np.concatenate([rng.uniform(-0.3, 0.3, 6), rng.uniform(2.0, 3.0, 3)]) if feature == "points"
           else np.array([0.2, 0.4, 0.1, -0.2, 1.0, -2.5]))
    twist = np.array(TWISTS["random"])
    exact = PlatformEstimator("free-camera", feature, method="exact").propagate(psi, twist, None, 0.4)
    reference = PlatformEstimator("free-camera", feature, method="scipy").propagate(psi, twist, None, 0.4)
    np.testing.assert_allclose(reference, exact, atol=1e-10)
    if feature == "points":
        u, q = np.array([0.3, 0.5, -0.8]), np.array([0.2])
        np.testing.assert_allclose(PlatformEstimator("cart-pan", method="scipy").propagate(psi, u, q, 0.4),
                                   PlatformEstimator("cart-pan", method="exact").propagate(psi, u, q, 0.4), atol=1e-10)
    assert PlatformEstimator(method="scipy").properties()["order"] is None


def test_the_stateful_layer_for_lines():
    est = PlatformEstimator("free-camera", "lines", method="exact")
    s, planes = np.array([0.2, 0.4, 0.1, -0.2]), np.array([0.0, 0.0, 1.0, -2.0, 0.3, 1.0, 0.2, -1.5])
    state = est.reset(estimators.Measurement(s=s), depth=planes)
    np.testing.assert_array_equal(state.psi, np.concatenate([s, planes]))
    moved = est.predict(state, np.array(TWISTS["random"]), None, 0.1)
    np.testing.assert_array_equal(moved.psi, est.propagate(state.psi, np.array(TWISTS["random"]), None, 0.1))
    seen = est.update(moved, estimators.Measurement(s=np.array([9.0, 9.0, 8.0, 8.0]), visible=np.array([False, True])))
    np.testing.assert_array_equal(seen.psi[:4], np.r_[moved.psi[:2], 8.0, 8.0])
    np.testing.assert_array_equal(seen.psi[4:], moved.psi[4:])
    with pytest.raises(ValueError, match="depth is required to reset an estimator of lines: the camera does not measure a, b"):
        est.reset(estimators.Measurement(s=s))
    with pytest.raises(ValueError, match="plane offset d must be nonzero"):
        est.reset(estimators.Measurement(s=s), depth=np.zeros(8))


def test_batch_equals_rows_and_the_properties(rng):
    est = PlatformEstimator("free-camera", "lines", method="rk4", substeps=3)
    psi = np.tile([0.2, 0.4, 0.1, -0.2, 1.0, -2.5], (4, 1)) + rng.uniform(-0.05, 0.05, (4, 6))
    u, dt = rng.uniform(-0.5, 0.5, (4, 6)), rng.uniform(0.1, 0.3, 4)
    batch = est.propagate(psi, u, None, dt)
    for b in range(4):
        np.testing.assert_array_equal(est.propagate(psi[b], u[b], None, dt[b]), batch[b])
    props = est.properties()
    assert props["order"] == 4 and props["features"] == "lines" and props["platform"] == "free-camera"
    assert set(estimators.Estimator.properties()) <= set(props)


def test_bad_input_names_the_parameter():
    est = PlatformEstimator("free-camera")
    psi = np.array([0.1, 0.2, 2.0])
    with pytest.raises(ValueError, match=r"u must have shape \(6,\) or \(1, 6\)"):
        est.propagate(psi, np.zeros(3), None, 0.1)
    with pytest.raises(ValueError, match="dt must be finite and > 0"):
        est.propagate(psi, np.zeros(6), None, 0.0)
    with pytest.raises(ValueError, match=r"depth z must be > 0"):
        est.propagate(np.array([0.1, 0.2, -2.0]), np.zeros(6), None, 0.1)
    with pytest.raises(ValueError, match=r"q must have shape \(1,\)"):
        PlatformEstimator("cart-pan").propagate(psi, np.zeros(3), None, 0.1)
    with pytest.raises(ValueError, match="method must be one of euler, rk4, scipy, exact"):
        PlatformEstimator(method="rk45")
    with pytest.raises(ValueError, match="substeps must be an integer >= 1"):
        PlatformEstimator(substeps=0)


def test_a_point_through_the_camera_plane_raises():
    est = PlatformEstimator("free-camera", method="exact")
    with pytest.raises(DepthCrossingError, match="sample 0"):
        est.propagate(np.array([0.0, 0.0, 0.5]), np.array([0.0, 0.0, 2.0, 0.0, 0.0, 0.0]), None, 0.5)


def test_arm_flows_converge_to_its_closed_form(rng):
    # forward kinematics at q and q + u dt gives the exact displacement; scipy and RK4 converge to it
    pytest.importorskip("roboticstoolbox")
    arm = platforms.create("panda")
    psi = np.concatenate([rng.uniform(-0.3, 0.3, 4), rng.uniform(0.5, 1.0, 2)])
    q, u = arm.robot.qr, rng.uniform(-0.3, 0.3, 7)
    exact = PlatformEstimator(arm, method="exact").propagate(psi, u, q, 0.2)
    np.testing.assert_allclose(PlatformEstimator(arm, method="scipy").propagate(psi, u, q, 0.2), exact, atol=1e-10)
    steps = [1, 2, 4]
    errors = _errors(lambda k: PlatformEstimator(arm, substeps=k), exact, psi, u, q, 0.2, steps)
    assert errors[0] / errors[1] > 12 and errors[1] / errors[2] > 12, errors  # order 4: 16 per halving
    lines = np.array([0.2, 0.4, 0.0, 0.0, 1.0, -0.8])
    np.testing.assert_allclose(PlatformEstimator(arm, "lines", substeps=64).propagate(lines, u, q, 0.2),
                               PlatformEstimator(arm, "lines", method="exact").propagate(lines, u, q, 0.2), atol=1e-11)
