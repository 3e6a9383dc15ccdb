"""The switching controller's rules, one period at a time, against hand-worked references.

Folio & Cadenat (IROS 2008), Sec. III, and the rules ``control.risk`` documents (Remark 2's hold,
our release): the hold/release of ``mu_coll`` and ``mu_occ`` step by step on scripted distances, the
release thresholds (``d0`` with the landmark on the free side, ``d+``, ``D+``) exactly at and just
before them, the held value decaying to 0 before the rotation sense is forgotten, which way the
rotative potential field turns the robot, the envelopes ``d-``, ``d0``, ``d+`` at and around each,
the saturation of the commands at, just under and just over the limits, the pan blend of eq. (13)
at ``mu_occ`` = 0, 0.3 and 1, eq. (14)'s blend, and NaN distances.

Every expected value is written here from the paper's formulas: smootherstep's polynomial,
``F = k1 (1/d - 1/d+) / d^2 + k2 (d+ - d)``, ``beta`` of Sec. III-C, eq. (10), eq. (11) with the second
row of eq. (3) typed out, eq. (8) with numpy's ``inv``/``pinv`` of ``robot``'s ``J_r`` and ``L(s)``.
No function of :mod:`control` computes an expected value. The controller is fed small hand-made
:class:`SensorInput` s and a stub estimator whose estimate ignores the measurement, so that the
measured and estimated features (and laws) differ and a swap shows. Nothing is random.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import robot
from control.avoidance import avoidance_velocity, force_direction, pan_tracking_velocity
from control.controller import ControllerState, ControlParams, SensorInput, SwitchingController, scale_to_limits
from control.risk import Envelopes, HeldRisk, hold_and_release, mu_coll, mu_occ
from estimators.base import EstimatorState
from robot.geometry import PAPER_SIM_GEOMETRY, RobotGeometry

G = PAPER_SIM_GEOMETRY
#: every length different from G's, and f != 1, so that a swapped or dropped parameter shows
G2, F2 = RobotGeometry(Dx=0.2, Cx=-0.03, Cy=0.04), 1.5
P = ControlParams()
DT = 0.05
DECAY = math.exp(-DT / P.tau_release)  # one period of the release decay, exp(-dt / tau)

# Three points with every coordinate different: the measured features, the (stale) estimate and
# the desired ones all differ, as do the X and Y coordinates and the depths.
S_STAR = np.array([0.10, -0.05, -0.12, 0.08, 0.05, 0.15])
Z_STAR = np.array([1.5, 1.7, 1.4])
Y_STAR = (-0.05 + 0.08 + 0.15) / 3  # Y_gc*: mean of the desired ordinates
S_MEAS = S_STAR + np.array([0.02, 0.03, -0.01, 0.04, 0.03, 0.05])
Z_MEAS = np.array([1.3, 1.8, 1.6])
S_EST = S_STAR + np.array([-0.03, -0.02, 0.02, -0.06, 0.01, -0.04])
Z_EST = np.array([1.2, 1.6, 2.3])

#: Obstacle on the robot's right (tangent along x_M, normal alpha + pi/2 = +y_M towards the robot),
#: landmark straight ahead: the obstacle's normal is across the camera's direction, cos = 0 < 0.3,
#: so the obstacle still stands between the robot and its goal (no release at d0).
BLOCKED = dict(alpha=0.0, theta=0.0)
#: Obstacle behind the robot (normal along x_M), landmark ahead: cos(theta - (alpha + pi/2)) = 1.
CLEAR = dict(alpha=-math.pi / 2, theta=0.0)


class HoldingEstimator:
    """Stub estimator: its estimate ignores measurements (``update``) and does not move (``predict``)."""

    def reset(self, measurement):
        return EstimatorState(psi=np.concatenate([measurement.s, measurement.z]))

    def update(self, state, measurement):
        return state

    def predict(self, state, qdot, theta, dt):
        return state


def controller(params=P, geometry=G, f=1.0, estimator=None):
    return SwitchingController(estimator or HoldingEstimator(), S_STAR, Z_STAR, geometry, f, params)


def state(mu_coll=HeldRisk(), mu_occ=HeldRisk(), sense=0, s_est=S_EST, z_est=Z_EST):
    return ControllerState(EstimatorState(np.concatenate([s_est, z_est])), mu_coll, mu_occ, sense)


def sensors(d_coll=math.inf, alpha=math.nan, d_occ=math.inf, theta=0.0, s=S_MEAS, visible=(True, True, True)):
    visible = np.asarray(visible, bool)
    s = np.where(np.repeat(visible, 2), s, np.nan)  # what a hidden point gives: nothing usable
    return SensorInput(s=s, visible=visible, depth=Z_MEAS, d_coll=d_coll, alpha=alpha, d_occ=d_occ, theta=theta)


LOST = (False, False, False)

# -- references, from the paper's formulas ----------------------------------------------------


def smootherstep_ref(x):
    x = min(max(x, 0.0), 1.0)
    return 6 * x**5 - 15 * x**4 + 10 * x**3


def mu_ref(d, minus, zero):
    """Sec. III-A with control.risk's documented shape: S((d0 - d) / (d0 - d-))."""
    return smootherstep_ref((zero - d) / (zero - minus))


