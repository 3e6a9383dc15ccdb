"""Kalman filters composed over a flow and a noise model (estimators.kalman, estimators.noise), and the checks
that stay on propagate whatever a subclass declares."""

from __future__ import annotations

import numpy as np
import pytest

import estimators
from estimators import Estimator, Measurement
from estimators.jacobians import central_input_jacobians, central_state_jacobian
from estimators.noise import FilterNoise
from experiments.sim import closed_loop, metrics
from experiments.sim import scenario as scenarios

from tests.helpers import random_case, rel_err


def test_ekf_rk4_is_the_ekf_over_rk4s_flow(rng):
    """propagate is rk4's, bit for bit; F is rk4's by central differences, close to exact's analytic F (the flows
    differ by RK4's step error, ~1e-6 relative in 50 ms)."""
    ekf, ekf_rk4, rk4 = (estimators.create(n) for n in ("ekf", "ekf-rk4", "rk4"))
    for n in (1, 4, 9):
        psi, qdot, theta, dt = random_case(rng, n)
        np.testing.assert_array_equal(ekf_rk4.propagate(psi, qdot, theta, dt), rk4.propagate(psi, qdot, theta, dt))
        F, F_rk4 = ekf.state_jacobian(psi, qdot, theta, dt), ekf_rk4.state_jacobian(psi, qdot, theta, dt)
        assert np.max(np.abs(F_rk4 - F)) <= 1e-4 * np.max(np.abs(F)), n
        (G, gT), (G4, gT4) = ekf.input_jacobians(psi, qdot, theta, dt), ekf_rk4.input_jacobians(psi, qdot, theta, dt)
        assert np.max(np.abs(G4 - G)) <= 1e-3 * np.max(np.abs(G)) and np.max(np.abs(gT4 - gT)) <= 1e-3 * np.max(np.abs(gT))


def test_central_jacobians_of_the_exact_flow_match_its_analytic_ones(rng):
    """The fallback a flow without Jacobians gets, on the exact flow: F to 1e-7 of the analytic one."""
    exact = estimators.create("exact")
    for n in (1, 9):
        psi, qdot, theta, dt = random_case(rng, n)
        F = exact.state_jacobian(psi, qdot, theta, dt)
        F_num = central_state_jacobian(exact.propagate, psi, qdot, theta, dt)
        assert np.max(np.abs(F_num - F)) <= 1e-7 * np.max(np.abs(F))
        G, gT = exact.input_jacobians(psi, qdot, theta, dt)
        G_num, gT_num = central_input_jacobians(exact.propagate, psi, qdot, theta, dt)
        np.testing.assert_array_equal(G_num, G)  # the same differences, checked or not
        np.testing.assert_array_equal(gT_num, gT)
    with pytest.raises(ValueError, match=r"psi must have shape \(3n,\) for a Jacobian"):
        central_state_jacobian(exact.propagate, np.ones((2, 3)), np.zeros(3), 0.0, 0.05)


def test_ekf_rk4_closed_loop_errors_are_the_ekfs_plus_rk4s_step_error():
    """paper-sim's loss from step 50, the same run for both: ekf-rk4's feature errors are ekf's plus at most rk4's
    own closed-loop bound (5e-5 px, tests/experiments/sim/test_closed_loop.py; measured 6.2e-7 px over the loss), and they are
    rk4's alone to 1 %: the filter adds nothing to its flow's error without noise."""
    sc = scenarios.with_fields(scenarios.load("paper-sim"), max_steps=160)
    stats = {n: metrics.run_metrics(closed_loop.run(sc, n), sc) for n in ("ekf", "ekf-rk4", "rk4")}
    windows = {n: [w["max_s_error_px"] for w in m["loss_windows"]] for n, m in stats.items()}
    assert len(windows["ekf"]) == len(windows["ekf-rk4"]) == 1, windows
    (ekf_px,), (filter_px,), (rk4_px,) = windows["ekf"], windows["ekf-rk4"], windows["rk4"]
    assert ekf_px < 1e-10 and 1e-9 < filter_px <= ekf_px + 5e-5, windows
    assert abs(filter_px - rk4_px) <= 0.01 * rk4_px, windows


