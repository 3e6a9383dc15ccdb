"""robot.platforms: each platform's camera twist against the paper's J_r, the registry, and the input checks."""

from __future__ import annotations

import sys
import types
import warnings
from pathlib import Path

import numpy as np
import pytest

from robot import platforms, plugins, psi_dot, reduced_jacobian
from robot.features import Points
from robot.geometry import RobotGeometry
from robot.platforms import registry
from robot.platforms.arm import hand_eye_adjoint
from robot.platforms.rigid_motion import point_motion, pose_step

GEOMETRY = RobotGeometry(Dx=0.12, Cx=0.04, Cy=-0.03)


def test_the_four_builtins_are_registered():
    assert {"cart-pan", "cart-fixed", "free-camera", "panda"} <= set(platforms.names())
    assert platforms.DEFAULT == "cart-pan"


@pytest.mark.parametrize("f", [1.0, 2.7])
def test_cart_pan_twist_through_the_point_matrix_is_eq_4(rng, f):
    # L(s, z) nu must give robot.psi_dot (eq. (4)-(5)): the same products summed in another order, so 1e-14
    cart = platforms.create("cart-pan", geometry=GEOMETRY)
    B, n = 20, 4
    s = rng.uniform(-0.5, 0.5, (B, n, 2)) * f
    z = rng.uniform(0.5, 4.0, (B, n, 1))
    u = rng.uniform(-1, 1, (B, 3))
    theta = rng.uniform(-np.pi, np.pi, B)
    twist = cart.camera_twist(u, theta[:, None])
    psi = Points().join(s, z)
    ref = psi_dot(psi, u, theta, GEOMETRY, f)
    L = Points().interaction(s, z, f)
    np.testing.assert_allclose(np.einsum("bij,bj->bi", L, twist), ref[:, : 2 * n], rtol=1e-14, atol=1e-14)
    np.testing.assert_allclose(Points().psi_dot(psi, twist, f), ref, rtol=1e-14, atol=1e-14)


def test_cart_pan_twist_is_J_r_in_the_camera_frame(rng):
    cart = platforms.CartPan(GEOMETRY)
    u, theta = rng.uniform(-1, 1, (8, 3)), rng.uniform(-3, 3, 8)
    twist = cart.camera_twist(u, theta[:, None])
    np.testing.assert_allclose(twist[:, 1:4], np.einsum("bij,bj->bi", reduced_jacobian(theta, GEOMETRY), u), rtol=1e-15,
                               atol=1e-16)
    assert (twist[:, [0, 4, 5]] == 0).all()  # a cart can neither lift its camera (x_C is vertical) nor tilt or roll it


def test_cart_fixed_is_cart_pan_with_varpi_zero(rng):
    mount = 0.4
    fixed, pan = platforms.CartFixed(GEOMETRY, theta=mount), platforms.CartPan(GEOMETRY)
    u = rng.uniform(-1, 1, (10, 2))
    pan_u = np.concatenate([u, np.zeros((10, 1))], axis=1)
    np.testing.assert_array_equal(fixed.camera_twist(u, np.zeros((10, 0))), pan.camera_twist(pan_u, np.full((10, 1), mount)))
    np.testing.assert_array_equal(pan.advance([mount], pan_u[0], 0.3), [mount])
    assert fixed.advance(np.zeros(0), u[0], 0.3).shape == (0,)


def test_advance_holds_the_inputs(rng):
    pan = platforms.CartPan()
    np.testing.assert_allclose(pan.advance([0.5], [0.1, 0.2, -0.7], 0.25), [0.5 - 0.7 * 0.25], rtol=1e-15)
    free = platforms.FreeCamera()
    u = rng.normal(size=6)
    np.testing.assert_array_equal(free.camera_twist(u, ()), u)
    assert free.advance((), u, 1.0).shape == (0,)


def test_limits_and_description():
    pan = platforms.CartPan(max_speeds=(0.5, 1.0, 2.0))
    np.testing.assert_array_equal(pan.limits.clip([1.0, -3.0, 0.1]), [0.5, -1.0, 0.1])
    d = platforms.FreeCamera().describe()
    assert d["name"] == "free-camera" and len(d["inputs"]) == 6 and d["configuration"] == []
    with pytest.raises(ValueError, match=r"low must be <= high, got low\[1\]"):
        platforms.InputLimits((0.0, 2.0), (1.0, 1.0))
    with pytest.raises(ValueError, match="max_speeds"):
        platforms.CartPan(max_speeds=(0.5, -1.0, 2.0))
    with pytest.raises(ValueError, match="max_speeds must hold one value per input"):
        platforms.CartFixed(max_speeds=(0.5, 1.0, 2.0))