def eq8_ref(s, theta, geometry=G, f=1.0, gain=P.lambda_vs):
    """``J_r^{-1} (-lambda) L(s*)^+ (s - s*)`` with numpy's inv and pinv."""
    L_star = robot.interaction_matrix(S_STAR, Z_STAR, f)
    e = np.linalg.pinv(L_star) @ (np.asarray(s) - S_STAR)
    return np.linalg.inv(robot.reduced_jacobian(theta, geometry)) @ (-gain * e)


def force_ref(d, p=P):
    d_plus = p.collision.plus
    return p.k1 * (1 / d - 1 / d_plus) / d**2 + p.k2 * (d_plus - d) if d <= d_plus else 0.0


def beta_ref(alpha, d, d0, sense):
    """Sec. III-C: ``alpha - pi/(2 d0) d + pi/2``; sense -1 mirrors it about the normal alpha + pi/2."""
    return alpha + math.pi / 2 - sense * math.pi / 2 * d / d0


def pan_ref(Y_gc, z_gc, q_mb, theta, geometry=G, f=1.0, gain=P.lambda_gc, guard=P.pan_guard, Y_star=Y_STAR):
    """Eq. (11): ``-(lambda_gc e_gc + L_Y J_mb q_mb) / (L_Y J_varpi)``, ``L_Y`` the 2nd row of eq. (3)."""
    L = np.array([-f / z_gc, Y_gc / z_gc, f + Y_gc * Y_gc / f])
    J = robot.reduced_jacobian(theta, geometry)
    denom = L @ J[:, 2]
    if abs(denom) < guard:
        denom = guard if denom >= 0 else -guard
    return -(gain * (Y_gc - Y_star) + L @ J[:, :2] @ np.asarray(q_mb)) / denom


def q_mb_ref(d, alpha, sense, p=P, geometry=G):
    """Eq. (10), then scaled as a whole into (v_max, w_max) (the controller saturates the base first)."""
    F, beta = force_ref(d, p), beta_ref(alpha, d, p.collision.zero, sense)
    q = np.array([p.kv * F * math.cos(beta), p.kw / geometry.Dx * F * math.sin(beta)])
    r = max(abs(q[0]) / p.v_max, abs(q[1]) / p.w_max)
    return q / r if r > 1 else q


def q_coll_ref(d, alpha, sense, theta, m_occ, available=True, s_est=S_EST, z_est=Z_EST, p=P, geometry=G, f=1.0):
    """Eq. (13): base of eq. (10), pan ``(1 - mu_occ) varpi(Y_gc) + mu_occ varpi(Y~_gc)``, eqs. (11)-(12)."""
    q_mb = q_mb_ref(d, alpha, sense, p, geometry)
    z_gc = np.mean(z_est)
    pan_est = pan_ref(np.mean(s_est[1::2]), z_gc, q_mb, theta, geometry, f, p.lambda_gc, p.pan_guard)
    pan_meas = pan_ref(np.mean(S_MEAS[1::2]), z_gc, q_mb, theta, geometry, f, p.lambda_gc, p.pan_guard) if available else pan_est
    return np.array([q_mb[0], q_mb[1], (1 - m_occ) * pan_meas + m_occ * pan_est])


def q_vs_ref(theta, m_occ, available=True, s_est=S_EST, geometry=G, f=1.0):
    """Eq. (9): ``(1 - mu_occ) q(s) + mu_occ q(s~)``."""
    q_est = eq8_ref(s_est, theta, geometry, f)
    q_meas = eq8_ref(S_MEAS, theta, geometry, f) if available else q_est
    return (1 - m_occ) * q_meas + m_occ * q_est


def close(a, b):
    np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-14)


def run(ctl, st, steps):
    """Feed the scripted SensorInputs; returns the outputs and the states after each period."""
    outs, states = [], []
    for sens in steps:
        out, st = ctl.command(st, sens, DT)
        outs.append(out)
        states.append(st)
    return outs, states


# --------------------------------------------------------------------------------------------
# mu_coll: hold (Remark 2) and release (control.risk), step by step
# --------------------------------------------------------------------------------------------

S13, S23 = mu_ref(0.40, 0.30, 0.45), mu_ref(0.35, 0.30, 0.45)  # S(1/3), S(2/3) with d- = 0.30, d0 = 0.45


def test_mu_coll_release_at_d0_with_the_landmark_clear():
    # The landmark lies on the obstacle's free side the whole time: the hold is released once
    # d_coll >= d0 and not before, then the held value decays by exp(-dt / tau) per period.
    assert 0 < S13 < S23 < 1  # hand values: S(1/3) = 0.2099, S(2/3) = 0.7901
    script = [  # (d_coll, expected mu_coll, expected engaged)
        (math.inf, 0.0, False),
        (0.55, 0.0, False),  # in (d0, d+): raw 0, nothing to hold
        (0.45, 0.0, False),  # at d0: raw S(0) = 0
        (0.40, S13, True),  # engage
        (0.35, S23, True),  # rises with the raw value
        (0.42, S23, True),  # hold while the distance grows again (raw S(0.2) < S(2/3))
        (math.nextafter(0.45, 0.0), S23, True),  # just inside xi_0, clear: still held
        (0.45, S23 * DECAY, False),  # exactly d0, clear: released
        (0.45, S23 * DECAY**2, False),
        (0.50, S23 * DECAY**3, False),
        (0.44, S23 * DECAY**3, True),  # a new rise inside xi_0 re-engages at the current level
    ]
    outs, states = run(controller(), state(), [sensors(d, **CLEAR) for d, _, _ in script])
    for k, ((d, mu, engaged), out, st) in enumerate(zip(script, outs, states)):
        assert out.mu_coll == pytest.approx(mu, rel=1e-12, abs=0.0), k
        assert st.mu_coll.value == out.mu_coll and st.mu_coll.engaged is engaged, k


