"""The ``ekf`` and ``ukf`` estimators (filterpy on the exact flow) and the scenario's ``depth`` option.

Seeded; the closed-loop checks run reduced exp-like variants (see ``experiments/sim/depth_source.py``).
"""

from __future__ import annotations

import numpy as np
import pytest

import estimators
from estimators import EstimatorState, Measurement
from estimators.ekf import FilterMemory
from experiments.sim import metrics
from experiments.sim import closed_loop, consistency as depth_study
from experiments.sim import scenario as scenarios
from experiments.sim.scenario import ScenarioError

from tests.helpers import DATA, GEOMETRIES, make_estimator, random_case, rel_err

FILTERS = ("ekf", "ukf")


@pytest.mark.parametrize("name", FILTERS + ("ekf-rk4",))
def test_registered_with_covariance(name):
    """A filter is never exact itself: its capabilities name the flow that carries its mean."""
    est = estimators.create(name)
    caps = estimators.capabilities(name)
    assert caps == est.capabilities == estimators.Capabilities.of(type(est).properties())
    assert caps.provides_covariance and caps.learns_depth and not caps.exact and caps.order is None
    assert caps.flow == ("rk4" if name.endswith("rk4") else "exact") == est.flow_estimator.name
    assert est.order_label() == f"on {caps.flow}"


@pytest.mark.parametrize("name", FILTERS)
@pytest.mark.parametrize("geometry_name", sorted(GEOMETRIES))
def test_prediction_is_the_exact_flow(name, geometry_name, rng):
    """propagate is the exact flow; noise-free with oracle depth, the filter's prediction over a loss too (1e-9)."""
    geometry, f = GEOMETRIES[geometry_name]
    est, exact = make_estimator(name, geometry, f), make_estimator("exact", geometry, f)
    for k in range(10):
        psi, qdot, theta, dt = random_case(rng, (1, 4, 9)[k % 3])
        assert rel_err(est.propagate(psi, qdot, theta, dt), exact.propagate(psi, qdot, theta, dt)) <= 1e-12
    psi, _, theta, _ = random_case(rng, 4)
    n = 4
    state = est.reset(Measurement(s=psi[: 2 * n], z=psi[2 * n :]))
    want = psi
    for k in range(40):  # 2 s of loss at 50 ms, moving and turning
        qdot = np.array([0.2, 0.3 * np.sin(0.2 * k), -0.2])
        state = est.predict(state, qdot, theta, 0.05)
        want = exact.propagate(want, qdot, theta, 0.05)
        theta += -0.2 * 0.05
    # the EKF's mean is the exact flow; the UKF's is the sigma points' weighted mean, which differs
    # by the flow's curvature times the prior covariance (observed 6e-6 here)
    assert rel_err(state.psi, want) <= (1e-9 if name == "ekf" else 1e-4)
    assert state.cov.shape == (3 * n, 3 * n)
    np.testing.assert_array_equal(state.cov, state.cov.T)
    assert np.linalg.eigvalsh(state.cov).min() > 0


def test_state_jacobian_against_finite_differences(rng):
    """Analytic F against central differences of the exact flow (h = 1e-6: agreement ~1e-9, asserted 1e-6)."""
    for geometry_name in sorted(GEOMETRIES):
        geometry, f = GEOMETRIES[geometry_name]
        est = make_estimator("ekf", geometry, f)
        for k in range(6):
            psi, qdot, theta, dt = random_case(rng, (1, 4, 9)[k % 3])
            F = est.state_jacobian(psi, qdot, theta, dt)
            h = 1e-6
            fd = np.column_stack([(est.propagate(psi + h * e, qdot, theta, dt) - est.propagate(psi - h * e, qdot, theta, dt)) / (2 * h)
                                  for e in np.eye(psi.size)])
            assert np.max(np.abs(F - fd)) <= 1e-6 * max(1.0, np.max(np.abs(F)))