def test_a_flow_by_instance_and_the_noise_by_object():
    rk4 = estimators.create("rk4", Dx=0.2, substeps=2)
    est = estimators.create("ekf", flow=rk4, Dx=0.2, noise=FilterNoise(feature_noise_px=2.0), depth_guess=1.5)
    assert est.flow_estimator is rk4 and est.flow == "rk4" and est.capabilities.flow == "rk4"
    assert est.feature_noise_px == 2.0 and est.depth_guess == 1.5 and est.depth_guess_std == 0.75
    assert estimators.create("ekf", feature_noise_px=2.0).feature_std == est.feature_std
    with pytest.raises(ValueError, match="another geometry"):
        estimators.create("ekf", flow=rk4)  # Dx = 0.2 against the filter's default
    with pytest.raises(ValueError, match="flow must be a flow, not a filter"):
        estimators.create("ekf", flow="ukf")
    with pytest.raises(ValueError, match="flow must be a registered estimator name or an estimator"):
        estimators.create("ekf", flow=3)
    with pytest.raises(ValueError, match="unknown estimator 'nope'"):
        estimators.create("ekf", flow="nope")
    with pytest.raises(TypeError, match="'feature_noise'"):
        estimators.create("ekf", feature_noise=2.0)
    with pytest.raises(ValueError, match="noise must be an estimators.noise.FilterNoise"):
        estimators.create("ekf", noise={"feature_noise_px": 2.0})
    with pytest.raises(ValueError, match="delay_fraction must be in"):
        FilterNoise(delay_fraction=1.0)
    with pytest.raises(TypeError, match="unknown filter option"):
        FilterNoise().replace(velocity_noise=1.0)


def test_a_filter_over_rk4_learns_depth_from_a_guess():
    """Reset from a guess and fold in features: the filter over rk4 works through the stateful layer."""
    est = estimators.create("ekf-rk4", depth_guess=2.0)
    s = np.array([0.1, -0.05, -0.1, 0.02])
    state = est.reset(Measurement(s=s))
    assert np.all(state.psi[4:] == 2.0) and state.cov.shape == (6, 6)
    state = est.predict(state, np.array([0.2, 0.1, 0.0]), 0.0, 0.05)
    state = est.update(state, Measurement(s=state.psi[:4]))
    assert state.memory.nis is not None and np.linalg.eigvalsh(state.cov).min() > 0


class _ClaimsItChecksItself(Estimator):
    """A plugin that sets the speed flags the public class once had: they are ignored, propagate checks all."""

    name = "claims-it-checks"
    inputs_checked = True
    result_checked = True
    single_sample_path = "raw"

    def _propagate_one(self, psi, qdot, theta, dt):
        raise AssertionError("a plugin's own fast path must not be taken")

    def _propagate(self, psi, qdot, theta, dt):
        out = psi.copy()
        out[:, 0] = np.nan if self.faulty else out[:, 0]
        return out

    faulty = False


def test_a_plugin_called_without_create_gets_every_check():
    est = _ClaimsItChecksItself()
    psi = np.array([0.1, -0.2, 2.0])
    np.testing.assert_array_equal(est.propagate(psi, np.zeros(3), 0.0, 0.05), psi)
    with pytest.raises(ValueError, match=r"psi must be finite, got psi\[1\] = nan"):
        est.propagate(np.array([0.1, np.nan, 2.0]), np.zeros(3), 0.0, 0.05)
    with pytest.raises(ValueError, match=r"depth z must be > 0"):
        est.propagate(np.array([0.1, 0.2, -2.0]), np.zeros(3), 0.0, 0.05)
    with pytest.raises(ValueError, match=r"dt must be > 0 seconds"):
        est.propagate(psi, np.zeros(3), 0.0, -0.05)
    with pytest.raises(ValueError, match=r"qdot must have shape"):
        est.propagate(psi, np.zeros(2), 0.0, 0.05)
    est.faulty = True  # a NaN from inputs that stay in front of the camera: the implementation's fault
    with pytest.raises(ValueError, match="_ClaimsItChecksItself._propagate"):
        est.propagate(psi, np.zeros(3), 0.0, 0.05)
    assert rel_err(estimators.create("exact").propagate(psi, np.zeros(3), 0.0, 0.05), psi) == 0.0