def test_mu_coll_held_at_one_until_beyond_d_plus_when_blocked():
    # Obstacle between the robot and its goal: reaching d0 does not release; d_coll >= d+
    # (outside the field) does, whatever the direction. Remark 2: held at 1 once there.
    # Re-entering (d0, d+) while decaying (raw 0) is no new rise: the decay goes on.
    script = [
        (math.inf, 0.0, False),
        (0.40, S13, True),
        (0.30, 1.0, True),  # at d-: S(1) = 1 exactly
        (0.29, 1.0, True),
        (0.30 + 1e-6, 1.0, True),  # just outside d-: raw < 1 but held
        (0.40, 1.0, True),
        (0.45, 1.0, True),  # at d0, blocked: held
        (0.52, 1.0, True),
        (math.nextafter(0.60, 0.0), 1.0, True),  # just inside xi_+: held
        (0.60, DECAY, False),  # exactly d+: released
        (0.61, DECAY**2, False),
        (0.50, DECAY**3, False),  # back in (d0, d+), raw 0: keeps decaying
        (0.44, DECAY**3, True),  # raw > 0: re-engaged at the current level
    ]
    outs, states = run(controller(), state(), [sensors(d, **BLOCKED) for d, _, _ in script])
    assert mu_ref(0.30 + 1e-6, 0.30, 0.45) < 1.0
    for k, ((d, mu, engaged), out, st) in enumerate(zip(script, outs, states)):
        assert out.mu_coll == pytest.approx(mu, rel=1e-12, abs=0.0), k
        assert st.mu_coll.engaged is engaged, k


@pytest.mark.parametrize("alpha,theta", [(-1.2, 0.1), (0.4, 2.3), (2.0, -0.9)])
def test_mu_coll_release_cos_threshold(alpha, theta):
    # Release at d0 needs cos(theta - (alpha + pi/2)) >= release_cos: released with release_cos at
    # exactly that cosine, held with release_cos one ulp above it (and with the default 0.3 the
    # sign of the cosine decides).
    c = math.cos(theta - (alpha + math.pi / 2))
    held = state(mu_coll=HeldRisk(0.6, True), sense=1)
    out, st = controller(ControlParams(release_cos=c)).command(held, sensors(0.45, alpha, theta=theta), DT)
    assert out.mu_coll == pytest.approx(0.6 * DECAY, rel=1e-12) and st.mu_coll.engaged is False
    out, st = controller(ControlParams(release_cos=math.nextafter(c, 1.0))).command(held, sensors(0.45, alpha, theta=theta), DT)
    assert out.mu_coll == 0.6 and st.mu_coll.engaged is True
    out, st = controller().command(held, sensors(0.45, alpha, theta=theta), DT)
    assert (out.mu_coll < 0.6) is (c >= 0.3)


def test_mu_coll_release_needs_d0_even_when_clear():
    # inside xi_0 with the landmark clear, and at d0 with it blocked: no release either way
    held = state(mu_coll=HeldRisk(0.6, True), sense=1)
    for d, where in ((0.35, CLEAR), (0.449, CLEAR), (0.45, BLOCKED), (0.55, BLOCKED)):
        out, st = controller().command(held, sensors(d, **where), DT)
        want = max(0.6, mu_ref(d, 0.30, 0.45))  # held, and rising with the raw value
        assert out.mu_coll == pytest.approx(want, rel=1e-12) and st.mu_coll.engaged is True, (d, where)


# --------------------------------------------------------------------------------------------
# mu_occ: hold and release at D+, total and partial loss
# --------------------------------------------------------------------------------------------