def test_input_jacobians_against_finite_differences(rng):
    """G = dPhi/dqdot and g_T = dPhi/dT (central differences at 1e-6 / 1e-7) against a step of 1e-4 (Richardson)."""
    est = make_estimator("ekf")
    for k in range(6):
        psi, qdot, theta, dt = random_case(rng, (1, 4)[k % 2])
        G, gT = est.input_jacobians(psi, qdot, theta, dt)

        def d(fun, h):  # fourth-order central difference
            return (8 * (fun(h) - fun(-h)) - (fun(2 * h) - fun(-2 * h))) / (12 * h)

        for j in range(3):
            e = np.eye(3)[j]
            ref = d(lambda h: est.propagate(psi, qdot + h * e, theta, dt), 1e-4)
            assert np.max(np.abs(G[:, j] - ref)) <= 1e-6 * max(1.0, np.max(np.abs(ref)))
        ref = d(lambda h: est.propagate(psi, qdot, theta, dt + h), 1e-5)
        assert np.max(np.abs(gT - ref)) <= 1e-6 * max(1.0, np.max(np.abs(ref)))
        Q = est.process_noise(psi, qdot, theta, dt)
        want = G @ np.diag(est.velocity_noise_std**2) @ G.T + est.period_jitter_std**2 * np.outer(gT, gT)
        np.testing.assert_allclose(Q, want, rtol=1e-12, atol=1e-20)


def test_measurement_noise_is_one_pixel_in_image_units():
    est = estimators.create("ekf")
    assert est.pixels_per_unit == pytest.approx(554.256, abs=1e-3)
    np.testing.assert_allclose(est.measurement_noise(3), np.eye(3) * (1.0 / 554.2562584220407) ** 2, rtol=1e-12)
    assert estimators.create("ekf", f=2.0).feature_std == pytest.approx(2.0 / 554.2562584220407)


@pytest.mark.parametrize("name", FILTERS)
def test_reset_with_and_without_depth(name):
    est = estimators.create(name, depth_guess=3.0, depth_guess_std=1.0, depth_std=0.01, depth_guess_correlation=0.0)
    s, z = np.array([0.1, -0.1, 0.05, 0.02]), np.array([2.0, 2.5])
    given = est.reset(Measurement(s=s, z=z))
    np.testing.assert_array_equal(given.psi, np.concatenate([s, z]))
    np.testing.assert_allclose(np.diag(given.cov)[4:], 1e-4)
    guessed = est.reset(Measurement(s=s))
    np.testing.assert_array_equal(guessed.psi[4:], [3.0, 3.0])
    np.testing.assert_allclose(np.diag(guessed.cov)[4:], 1.0)
    with pytest.raises(ValueError, match="visible"):
        est.reset(Measurement(s=s, visible=np.array([True, False])))
    with pytest.raises(ValueError, match="depth_guess"):
        estimators.create(name, depth_guess=-1.0)
    with pytest.raises(ValueError, match=r"\bz\b.*depth_guess"):  # no guess configured: like every estimator
        estimators.create(name).reset(Measurement(s=s))


