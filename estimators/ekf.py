r"""Kalman filters on the exact flow: ``ekf`` (filterpy's ExtendedKalmanFilter) and ``ukf`` (its UKF).

The state is the paper's ``psi = [X1, Y1, ..., Xn, Yn, z1, ..., zn]``
(features in units of ``f``, depths in metres) with its covariance ``P``,
carried in :class:`~estimators.base.EstimatorState` (``psi``, ``cov``).
Nothing is kept between calls: each ``predict``/``update`` builds a filterpy
filter from ``(psi, cov)``, runs the library's own ``predict``/``update`` and
returns a new state. ``propagate`` is the exact closed form of
:mod:`estimators.exact` (the filter's predicted mean), so the shared contract
holds unchanged and, noise-free, the prediction during a loss *is* the exact flow.

Model
-----
Prediction over one period, with ``qdot`` held and ``theta_k`` known (eq. (5))::

    psi_{k+1} = Phi(psi_k, qdot_k, theta_k, T)          (the exact flow, eq. (6) corrected)
    P_{k+1}   = F P_k F' + Q                             (filterpy: predict)

``F = d Phi / d psi`` is analytic: per point, with ``(ca, sa, bz, by)`` of
:func:`estimators.exact.flow_coefficients`,

    z1 = z (ca + sa Y / f) + bz,   f y1 = z (ca Y - sa f) + f by,   Y1 = f y1 / z1,   X1 = X z / z1

is a 3x3 block in ``(X, Y, z)`` (:meth:`EKFEstimator.state_jacobian`), mapped
into the filter's coordinates by the chain rule (below).

Parametrization: the filter carries the depths as inverse depths,
``phi = [X1, Y1, ..., 1/z1, ..., 1/zn]`` (``parametrization = "inverse-depth"``,
the default; ``"depth"`` keeps ``z``). The linearized prediction of ``P`` is
the same in either coordinate (chain rule; a test checks it); what differs is
the update, which adds its correction ``K y`` linearly in the filter's
coordinates and then linearizes again at the corrected mean. The features'
motion over a period is nearly affine in ``1/z``
(``X1 = X / (ca + sa Y / f + bz / z)``: the translation enters through
``bz / z``) and far from affine in ``z``, so a linear correction in ``1/z``
lands near the depth the features imply, while one in ``z`` overshoots: from
a 50 % wrong guess, the first updates in ``z`` swing the depth from +65 % to
-40 % within a second (exp-like, seed 19), the covariance collapsing on the
wrong depth (NEES 190 over the loss); in ``1/z`` they do not (NEES 10.2).
The state exposed through the interface stays ``(psi, cov)`` in ``z``: each
call maps ``phi = T(psi)`` and ``P_phi = D P D'`` with
``D = dT/dpsi = diag(1, ..., -1/z^2)`` at the same point, and back (exact
for ``P``, to an ulp for the mean); ``F``, ``Q`` and measured depths are
mapped by the chain rule.

Process noise: the robot knows ``qdot`` through its encoders and the period
only nominally, so

    Q = G (Sigma_q + Sigma_m + Sigma_d) G' + sigma_T^2 g_T g_T'

with ``G = d Phi / d qdot`` and ``g_T = d Phi / d T`` by central differences
of the exact flow (steps ``1e-6`` rad/s or m/s and ``1e-7`` s; truncation
``O(h^2)``, round-off ``~1e-10`` relative: far below the noise they scale),
``Sigma_q = diag(velocity_noise_std^2)`` the encoders' white noise, and the
*model-error terms*: ``sigma_T = period_jitter_std`` (the actual period
jitters around the nominal one); ``Sigma_d`` for encoders that report
``(1 - a) q_k + a q_{k-1}`` (``a = delay_fraction``): the error
``a (q_{k-1} - q_k)``, squared, with ``q_k - q_{k-1}`` the slope of the last
``DELAY_BASELINE_STEPS`` measured velocities (kept in
``EstimatorState.memory["qdot_history"]``), less the noise that slope
carries in expectation (:meth:`EKFEstimator.delay_variance`; with the
one-period difference instead, the clipped noise inflates ``Q``: NIS 7.88
instead of 8.00 on 8 dof, seeds 0-16); and ``Sigma_m =
diag(model_velocity_std^2)``, white velocity noise standing for what is not
modelled otherwise (0 by default: a velocity bias ``drift`` such as
exp-like's 2e-4 was measured not to matter, the NEES over a loss being the
same with and without it). Defaults are exp-like's sensors
(``experiments/scenarios/exp-like.toml``).

Depth model error (optional, ``depth_process_rel = r``, 0 by default): in the
prediction that follows an update that saw a point (``memory["seen"]``, set
by ``update``, cleared by ``predict``), a relative random walk of the depths

    Q_z = r^2 (rho z z' + (1 - rho) diag(z^2)),   rho = depth_guess_correlation

for a filter that still gains spurious information on the weakly observable
depth. It was needed in ``z`` (``parametrization = "depth"``: NEES over the
loss 31.4 without, ``visloss study depth``; 14.1 with ``r = 3e-4``, measured
with an earlier delay term; both above the 95 % interval [10.68, 13.40] for
seeds 0-49); in inverse depth it is not (the NEES is in
its interval without it, and ``r = 3e-4`` makes the filter conservative,
NEES 8.6). Never added during a loss (nothing learns the depth then), nor
when the depths are given.

Measurement: the visible points' features, ``H`` the selection of their
``(X, Y)`` rows (linear), ``R = (feature_noise_px / pixels_per_unit)^2 I``
(units of ``f``; ``Measurement.R`` overrides it); when ``Measurement.z``
gives depths (``depth = "oracle"``/``"fixed"``/``"ekf"`` in a scenario) the
visible points' depths are measured too, with ``depth_std``. A partly
occluded landmark updates only its visible points; with nothing visible
(total loss) there is no update, only prediction.

Start (:meth:`EKFEstimator.reset`): the measured features with the feature
variance; depths given: them with ``depth_std``; none given (the camera does
not measure depth): ``depth_guess`` metres with ``depth_guess_std``
(default half the guess), from which the filter learns the depth while the
robot moves with the landmark in view.

After an update a depth is kept in ``[min_depth, max_depth]`` (a wrong guess
and a large gain could otherwise put a point behind the camera, or, in inverse
depth, beyond infinity: an update that drives ``1/z`` to 0 or below leaves the
point at ``max_depth``, with the large ``z`` variance ``z^4 var(1/z)``). The
EKF's update is filterpy's Joseph form, so ``P`` stays positive definite where
the textbook ``(I - K H) P`` would not; filterpy's UKF update is
``P - K S K'``, which can lose it against near-perfect measurements (given
depths with ``depth_std`` of 1e-7 m or less). Every call refuses a ``cov`` or
``R`` that is not symmetric positive definite
(:func:`estimators.base.check_covariance`), so such a loss stops there with a
clear error instead of propagating. ``update`` leaves the normalized
innovation squared in ``memory["nis"]`` (with its degrees of freedom
``memory["nis_dof"]``) for consistency checks.

Consistency (exp-like, closed loop, depth learnt from 1.5 x the true start
depth, hand occlusion, :func:`experiments.sim.depth.consistency`): average NEES
over the loss 11.05 for 12 dof on seeds 0-49 (95 % interval [10.68, 13.40]),
11.72 on seeds 100-149; average NIS 8.027 and 7.984 for 8 dof (intervals
[7.9505, 8.0496]).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import math

import numpy as np
from scipy.linalg import block_diag
from filterpy.kalman import ExtendedKalmanFilter, MerweScaledSigmaPoints, UnscentedKalmanFilter

from estimators._checks import check_covariance, check_inputs, scalar
from estimators.base import EstimatorState, Measurement
from estimators.exact import ExactEstimator, exact_flow, flow_coefficients, sinc_scalar

#: exp-like's encoder noise (v m/s, omega rad/s, varpi rad/s), its period jitter (s) and 1 px of feature noise.
DEFAULT_VELOCITY_NOISE_STD = (0.002, 0.003, 0.003)
DEFAULT_PERIOD_JITTER_STD = 0.003
DEFAULT_FEATURE_NOISE_PX = 1.0
#: exp-like's encoders report (1 - a) q_k + a q_{k-1}: a fractional delay of a = 0.4 period.
DEFAULT_DELAY_FRACTION = 0.4
#: Relative random walk of the depths per period after an update (optional model-error term, module docstring).
DEFAULT_DEPTH_PROCESS_REL = 0.0
#: Periods over which the delay error's velocity difference is estimated (:meth:`EKFEstimator.delay_variance`).
DELAY_BASELINE_STEPS = 4
#: How the filter carries depth internally (module docstring, "Parametrization").
PARAMETRIZATIONS = ("inverse-depth", "depth")
#: Central-difference steps for G (velocity units) and g_T (seconds).
_H_QDOT = 1e-6
_H_DT = 1e-7


def _triple(name: str, value) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.shape != (3,) or not np.isfinite(arr).all() or (arr < 0).any():
        raise ValueError(f"{name} must be 3 finite values >= 0 (v, omega, varpi), got {name} = {value!r}")
    return arr


def _positive(name: str, value, allow_zero: bool = False) -> float:
    out = scalar(name, value)
    if not (out >= 0 if allow_zero else out > 0):
        raise ValueError(f"{name} must be {'>= 0' if allow_zero else '> 0'}, got {name} = {value!r}")
    return out


class _ExactFlowEKF(ExtendedKalmanFilter):
    """filterpy's EKF whose predicted mean ``u`` is given: the exact flow's, computed once beside ``F`` and ``Q``."""

    def predict_x(self, u=0):
        self.x = np.asarray(u, dtype=float).reshape(-1, 1)


class _ExactFlowUKF(UnscentedKalmanFilter):
    """filterpy's UKF with its sigma points sent through the exact flow in one batched call."""

    def compute_process_sigmas(self, dt, fx=None, **fx_args):
        sigmas = self.points_fn.sigma_points(self.x, self.P)
        self.sigmas_f = self.fx(sigmas, dt, **fx_args)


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
    depth_guess_correlation: correlation of the points' depth errors under the guess (one guess for
        the whole landmark: its error is common to the points; 0.9 by default).
    delay_fraction: the encoders' fractional delay ``a`` (model-error term, module docstring).
    min_depth, max_depth: bounds on a depth after an update, m.
    depth_process_rel: relative random walk of the depths per period after an update that saw a point
        (optional model-error term of the learnt depth, module docstring); 0 (default) turns it off.
    parametrization: ``"inverse-depth"`` (default) or ``"depth"``: how the filter carries depth
        internally (module docstring); the interface's ``psi`` and ``cov`` are in ``z`` either way.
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
        self.velocity_noise_std = _triple("velocity_noise_std", velocity_noise_std)
        self.model_velocity_std = _triple("model_velocity_std", model_velocity_std)
        self.period_jitter_std = _positive("period_jitter_std", period_jitter_std, allow_zero=True)
        self.delay_fraction = _positive("delay_fraction", delay_fraction, allow_zero=True)
        if not self.delay_fraction < 1.0:
            raise ValueError(f"delay_fraction must be in [0, 1), got delay_fraction = {delay_fraction!r}")
        self.feature_noise_px = _positive("feature_noise_px", feature_noise_px)
        if pixels_per_unit is None:
            from robot.camera import PinholeCamera

            pixels_per_unit = PinholeCamera(f=self.f).pixels_per_unit
        self.pixels_per_unit = _positive("pixels_per_unit", pixels_per_unit)
        self.depth_std = _positive("depth_std", depth_std)
        self.depth_guess = None if depth_guess is None else _positive("depth_guess", depth_guess)
        if depth_guess_std is not None:
            self.depth_guess_std = _positive("depth_guess_std", depth_guess_std)
        else:
            self.depth_guess_std = None if self.depth_guess is None else 0.5 * self.depth_guess
        self.min_depth = _positive("min_depth", min_depth)
        self.max_depth = _positive("max_depth", max_depth)
        if not self.max_depth > self.min_depth:
            raise ValueError(f"max_depth must be > min_depth = {self.min_depth}, got max_depth = {max_depth!r}")
        if parametrization not in PARAMETRIZATIONS:
            raise ValueError(f"parametrization must be one of {PARAMETRIZATIONS}, got parametrization = {parametrization!r}")
        self.parametrization = parametrization
        self.depth_process_rel = _positive("depth_process_rel", depth_process_rel, allow_zero=True)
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
        return psi, _symmetric(P / np.outer(d, d))

    def _filter_flow(self, phi, qdot, theta, dt):
        """The exact flow in the filter's coordinates (``phi`` of shape ``(3n,)`` or ``(B, 3n)``)."""
        return self._to_filter(self.propagate(self._from_filter(phi), qdot, theta, dt))

    def _filter_prior(self, state: EstimatorState, qdot, theta, dt):
        """``(phi, P)`` of the state, the flow's mean ``psi1``, and ``Q`` mapped into the filter's coordinates at it."""
        psi = np.asarray(state.psi, dtype=float)
        cov = self._checked_cov(state)
        psi1 = self.propagate(psi, qdot, theta, dt)
        d1 = self._depth_scale(psi1)
        memory = _memory(state)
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
        return state.replace(psi=psi1, cov=cov_out, memory=_remember(state, qdot))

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
        memory = dataclasses.replace(_memory(state), nis=float(nis), nis_dof=int(dof), seen=bool(seen))
        return state.replace(psi=psi, cov=cov, memory=memory)