def test_mu_occ_hold_and_release_at_D_plus():
    # (D-, D0, D+) = (20, 60, 100) px. S(0.5) = 0.5 and S(0.75) = 0.896484375 exactly.
    S75 = 6 * 0.75**5 - 15 * 0.75**4 + 10 * 0.75**3
    assert S75 == 0.896484375 and mu_ref(40.0, 20.0, 60.0) == 0.5
    script = [  # (d_occ, visible, expected mu_occ, engaged)
        (math.inf, (1, 1, 1), 0.0, False),
        (110.0, (1, 1, 1), 0.0, False),
        (60.0, (1, 1, 1), 0.0, False),  # at D0: raw 0
        (40.0, (1, 1, 1), 0.5, True),
        (30.0, (1, 1, 1), S75, True),
        (50.0, (1, 1, 1), S75, True),  # hold
        (70.0, (1, 1, 1), S75, True),  # beyond D0 but within D+: still held
        (100.0, (1, 1, 1), S75, True),  # exactly D+: held (release needs d_occ > D+)
        (math.nextafter(100.0, 200.0), (1, 1, 1), S75 * DECAY, False),  # released
        (math.inf, (1, 1, 1), S75 * DECAY**2, False),
        (math.inf, LOST, 1.0, True),  # total loss: mu_occ = 1 whatever d_occ says
        (80.0, (1, 1, 1), 1.0, True),  # seen again, occluder within D+: held at 1
        (math.inf, (1, 0, 1), 1.0, True),  # partial loss: 1, and no release (not every point seen)
        (150.0, (1, 1, 1), DECAY, False),  # every point seen, no occluder within D+: released
        (150.0, (1, 1, 1), DECAY**2, False),
    ]
    ctl = controller()
    steps = [sensors(d_occ=d, visible=np.asarray(v, bool)) for d, v, _, _ in script]
    outs, states = run(ctl, state(), steps)
    for k, ((d, v, mu, engaged), out, st) in enumerate(zip(script, outs, states)):
        assert out.mu_occ == pytest.approx(mu, rel=1e-12, abs=0.0), k
        assert st.mu_occ.value == out.mu_occ and st.mu_occ.engaged is engaged, k
        # eq. (9) with the held mu_occ; without every point the measured law is not computed
        close(out.q_vs, q_vs_ref(0.0, out.mu_occ, available=all(v)))


@pytest.mark.parametrize("d_occ", [math.inf, math.nan, 0.0, 250.0])
def test_total_loss_forces_mu_occ_one(d_occ):
    out, st = controller().command(state(), sensors(d_occ=d_occ, visible=LOST), DT)
    assert out.mu_occ == 1.0 and st.mu_occ.engaged is True
    close(out.q_vs, eq8_ref(S_EST, 0.0))  # eq. (9) on the estimate alone
    close(out.unsaturated, out.q_vs)


# --------------------------------------------------------------------------------------------
# rotation sense of the rotative potential field
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("side,alpha,sense", [("right", 0.0, 1), ("left", math.pi, -1), ("left", -math.pi, -1)])
@pytest.mark.parametrize("d", [0.35, 0.40, 0.50, 0.58])
def test_rotation_sense_obstacle_left_or_right(side, alpha, sense, d):
    # alpha: the obstacle's tangent in F_M, its normal alpha + pi/2 pointing at the robot (0 for an
    # obstacle on the right, +-pi on the left). The landmark ahead (theta = 0) picks the tangent
    # nearer the camera's direction: forward. Inside xi_0 (d < d0 = 0.45) the robot moves forward
    # and turns away from the obstacle (left, omega > 0, for one on its right); between d0 and d+
    # the field turns it back towards the obstacle.
    out, st = controller().command(state(mu_coll=HeldRisk(1.0, True)), sensors(d, alpha, theta=0.0), DT)
    assert st.sense == sense
    v, w = out.q_coll[:2]
    assert v > 0
    away = bool(w > 0 if side == "right" else w < 0)
    assert away is (d < 0.45)
    close(out.q_coll, q_coll_ref(d, alpha, sense, 0.0, 0.0))


@pytest.mark.parametrize("alpha,theta,sense", [(0.3, 1.5, 1), (0.3, -1.2, 1), (2.0, 0.3, -1), (-1.0, 2.0, -1),
                                               (1.0, 1.5, 1)])
def test_rotation_sense_follows_the_landmark(alpha, theta, sense):
    # sense = +1 (tangent alpha) where cos(alpha - theta) >= 0, else -1 (tangent alpha + pi)
    assert (math.cos(alpha - theta) >= 0) is (sense == 1)
    out, st = controller().command(state(mu_coll=HeldRisk(1.0, True)), sensors(0.40, alpha, theta=theta), DT)
    assert st.sense == sense
    close(out.q_coll, q_coll_ref(0.40, alpha, sense, theta, 0.0))


def test_rotation_sense_kept_until_the_held_value_reaches_zero():
    # chosen when the avoidance engages, kept while engaged (even if the obstacle's orientation would
    # now pick the other tangent) and while the released value decays; forgotten (0) only once
    # mu_coll is back to exactly 0, so the next engagement chooses afresh.
    ctl = controller()
    out, st = ctl.command(state(), sensors(0.40, 0.0), DT)
    assert st.sense == 1 and out.mu_coll == pytest.approx(S13, rel=1e-12)
    out, st = ctl.command(st, sensors(0.40, math.pi), DT)  # alone, alpha = pi would choose -1
    assert st.sense == 1
    close(out.q_coll, q_coll_ref(0.40, math.pi, 1, 0.0, 0.0))
    k = 0
    while True:  # beyond d+: released, decays; not near, so no avoidance velocity
        expected = out.mu_coll * DECAY
        expected = expected if expected > 1e-9 else 0.0
        out, st = ctl.command(st, sensors(0.7, math.pi), DT)
        k += 1
        assert out.mu_coll == expected and st.mu_coll.engaged is False
        np.testing.assert_array_equal(out.q_coll, np.zeros(3))
        if expected == 0.0:
            break
        assert st.sense == 1, k
    assert st.sense == 0 and k == math.ceil(math.log(S13 / 1e-9) / (DT / P.tau_release))  # 192 periods
    out, st = ctl.command(st, sensors(0.40, math.pi), DT)
    assert st.sense == -1
    close(out.q_coll, q_coll_ref(0.40, math.pi, -1, 0.0, 0.0))