@pytest.mark.parametrize("name", FILTERS)
def test_update_uses_only_the_visible_points(name, rng):
    est = estimators.create(name)
    n = 3
    psi = np.array([0.1, 0.0, -0.1, 0.05, 0.0, -0.05, 2.0, 2.2, 2.4])
    state = est.predict(est.reset(Measurement(s=psi[:6], z=psi[6:])), np.array([0.2, 0.1, -0.1]), 0.1, 0.05)
    s = state.psi[:6] + 3.0 / est.pixels_per_unit  # 3 px off everywhere
    visible = np.array([True, False, True])
    garbage = s.copy()
    garbage[2:4] = [np.nan, 1e6]  # the hidden point's entries are never read
    a = est.update(state, Measurement(s=s, visible=visible))
    b = est.update(state, Measurement(s=garbage, visible=visible))
    np.testing.assert_array_equal(a.psi, b.psi)
    assert a.memory.nis_dof == 4
    feat = np.repeat(visible, 2)
    # the visible points move towards the measurement and become more certain
    assert np.all(np.abs(a.psi[:6][feat] - s[feat]) < np.abs(state.psi[:6][feat] - s[feat]))
    assert np.all(np.diag(a.cov)[:6][feat] < np.diag(state.cov)[:6][feat])
    # nothing visible (total loss): no update at all
    none = est.update(state, Measurement(s=s, visible=np.zeros(n, dtype=bool)))
    assert none is state
    # EKF and UKF agree on a linear measurement (to the UKF's sigma-point spread of the prior)
    other = estimators.create("ukf" if name == "ekf" else "ekf").update(state, Measurement(s=s, visible=visible))
    assert rel_err(other.psi, a.psi) < 1e-9


def test_scenario_depth_option_is_validated():
    data = depth_study.exp_like_source(depth="guess")
    with pytest.raises(ScenarioError, match="depth"):
        scenarios.from_dict(data)
    with pytest.raises(ScenarioError, match="depth_guess"):
        scenarios.from_dict(depth_study.exp_like_source(depth="fixed"))
    with pytest.raises(ScenarioError, match="depth_guess"):
        scenarios.from_dict(depth_study.exp_like_source(depth="ekf", depth_guess=-2.0))
    sc = scenarios.from_dict(depth_study.exp_like_source(depth="fixed", depth_guess=3.0))
    assert sc.depth == "fixed" and sc.depth_guess == 3.0


def test_consistency_reduced_open_loop():
    """NEES over a 3 s loss and NIS while seen, 10 seeded runs of exp-like's sensors on a known drive.

    Conditions: feature noise 1 px, encoder noise and period jitter (modelled in Q), no encoder delay or
    drift. Depth learnt from a 50 % wrong start (no depth given): NEES and NIS inside their two-sided
    95 % chi-square intervals (observed NEES 11.0 in [9.16, 15.2] and NIS 8.02 in [7.80, 8.20] here;
    12.2 and 7.96 with seed 0; in z instead of 1/z, NEES 21.0 with seed 0, 27.4 before any depth
    model error). Oracle depth: the simulator's depth is exact while the filter allows ``depth_std``,
    so the four depth directions contribute about nothing: conservative (observed NEES 7.5 and NIS 9.9
    for 12 dof), below the intervals, never above.
    """
    learnt = depth_study.open_loop_consistency(runs=10, visible_steps=150, loss_steps=60, depth="ekf", seed=3)
    lo, hi = learnt["nis_interval"]
    assert learnt["nis_dof"] == 8.0
    assert lo < learnt["nis_mean"] < hi, (learnt["nis_mean"], lo, hi)
    lo, hi = learnt["nees_interval"]
    assert lo < learnt["nees_mean"] < hi, (learnt["nees_mean"], lo, hi)
    assert np.nanmax(learnt["convergence_s"]) < 150 * 0.05  # every run within 5 % before the loss
    oracle = depth_study.open_loop_consistency(runs=10, visible_steps=150, loss_steps=60, depth="oracle", seed=3)
    assert 5.0 < oracle["nees_mean"] < oracle["nees_interval"][1]  # conservative, never over-confident
    assert 8.0 < oracle["nis_mean"] < oracle["nis_interval"][1]


def test_depth_converges_before_the_first_loss_in_exp_like():
    """The EKF learns depth from a guess 1.5 x the true start depth (4.89 m): within 5 % before the hand comes."""
    base = depth_study.exp_like_source(max_steps=540)  # the hand comes at step 532
    sc0 = scenarios.from_dict(base)
    guess = 1.5 * depth_study.start_depth(sc0)
    log = closed_loop.run(scenarios.from_dict(dict(base, depth="ekf", depth_guess=guess)), "ekf")
    loss_start = metrics.loss_windows(log["visible"])[0][0]
    t_conv = depth_study.convergence_time(log)
    assert t_conv < log["t"][loss_start]  # the loss at about 26.6 s
    rel = np.abs(log["z_est"][loss_start] - log["z"][loss_start]) / log["z"][loss_start]
    assert rel.max() < 0.05
    assert log.aborted is None


