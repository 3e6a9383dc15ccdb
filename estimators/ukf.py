"""``ukf``: the unscented Kalman filter (filterpy's ``UnscentedKalmanFilter``) over a flow.

The same model, options and interface as every :class:`estimators.kalman.KalmanFilter`
(``docs/filters.md``); only the prior differs from the EKF's: the sigma points go
through the flow in one batched call, so the predicted mean is their weighted
mean, not the flow's own. ``ukf`` runs on ``exact``; ``create("ukf", flow="rk4")`` on ``rk4``.
"""

from __future__ import annotations

import numpy as np
from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter

from estimators._checks import positive, scalar
from estimators.base import EstimatorState, Measurement
from estimators.kalman import KalmanFilter, remember


def joseph_update(P: np.ndarray, K: np.ndarray, idx: np.ndarray, R: np.ndarray) -> np.ndarray:
    """The posterior covariance ``(I - K H) P (I - K H)' + K R K'`` for ``H`` the selection of entries ``idx``.

    filterpy's UKF returns ``P - K S K'``, which loses definiteness when the update shrinks an
    ill-conditioned covariance by many orders (a prior with eigenvalues from 2e-12 to 0.036, after a
    loss with a jittered period, gave a smallest eigenvalue of -8.6e-10 for a largest of 2e-9). With
    ``h`` linear the two are equal in exact arithmetic; the Joseph form (filterpy's EKF uses it) is a
    sum of positive semi-definite terms, so rounding leaves it indefinite only at its own ulp level.
    """
    I_KH = np.eye(P.shape[0])
    I_KH[:, idx] -= K
    out = I_KH @ P @ I_KH.T + K @ R @ K.T
    return 0.5 * (out + out.T)


class _BatchedFlowUKF(UnscentedKalmanFilter):
    """filterpy's UKF with its sigma points sent through the flow in one batched call."""

    def compute_process_sigmas(self, dt, fx=None, **fx_args):
        sigmas = self.points_fn.sigma_points(self.x, self.P)
        self.sigmas_f = self.fx(sigmas, dt, **fx_args)


class UKFEstimator(KalmanFilter):
    """Unscented Kalman filter over a flow (filterpy's ``UnscentedKalmanFilter``, Merwe sigma points).

    The same model, options and interface as :class:`~estimators.kalman.KalmanFilter`; the prior
    comes from the sigma points sent through the flow (``Q`` still the
    linearized ``G Sigma G'`` of the velocity noise). ``alpha``, ``beta``,
    ``kappa``: the sigma points' spread (``alpha`` small keeps them in front
    of the camera under a large depth variance).
    """

    name = "ukf"
    # The predicted mean is the sigma points' weighted mean, not the flow's: off by the unscented
    # transform's error (docs/filters.md).
    flow = "exact"

    def __init__(self, geometry=None, *, alpha: float = 0.1, beta: float = 2.0, kappa: float = 0.0, **options):
        super().__init__(geometry, **options)
        self.alpha = positive("alpha", alpha)
        self.beta = positive("beta", beta, allow_zero=True)
        self.kappa = scalar("kappa", kappa)

    def _ukf(self, dim_x: int, dim_z: int, hx=None) -> _BatchedFlowUKF:
        points = MerweScaledSigmaPoints(dim_x, alpha=self.alpha, beta=self.beta, kappa=self.kappa)
        return _BatchedFlowUKF(dim_x, dim_z, 1.0, hx, self._batched_flow, points)

    def _batched_flow(self, sigmas, dt, qdot=None, theta=None):
        return self._filter_flow(sigmas, qdot, theta, dt)

    def predict(self, state: EstimatorState, qdot, theta, dt) -> EstimatorState:
        """Filterpy's UKF predict: sigma points through the flow, plus ``Q`` (in the filter's coordinates)."""
        psi, phi, P, _, Q = self._filter_prior(state, qdot, theta, dt)
        ukf = self._ukf(psi.size, 1)
        ukf.x, ukf.P, ukf.Q = phi, P, Q
        ukf.predict(dt=float(dt), qdot=np.asarray(qdot, dtype=float), theta=float(theta))
        psi_out, cov_out = self._from_filter(ukf.x, ukf.P)
        return state.replace(psi=psi_out, cov=cov_out, memory=remember(state, qdot))

    def update(self, state: EstimatorState, measurement: Measurement) -> EstimatorState:
        """Filterpy's UKF update with the visible points (linear ``h``: the selection of their entries)."""
        inputs = self._update_inputs(state, measurement)
        if inputs is None:
            return state
        idx, values, R, phi, P = inputs
        ukf = self._ukf(phi.size, idx.size, hx=lambda x: x[idx])
        ukf.x, ukf.P = phi, P
        ukf.sigmas_f = ukf.points_fn.sigma_points(ukf.x, ukf.P)  # what predict() leaves for update()
        ukf.update(values, R=R)
        nis = float(ukf.y @ ukf.SI @ ukf.y)
        return self._finish(state, ukf.x, joseph_update(P, ukf.K, idx, R), nis, idx.size, seen=measurement.z is None)