# --------------------------------------------------------------------------------------------
# envelopes d-, d0, d+: raw mu_coll, the field's extent
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("d", [0.0, 0.29, 0.30, 0.30 + 1e-6, 0.31, 0.375, 0.44,
                               math.nextafter(0.45, 0.0), 0.45, math.nextafter(0.45, 1.0), 0.5,
                               math.nextafter(0.6, 0.0), 0.6, 0.7, 10.0])
def test_mu_coll_at_and_around_each_envelope(d):
    want = 1.0 if d <= 0.30 else 0.0 if d >= 0.45 else smootherstep_ref((0.45 - d) / 0.15)
    assert mu_coll(d, P.collision) == pytest.approx(want, rel=1e-12, abs=0.0)
    if d > 0:  # through the controller, from a fresh state (the landmark clear: no hold beyond d0)
        out, _ = controller().command(state(), sensors(d, **CLEAR), DT)
        assert out.mu_coll == pytest.approx(want, rel=1e-12, abs=0.0)
    assert (0.0 < want < 1.0) is (0.30 < d < 0.45)


@pytest.mark.parametrize("d", [math.nextafter(0.6, 0.0), 0.59, 0.6, math.nextafter(0.6, 1.0), 0.8])
def test_avoidance_field_ends_at_d_plus(d):
    # the field acts for d_coll < d+ (F of Sec. III-C, 0 at d+); at and beyond d+ there is no
    # avoidance velocity at all, not even the pan tracking
    out, st = controller().command(state(mu_coll=HeldRisk(1.0, True), sense=1), sensors(d, **BLOCKED), DT)
    if d < 0.6:
        assert out.q_coll[2] != 0.0
        close(out.q_coll, q_coll_ref(d, 0.0, 1, 0.0, 0.0))
        assert out.mu_coll == 1.0
    else:
        np.testing.assert_array_equal(out.q_coll, np.zeros(3))
        assert out.mu_coll == pytest.approx(DECAY, rel=1e-12)


# --------------------------------------------------------------------------------------------
# eqs. (13)-(14) in the controller: the pan blend and the global blend
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("geometry,f", [(G, 1.0), (G2, F2)], ids=["paper", "other"])
@pytest.mark.parametrize("case", ["mu_occ=0", "mu_occ=0.3", "mu_occ=0.5", "mu_occ=1"])
@pytest.mark.parametrize("d,alpha,theta", [(0.40, 0.0, 0.0), (0.33, 2.5, 0.4), (0.55, -0.7, -0.3)])
def test_pan_blend_and_global_blend(geometry, f, case, d, alpha, theta):
    # Eq. (13): varpi = (1 - mu_occ) varpi(Y_gc) + mu_occ varpi~(Y~_gc); eq. (9) likewise; eq. (14):
    # q = (1 - mu_coll) q_VS + mu_coll q_coll. The estimate differs from the measurement, so
    # swapping mu_occ and 1 - mu_occ, or the measured and estimated laws, shows.
    mu_occ_state, d_occ, visible = {
        "mu_occ=0": (HeldRisk(), math.inf, (1, 1, 1)),
        "mu_occ=0.3": (HeldRisk(0.3, True), 80.0, (1, 1, 1)),  # held: occluder still within D+
        "mu_occ=0.5": (HeldRisk(), 40.0, (1, 1, 1)),  # S(0.5) = 0.5
        "mu_occ=1": (HeldRisk(), math.inf, LOST),
    }[case]
    m_occ = {"mu_occ=0": 0.0, "mu_occ=0.3": 0.3, "mu_occ=0.5": 0.5, "mu_occ=1": 1.0}[case]
    available = all(visible)
    sense = 1 if math.cos(alpha - theta) >= 0 else -1
    ctl = controller(geometry=geometry, f=f)
    out, st = ctl.command(state(mu_occ=mu_occ_state), sensors(d, alpha, d_occ, theta, visible=np.asarray(visible, bool)), DT)
    m_coll = mu_ref(d, 0.30, 0.45)
    assert out.mu_occ == m_occ and out.mu_coll == pytest.approx(m_coll, rel=1e-12, abs=0.0)
    assert st.sense == (sense if m_coll > 0 else 0)  # forgotten where mu_coll stays 0
    q_coll = q_coll_ref(d, alpha, sense, theta, m_occ, available, geometry=geometry, f=f)
    q_vs = q_vs_ref(theta, m_occ, available, geometry=geometry, f=f)
    close(out.q_coll, q_coll)
    close(out.q_vs, q_vs)
    q = (1 - m_coll) * q_vs + m_coll * q_coll
    close(out.unsaturated, q)
    r = max(abs(q[0]) / P.v_max, abs(q[1]) / P.w_max, abs(q[2]) / P.varpi_max)
    close(out.command, q / r if r > 1 else q)
    assert out.pan_guarded is False