@pytest.mark.parametrize("name", FILTERS)
def test_depth_model_error_only_after_a_learning_update(name):
    """Q_z = r^2 (rho z z' + (1 - rho) diag z^2) on the depths after an update that learnt depth; none otherwise."""
    est = estimators.create(name, depth_guess=3.0, depth_process_rel=1e-3)
    off = estimators.create(name, depth_guess=3.0, depth_process_rel=0.0)
    psi = np.array([0.1, 0.0, -0.1, 0.05, 2.0, 2.5])
    qdot, theta, dt = np.array([0.2, 0.1, -0.1]), 0.1, 0.05
    dQ = est.process_noise(psi, qdot, theta, dt, seen=True) - off.process_noise(psi, qdot, theta, dt, seen=True)
    z, rho = psi[4:], est.depth_guess_correlation
    np.testing.assert_allclose(dQ[4:, 4:], 1e-6 * (rho * np.outer(z, z) + (1 - rho) * np.diag(z**2)), rtol=1e-12)
    assert not dQ[:4].any() and not dQ[:, :4].any()
    np.testing.assert_array_equal(est.process_noise(psi, qdot, theta, dt), off.process_noise(psi, qdot, theta, dt))
    s = psi[:4]
    learnt = est.update(est.predict(est.reset(Measurement(s=s)), qdot, theta, dt), Measurement(s=s))
    given = est.update(est.predict(est.reset(Measurement(s=s, z=z)), qdot, theta, dt), Measurement(s=s, z=z))
    assert learnt.memory.seen and not given.memory.seen
    assert not est.predict(learnt, qdot, theta, dt).memory.seen  # a loss (no update) adds none


def test_prediction_covariance_is_the_same_in_either_parametrization(rng):
    """Linearized propagation is invariant under the chain rule: predicting in 1/z and mapping back gives
    the covariance ``F P F' + Q`` of the filter in z (an independent check of the mapped F and Q)."""
    inv, direct = (estimators.create("ekf", parametrization=p) for p in ("inverse-depth", "depth"))
    for k in range(5):
        psi, qdot, theta, dt = random_case(rng, (1, 4, 9)[k % 3])
        n = psi.size // 3
        A = rng.normal(size=(3 * n, 3 * n))
        cov = 1e-4 * (A @ A.T + np.eye(3 * n))
        state = EstimatorState(psi=psi, cov=cov, memory=FilterMemory(qdot_history=(qdot - 0.01,)))
        a, b = inv.predict(state, qdot, theta, dt), direct.predict(state, qdot, theta, dt)
        np.testing.assert_allclose(a.psi, b.psi, rtol=1e-12)
        F = direct.state_jacobian(psi, qdot, theta, dt)
        want = F @ cov @ F.T + direct.process_noise(psi, qdot, theta, dt, qdot_history=(qdot - 0.01,))
        np.testing.assert_allclose(b.cov, want, rtol=1e-10, atol=1e-18)
        np.testing.assert_allclose(a.cov, want, rtol=1e-8, atol=1e-16)