def test_bad_inputs_name_the_parameter():
    pan = platforms.CartPan()
    with pytest.raises(ValueError, match=r"u must have shape \(\.\.\., 3\)"):
        pan.camera_twist([0.1, 0.2], [0.0])
    with pytest.raises(ValueError, match=r"q must be finite, got q\[0\] = nan"):
        pan.camera_twist([0.1, 0.2, 0.3], [np.nan])
    with pytest.raises(ValueError, match=r"q is required for platform 'cart-pan': q = \(theta \[rad\]\)"):
        pan.camera_twist([0.1, 0.2, 0.3], None)
    np.testing.assert_array_equal(platforms.FreeCamera().camera_twist(np.ones(6), None), np.ones(6))
    with pytest.raises(ValueError, match="dt must be >= 0"):
        pan.advance([0.0], [0.1, 0.2, 0.3], -1.0)
    with pytest.raises(ValueError, match="geometry must be a RobotGeometry"):
        platforms.CartPan(geometry=(0.1, 0.0, 0.0))
    with pytest.raises(ValueError, match="max_linear"):
        platforms.FreeCamera(max_linear=0.0)


def test_describe_reads_the_class_without_building_it():
    # the arm's class data are read without the Robotics Toolbox
    arm = platforms.describe("panda")
    assert arm["name"] == "panda" and len(arm["inputs"]) == 7 and arm["configuration"][0] == "q_1 [rad]"
    assert platforms.describe("cart-pan")["configuration"] == ["theta [rad]"]


def test_registry_names_errors_and_runtime_registration():
    with pytest.raises(ValueError, match="unknown platform 'boat'; valid names: cart-fixed, cart-pan"):
        platforms.get("boat")
    platforms.register("my-free", lambda **kw: platforms.FreeCamera(**kw))
    try:
        assert "my-free" in platforms.names()
        assert platforms.create("my-free", max_linear=2.0).limits.high[0] == 2.0
        with pytest.raises(ValueError, match="already registered"):
            platforms.register("my-free", platforms.FreeCamera)
    finally:
        platforms.unregister("my-free")
    with pytest.raises(ValueError, match="factory must be callable"):
        platforms.register("x", 3)
    with pytest.raises(TypeError, match="create takes a registered platform name"):
        platforms.create(3)


class _EntryPoint:
    def __init__(self, name, target):
        self.name, self._target = name, target

    def load(self):
        if isinstance(self._target, Exception):
            raise self._target
        return self._target


def test_entry_points_are_read_lazily_and_a_broken_one_warns(monkeypatch):
    calls = []

    def fake_entry_points(group):
        calls.append(group)
        return [_EntryPoint("plugged", platforms.FreeCamera), _EntryPoint("broken", ImportError("no module"))]

    monkeypatch.setattr(plugins, "entry_points", fake_entry_points)  # where every registry reads its group
    monkeypatch.setattr(registry, "_plugins_loaded", False)
    monkeypatch.setattr(registry, "_registry", dict(registry._BUILTINS))
    platforms.get("cart-pan")  # a built-in found without reading the group
    assert calls == []
    assert isinstance(platforms.create("plugged"), platforms.FreeCamera)
    assert calls == ["visloss.platforms"]
    with pytest.warns(registry.PlatformPluginWarning, match="'broken' failed to load"):
        with pytest.raises(ValueError, match="unknown platform 'broken'"):
            platforms.get("broken")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert "broken" not in platforms.names()