def test_global_blend_with_a_held_mu_coll():
    # mu_coll held at 0.4 in (d0, d+) (blocked), and at 1: q = 0.6 q_VS + 0.4 q_coll, then q = q_coll
    for held, m in ((HeldRisk(0.4, True), 0.4), (HeldRisk(1.0, True), 1.0)):
        out, _ = controller().command(state(mu_coll=held, sense=1), sensors(0.5, **BLOCKED), DT)
        assert out.mu_coll == m
        q = (1 - m) * eq8_ref(S_MEAS, 0.0) + m * q_coll_ref(0.5, 0.0, 1, 0.0, 0.0)
        close(out.unsaturated, q)


def test_base_saturated_before_the_pan_law():
    # Close to the obstacle F is large: (v, omega) of eq. (10) is scaled into (v_max, w_max) first,
    # and the pan law compensates the scaled base velocity.
    d, alpha = 0.31, 0.0
    F, beta = force_ref(d), beta_ref(alpha, d, 0.45, 1)
    raw = np.array([P.kv * F * math.cos(beta), P.kw / G.Dx * F * math.sin(beta)])
    assert max(abs(raw[0]) / P.v_max, abs(raw[1]) / P.w_max) > 1.5
    out, _ = controller().command(state(mu_coll=HeldRisk(1.0, True)), sensors(d, alpha), DT)
    q_mb = out.q_coll[:2]
    assert max(abs(q_mb[0]) / P.v_max, abs(q_mb[1]) / P.w_max) == pytest.approx(1.0, rel=1e-15)
    close(q_mb[1] / q_mb[0], raw[1] / raw[0])
    close(out.q_coll, q_coll_ref(d, alpha, 1, 0.0, 0.0))
    unscaled_pan = pan_ref(np.mean(S_MEAS[1::2]), np.mean(Z_EST), raw, 0.0)
    assert abs(out.q_coll[2] - unscaled_pan) > 1e-3


def test_pan_guard_flag_when_either_law_is_guarded():
    # L_Y J_varpi = -(f Cx / z + Y Cy / z + f + Y^2 / f): with f = 1, Cx = -1, z_gc = 1 it is
    # -(0.02 Y + Y^2), 0 for the measured Y_gc = 0 (guarded) and -0.044 for the estimated
    # Y~_gc = 0.2 (not): the output says the guard acted.
    geometry = RobotGeometry(Dx=0.1, Cx=-1.0, Cy=0.02)
    s_meas = np.array([0.10, -0.1, -0.12, 0.0, 0.05, 0.1])  # Y mean 0 exactly
    s_est = np.array([0.10, 0.1, -0.12, 0.2, 0.05, 0.3])  # Y mean 0.2
    z_est = np.array([0.5, 1.0, 1.5])  # mean 1 exactly
    assert np.mean(s_meas[1::2]) == 0.0 and np.mean(z_est) == 1.0
    ctl = controller(geometry=geometry)
    st = state(mu_coll=HeldRisk(1.0, True), s_est=s_est, z_est=z_est)
    for m_occ, sens in ((0.0, sensors(0.40, 0.0, s=s_meas)), (1.0, sensors(0.40, 0.0, s=s_meas, visible=LOST))):
        out, _ = ctl.command(st, sens, DT)
        q_mb = q_mb_ref(0.40, 0.0, 1, geometry=geometry)
        pan_meas = pan_ref(0.0, 1.0, q_mb, 0.0, geometry)
        pan_est = pan_ref(np.mean(s_est[1::2]), 1.0, q_mb, 0.0, geometry)
        close(out.q_coll, [q_mb[0], q_mb[1], (1 - m_occ) * pan_meas + m_occ * pan_est])
        # measured law guarded while the image is available; the estimated one alone is not
        assert out.pan_guarded is (m_occ == 0.0)
    out, _ = ctl.command(state(), sensors(), DT)
    assert out.pan_guarded is False  # free space: no pan law at all
    # ControlParams.pan_guard reaches both laws: at 0.05 the estimated law (|-0.044| < 0.05) is
    # guarded too, and the measured one is held at +0.05 instead of +1e-3
    ctl = controller(ControlParams(pan_guard=0.05), geometry=geometry)
    for m_occ, sens in ((0.0, sensors(0.40, 0.0, s=s_meas)), (1.0, sensors(0.40, 0.0, s=s_meas, visible=LOST))):
        out, _ = ctl.command(st, sens, DT)
        q_mb = q_mb_ref(0.40, 0.0, 1, geometry=geometry)
        pan = pan_ref(0.0, 1.0, q_mb, 0.0, geometry, guard=0.05) if m_occ == 0.0 else \
            pan_ref(np.mean(s_est[1::2]), 1.0, q_mb, 0.0, geometry, guard=0.05)
        close(out.q_coll, [q_mb[0], q_mb[1], pan])
        assert out.pan_guarded is True


# --------------------------------------------------------------------------------------------
# saturation
# --------------------------------------------------------------------------------------------

LIMITS = np.array([0.5, 1.0, 1.5])


