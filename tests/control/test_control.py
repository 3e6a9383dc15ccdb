"""The control laws of Sec. III: risk parameters, eqs. (7)-(14) and the switching controller.

References are independent of :mod:`control`: the closed-form flow of eq. (5)
(``estimators.create("exact")``), ``robot.psi_dot`` (eq. (4)/(5)),
``robot.interaction_matrix`` / ``robot.reduced_jacobian`` with numpy's own
``pinv`` / ``inv``, central finite differences and values worked out by hand.
Every random draw goes through a seeded generator.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import estimators
import robot
from control.avoidance import (
    base_avoidance_velocity,
    force_direction,
    pan_tracking_velocity,
    repulsive_force,
    rotative_potential,
)
from control.controller import ControlParams, SensorInput, SwitchingController
from control.risk import Envelopes, HeldRisk, hold_and_release, mu_coll, mu_occ
from control.visual_servoing import desired_interaction_pinv, task_error, visual_servoing_velocity
from estimators.base import Estimator
from robot.geometry import PAPER_SIM_GEOMETRY, RobotGeometry
from robot.landmark import Landmark, project

from tests.helpers import GEOMETRIES, SEED

G = PAPER_SIM_GEOMETRY


def _wrap(a):
    """Angle in (-pi, pi]."""
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def eq8_reference(s, s_star, z_star, theta, geometry, f, gain):
    """``J_r^{-1} (-lambda) L(s*)^+ (s - s*)`` with numpy's inv and pinv (not control's closed form)."""
    L_star = robot.interaction_matrix(s_star, z_star, f)
    e = np.linalg.pinv(L_star) @ (np.asarray(s) - np.asarray(s_star))
    return np.linalg.inv(robot.reduced_jacobian(theta, geometry)) @ (-gain * e)


# --------------------------------------------------------------------------------------------
# eq. (8): exponential decrease of the task error
# --------------------------------------------------------------------------------------------

#: A 0.4 m x 0.4 m 3x3 landmark 1.5 m in front of the camera at the goal (robot at the origin,
#: heading 0, pan 0); slightly off-centre so that no symmetry hides a dropped term.
SMALL_LANDMARK = Landmark.grid([1.65, 0.02, 0.5], 0.4, 0.4, 3, 3, math.pi)
LAMBDA = 1.0
DT = 1e-3


def _servo(pose0, pan0, T, landmark=SMALL_LANDMARK, gain=LAMBDA, dt=DT, record_delta=False):
    """Closed loop of eq. (8) on perfect features: qdot held over dt, psi by the exact flow of eq. (5).

    Returns ``||e_k||`` for k = 0..T/dt and, if asked, ``||L*^+ L(s_k, z_k) - I||_2``.
    """
    s_star, z_star = project(landmark.points, np.zeros(3), 0.0, G)
    Lp = desired_interaction_pinv(s_star, z_star, 1.0)
    n = landmark.n
    s, z = project(landmark.points, np.asarray(pose0, float), pan0, G)
    psi, theta = np.concatenate([s, z]), float(pan0)
    flow = estimators.create("exact", geometry=G, f=1.0)
    Lp_ref = np.linalg.pinv(robot.interaction_matrix(s_star, z_star, 1.0))
    norms, deltas = [], []
    for _ in range(int(round(T / dt)) + 1):
        norms.append(np.linalg.norm(task_error(psi[: 2 * n], s_star, Lp)))
        if record_delta:
            M = Lp_ref @ robot.interaction_matrix(psi[: 2 * n], psi[2 * n :], 1.0)
            deltas.append(np.linalg.norm(M - np.eye(3), 2))
        q = visual_servoing_velocity(psi[: 2 * n], s_star, Lp, theta, G, gain)
        psi = flow.propagate(psi, q, theta, dt)
        theta += q[2] * dt
    return np.array(norms), np.array(deltas)


def _offset_pose(direction_deg, heading_deg, dist=0.05):
    a = math.radians(direction_deg)
    return np.array([-dist * math.cos(a), dist * math.sin(a), math.radians(heading_deg)])


@pytest.mark.parametrize("heading_deg", [2.0, -2.0])
def test_eq8_exponential_decrease_small_lateral_offset(heading_deg):
    # Robot 5 cm to the side of the goal, heading 2 degrees off. With L(s) = L(s*) the loop gives
    # de/dt = -lambda L*^+ L(s) e = -lambda e exactly; here L(s) = L(s*) + O(|s - s*|), so the rate
    # deviates to first order in the offset. A lateral offset leaves the depths unchanged to first
    # order (the larger effect, see the next test), and the held velocity over 1 ms adds
    # exp(-lambda^2 t dt / 2) ~ 1e-3. Observed: |ratio - 1| <= 3e-3 up to t = 2/lambda;
    # tolerance 2 % ("a few percent").
    norms, _ = _servo(_offset_pose(90.0, heading_deg), 0.0, T=2.0 / LAMBDA)
    for t in (0.25, 0.5, 1.0, 1.5, 2.0):
        k = int(round(t / DT))
        assert norms[k] == pytest.approx(norms[0] * math.exp(-LAMBDA * t), rel=0.02), t


@pytest.mark.parametrize("direction_deg,heading_deg", [(0.0, 2.0), (60.0, 2.0), (135.0, -2.0), (180.0, 2.0)])
def test_eq8_decrease_within_first_order_bound(direction_deg, heading_deg):
    # 5 cm / 2 degrees off in other directions (0: straight back, 180: straight ahead). Writing
    # L*^+ L(s) = I + Delta(t), d ln||e|| / dt = -lambda (1 + e.Delta e / |e|^2), so
    # |ln(||e(t)|| / (||e(0)|| exp(-lambda t)))| <= lambda int_0^t ||Delta||_2: an a priori bound
    # computed along the run from the interaction matrix alone. Margin 2e-3 for the held velocity
    # (lambda^2 t dt / 2 = 1e-3 at t = 2). Observed: the ratio stays within [0.895, 1.109] while the
    # bound reaches exp(+-0.11..0.15); the deviation stays of the order of the offset (< 15 %).
    norms, deltas = _servo(_offset_pose(direction_deg, heading_deg), 0.0, T=2.0 / LAMBDA, record_delta=True)
    ts = np.arange(norms.size) * DT
    log_ratio = np.log(norms / (norms[0] * np.exp(-LAMBDA * ts)))
    bound = np.concatenate([[0.0], np.cumsum(LAMBDA * deltas[:-1] * DT)]) + 2e-3
    assert np.all(np.abs(log_ratio) <= bound)
    assert np.all(np.abs(np.exp(log_ratio) - 1.0) < 0.15)
    assert np.all(np.diff(norms) < 0)


def test_eq8_monotone_decrease_from_far():
    # 0.6 m back, 0.3 m to the side, 15 degrees heading and -5 degrees pan: far outside the linear
    # regime, but ||e|| must still decrease at every step (observed: each step's ratio <= 0.99941,
    # and ||e|| / ||e(0)|| = 0.097 after 3 s at lambda = 1; exp(-3) = 0.050).
    norms, _ = _servo(np.array([-0.6, 0.3, math.radians(15.0)]), math.radians(-5.0), T=3.0)
    assert np.all(np.diff(norms) < 0)
    assert norms[-1] < 0.2 * norms[0]


# --------------------------------------------------------------------------------------------
# eq. (11): pan tracking of the gravity centre
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("geometry_name", list(GEOMETRIES))
def test_eq11_pan_rate_gives_exponential_decrease_of_Y(geometry_name):
    # For n = 1, Y_gc = Y; with varpi from eq. (11), dY/dt of eq. (4) with qdot = (v_mb, w_mb, varpi)
    # must equal -lambda_gc (Y - Y*): algebraically exact, so only round-off remains (1e-10 abs,
    # values of order 1).
    geometry, f = GEOMETRIES[geometry_name]
    rng = np.random.default_rng(SEED)
    for _ in range(50):
        X, Y, z = rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5) * f, rng.uniform(0.8, 4.0)
        Y_star, gain = rng.uniform(-0.3, 0.3) * f, rng.uniform(0.5, 3.0)
        q_mb = rng.uniform(-0.5, 0.5, 2)
        theta = rng.uniform(-math.pi / 2, math.pi / 2)
        varpi, guarded = pan_tracking_velocity(Y, Y_star, z, q_mb, theta, geometry, f, gain)
        assert not guarded
        dpsi = robot.psi_dot(np.array([X, Y, z]), np.array([q_mb[0], q_mb[1], varpi]), theta, geometry, f)
        assert dpsi[1] == pytest.approx(-gain * (Y - Y_star), abs=1e-10)


@pytest.mark.parametrize("eps", [0.0, 1e-6, -1e-6])
def test_eq11_guard_when_pan_has_no_effect_on_Y(eps):
    # L_(Y) J_varpi = -(f C_x / z + Y C_y / z + f + Y^2 / f); with Y = 0, f = 1 and C_x = -z (1 + eps)
    # it is eps (0 or +-1e-6 < guard = 1e-3): the pan cannot move Y. The guard holds the denominator
    # at +-guard (sign of eps, + for 0), so the rate is finite and known by hand.
    z, f, guard, gain = 1.0, 1.0, 1e-3, 2.0
    geometry = RobotGeometry(Dx=0.1, Cx=-z * (1.0 + eps), Cy=0.02)
    Y, Y_star, theta, q_mb = 0.0, 0.1, 0.3, np.array([0.2, -0.1])
    J = robot.reduced_jacobian(theta, geometry)
    L = np.array([-f / z, Y / z, f + Y * Y / f])
    assert abs(L @ J[:, 2]) == pytest.approx(abs(eps), abs=1e-15)
    varpi, guarded = pan_tracking_velocity(Y, Y_star, z, q_mb, theta, geometry, f, gain, guard)
    assert guarded
    assert math.isfinite(varpi)
    denom = math.copysign(guard, eps if eps != 0 else 1.0)
    want = -(gain * (Y - Y_star) + L @ J[:, :2] @ q_mb) / denom
    assert varpi == pytest.approx(want, rel=1e-12)


# --------------------------------------------------------------------------------------------
# risk parameters
# --------------------------------------------------------------------------------------------

ENVS = [Envelopes(0.30, 0.45, 0.60, "d"), Envelopes(20.0, 60.0, 100.0, "D")]


@pytest.mark.parametrize("env", ENVS, ids=["collision", "occlusion"])
@pytest.mark.parametrize("mu", [mu_coll, mu_occ], ids=["mu_coll", "mu_occ"])
def test_mu_shape(mu, env):
    span = env.zero - env.minus
    d = np.linspace(env.minus - span, env.plus + span, 4001)
    values = np.array([mu(x, env) for x in d])
    # exactly 0 at and beyond d0 and exactly 1 at and inside d- (Sec. III-A)
    assert np.all(values[d >= env.zero] == 0.0)
    assert np.all(values[d <= env.minus] == 1.0)
    assert mu(math.inf, env) == 0.0 and mu(0.0, env) == 1.0
    assert np.all((values >= 0.0) & (values <= 1.0))
    # monotone non-increasing on the dense grid (exact comparison: no tolerance needed)
    assert np.all(np.diff(values) <= 0.0)
    assert 0.0 < mu(0.5 * (env.minus + env.zero), env) < 1.0
    # C1: central differences with h = 1e-6 span. At both ends the derivative is 0 (|FD| <= 1e-5:
    # a C1 function with zero end slope gives O(h) there, a kink would give O(1 / span)); and the
    # FD derivative on a fine grid never jumps by more than 2 % of its largest magnitude between
    # neighbours 1e-3 span apart (a jump in the derivative would show as O(1 / span)).
    h = 1e-6 * span
    fd = lambda x: (mu(x + h, env) - mu(x - h, env)) / (2 * h)  # noqa: E731
    assert abs(fd(env.zero)) * span <= 1e-5
    assert abs(fd(env.minus)) * span <= 1e-5
    grid = np.linspace(env.minus - 0.1 * span, env.zero + 0.1 * span, 1201)
    deriv = np.array([fd(x) for x in grid])
    assert np.max(np.abs(np.diff(deriv))) <= 0.02 * np.max(np.abs(deriv))
    assert np.all(deriv <= 1e-9 / span)


@pytest.mark.parametrize("values,names", [((0.5, 0.4, 0.6), ("d-", "d0")), ((0.3, 0.7, 0.6), ("d0", "d+")),
                                          ((-0.1, 0.4, 0.6), ("d-",)), ((0.4, 0.4, 0.6), ("d-", "d0"))])
def test_envelopes_reject_out_of_order(values, names):
    with pytest.raises(ValueError) as info:
        Envelopes(*values, name="d")
    msg = str(info.value)
    for name in names:
        assert name in msg
    for v in values:
        assert repr(v) in msg


def test_envelopes_capital_name_in_message():
    with pytest.raises(ValueError, match=r"D- = 70\.0.*D0 = 60\.0"):
        Envelopes(70.0, 60.0, 100.0, "D")


def test_hold_and_release_holds_one_until_released():
    dt, tau = 0.05, 0.5
    state = HeldRisk()
    for raw in (0.0, 0.2, 0.7, 1.0):
        state = hold_and_release(state, raw, False, dt, tau)
        assert state.value == raw
    # Remark 2: once at 1 it stays 1 while not released, whatever the raw value does
    for raw in (0.5, 0.0, 0.0, 0.3, 0.0):
        state = hold_and_release(state, raw, False, dt, tau)
        assert state.value == 1.0 and state.engaged
    # after release: exp(-k dt / tau) decay (1e-12 rel: the product of k exact exponentials)
    for k in range(1, 30):
        state = hold_and_release(state, 0.0, True, dt, tau)
        assert state.value == pytest.approx(math.exp(-k * dt / tau), rel=1e-12)
        assert not state.engaged
    # never below the raw value while decaying
    value = state.value
    assert value < 0.1
    released = hold_and_release(state, 0.3, True, dt, tau)
    assert released.value == 0.3
    slower = hold_and_release(HeldRisk(0.9, False), 0.05, True, dt, tau)
    assert slower.value == pytest.approx(0.9 * math.exp(-dt / tau), rel=1e-12)


def test_hold_and_release_holds_a_lower_level():
    dt, tau = 0.05, 0.5
    state = hold_and_release(HeldRisk(), 0.4, False, dt, tau)
    for raw in (0.1, 0.0, 0.39):
        state = hold_and_release(state, raw, False, dt, tau)
        assert state.value == 0.4 and state.engaged
    state = hold_and_release(state, 0.6, False, dt, tau)
    assert state.value == 0.6
    # decays to exactly 0 eventually (values below 1e-9 are dropped)
    for _ in range(1000):
        state = hold_and_release(state, 0.0, True, dt, tau)
    assert state.value == 0.0 and not state.engaged
    # a new rise re-engages the hold
    state = hold_and_release(state, 0.2, False, dt, tau)
    assert state.value == 0.2 and state.engaged


# --------------------------------------------------------------------------------------------
# rotative potential and eq. (10)
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("d_plus,k1,k2", [(0.6, 0.1, 1.0), (0.8, 0.3, 0.5), (1.2, 1.0, 4.0)])
def test_repulsive_force_is_minus_dU(d_plus, k1, k2):
    # central differences with h = 1e-6 d: truncation (h/d)^2 ~ 1e-12 rel, round-off
    # eps U / (h F) ~ 1e-10 rel; tolerance 1e-6 rel (plus 1e-9 abs near d+, where F -> 0).
    for d in np.linspace(0.02, 0.999 * d_plus, 200):
        h = 1e-6 * d
        fd = -(rotative_potential(d + h, d_plus, k1, k2) - rotative_potential(d - h, d_plus, k1, k2)) / (2 * h)
        F = repulsive_force(d, d_plus, k1, k2)
        assert F >= 0.0
        assert F == pytest.approx(fd, rel=1e-6, abs=1e-9)
    assert repulsive_force(d_plus, d_plus, k1, k2) == 0.0
    for d in (d_plus + 1e-9, 1.5 * d_plus, 100.0, math.inf):
        assert repulsive_force(d, d_plus, k1, k2) == 0.0
        assert rotative_potential(d, d_plus, k1, k2) == 0.0


@pytest.mark.parametrize("d", [0.0, -0.1, -5.0])
def test_repulsive_force_rejects_contact(d):
    with pytest.raises(ValueError, match="d_coll"):
        repulsive_force(d, 0.6, 0.1, 1.0)


def test_force_direction():
    rng = np.random.default_rng(SEED)
    for _ in range(20):
        alpha, d0 = rng.uniform(-math.pi, math.pi), rng.uniform(0.2, 1.0)
        for sense in (1, -1):
            # d = 0: the outward normal alpha + pi/2 (1e-12: a few additions of angles)
            assert _wrap(force_direction(alpha, 0.0, d0, sense) - (alpha + math.pi / 2)) == pytest.approx(0.0, abs=1e-12)
        assert _wrap(force_direction(alpha, d0, d0, 1) - alpha) == pytest.approx(0.0, abs=1e-12)
        assert _wrap(force_direction(alpha, d0, d0, -1) - (alpha + math.pi)) == pytest.approx(0.0, abs=1e-12)
        # between: linear in d, turning by pi/2 over d0 (towards the obstacle beyond)
        d = rng.uniform(0.0, 2 * d0)
        assert force_direction(alpha, d, d0, 1) == pytest.approx(alpha + math.pi / 2 - math.pi / 2 * d / d0, abs=1e-12)
        assert force_direction(alpha, d, d0, -1) == pytest.approx(alpha + math.pi / 2 + math.pi / 2 * d / d0, abs=1e-12)


def test_base_avoidance_velocity_by_hand():
    # eq. (10): v = kv F cos(beta), omega = kw / Dx F sin(beta)
    got = base_avoidance_velocity(2.0, 0.3, 0.5, 0.8, 0.1)
    np.testing.assert_allclose(got, [0.5 * 2.0 * math.cos(0.3), 0.8 / 0.1 * 2.0 * math.sin(0.3)], rtol=1e-15)
    got = base_avoidance_velocity(1.5, math.pi, 0.4, 0.15, 0.2)
    np.testing.assert_allclose(got, [-0.6, 0.0], atol=1e-15)


# --------------------------------------------------------------------------------------------
# the switching controller, eq. (14)
# --------------------------------------------------------------------------------------------

GOAL_POSE, GOAL_PAN = np.zeros(3), 0.0


def _features(pose, pan, landmark=SMALL_LANDMARK):
    return project(landmark.points, np.asarray(pose, float), pan, G)


S_STAR, Z_STAR = _features(GOAL_POSE, GOAL_PAN)


def _sensors(s, z, theta, visible=None, d_coll=math.inf, alpha=math.nan, d_occ=math.inf):
    n = z.size
    visible = np.ones(n, bool) if visible is None else np.asarray(visible, bool)
    return SensorInput(s=np.asarray(s, float), visible=visible, depth=z, d_coll=d_coll, alpha=alpha, d_occ=d_occ,
                       theta=theta)


def test_controller_with_name_and_instance_agree():
    pose, pan = np.array([-0.1, 0.05, 0.05]), -0.03
    s, z = _features(pose, pan)
    outs = []
    instance = estimators.create("exact", geometry=G, f=1.0)
    for est in ("exact", instance):
        ctl = SwitchingController(est, S_STAR, Z_STAR, G, 1.0)
        out, state = ctl.command(ctl.initial_state(), _sensors(s, z, pan), 0.05)
        outs.append(out.command)
        assert state.estimate is not None
    assert ctl.estimator is instance
    np.testing.assert_array_equal(outs[0], outs[1])


def test_controller_free_space_is_eq8_on_measured_features():
    # no obstacle, image fully available: mu_coll = mu_occ = 0 and eq. (14) reduces to eq. (8)
    # on the measured features (1e-12 rel: the same formula by two routes, inv/pinv vs closed form).
    pose, pan = np.array([-0.1, 0.05, 0.05]), -0.03
    s, z = _features(pose, pan)
    params = ControlParams()
    ctl = SwitchingController("exact", S_STAR, Z_STAR, G, 1.0, params)
    out, _ = ctl.command(ctl.initial_state(), _sensors(s, z, pan), 0.05)
    want = eq8_reference(s, S_STAR, Z_STAR, pan, G, 1.0, params.lambda_vs)
    assert out.mu_coll == 0.0 and out.mu_occ == 0.0
    assert not out.saturated.any()
    np.testing.assert_allclose(out.command, want, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(out.q_vs, want, rtol=1e-12, atol=1e-15)
    np.testing.assert_array_equal(out.q_coll, np.zeros(3))


def test_controller_image_lost_uses_estimate():
    # step 0: all visible (reset); propagate with the applied command; step 1: nothing visible:
    # mu_occ = 1 and the command is eq. (8) on s~ = exact flow of (s0, z0) (1e-12 rel).
    pose, pan, dt = np.array([-0.1, 0.05, 0.05]), -0.03, 0.05
    s0, z0 = _features(pose, pan)
    params = ControlParams()
    ctl = SwitchingController("exact", S_STAR, Z_STAR, G, 1.0, params)
    out0, state = ctl.command(ctl.initial_state(), _sensors(s0, z0, pan), dt)
    qdot = out0.command
    state = ctl.predict(state, qdot, pan, dt)
    psi_pred = estimators.create("exact", geometry=G, f=1.0).propagate(np.concatenate([s0, z0]), qdot, pan, dt)
    theta1 = pan + qdot[2] * dt
    n = z0.size
    lost = SensorInput(s=np.full(2 * n, np.nan), visible=np.zeros(n, bool), depth=None, d_coll=math.inf,
                       alpha=math.nan, d_occ=0.0, theta=theta1)
    out1, state1 = ctl.command(state, lost, dt)
    assert out1.mu_occ == 1.0 and out1.mu_coll == 0.0
    np.testing.assert_allclose(state1.estimate.psi, psi_pred, rtol=1e-12)
    want = eq8_reference(psi_pred[: 2 * n], S_STAR, Z_STAR, theta1, G, 1.0, params.lambda_vs)
    np.testing.assert_allclose(out1.command, want, rtol=1e-12, atol=1e-15)


def test_controller_saturation():
    # Limits far below the eq. (8) command. The controller scales the whole vector into the box
    # (control.controller.scale_to_limits: the direction of the camera's motion is kept), so the
    # command is want / max_i(|want_i| / limit_i): the most violating component sits exactly at its
    # limit, none exceeds it, and `saturated` flags every component whose unsaturated value is
    # beyond its limit (1e-12 rel: eq. (8) by two routes).
    pose, pan = np.array([-0.8, 0.3, 0.2]), -0.1
    s, z = _features(pose, pan)
    params = ControlParams(v_max=0.05, w_max=0.02, varpi_max=0.03)
    limits = np.array([0.05, 0.02, 0.03])
    ctl = SwitchingController("exact", S_STAR, Z_STAR, G, 1.0, params)
    out, _ = ctl.command(ctl.initial_state(), _sensors(s, z, pan), 0.05)
    want = eq8_reference(s, S_STAR, Z_STAR, pan, G, 1.0, params.lambda_vs)
    np.testing.assert_allclose(out.unsaturated, want, rtol=1e-12)
    np.testing.assert_array_equal(out.saturated, np.abs(want) > limits)
    assert out.saturated.sum() >= 2
    assert np.all(np.abs(out.command) <= limits * (1 + 1e-15))
    worst = int(np.argmax(np.abs(want) / limits))
    assert abs(out.command[worst]) == pytest.approx(limits[worst], rel=1e-15)
    np.testing.assert_allclose(out.command, want / np.max(np.abs(want) / limits), rtol=1e-12)
    # within the limits nothing changes
    ctl = SwitchingController("exact", S_STAR, Z_STAR, G, 1.0, ControlParams(v_max=10.0, w_max=10.0, varpi_max=10.0))
    out, _ = ctl.command(ctl.initial_state(), _sensors(s, z, pan), 0.05)
    assert not out.saturated.any()
    np.testing.assert_array_equal(out.command, out.unsaturated)


def test_controller_first_call_needs_every_point():
    s, z = _features(np.array([-0.1, 0.0, 0.0]), 0.0)
    visible = np.ones(z.size, bool)
    visible[3] = False
    ctl = SwitchingController("exact", S_STAR, Z_STAR, G, 1.0)
    with pytest.raises(ValueError, match="visible"):
        ctl.command(ctl.initial_state(), _sensors(s, z, 0.0, visible=visible), 0.05)


# -- the controller uses the estimator only through its interface ----------------------------

ALLOWED = {"reset", "update", "predict", "propagate"}


class RecordingEstimator(Estimator):
    """Geometric ground-truth propagation; records every attribute the outside world touches.

    Accesses made while one of its own methods runs (depth > 0) are internal and not recorded.
    """

    name = "test-recording"
    order = None
    exact = True
    instances: list = []

    def __init__(self, geometry=None, *, f=1.0, **kw):
        object.__setattr__(self, "_log", [])
        object.__setattr__(self, "_depth", 0)
        super().__init__(geometry, f=f, **kw)
        RecordingEstimator.instances.append(self)

    def __getattribute__(self, name):
        value = object.__getattribute__(self, name)
        if name.startswith("__") or object.__getattribute__(self, "_depth") > 0:
            return value
        object.__getattribute__(self, "_log").append(name)
        if callable(value):
            def call(*args, **kwargs):
                object.__setattr__(self, "_depth", object.__getattribute__(self, "_depth") + 1)
                try:
                    return value(*args, **kwargs)
                finally:
                    object.__setattr__(self, "_depth", object.__getattribute__(self, "_depth") - 1)
            return call
        return value

    def _propagate(self, psi, qdot, theta, dt):
        return robot.geometric_flow(psi, qdot, theta, dt, self.geometry, self.f)


@pytest.fixture
def recording_name():
    name = "test-recording"
    RecordingEstimator.instances.clear()
    estimators.register(name, RecordingEstimator)
    try:
        yield name
    finally:
        estimators.unregister(name)
        RecordingEstimator.instances.clear()


def _drive(ctl, steps=6, lost_from=3):
    """A few periods: all visible, then the image lost; returns the commands."""
    pose, pan, dt = np.array([-0.1, 0.05, 0.05]), -0.03, 0.05
    state, theta, cmds = ctl.initial_state(), pan, []
    n = SMALL_LANDMARK.n
    psi = np.concatenate(_features(pose, pan))
    flow = estimators.create("exact", geometry=G, f=1.0)
    for k in range(steps):
        if k < lost_from:
            sens = _sensors(psi[: 2 * n], psi[2 * n :], theta)
        else:
            sens = SensorInput(np.full(2 * n, np.nan), np.zeros(n, bool), None, math.inf, math.nan, 0.0, theta)
        out, state = ctl.command(state, sens, dt)
        cmds.append(out.command)
        state = ctl.predict(state, out.command, theta, dt)
        psi = flow.propagate(psi, out.command, theta, dt)
        theta += out.command[2] * dt
    return np.array(cmds), state, psi


def test_controller_uses_only_the_estimator_interface(recording_name):
    ctl = SwitchingController(recording_name, S_STAR, Z_STAR, G, 1.0)
    (est,) = RecordingEstimator.instances
    assert ctl.estimator is est
    log = object.__getattribute__(est, "_log")
    log.clear()
    cmds, state, psi_true = _drive(ctl)
    assert set(log) <= ALLOWED, set(log) - ALLOWED
    # reset once, update while seen, predict every period
    assert log[0] == "reset" and log.count("reset") == 1
    assert log.count("update") == 2 and log.count("predict") == 6
    # and it reconstructs: ground-truth propagation in the estimator vs the exact flow (1e-9 rel:
    # two closed forms of the same motion over 3 periods)
    np.testing.assert_allclose(state.estimate.psi, psi_true, rtol=1e-9)
    # the commands match those with the built-in exact estimator (same flow, 1e-9 rel)
    ref, _, _ = _drive(SwitchingController("exact", S_STAR, Z_STAR, G, 1.0))
    np.testing.assert_allclose(cmds, ref, rtol=1e-9, atol=1e-13)
