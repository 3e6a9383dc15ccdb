"""The paper's switching controller: eqs. (7)-(14) around any estimator.

The controller owns an estimator (by registered name or instance) and uses it
only through the :mod:`estimators` interface: ``reset``/``update`` while
features are seen, ``predict`` with the encoder velocities after each period.
Its state (:class:`ControllerState`) is a small frozen object passed in and
returned, so a run can be replayed or branched.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

import estimators as _estimators
from control.avoidance import (
    avoidance_velocity,
    base_avoidance_velocity,
    force_direction,
    pan_tracking_velocity,
    repulsive_force,
)
from control.risk import Envelopes, HeldRisk, hold_and_release, mu_coll as mu_coll_raw, mu_occ as mu_occ_raw
from control.visual_servoing import blend_visual_servoing, desired_interaction_pinv, visual_servoing_velocity
from estimators.base import EstimatorState, Measurement
from robot.checks import reject_boolean_fields, require_positive_fields
from robot.geometry import RobotGeometry


@dataclass(frozen=True)
class ControlParams:
    """Gains, envelopes and limits (the paper gives none of the gains; these are our defaults)."""

    lambda_vs: float = 0.5
    lambda_gc: float = 2.0
    k1: float = 0.1
    k2: float = 1.0
    kv: float = 0.5
    kw: float = 0.15
    collision: Envelopes = field(default_factory=lambda: Envelopes(0.30, 0.45, 0.60, "d"))
    occlusion: Envelopes = field(default_factory=lambda: Envelopes(20.0, 60.0, 100.0, "D"))
    tau_release: float = 0.5
    release_cos: float = 0.3
    v_max: float = 0.5
    w_max: float = 1.0
    varpi_max: float = 1.5
    pan_guard: float = 1e-3
    # Gain of the correction of the predicted features by the measured ones: 1 (the default) uses the
    # measurement alone, as the paper does; below 1 averages the feature noise (``_filter_features``).
    feature_gain: float = 1.0
    # The paper's ablations (Sec. IV-A: a task "with or without taking into account the occlusion and/or
    # collision phenomena"): off, mu_coll stays 0 (pure visual servoing); off, mu_occ stays 0 and a lost
    # image leaves the controller with the last measured features (no reconstruction).
    avoid_collisions: bool = True
    handle_occlusions: bool = True

    def __post_init__(self) -> None:
        reject_boolean_fields(self)
        require_positive_fields(self, ("lambda_vs", "lambda_gc", "k1", "k2", "kv", "kw", "tau_release", "v_max", "w_max",
                                       "varpi_max", "pan_guard"))
        if not 0.0 < self.feature_gain <= 1.0:
            raise ValueError(f"feature_gain must be in (0, 1], got feature_gain = {self.feature_gain!r}")
        if not -1.0 <= self.release_cos < 1.0:
            raise ValueError(f"release_cos must be in [-1, 1), got release_cos = {self.release_cos!r}")
        limits = np.array([self.v_max, self.w_max, self.varpi_max])
        limits.flags.writeable = False
        object.__setattr__(self, "_limits", limits)  # read every period: built once (not a field)

    @property
    def limits(self) -> np.ndarray:
        """``(v_max, w_max, varpi_max)``, read-only."""
        return self._limits


@dataclass(frozen=True)
class ControllerState:
    estimate: EstimatorState | None = None
    mu_coll: HeldRisk = HeldRisk()
    mu_occ: HeldRisk = HeldRisk()
    sense: int = 0  # rotation sense round the obstacle, chosen when the avoidance engages
    s_filtered: np.ndarray | None = None  # the measured features the laws (8), (11) use (see ``_filter_features``)


@dataclass(frozen=True)
class SensorInput:
    """What the controller reads in one period."""

    s: np.ndarray  # measured features (2n,), meaningful where visible
    visible: np.ndarray  # (n,) bool
    depth: np.ndarray | None  # depths given to the estimator while visible (the paper: known)
    d_coll: float
    alpha: float
    d_occ: float
    theta: float  # measured pan angle


@dataclass(frozen=True)
class ControlOutput:
    command: np.ndarray  # saturated (v, omega, varpi)
    unsaturated: np.ndarray
    saturated: np.ndarray  # (3,) bool
    mu_coll: float
    mu_occ: float
    q_vs: np.ndarray
    q_coll: np.ndarray
    pan_guarded: bool


def scale_to_limits(q, limits) -> np.ndarray:
    """Scale the whole velocity vector into ``|q_i| <= limits_i``.

    Scaling, not clipping each component, keeps the direction of the camera's
    motion: the pan's compensation of the base (eq. 11) and the visual
    servoing's coordination of base and pan (eq. 8) survive the saturation.
    """
    q = np.asarray(q, dtype=float)
    ratio = float(np.max(np.abs(q) / limits))
    return q / ratio if ratio > 1.0 else q


class SwitchingController:
    """Eq. (14) with eqs. (9) and (13), fed by an estimator through its interface."""

    def __init__(self, estimator, s_star, z_star, geometry: RobotGeometry, f: float = 1.0,
                 params: ControlParams | None = None):
        self.estimator = _estimators.create(estimator, geometry=geometry, f=f) if isinstance(estimator, str) else estimator
        self.geometry, self.f = geometry, float(f)
        self.params = params or ControlParams()
        self.s_star = np.asarray(s_star, dtype=float)
        self.z_star = np.asarray(z_star, dtype=float)
        if self.s_star.shape != (2 * self.z_star.size,):
            raise ValueError(f"s_star must have shape ({2 * self.z_star.size},), got shape {self.s_star.shape}")
        self.L_star_pinv = desired_interaction_pinv(self.s_star, self.z_star, self.f)
        self.Y_gc_star = float(self.s_star[1::2].mean())

    def initial_state(self) -> ControllerState:
        return ControllerState()

    def command(self, state: ControllerState, sensors: SensorInput, dt: float) -> tuple[ControlOutput, ControllerState]:
        """Velocity to apply over the next period, and the updated state (eq. 14 of eqs. 9 and 13)."""
        estimate = self._estimate(state.estimate, sensors)
        n = self.z_star.size
        s_tilde, z_tilde = estimate.psi[: 2 * n], estimate.psi[2 * n :]
        available = bool(np.all(sensors.visible))
        s_filtered = self._filter_features(state.s_filtered, sensors, s_tilde)
        seen = SensorInput(s_filtered, sensors.visible, sensors.depth, sensors.d_coll, sensors.alpha, sensors.d_occ,
                           sensors.theta)  # sensors with the filtered features (dataclasses.replace is slower)
        held_occ = self._occlusion_risk(state.mu_occ, sensors, available, dt)
        m_occ = held_occ.value
        q_vs = self._visual_servoing(s_tilde, seen, available, m_occ)
        near = self.params.avoid_collisions and math.isfinite(sensors.d_coll) and sensors.d_coll < self.params.collision.plus
        q_coll, guarded, sense = ((np.zeros(3), False, state.sense) if not near else
                                  self._avoidance(s_tilde, z_tilde, seen, available, m_occ, state.sense))
        held_coll = self._collision_risk(state.mu_coll, sensors, near, dt)
        if not held_coll.engaged and held_coll.value == 0.0:
            sense = 0  # the avoidance is over: the next one chooses its sense afresh
        out = self._blend(q_vs, q_coll, held_coll.value, m_occ, guarded)
        return out, ControllerState(estimate=estimate, mu_coll=held_coll, mu_occ=held_occ, sense=sense, s_filtered=s_filtered)

    def _filter_features(self, prior: np.ndarray | None, sensors: SensorInput, s_tilde: np.ndarray) -> np.ndarray:
        """Measured features for eqs. (8) and (11): eq. (5)'s prediction corrected by the measurement.

        ``prior`` is last period's value moved by the estimator's own prediction over the period
        (:meth:`predict`), so the camera's motion passes through without lag and only the feature
        extraction's noise (about 1 pixel on the robot, Sec. IV) is averaged, with the gain
        ``feature_gain``. Eq. (8) multiplies that noise by ``J_r^-1``, whose ``1 / D_x`` turns a
        pixel into tenths of rad/s of ``omega``. A hidden point takes its estimate ``s~``, so the
        filter restarts from the estimate when the image returns (Remark 1).
        """
        g = self.params.feature_gain
        seen = np.repeat(np.asarray(sensors.visible, dtype=bool), 2)
        s = np.asarray(sensors.s, dtype=float)
        if prior is None:
            return np.where(seen, s, s_tilde)
        return np.where(seen, prior + g * (s - prior), s_tilde)

    def _estimate(self, estimate: EstimatorState | None, sensors: SensorInput) -> EstimatorState:
        """The estimate of ``psi = (s, z)`` after this period's measurement: reset, update or kept (Sec. II-D).

        The controller owns the estimator's lifecycle: it resets it on the
        first period (every point seen, the paper's first hypothesis),
        updates it while any point is seen, and keeps the prediction alone
        when none is.
        """
        meas = Measurement(s=sensors.s, visible=sensors.visible, z=sensors.depth)
        if estimate is None:
            if not np.all(sensors.visible):
                raise ValueError("every landmark point must be visible at the start of the task (the paper's first hypothesis)")
            return self.estimator.reset(meas)
        if np.any(sensors.visible):
            return self.estimator.update(estimate, meas)
        return estimate

    def _occlusion_risk(self, prev: HeldRisk, sensors: SensorInput, available: bool, dt: float) -> HeldRisk:
        """``mu_occ`` (Sec. III-A), the weight of eq. (9), with the hold/release of Remark 2.

        A total or partial loss of the features forces it to 1 (Sec. III-B).
        """
        p = self.params
        if not p.handle_occlusions:
            return HeldRisk()
        raw = mu_occ_raw(sensors.d_occ, p.occlusion) if available else 1.0
        return hold_and_release(prev, raw, available and sensors.d_occ > p.occlusion.plus, dt, p.tau_release)

    def _visual_servoing(self, s_tilde: np.ndarray, sensors: SensorInput, available: bool, m_occ: float) -> np.ndarray:
        """``qdot_VS = (1 - mu_occ) qdot_(s) + mu_occ qdot_(s~)``, eq. (9), of eq. (8) on measured and estimated ``s``.

        Without every feature measured, ``qdot_(s)`` cannot be computed and
        ``qdot_(s~)`` stands in for it (``mu_occ`` is 1 then anyway).
        """
        p, theta = self.params, sensors.theta
        q_est = visual_servoing_velocity(s_tilde, self.s_star, self.L_star_pinv, theta, self.geometry, p.lambda_vs)
        q_meas = (visual_servoing_velocity(sensors.s, self.s_star, self.L_star_pinv, theta, self.geometry, p.lambda_vs)
                  if available else q_est)
        return blend_visual_servoing(q_meas, q_est, m_occ)

    def _avoidance(self, s_tilde: np.ndarray, z_tilde: np.ndarray, sensors: SensorInput, available: bool, m_occ: float,
                   sense: int) -> tuple[np.ndarray, bool, int]:
        """``qdot_coll``, eqs. (10)-(13): force, direction, base (10), pan laws (11)/(12) blended by ``mu_occ`` (13).

        ``sense`` is the rotation sense round the obstacle, 0 until this
        avoidance has chosen one. Returns ``(q_coll, guarded, sense)``,
        ``guarded`` when a pan law hit its guard against a vanishing
        ``L_(Y_gc) J_varpi``.
        """
        p, theta = self.params, sensors.theta
        if sense == 0:
            sense = self._choose_sense(sensors.alpha, theta)
        F = repulsive_force(sensors.d_coll, p.collision.plus, p.k1, p.k2)
        beta = force_direction(sensors.alpha, sensors.d_coll, p.collision.zero, sense)
        # Saturate the base first, so that the pan law compensates what the base will really do.
        q_mb = scale_to_limits(base_avoidance_velocity(F, beta, p.kv, p.kw, self.geometry.Dx), p.limits[:2])
        z_gc = float(np.mean(z_tilde))
        pan_est, g1 = pan_tracking_velocity(float(s_tilde[1::2].mean()), self.Y_gc_star, z_gc, q_mb, theta,
                                            self.geometry, self.f, p.lambda_gc, p.pan_guard)
        pan_meas, g2 = (pan_tracking_velocity(float(sensors.s[1::2].mean()), self.Y_gc_star, z_gc, q_mb, theta,
                                              self.geometry, self.f, p.lambda_gc, p.pan_guard)
                        if available else (pan_est, g1))
        return avoidance_velocity(q_mb[0], q_mb[1], pan_meas, pan_est, m_occ), g1 or g2, sense

    def _collision_risk(self, prev: HeldRisk, sensors: SensorInput, near: bool, dt: float) -> HeldRisk:
        """``mu_coll`` (Sec. III-A) with the hold/release of Remark 2; 0 without collision avoidance."""
        p, env = self.params, self.params.collision
        if not p.avoid_collisions:
            return HeldRisk()
        raw = mu_coll_raw(sensors.d_coll, env) if math.isfinite(sensors.d_coll) else 0.0
        # Release once outside xi_0 with the landmark (where the camera looks) on the far side of the
        # obstacle's normal: the obstacle no longer stands between the robot and its goal.
        clear = near and math.cos(sensors.theta - (sensors.alpha + math.pi / 2)) >= p.release_cos
        release = (not near) or (sensors.d_coll >= env.zero and clear)
        return hold_and_release(prev, raw, release, dt, p.tau_release)

    def _blend(self, q_vs: np.ndarray, q_coll: np.ndarray, m_coll: float, m_occ: float, guarded: bool) -> ControlOutput:
        """``qdot = (1 - mu_coll) qdot_VS + mu_coll qdot_coll``, eq. (14), scaled into the velocity limits."""
        p = self.params
        q = (1.0 - m_coll) * q_vs + m_coll * q_coll
        command = scale_to_limits(q, p.limits)
        return ControlOutput(command, q, np.abs(q) > p.limits, m_coll, m_occ, q_vs, q_coll, guarded)

    def predict(self, state: ControllerState, qdot_measured, theta_measured: float, dt: float) -> ControllerState:
        """Advance the estimate over the period with the encoders' velocities (eq. 5), and the filtered
        features by the same predicted change. Without occlusion handling nothing moves: a lost point keeps
        its last measured features."""
        if not self.params.handle_occlusions:
            return state
        estimate = self.estimator.predict(state.estimate, qdot_measured, theta_measured, dt)
        n2 = self.s_star.size
        s_filtered = (None if state.s_filtered is None else
                      state.s_filtered + (estimate.psi[:n2] - state.estimate.psi[:n2]))
        return ControllerState(estimate=estimate, mu_coll=state.mu_coll, mu_occ=state.mu_occ, sense=state.sense,
                               s_filtered=s_filtered)

    @staticmethod
    def _choose_sense(alpha: float, theta: float) -> int:
        """Go round the obstacle on the landmark's side: the tangent nearer the camera's direction ``theta``."""
        return 1 if math.cos(alpha - theta) >= 0 else -1
