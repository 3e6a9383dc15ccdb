r"""Kalman filters on the exact flow: ``ekf`` (filterpy's ExtendedKalmanFilter; ``ukf``, its UKF, in :mod:`estimators.ukf`).

The state is the paper's ``psi = [X1, Y1, ..., Xn, Yn, z1, ..., zn]`` with its
covariance ``P``, carried in :class:`~estimators.base.EstimatorState`; the
filter's own record between calls is a :class:`FilterMemory`. Each
``predict``/``update`` builds a filterpy filter from ``(psi, cov)``, runs the
library's own ``predict``/``update`` and returns a new state. ``propagate`` is
the exact closed form of :mod:`estimators.exact`, so noise-free the
prediction during a loss *is* the exact flow. ``docs/filters.md`` gives the
derivations and the measurements behind each choice.

Model (eq. (5) and eq. (6) corrected)::

    psi_{k+1} = Phi(psi_k, qdot_k, theta_k, T)          the exact flow
    P_{k+1}   = F P_k F' + Q                             filterpy: predict
    Q = G (Sigma_q + Sigma_m + Sigma_d) G' + sigma_T^2 g_T g_T'

``F = d Phi / d psi`` is analytic (:meth:`EKFEstimator.state_jacobian`); ``G``
and ``g_T`` are central differences of the exact flow. ``Sigma_q``: the
encoders' white noise; ``Sigma_d``: the error of encoders that report
``(1 - a) q_k + a q_{k-1}`` (:meth:`EKFEstimator.delay_variance`, from the
slope of the last ``DELAY_BASELINE_STEPS`` velocities); ``Sigma_m``: optional
white model error; ``sigma_T``: the period's jitter. An optional relative
random walk of the depths (``depth_process_rel``, 0 by default) follows an
update that learnt depth.

Parametrization: the filter carries inverse depths ``1/z`` (``"inverse-depth"``,
the default; ``"depth"`` keeps ``z``). The predicted covariance is the same in
either coordinate; the update, linear in the filter's coordinates, is not:
the features' motion is nearly affine in ``1/z``, so a correction from a
wrong depth guess lands near the depth the features imply instead of
overshooting. The interface's ``psi`` and ``cov`` stay in ``z``.

Measurement: the visible points' features (``R`` from ``feature_noise_px``,
or ``Measurement.R``) and, when given, their depths (``depth_std``). A partly
occluded landmark updates only its visible points; a total loss only
predicts. Start (:meth:`EKFEstimator.reset`): given depths, or
``depth_guess`` with ``depth_guess_std``. After an update each depth is kept
in ``[min_depth, max_depth]``. The EKF's update is filterpy's Joseph form;
every call refuses a ``cov`` or ``R`` that is not symmetric positive
definite. ``update`` leaves the normalized innovation squared in
``FilterMemory.nis`` for consistency checks.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import math

import numpy as np
from scipy.linalg import block_diag
from filterpy.kalman import ExtendedKalmanFilter

from estimators._checks import check_covariance, check_inputs, positive, scalar, triple
from estimators.base import EstimatorState, Measurement
from estimators.exact import ExactEstimator, exact_flow, flow_coefficients, sinc_scalar

#: exp-like's encoder noise (v m/s, omega rad/s, varpi rad/s), its period jitter (s) and 1 px of feature noise.
DEFAULT_VELOCITY_NOISE_STD = (0.002, 0.003, 0.003)
DEFAULT_PERIOD_JITTER_STD = 0.003
DEFAULT_FEATURE_NOISE_PX = 1.0
#: exp-like's encoders report (1 - a) q_k + a q_{k-1}: a fractional delay of a = 0.4 period.
DEFAULT_DELAY_FRACTION = 0.4
DEFAULT_DEPTH_PROCESS_REL = 0.0  # relative random walk of the learnt depths per period (optional, off)
#: Periods over which the delay error's velocity difference is estimated (:meth:`EKFEstimator.delay_variance`).
DELAY_BASELINE_STEPS = 4
#: How the filter carries depth internally (module docstring, "Parametrization").
PARAMETRIZATIONS = ("inverse-depth", "depth")
#: Central-difference steps for G (velocity units) and g_T (seconds).
_H_QDOT = 1e-6
_H_DT = 1e-7


class _ExactFlowEKF(ExtendedKalmanFilter):
    """filterpy's EKF whose predicted mean ``u`` is given: the exact flow's, computed once beside ``F`` and ``Q``."""

    def predict_x(self, u=0):
        self.x = np.asarray(u, dtype=float).reshape(-1, 1)


class EKFEstimator(ExactEstimator):
    """Extended Kalman filter on the exact flow (filterpy's ``ExtendedKalmanFilter``).

    Options (all keyword; see the module docstring for the model):
    velocity_noise_std: encoder noise (v, omega, varpi), m/s and rad/s.
    model_velocity_std: the model-error term, extra white velocity noise (same units).
    period_jitter_std: standard deviation of the actual period around the nominal one, s.
    feature_noise_px, pixels_per_unit: feature noise in pixels and the conversion to units of ``f``
        (default ``robot.camera.PinholeCamera(f=f).pixels_per_unit``).
    depth_std: standard deviation of given depths (reset and updates), m.
    depth_guess, depth_guess_std: starting depth (m) when none is given (default ``None``: reset then needs
        depths, like every estimator), and its standard deviation (default half the guess).
    depth_guess_correlation: correlation of the points' depth errors under the one guess (0.9 by default).
    delay_fraction: the encoders' fractional delay ``a`` (model-error term, module docstring).
    min_depth, max_depth: bounds on a depth after an update, m.
    depth_process_rel: relative random walk of the learnt depths per period after an update (0: off).
    parametrization: ``"inverse-depth"`` (default) or ``"depth"``: how the filter carries depth inside.
    """

    name = "ekf"
    order = None
    exact = True  # the predicted mean is the closed form
    batched = True
    differentiable = False
    provides_covariance = True
    #: Given no depths (``depth = "ekf"`` in a scenario) it learns them from the features, from ``depth_guess``.
    learns_depth = True

    def __init__(self, geometry=None, *, Dx=None, Cx=None, Cy=None, f: float = 1.0,
                 velocity_noise_std=DEFAULT_VELOCITY_NOISE_STD, model_velocity_std=(0.0, 0.0, 0.0),
                 period_jitter_std: float = DEFAULT_PERIOD_JITTER_STD, feature_noise_px: float = DEFAULT_FEATURE_NOISE_PX,
                 delay_fraction: float = DEFAULT_DELAY_FRACTION,
                 pixels_per_unit: float | None = None, depth_std: float = 1e-5, depth_guess: float | None = None,
                 depth_guess_std: float | None = None, depth_guess_correlation: float = 0.9, min_depth: float = 1e-2,
                 max_depth: float = 1e3, depth_process_rel: float = DEFAULT_DEPTH_PROCESS_REL,
                 parametrization: str = "inverse-depth"):
        super().__init__(geometry, Dx=Dx, Cx=Cx, Cy=Cy, f=f)
        self.velocity_noise_std = triple("velocity_noise_std", velocity_noise_std)
        self.model_velocity_std = triple("model_velocity_std", model_velocity_std)
        self.period_jitter_std = positive("period_jitter_std", period_jitter_std, allow_zero=True)
        self.delay_fraction = positive("delay_fraction", delay_fraction, allow_zero=True)
        if not self.delay_fraction < 1.0:
            raise ValueError(f"delay_fraction must be in [0, 1), got delay_fraction = {delay_fraction!r}")
        self.feature_noise_px = positive("feature_noise_px", feature_noise_px)
        if pixels_per_unit is None:
            from robot.camera import PinholeCamera

            pixels_per_unit = PinholeCamera(f=self.f).pixels_per_unit
        self.pixels_per_unit = positive("pixels_per_unit", pixels_per_unit)
        self.depth_std = positive("depth_std", depth_std)
        self.depth_guess = None if depth_guess is None else positive("depth_guess", depth_guess)
        if depth_guess_std is not None:
            self.depth_guess_std = positive("depth_guess_std", depth_guess_std)
        else:
            self.depth_guess_std = None if self.depth_guess is None else 0.5 * self.depth_guess
        self.min_depth = positive("min_depth", min_depth)
        self.max_depth = positive("max_depth", max_depth)
        if not self.max_depth > self.min_depth:
            raise ValueError(f"max_depth must be > min_depth = {self.min_depth}, got max_depth = {max_depth!r}")
        if parametrization not in PARAMETRIZATIONS:
            raise ValueError(f"parametrization must be one of {PARAMETRIZATIONS}, got parametrization = {parametrization!r}")
        self.parametrization = parametrization
        self.depth_process_rel = positive("depth_process_rel", depth_process_rel, allow_zero=True)
        self.depth_guess_correlation = scalar("depth_guess_correlation", depth_guess_correlation)
        if not 0.0 <= self.depth_guess_correlation < 1.0:
            raise ValueError(f"depth_guess_correlation must be in [0, 1), got depth_guess_correlation = {depth_guess_correlation!r}")

    def __repr__(self) -> str:
        g = self.geometry
        return (f"{type(self).__name__}(Dx={g.Dx}, Cx={g.Cx}, Cy={g.Cy}, f={self.f}, "
                f"velocity_noise_std={self.velocity_noise_std.tolist()}, model_velocity_std={self.model_velocity_std.tolist()}, "
                f"period_jitter_std={self.period_jitter_std}, feature_noise_px={self.feature_noise_px}, "
                f"depth_std={self.depth_std}, depth_guess={self.depth_guess}, depth_guess_std={self.depth_guess_std}, "
                f"parametrization={self.parametrization!r})")

    # -- model -------------------------------------------------------------------------
    @property
    def feature_std(self) -> float:
        """Feature noise in units of ``f``."""
        return self.feature_noise_px / self.pixels_per_unit

    def state_jacobian(self, psi, qdot, theta, dt) -> np.ndarray:
        """``F = d Phi / d psi`` ``(3n, 3n)`` of the exact flow, analytic (module docstring)."""
        psi2, qdot2, theta2, dt2, single = check_inputs(psi, qdot, theta, dt)
        if not single:
            raise ValueError(f"psi must have shape (3n,) for a Jacobian, got shape {np.shape(psi)}")
        p, g, f = psi2[0], self.geometry, self.f
        v, w, pan = (float(x) for x in qdot2[0])
        ca, sa, bz, by, _, _ = flow_coefficients(v, w, pan, float(theta2[0]), float(dt2[0]), g.Dx, g.Cx, g.Cy,
                                                 math.sin, math.cos, sinc_scalar)
        n = p.size // 3
        X, Y, z = p[0 : 2 * n : 2], p[1 : 2 * n : 2], p[2 * n :]
        z1 = z * (ca + sa * Y / f) + bz
        N = z * (ca * Y - sa * f) + f * by  # f y1
        dz1_dY, dz1_dz = z * sa / f, ca + sa * Y / f
        dN_dY, dN_dz = z * ca, ca * Y - sa * f
        F = np.zeros((3 * n, 3 * n))
        i = np.arange(n)
        ix, iy, iz = 2 * i, 2 * i + 1, 2 * n + i
        F[ix, ix] = z / z1
        F[ix, iy] = -X * z * dz1_dY / z1**2
        F[ix, iz] = X / z1 - X * z * dz1_dz / z1**2
        F[iy, iy] = (dN_dY * z1 - N * dz1_dY) / z1**2
        F[iy, iz] = (dN_dz * z1 - N * dz1_dz) / z1**2
        F[iz, iy] = dz1_dY
        F[iz, iz] = dz1_dz
        return F

    def input_jacobians(self, psi, qdot, theta, dt) -> tuple[np.ndarray, np.ndarray]:
        """``G = d Phi / d qdot`` ``(3n, 3)`` and ``g_T = d Phi / d T`` ``(3n,)``, central differences."""
        psi2, qdot2, theta2, dt2, single = check_inputs(psi, qdot, theta, dt)
        if not single:
            raise ValueError(f"psi must have shape (3n,) for a Jacobian, got shape {np.shape(psi)}")
        q0, T = qdot2[0], float(dt2[0])
        hT = min(_H_DT, 0.5 * T)
        steps = np.zeros((8, 3))
        steps[[0, 2, 4], [0, 1, 2]] = _H_QDOT
        steps[[1, 3, 5], [0, 1, 2]] = -_H_QDOT
        qs = q0 + steps
        dts = np.full(8, T)
        dts[6], dts[7] = T + hT, T - hT
        g = self.geometry
        out = exact_flow(np.repeat(psi2, 8, axis=0), qs, np.broadcast_to(theta2, (8,)), dts, g.Dx, g.Cx, g.Cy, self.f,
                         check_depth=False)
        G = ((out[0:6:2] - out[1:6:2]) / (2 * _H_QDOT)).T
        gT = (out[6] - out[7]) / (2 * hT)
        return G, gT

    def depth_process_noise(self, psi) -> np.ndarray:
        """``Q_z = r^2 (rho z z' + (1 - rho) diag(z^2))`` on the depths, ``r = depth_process_rel`` (module docstring)."""
        psi = np.asarray(psi, dtype=float)
        n = psi.size // 3
        z = psi[2 * n :]
        rho = self.depth_guess_correlation
        Qz = self.depth_process_rel**2 * (rho * np.outer(z, z) + (1.0 - rho) * np.diag(z**2))
        Q = np.zeros((psi.size, psi.size))
        Q[2 * n :, 2 * n :] = Qz
        return Q

    def delay_variance(self, qdot, history=()) -> np.ndarray:
        """``Sigma_d``: variance of the error ``a (q_{k-1} - q_k)`` of encoders with a fractional delay ``a``.

        ``q_k - q_{k-1}`` is estimated by the slope of the measured velocities over the last
        ``j <= DELAY_BASELINE_STEPS`` periods, ``(qdot - history[0]) / j`` (``history``: the previous
        measured velocities, oldest first). The longer baseline divides the noise of the difference
        by ``j^2``, ``2 sigma_q^2 / j^2``, which is removed (not below 0). Zero without a history.
        """
        a = self.delay_fraction
        history = np.asarray(history, dtype=float).reshape(-1, 3) if len(history) else np.zeros((0, 3))
        if a == 0 or history.shape[0] == 0:
            return np.zeros(3)
        j = history.shape[0]
        slope = (np.asarray(qdot, dtype=float) - history[0]) / j
        return np.maximum((a * slope) ** 2 - 2.0 * (a * self.velocity_noise_std / j) ** 2, 0.0)

    def process_noise(self, psi, qdot, theta, dt, *, qdot_history=(), seen: bool = False) -> np.ndarray:
        """``Q = G (Sigma_q + Sigma_m + Sigma_d) G' + sigma_T^2 g_T g_T'`` (module docstring).

        ``Sigma_d`` (:meth:`delay_variance`) from the previous measured velocities ``qdot_history``
        (oldest first; none before the first period); ``seen``: add the depth model error.
        """
        G, gT = self.input_jacobians(psi, qdot, theta, dt)
        var = self.velocity_noise_std**2 + self.model_velocity_std**2 + self.delay_variance(qdot, qdot_history)
        Q = (G * var) @ G.T + self.period_jitter_std**2 * np.outer(gT, gT)
        if seen and self.depth_process_rel > 0:
            Q = Q + self.depth_process_noise(psi)
        return Q

    def measurement_noise(self, m: int) -> np.ndarray:
        return np.eye(m) * self.feature_std**2

    # -- the stateful layer ------------------------------------------------------------
    def reset(self, measurement: Measurement, z=None) -> EstimatorState:
        """Measured features; depths ``z`` (or ``measurement.z``) if given, else ``depth_guess`` with a large variance.

        Given depths get ``depth_std``; the guess ``depth_guess_std`` with correlation ``depth_guess_correlation``.
        """
        s = np.asarray(measurement.s, dtype=float)
        n = s.size // 2
        if not measurement.visible_mask().all():
            raise ValueError("every landmark point must be visible to reset a filter (its features start the state)")
        z = measurement.z if z is None else z
        if z is None and self.depth_guess is None:
            raise ValueError("z is required to reset without a depth_guess: the camera does not measure depth "
                             f"(create the {self.name} estimator with depth_guess=... metres to learn it)")
        if z is None:
            # One guess for the whole landmark: its error is shared by the points (correlation rho).
            rho = self.depth_guess_correlation
            depths = np.full(n, self.depth_guess)
            depth_cov = self.depth_guess_std**2 * (rho * np.ones((n, n)) + (1.0 - rho) * np.eye(n))
        else:
            depths, depth_cov = np.asarray(z, dtype=float), self.depth_std**2 * np.eye(n)
        psi = np.concatenate([s, depths])
        check_inputs(psi, np.zeros(3), 0.0, 1.0)
        R = self.measurement_noise(2 * n) if measurement.R is None else check_covariance("R", measurement.R, 2 * n)
        cov = np.zeros((3 * n, 3 * n))
        cov[: 2 * n, : 2 * n] = R
        cov[2 * n :, 2 * n :] = depth_cov
        return EstimatorState(psi=psi, cov=cov)

    def _checked_cov(self, state: EstimatorState) -> np.ndarray:
        psi = np.asarray(state.psi, dtype=float)
        if state.cov is None:
            raise ValueError(f"{self.name} needs a state with a covariance: start it with reset()")
        return check_covariance("cov", state.cov, psi.size)

    # -- parametrization (module docstring) -------------------------------------------
    def _depth_coordinate(self, z) -> np.ndarray:
        """The filter's depth coordinate of depths ``z``: ``1 / z`` (inverse depth) or ``z``; its own inverse."""
        z = np.asarray(z, dtype=float)
        return 1.0 / z if self.parametrization == "inverse-depth" else z.copy()

    def _depth_derivative(self, z) -> np.ndarray:
        """``d (depth coordinate) / d z``: ``-1 / z^2`` or 1."""
        z = np.asarray(z, dtype=float)
        return -1.0 / z**2 if self.parametrization == "inverse-depth" else np.ones_like(z)

    def _depth_scale(self, psi: np.ndarray) -> np.ndarray:
        """Diagonal of ``D = d phi / d psi``: ones on the features, :meth:`_depth_derivative` on the depths."""
        n = psi.size // 3
        return np.concatenate([np.ones(2 * n), self._depth_derivative(psi[2 * n :])])

    def _to_filter(self, psi: np.ndarray, cov: np.ndarray | None = None):
        """``psi -> phi`` (also batched), and ``cov -> D cov D`` with ``D = d phi / d psi`` at ``psi``."""
        phi = np.array(psi, dtype=float)
        n = phi.shape[-1] // 3
        phi[..., 2 * n :] = self._depth_coordinate(phi[..., 2 * n :])
        if cov is None:
            return phi
        d = self._depth_scale(np.asarray(psi, dtype=float))
        return phi, cov * np.outer(d, d)

    def _from_filter(self, phi: np.ndarray, P: np.ndarray | None = None):
        """The inverse of :meth:`_to_filter`, the covariance mapped at the same point (a lossless round trip)."""
        psi = self._to_filter(phi)  # 1/x is its own inverse
        if P is None:
            return psi
        d = self._depth_scale(psi)
        P = np.asarray(P / np.outer(d, d), dtype=float)
        return psi, 0.5 * (P + P.T)

    def _filter_flow(self, phi, qdot, theta, dt):
        """The exact flow in the filter's coordinates (``phi`` of shape ``(3n,)`` or ``(B, 3n)``)."""
        return self._to_filter(self.propagate(self._from_filter(phi), qdot, theta, dt))

    def _filter_prior(self, state: EstimatorState, qdot, theta, dt):
        """``(phi, P)`` of the state, the flow's mean ``psi1``, and ``Q`` mapped into the filter's coordinates at it."""
        psi = np.asarray(state.psi, dtype=float)
        cov = self._checked_cov(state)
        psi1 = self.propagate(psi, qdot, theta, dt)
        d1 = self._depth_scale(psi1)
        memory = filter_memory(state)
        Q = self.process_noise(psi, qdot, theta, dt, qdot_history=memory.qdot_history, seen=memory.seen)
        phi, P = self._to_filter(psi, cov)
        return psi, phi, P, psi1, Q * np.outer(d1, d1)

    def predict(self, state: EstimatorState, qdot, theta, dt) -> EstimatorState:
        """Filterpy's predict: mean by the exact flow, ``P = F P F' + Q`` (in the filter's coordinates)."""
        psi, phi, P, psi1, Q = self._filter_prior(state, qdot, theta, dt)
        kf = _ExactFlowEKF(psi.size, 1)
        kf.x = phi.reshape(-1, 1)
        kf.P = P
        # chain rule: F_phi = D(psi1) F D(psi)^-1; filterpy uses F as set before predict()
        kf.F = self._depth_scale(psi1)[:, None] * self.state_jacobian(psi, qdot, theta, dt) / self._depth_scale(psi)
        kf.Q = Q
        kf.predict(u=self._to_filter(psi1))
        _, cov_out = self._from_filter(kf.x[:, 0], kf.P)
        return state.replace(psi=psi1, cov=cov_out, memory=remember(state, qdot))

    def _measurement(self, state: EstimatorState, measurement: Measurement):
        """Indices of ``phi`` measured, the measured values and their noise covariance, in the filter's
        coordinates (``None`` if nothing is seen)."""
        psi = np.asarray(state.psi, dtype=float)
        n = psi.size // 3
        s = np.asarray(measurement.s, dtype=float)
        if s.shape != (2 * n,):
            raise ValueError(f"s must have shape ({2 * n},), got shape {s.shape}")
        mask = measurement.visible_mask()
        if not mask.any():
            return None
        feat = np.flatnonzero(np.repeat(mask, 2))
        if not np.isfinite(s[feat]).all():
            raise ValueError("s must be finite for the visible points")
        if measurement.R is not None:
            R_feat = check_covariance("R", measurement.R, 2 * n)[np.ix_(feat, feat)]
        else:
            R_feat = self.measurement_noise(feat.size)
        idx, values, blocks = [feat], [s[feat]], [R_feat]
        if measurement.z is not None:
            zm = np.asarray(measurement.z, dtype=float)
            if zm.shape != (n,):
                raise ValueError(f"z must have shape ({n},), got shape {zm.shape}")
            seen = np.flatnonzero(mask)
            if not (np.isfinite(zm[seen]).all() and (zm[seen] > 0).all()):
                raise ValueError("depth z must be finite and > 0 for the visible points")
            idx.append(2 * n + seen)
            # a measured depth z (std sigma) is 1/z with std sigma/z^2 in inverse depth (sigma << z)
            values.append(self._depth_coordinate(zm[seen]))
            blocks.append(np.diag((self._depth_derivative(zm[seen]) * self.depth_std) ** 2))
        return np.concatenate(idx), np.concatenate(values), block_diag(*blocks)

    def _update_inputs(self, state: EstimatorState, measurement: Measurement):
        """What both filters' updates start from, in the filter's coordinates: ``(idx, values, R, phi, P)``
        of :meth:`_measurement` and the state, or ``None`` when no point is visible."""
        cov = self._checked_cov(state)
        meas = self._measurement(state, measurement)
        if meas is None:
            return None
        return (*meas, *self._to_filter(np.asarray(state.psi, dtype=float), cov))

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

    def _finish(self, state, phi, P, nis, dof, seen: bool = True) -> EstimatorState:
        """Depths kept in ``[min_depth, max_depth]`` (in the filter's coordinates), back to ``(psi, cov)``."""
        phi = np.array(phi, dtype=float)
        n = phi.size // 3
        lo, hi = sorted(self._depth_coordinate([self.min_depth, self.max_depth]))
        phi[2 * n :] = np.clip(phi[2 * n :], lo, hi)
        psi, cov = self._from_filter(phi, P)
        # seen: depth learnt from this update's features (none given), for the depth model error of predict
        memory = dataclasses.replace(filter_memory(state), nis=float(nis), nis_dof=int(dof), seen=bool(seen))
        return state.replace(psi=psi, cov=cov, memory=memory)


@dataclass(frozen=True)
class FilterMemory:
    """What a filter carries between calls in ``EstimatorState.memory``.

    qdot_history: the last measured velocities (newest last), for the delay term of ``Q``;
    seen: the last update learnt depth from features (none given), for the depth model error;
    nis, nis_dof: the last update's normalized innovation squared and its degrees of freedom
    (``None`` and 0 before any update), for consistency checks.
    """

    qdot_history: tuple = ()
    seen: bool = False
    nis: float | None = None
    nis_dof: int = 0


def filter_memory(state: EstimatorState) -> FilterMemory:
    """The state's :class:`FilterMemory`; a mapping with its field names (a state made by hand) is read into
    one, and a state made by another estimator has none yet."""
    if isinstance(state.memory, FilterMemory):
        return state.memory
    known = {f.name: dict(state.memory or {})[f.name] for f in dataclasses.fields(FilterMemory) if f.name in (state.memory or {})}
    return FilterMemory(**{**known, "qdot_history": tuple(known.get("qdot_history", ()))})


def remember(state: EstimatorState, qdot) -> FilterMemory:
    """The memory after a prediction with ``qdot``: the velocity kept, ``seen`` cleared."""
    memory = filter_memory(state)
    history = (memory.qdot_history + (np.array(qdot, dtype=float),))[-DELAY_BASELINE_STEPS:]
    return dataclasses.replace(memory, qdot_history=history, seen=False)  # seen again by the next update