@pytest.mark.parametrize("q,want", [
    ([0.5, -1.0, 1.5], [0.5, -1.0, 1.5]),  # every component at its limit: unchanged
    ([math.nextafter(0.5, 0.0), 0.2, -0.3], [math.nextafter(0.5, 0.0), 0.2, -0.3]),  # just under
    ([0.0, 0.0, 0.0], [0.0, 0.0, 0.0]),
    ([0.3, -1.5, 0.6], [0.2, -1.0, 0.4]),  # 1.5 times over on omega: the whole vector / 1.5
    ([-1.0, 0.5, 3.0], [-0.5, 0.25, 1.5]),  # twice over on v and varpi
    ([2.0, 0.0, 0.0], [0.5, 0.0, 0.0]),
])
def test_scale_to_limits_by_hand(q, want):
    got = scale_to_limits(np.array(q), LIMITS)
    np.testing.assert_allclose(got, want, rtol=1e-15, atol=0.0)


def test_scale_to_limits_just_over():
    q = np.array([math.nextafter(0.5, 1.0), 0.2, -0.3])
    got = scale_to_limits(q, LIMITS)
    assert got[0] == pytest.approx(0.5, rel=1e-15) and got[0] <= 0.5
    np.testing.assert_allclose(got[1:] / q[1:], got[0] / q[0], rtol=1e-15)
    assert got[0] < q[0]


@pytest.mark.parametrize("component", [0, 1, 2])
def test_controller_saturation_flags_at_the_limit(component):
    # A component exactly at its limit is not saturated and the command is the unsaturated one;
    # one ulp below its value as the limit: saturated and scaled onto it; one ulp above: free.
    big = dict(v_max=10.0, w_max=10.0, varpi_max=10.0)
    out, _ = controller(ControlParams(**big)).command(state(), sensors(theta=0.2), DT)
    q = out.unsaturated
    close(q, eq8_ref(S_MEAS, 0.2))
    name = ("v_max", "w_max", "varpi_max")[component]
    limit = abs(float(q[component]))
    for lim, saturated in ((limit, False), (math.nextafter(limit, 0.0), True), (math.nextafter(limit, 1.0), False)):
        out, _ = controller(ControlParams(**{**big, name: lim})).command(state(), sensors(theta=0.2), DT)
        np.testing.assert_array_equal(out.unsaturated, q)
        want = np.zeros(3, bool)
        want[component] = saturated
        np.testing.assert_array_equal(out.saturated, want)
        if saturated:
            assert abs(out.command[component]) == pytest.approx(lim, rel=1e-15)
            assert abs(out.command[component]) <= lim * (1 + 1e-15)
            close(out.command, q * (lim / limit))
        else:
            np.testing.assert_array_equal(out.command, q)


# --------------------------------------------------------------------------------------------
# NaN distances
# --------------------------------------------------------------------------------------------

def test_mu_of_nan_distance_is_an_error_not_nan():
    with pytest.raises(ValueError, match=r"d must be a number, got d = nan"):
        mu_coll(math.nan, P.collision)
    with pytest.raises(ValueError, match=r"D must be a number, got D = nan"):
        mu_occ(math.nan, P.occlusion)


def test_controller_nan_collision_distance_is_no_obstacle():
    # the controller reads a non-finite d_coll as "nothing in range" (the sonar gives inf, nan
    # alpha): mu_coll = 0, no avoidance velocity, the command is eq. (8), nothing is NaN
    for d in (math.nan, math.inf):
        out, st = controller().command(state(), sensors(d, math.nan), DT)
        assert out.mu_coll == 0.0 and st.mu_coll == HeldRisk(0.0, False) and st.sense == 0
        np.testing.assert_array_equal(out.q_coll, np.zeros(3))
        close(out.command, eq8_ref(S_MEAS, 0.0))


def test_controller_nan_occlusion_distance_with_the_image_is_an_error():
    with pytest.raises(ValueError, match="D must be a number"):
        controller().command(state(), sensors(d_occ=math.nan), DT)


# --------------------------------------------------------------------------------------------
# the estimator and the controller's own parameters
# --------------------------------------------------------------------------------------------

def test_partial_visibility_updates_only_the_visible_points():
    # the built-in estimator's update takes the visible points' measurement only: the hidden point
    # keeps its estimate (the measurement's visibility mask reaches the estimator)
    ctl = SwitchingController("exact", S_STAR, Z_STAR, G, 1.0)
    _, st = ctl.command(ctl.initial_state(), sensors(s=S_MEAS), DT)
    out, st = ctl.command(st, sensors(s=S_EST, visible=(True, False, True)), DT)
    s_tilde = S_EST.copy()
    s_tilde[2:4] = S_MEAS[2:4]
    np.testing.assert_array_equal(st.estimate.psi, np.concatenate([s_tilde, Z_MEAS]))
    assert out.mu_occ == 1.0
    close(out.q_vs, eq8_ref(s_tilde, 0.0))


def test_estimator_built_with_the_controllers_geometry_and_f():
    ctl = SwitchingController("exact", S_STAR, Z_STAR, G2, F2)
    assert ctl.estimator.geometry == G2 and ctl.estimator.f == F2
    psi = np.concatenate([S_MEAS, Z_MEAS])
    qdot, theta = np.array([0.2, -0.3, 0.4]), 0.25
    st = ctl.predict(ControllerState(EstimatorState(psi)), qdot, theta, 0.1)
    np.testing.assert_allclose(st.estimate.psi, robot.geometric_flow(psi, qdot, theta, 0.1, G2, F2), rtol=1e-9)