def test_inverse_depth_update_is_the_kalman_update_in_inverse_depth(rng):
    """One update from a wide depth prior, against the Kalman equations written out in (X, Y, 1/z)."""
    est = estimators.create("ekf", depth_guess=4.0)
    n = 2
    s = np.array([0.1, -0.05, -0.08, 0.02])
    state = est.predict(est.reset(Measurement(s=s)), np.array([0.25, 0.2, -0.1]), 0.05, 0.05)
    meas = s + np.array([0.004, -0.003, 0.002, 0.001])
    got = est.update(state, Measurement(s=meas))
    z = state.psi[2 * n :]
    D = np.diag(np.concatenate([np.ones(2 * n), -1.0 / z**2]))
    phi, P = np.concatenate([state.psi[: 2 * n], 1.0 / z]), D @ state.cov @ D
    H = np.eye(3 * n)[: 2 * n]
    S = H @ P @ H.T + est.measurement_noise(2 * n)
    K = P @ H.T @ np.linalg.inv(S)
    phi1, P1 = phi + K @ (meas - phi[: 2 * n]), (np.eye(3 * n) - K @ H) @ P
    z1 = 1.0 / phi1[2 * n :]
    D1 = np.diag(np.concatenate([np.ones(2 * n), -1.0 / z1**2]))
    np.testing.assert_allclose(got.psi, np.concatenate([phi1[: 2 * n], z1]), rtol=1e-10)
    Dinv = np.linalg.inv(D1)
    np.testing.assert_allclose(got.cov, Dinv @ P1 @ Dinv, rtol=1e-7, atol=1e-14)
    # in z the same update moves the depths differently (a linearization at the wrong depth)
    direct = estimators.create("ekf", depth_guess=4.0, parametrization="depth").update(state, Measurement(s=meas))
    assert np.max(np.abs(direct.psi[2 * n :] - got.psi[2 * n :])) > 1e-6


def test_delay_variance_is_unbiased_for_a_ramp(rng):
    """Encoders reporting (1 - a) q_k + a q_{k-1} + noise on a velocity ramp: the mean of Sigma_d over many
    draws is (a dq)^2, the variance of the delay's error (within 5 %); none without delay or history."""
    est = estimators.create("ekf")
    a, sigma = est.delay_fraction, est.velocity_noise_std
    dq = np.array([0.006, 0.004, -0.005])  # per period, exp-like's accelerations
    q = np.arange(6)[:, None] * dq
    clean = (1 - a) * q[1:] + a * q[:-1]  # measured, before noise, periods 1..5
    draws = np.array([est.delay_variance(m[-1], tuple(m[:-1]))
                      for m in (clean + rng.normal(size=(20000, 5, 3)) * sigma)])
    np.testing.assert_allclose(draws.mean(axis=0), (a * dq) ** 2, rtol=0.05)
    assert not est.delay_variance(clean[-1]).any()
    assert not estimators.create("ekf", delay_fraction=0.0).delay_variance(clean[-1], tuple(clean[:-1])).any()


@pytest.mark.parametrize("options, name", [({"parametrization": "log-depth"}, "parametrization"),
                                           ({"max_depth": 0.005}, "max_depth"),
                                           ({"delay_fraction": 1.0}, "delay_fraction")])
def test_bad_filter_options_are_named(options, name):
    with pytest.raises(ValueError, match=name):
        estimators.create("ekf", **options)


def test_consistency_closed_loop_exp_like_reduced():
    """The acceptance check of the depth study in a reduced size: 8 seeded closed-loop exp-like runs, depth
    learnt from 1.5 x the true start depth (hand occlusion, encoder delay and drift, period jitter).

    Average NEES over the loss and NIS while seen inside their two-sided 95 % intervals (observed seeds
    0-7: NEES 12.0 in [8.85, 15.6], NIS 8.01 in [7.88, 8.12]; the full study, seeds 0-49: NEES 11.05 in
    [10.68, 13.40], NIS 8.027 in [7.9505, 8.0496]; seeds 100-149: 11.72 and 7.984).
    """
    base = depth_study.exp_like_source()
    guess = depth_study.GUESS_FACTOR * depth_study.start_depth(scenarios.from_dict(base))
    c = depth_study.consistency(dict(base, depth="ekf", depth_guess=guess), range(8), "ekf")
    assert c["nees_dof"] == 12 and c["loss_steps"] > 300
    lo, hi = c["nees_interval"]
    assert lo < c["nees_mean"] < hi, (c["nees_mean"], lo, hi)
    lo, hi = c["nis_interval"]
    assert lo < c["nis_mean"] < hi, (c["nis_mean"], lo, hi)