def test_hand_eye_adjoint_carries_the_flange_twist_to_the_camera(rng):
    # the camera frame c = e T_ec rides on e: its twist, by differentiating its pose, is Ad(T_ec^-1) nu_e
    a = rng.normal(size=3)
    a /= np.linalg.norm(a)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    T_ec = np.eye(4)
    T_ec[:3, :3] = np.eye(3) + np.sin(0.8) * K + (1 - np.cos(0.8)) * K @ K
    T_ec[:3, 3] = (0.05, -0.02, 0.1)
    nu_e = rng.normal(size=6)
    h = 1e-6
    Tc = [np.linalg.inv(T_ec) @ pose_step(nu_e, t) @ T_ec for t in (-h, h)]
    dT = (Tc[1] - Tc[0]) / (2 * h)  # at t = 0 the camera frame is the identity here
    nu_c = np.concatenate([dT[:3, 3], [dT[2, 1], dT[0, 2], dT[1, 0]]])
    np.testing.assert_allclose(hand_eye_adjoint(T_ec) @ nu_e, nu_c, atol=1e-8)  # central difference: O(h^2)
    with pytest.raises(ValueError, match="hand_eye must be a 4x4"):
        hand_eye_adjoint(np.eye(3))


def test_pose_step_moves_the_camera_as_the_points_move_back(rng):
    # a fixed point's camera coordinates after the step are inv(step) applied to them: point_motion's map
    twist, P = rng.normal(size=6), rng.normal(size=3)
    R, p = point_motion(twist, 0.7)
    step = pose_step(twist, 0.7)
    np.testing.assert_allclose((np.linalg.inv(step) @ np.append(P, 1.0))[:3], R @ P + p, rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(pose_step(twist, 0.3) @ pose_step(twist, 0.4), step, rtol=1e-14, atol=1e-15)


def test_arm_twist_is_the_toolbox_jacobian(rng):
    rtb = pytest.importorskip("roboticstoolbox")
    arm = platforms.create("panda")
    q = arm.robot.qr + rng.uniform(-0.3, 0.3, (3, 7))
    u = rng.uniform(-0.5, 0.5, (3, 7))
    twist = arm.camera_twist(u, q)
    panda = rtb.models.Panda()
    for b in range(3):
        np.testing.assert_allclose(twist[b], panda.jacobe(q[b]) @ u[b], rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(arm.advance(q, u, 0.1), q + 0.1 * u, rtol=1e-15)
    assert len(arm.limits.high) == 7


def test_the_docs_example_platform_works(monkeypatch):
    # docs/platforms.md's "Adding one" code, run as written: a drone with a constant twist has the screw flow
    from estimators.platform_flows import PlatformEstimator

    text = (Path(__file__).resolve().parents[2] / "docs" / "platforms.md").read_text()
    code = text.split("```python\n", 1)[1].split("```", 1)[0]
    module = types.ModuleType("docs_platform_example")
    monkeypatch.setitem(sys.modules, module.__name__, module)  # dataclasses look their module up
    try:
        exec(compile(code, "docs/platforms.md", "exec"), module.__dict__)
        drone = platforms.create("drone")
        np.testing.assert_array_equal(drone.camera_twist([1.0, 0.5, 0.2, 0.3], ()), [0.5, -0.2, 1.0, 0.0, -0.3, 0.0])
        psi = np.array([0.1, -0.2, 3.0])
        exact = PlatformEstimator("drone", method="exact").propagate(psi, [1.0, 0.5, 0.2, 0.3], None, 0.2)
        rk4 = PlatformEstimator("drone", substeps=20).propagate(psi, [1.0, 0.5, 0.2, 0.3], None, 0.2)
        np.testing.assert_allclose(exact, rk4, atol=1e-10)
    finally:
        if "drone" in platforms.names():
            platforms.unregister("drone")


def test_arm_twist_is_the_derivative_of_the_camera_pose(rng):
    # independent of jacobe's frame convention: the body twist T^-1 dT/dt of fkine(q + u t) T_ec, by central
    # differences (h = 1e-6: O(h^2) truncation, 1e-8 tolerance)
    pytest.importorskip("roboticstoolbox")
    c, s = np.cos(0.4), np.sin(0.4)
    hand_eye = np.array([[c, -s, 0, 0.02], [s, c, 0, -0.01], [0, 0, 1, 0.05], [0, 0, 0, 1]])
    arm = platforms.Arm(hand_eye=hand_eye)
    q, u, h = arm.robot.qr + rng.uniform(-0.2, 0.2, 7), rng.uniform(-0.5, 0.5, 7), 1e-6
    T = arm.camera_pose(q)
    dT = (arm.camera_pose(q + h * u) - arm.camera_pose(q - h * u)) / (2 * h)
    body = np.linalg.inv(T) @ dT
    nu = np.r_[body[:3, 3], body[2, 1], body[0, 2], body[1, 0]]
    np.testing.assert_allclose(arm.camera_twist(u, q), nu, atol=1e-8)