class UKFEstimator(EKFEstimator):
    """Unscented Kalman filter on the exact flow (filterpy's ``UnscentedKalmanFilter``, Merwe sigma points).

    The same model, options and interface as :class:`EKFEstimator`; the prior
    comes from the sigma points sent through the exact flow (``Q`` still the
    linearized ``G Sigma G'`` of the velocity noise). ``alpha``, ``beta``,
    ``kappa``: the sigma points' spread (``alpha`` small keeps them in front
    of the camera under a large depth variance).
    """

    name = "ukf"
    # The predicted mean is the sigma points' weighted mean, not the closed form: off by the
    # unscented transform's error (~6e-6 relative over a 50 ms period at paper-sim's speeds).
    exact = False

    def __init__(self, geometry=None, *, alpha: float = 0.1, beta: float = 2.0, kappa: float = 0.0, **options):
        super().__init__(geometry, **options)
        self.alpha = _positive("alpha", alpha)
        self.beta = _positive("beta", beta, allow_zero=True)
        self.kappa = scalar("kappa", kappa)

    def _ukf(self, dim_x: int, dim_z: int, hx=None) -> _ExactFlowUKF:
        points = MerweScaledSigmaPoints(dim_x, alpha=self.alpha, beta=self.beta, kappa=self.kappa)
        return _ExactFlowUKF(dim_x, dim_z, 1.0, hx, self._batched_flow, points)

    def _batched_flow(self, sigmas, dt, qdot=None, theta=None):
        return self._filter_flow(sigmas, qdot, theta, dt)

    def predict(self, state: EstimatorState, qdot, theta, dt) -> EstimatorState:
        """Filterpy's UKF predict: sigma points through the exact flow, plus ``Q`` (in the filter's coordinates)."""
        psi, phi, P, _, Q = self._filter_prior(state, qdot, theta, dt)
        ukf = self._ukf(psi.size, 1)
        ukf.x, ukf.P, ukf.Q = phi, P, Q
        ukf.predict(dt=float(dt), qdot=np.asarray(qdot, dtype=float), theta=float(theta))
        psi_out, cov_out = self._from_filter(ukf.x, ukf.P)
        return state.replace(psi=psi_out, cov=cov_out, memory=_remember(state, qdot))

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
        return self._finish(state, ukf.x, ukf.P, nis, idx.size, seen=measurement.z is None)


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


def _memory(state: EstimatorState) -> FilterMemory:
    # a state made by another estimator (or by hand) has no filter memory yet
    return state.memory if isinstance(state.memory, FilterMemory) else FilterMemory()


def _remember(state: EstimatorState, qdot) -> FilterMemory:
    memory = _memory(state)
    history = (memory.qdot_history + (np.array(qdot, dtype=float),))[-DELAY_BASELINE_STEPS:]
    return dataclasses.replace(memory, qdot_history=history, seen=False)  # seen again by the next update


def _symmetric(P) -> np.ndarray:
    P = np.asarray(P, dtype=float)
    return 0.5 * (P + P.T)