def _symmetric(P):
    return 0.5 * (P + P.T)


def _spd(P) -> bool:
    try:
        np.linalg.cholesky(P)
    except np.linalg.LinAlgError:
        return False
    return bool(np.array_equal(P, P.T))


@pytest.mark.parametrize("name", FILTERS)
def test_bad_noise_mask_and_measurement_are_named(name):
    est = estimators.create(name, depth_guess=3.0)
    s = np.array([0.1, -0.1, 0.05, 0.02])
    state = est.reset(Measurement(s=s))
    not_pd = np.diag([1e-6, 1e-6, -1e-6, 1e-6])
    with pytest.raises(ValueError, match=r"\bR\b.*positive definite"):
        est.update(state, Measurement(s=s, R=not_pd))
    with pytest.raises(ValueError, match=r"\bR\b.*positive definite"):
        est.reset(Measurement(s=s, R=not_pd))
    asym = np.eye(4) * 1e-6
    asym[0, 1] = 1e-7
    with pytest.raises(ValueError, match=r"\bR\b.*symmetric"):
        est.update(state, Measurement(s=s, R=asym))
    with pytest.raises(ValueError, match=r"\bR\b.*shape"):
        est.update(state, Measurement(s=s, R=np.eye(3)))
    with pytest.raises(ValueError, match=r"\bvisible\b.*shape"):
        est.update(state, Measurement(s=s, visible=np.array([True, False, True])))
    with pytest.raises(ValueError, match=r"\bs\b.*finite"):
        est.update(state, Measurement(s=np.array([0.1, np.nan, 0.05, 0.02])))
    with pytest.raises(ValueError, match=r"\bvelocity_noise_std\b"):
        estimators.create(name, velocity_noise_std=(0.002, -0.003, 0.003))
    # a covariance that has lost positive definiteness or symmetry is refused, not propagated
    for bad, what in ((state.cov - 2 * np.diag(np.diag(state.cov)), "positive definite"),
                      (state.cov + np.triu(np.full_like(state.cov, 1e-3), 1), "symmetric")):
        with pytest.raises(ValueError, match=rf"\bcov\b.*{what}"):
            est.predict(state.replace(cov=bad), np.array([0.2, 0.1, 0.0]), 0.0, 0.05)


def test_update_keeps_an_ill_conditioned_covariance_positive_definite():
    """A wide depth prior (30 m on 3 m) against near-perfect features (R = 1e-14): the textbook
    ``(I - KH) P`` is not positive definite in floating point here (checked below, so the case stays
    hard); the EKF's update, filterpy's Joseph form, is."""
    est = estimators.create("ekf", depth_guess=3.0, depth_guess_std=30.0, depth_guess_correlation=0.0)
    s, qdot = np.array([0.1, -0.1, 0.05, 0.02]), np.array([0.3, 0.2, -0.1])
    state = est.predict(est.reset(Measurement(s=s, R=np.eye(4) * 1e-12)), qdot, 0.1, 0.05)
    R = np.eye(4) * 1e-14
    P, H = state.cov, np.eye(6)[:4]
    K = P @ H.T @ np.linalg.inv(H @ P @ H.T + R)
    textbook = (np.eye(6) - K @ H) @ P
    assert not _spd(0.5 * (textbook + textbook.T))
    out = est.update(state, Measurement(s=s + 1e-9, R=R))
    assert _spd(out.cov)
    assert _spd(est.predict(out, qdot, 0.1, 0.05).cov)