def test_default_focal_length_is_one():
    ctl = SwitchingController(HoldingEstimator(), S_STAR, Z_STAR, G)
    out, _ = ctl.command(state(mu_coll=HeldRisk(0.5, True)), sensors(0.40, 0.3, theta=0.1), DT)
    close(out.q_vs, eq8_ref(S_MEAS, 0.1, f=1.0))
    close(out.q_coll, q_coll_ref(0.40, 0.3, 1, 0.1, 0.0))


@pytest.mark.parametrize("c,ok", [(-1.0, True), (0.0, True), (math.nextafter(1.0, 0.0), True), (1.0, False),
                                  (1.5, False), (math.nextafter(-1.0, -2.0), False), (-1.5, False)])
def test_release_cos_range(c, ok):
    # release_cos in [-1, 1): 1 would never release (a cosine reaches 1 only on the normal itself)
    if ok:
        assert ControlParams(release_cos=c).release_cos == c
    else:
        with pytest.raises(ValueError, match="release_cos"):
            ControlParams(release_cos=c)


# --------------------------------------------------------------------------------------------
# control.risk and control.avoidance directly
# --------------------------------------------------------------------------------------------

def test_envelopes_bounds():
    assert Envelopes(0.0, 0.45, 0.6).minus == 0.0  # d- = 0 allowed
    for bad in ((0.3, 0.6, 0.6), (0.3, 0.3, 0.6), (-1e-9, 0.45, 0.6)):
        with pytest.raises(ValueError):
            Envelopes(*bad)


def test_hold_and_release_flags_and_cut():
    dt, tau = 0.05, 0.5
    e = math.exp(-dt / tau)
    # released: decays, and is no longer engaged (False, not just falsy)
    st = hold_and_release(HeldRisk(0.5, True), 0.0, True, dt, tau)
    assert st.value == pytest.approx(0.5 * e, rel=1e-15) and st.engaged is False
    # not released but raw 0 and not engaged: no rise, the decay goes on
    st = hold_and_release(HeldRisk(0.5, False), 0.0, False, dt, tau)
    assert st.value == pytest.approx(0.5 * e, rel=1e-15) and st.engaged is False
    st = hold_and_release(HeldRisk(), 0.0, False, dt, tau)
    assert st == HeldRisk(0.0, False) and st.engaged is False
    # values not above 1e-9 are dropped to exactly 0 (dt = 1e-20: exp(-dt/tau) == 1 in doubles)
    assert math.exp(-1e-20) == 1.0
    assert hold_and_release(HeldRisk(1e-9, False), 0.0, True, 1e-20, 1.0).value == 0.0
    above = math.nextafter(1e-9, 1.0)
    assert hold_and_release(HeldRisk(above, False), 0.0, True, 1e-20, 1.0).value == above


@pytest.mark.parametrize("mu,want", [(0.0, 0.8), (1.0, -0.4), (0.3, 0.7 * 0.8 + 0.3 * -0.4)])
def test_avoidance_velocity_pan_blend(mu, want):
    # eq. (13): the measured pan rate at mu_occ = 0, the estimated one at 1, 0.7/0.3 in between
    got = avoidance_velocity(0.2, -0.1, 0.8, -0.4, mu)
    np.testing.assert_allclose(got, [0.2, -0.1, want], rtol=1e-15, atol=1e-16)


def test_force_direction_default_sense():
    for alpha, d in ((0.3, 0.2), (-2.0, 0.7)):
        assert force_direction(alpha, d, 0.45) == pytest.approx(alpha - math.pi / 0.9 * d + math.pi / 2, abs=1e-15)


def _pan_denominator(Y, z, theta, geometry, f):
    L = robot.point_interaction_matrix(0.0, Y, z, f)[1]
    return float(L @ robot.reduced_jacobian(theta, geometry)[:, 2])


def test_pan_guard_default_and_threshold():
    # f = 1, Y = 0, z = 1: L_Y J_varpi = -(Cx + 1): -0.5 with Cx = -0.5 (not guarded by the default
    # 1e-3), 5e-4 in size with Cx = -1.0005 (guarded)
    q_mb, theta = np.array([0.2, -0.1]), 0.3
    for Cx, guarded in ((-0.5, False), (-1.0005, True)):
        geometry = RobotGeometry(Dx=0.1, Cx=Cx, Cy=0.02)
        varpi, g = pan_tracking_velocity(0.0, 0.1, 1.0, q_mb, theta, geometry, 1.0, 2.0)
        assert g is guarded
        assert varpi == pytest.approx(pan_ref(0.0, 1.0, q_mb, theta, geometry, 1.0, 2.0, 1e-3, Y_star=0.1), rel=1e-12)
    # the guard acts strictly below its value
    geometry = RobotGeometry(Dx=0.1, Cx=-0.5, Cy=0.02)
    denom = _pan_denominator(0.05, 1.2, theta, geometry, 1.0)
    _, g = pan_tracking_velocity(0.05, 0.1, 1.2, q_mb, theta, geometry, 1.0, 2.0, abs(denom))
    assert g is False
    _, g = pan_tracking_velocity(0.05, 0.1, 1.2, q_mb, theta, geometry, 1.0, 2.0, math.nextafter(abs(denom), 1.0))
    assert g is True
