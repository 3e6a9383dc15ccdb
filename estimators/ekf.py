r"""``ekf`` and ``ekf-rk4``: the extended Kalman filter (filterpy's ``ExtendedKalmanFilter``) over a flow.

The mechanics, the model and the options are :class:`estimators.kalman.KalmanFilter`'s; here only the
prior and the update are filterpy's EKF::

    psi_{k+1} = Phi(psi_k, qdot_k, theta_k, T)          the flow's mean
    P_{k+1}   = F P_k F' + Q                             filterpy: predict, F = d Phi / d psi
    K = P H' (H P H' + R)^-1,  P = (I - K H) P (I - K H)' + K R K'   filterpy: update (Joseph form)

``ekf`` runs on ``exact`` (its analytic ``F``: noise-free, the prediction during a loss *is* the exact
flow), ``ekf-rk4`` on ``rk4`` (``F`` by central differences of RK4's step).
"""

from __future__ import annotations

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter

from estimators.base import EstimatorState, Measurement
from estimators.kalman import FilterMemory, KalmanFilter, filter_memory, remember  # noqa: F401  (re-exported)
from estimators.noise import FilterNoise  # noqa: F401  (re-exported: create("ekf", noise=FilterNoise(...)))


class _GivenMeanEKF(ExtendedKalmanFilter):
    """filterpy's EKF whose predicted mean ``u`` is given: the flow's, computed once beside ``F`` and ``Q``."""

    def predict_x(self, u=0):
        self.x = np.asarray(u, dtype=float).reshape(-1, 1)


class EKFEstimator(KalmanFilter):
    """Extended Kalman filter over a flow (``exact`` by default; options of :class:`~estimators.kalman.KalmanFilter`)."""

    name = "ekf"
    flow = "exact"

    def predict(self, state: EstimatorState, qdot, theta, dt) -> EstimatorState:
        """Filterpy's predict: mean by the flow, ``P = F P F' + Q`` (in the filter's coordinates)."""
        psi, phi, P, psi1, Q = self._filter_prior(state, qdot, theta, dt)
        kf = _GivenMeanEKF(psi.size, 1)
        kf.x = phi.reshape(-1, 1)
        kf.P = P
        # chain rule: F_phi = D(psi1) F D(psi)^-1; filterpy uses F as set before predict()
        kf.F = self._depth_scale(psi1)[:, None] * self.state_jacobian(psi, qdot, theta, dt) / self._depth_scale(psi)
        kf.Q = Q
        kf.predict(u=self._to_filter(psi1))
        _, cov_out = self._from_filter(kf.x[:, 0], kf.P)
        return state.replace(psi=psi1, cov=cov_out, memory=remember(state, qdot))

    def update(self, state: EstimatorState, measurement: Measurement) -> EstimatorState:
        """Filterpy's update with the visible points' features (and depths, if given); none visible: unchanged."""
        inputs = self._update_inputs(state, measurement)
        if inputs is None:
            return state
        idx, values, R, phi, P = inputs
        H = np.zeros((idx.size, phi.size))
        H[np.arange(idx.size), idx] = 1.0
        kf = ExtendedKalmanFilter(phi.size, idx.size)
        kf.x = phi.reshape(-1, 1)
        kf.P = P
        # z as a column: a 1-D z against a column Hx broadcasts silently in filterpy.
        kf.update(values.reshape(-1, 1), HJacobian=lambda x: H, Hx=lambda x: H @ x, R=R)
        nis = float(kf.y[:, 0] @ kf.SI @ kf.y[:, 0])
        return self._finish(state, kf.x[:, 0], kf.P, nis, idx.size, seen=measurement.z is None)


class EKFRK4Estimator(EKFEstimator):
    """``ekf-rk4``: the extended Kalman filter over ``rk4``'s flow (``F`` by central differences)."""

    name = "ekf-rk4"
    flow = "rk4"