def test_ukf_update_of_a_recorded_ill_conditioned_prior_stays_positive_definite():
    """A prior recorded in a closed loop (n = 9, a 100-step loss with a 0.0166 s period jitter; its
    eigenvalues run from 2e-12 to 0.036) updated with every feature and depth measured. filterpy's
    ``P - K S K'`` gives a smallest eigenvalue of -5.7e-10 here, and the run stopped on the next
    step's covariance check; the Joseph form is positive definite and is the Kalman posterior."""

    from robot.geometry import RobotGeometry

    data = np.load(DATA / "ukf_ill_conditioned_prior.npz")
    geometry = RobotGeometry(Dx=0.1, Cx=0.05, Cy=0.02)
    est = estimators.create("ukf", geometry=geometry)
    state, meas = EstimatorState(psi=data["psi"], cov=data["cov"]), Measurement(s=data["s"], z=data["z"])
    out = est.update(state, meas)
    assert _spd(out.cov)
    est.predict(out, np.array([0.34, 0.0, 0.0]), 0.0, 0.05)  # where the run used to stop
    # against the information form, in the filter's coordinates (inverse depth): P1^-1 = P^-1 + R^-1
    idx, _, R, _, P = est._update_inputs(state, meas)
    assert idx.size == P.shape[0]  # everything measured: H = I
    want = np.linalg.inv(np.linalg.inv(P) + np.linalg.inv(R))
    got = est._to_filter(out.psi, out.cov)[1]
    assert np.abs(got - want).max() <= 1e-9 * np.abs(want).max()  # 5e-12 observed
    # the case stays hard: with the exact gain, both textbook forms lose definiteness; Joseph's keeps it
    from estimators.ukf import joseph_update

    K = P @ np.linalg.inv(P + R)
    assert not _spd(_symmetric(P - K @ (P + R) @ K.T)) and not _spd(_symmetric(P - K @ P))
    assert _spd(joseph_update(P, K, idx, R))


@pytest.mark.parametrize("name", FILTERS)
def test_covariance_stays_symmetric_positive_definite_over_a_run(name):
    """Every covariance a filter hands the controller over exp-like (depth learnt, hand occlusion) is
    exactly symmetric and positive definite (Cholesky)."""
    base = depth_study.exp_like_source(max_steps=700)
    guess = depth_study.GUESS_FACTOR * depth_study.start_depth(scenarios.from_dict(base))
    run = depth_study.filter_run(dict(base, depth="ekf", depth_guess=guess), 0, name)
    assert run.window is not None and run.cov.shape[0] == 700
    assert all(_spd(P) for P in run.cov)


def test_depth_study_command_reduced(tmp_path):
    """``visloss study depth --quick`` writes its data and figure; the EKF learns depth before the loss
    and, starting the loss from it, the closed form does far better than from the fixed guess."""
    import json

    from experiments import cli
    assert cli.main(["study", "depth", "--quick", "--out", str(tmp_path)]) == 0
    for ext in ("json", "csv", "png", "pdf"):
        assert (tmp_path / f"depth.{ext}").stat().st_size > 0
    data = json.loads((tmp_path / "depth.json").read_text())
    assert data["depth_guess_m"] == pytest.approx(1.5 * data["true_start_depth_m"])
    assert data["ekf_depth_convergence_s"] < 250 * 0.05  # the quick study's loss starts at step 250
    assert set(data["consistency"]) == {"ekf, depth=ekf", "ekf, depth=oracle", "ukf, depth=ekf", "ekf in z, depth=ekf"}
    rows = {(r["depth"], r["estimator"]): r for r in data["rows"]}
    assert {d for d, _ in rows} == {"oracle", "fixed", "ekf"}
    # a depth 50 % wrong costs the closed form ~50 px; the EKF's learnt depth (within a few %) ~9 px
    assert rows[("ekf", "exact")]["max_s_error_px"] < 0.5 * rows[("fixed", "exact")]["max_s_error_px"]
    assert rows[("ekf", "exact")]["z_error_at_loss_m"] < 0.05 * data["true_start_depth_m"]
