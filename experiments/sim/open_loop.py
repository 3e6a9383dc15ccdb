"""Open-loop reconstruction: a known motion, the image lost throughout, every error source under control.

The truth is the exact motion of the platform under a velocity sequence
(held over each actual period) and the exact projection of the landmark.
The estimator starts from the last measurement (true features plus feature
noise, true depths: the paper's assumption) and is fed what the robot would
know: encoder velocities (noise, delay, drift), the nominal period, and its
model of the robot (calibration errors). Monte Carlo draws run as one batch
through ``propagate``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

import estimators as _estimators
from estimators.base import DepthCrossingError
from experiments.sim import closed_loop
from experiments.sim.metrics import loss_windows
from experiments.sim.scenario import Calibration, Scenario
from robot.sim.clock import actual_period
from robot.sim.encoders import EncoderModel, Encoders
from robot.landmark import project
from robot.kinematics import move


@dataclass(frozen=True)
class ErrorSources:
    """What corrupts the reconstruction (all off by default)."""

    feature_noise_px: float = 0.0
    encoders: EncoderModel = field(default_factory=EncoderModel)
    sample_period_jitter: float = 0.0
    calibration: Calibration = field(default_factory=Calibration)

    @classmethod
    def of(cls, scenario: Scenario) -> "ErrorSources":
        """The error sources of a scenario (its camera noise, encoders, jitter and calibration)."""
        robot = scenario.robot
        return cls(robot.camera.feature_noise_px, robot.encoders, scenario.run.sample_period_jitter, robot.calibration)


@dataclass(frozen=True)
class Motion:
    """Velocities ``qdot`` ``(K, 3)`` held over periods of nominal length ``T``, from ``pose0``, ``theta0``."""

    pose0: np.ndarray
    theta0: float
    qdot: np.ndarray
    T: float


def synthetic_motion(T: float, duration: float, pose0=(0.0, 0.0, 0.0), theta0: float = 0.0) -> Motion:
    """A smooth drive with turns of the base and the pan, sampled and held at ``T`` (zero-order hold)."""
    t = np.arange(int(round(duration / T))) * T
    q = np.column_stack([0.25 + 0.1 * np.sin(0.5 * t), 0.3 * np.sin(0.4 * t), -0.3 * np.sin(0.4 * t) + 0.15 * np.cos(0.7 * t)])
    return Motion(np.array(pose0, dtype=float), float(theta0), q, T)


def motion_from_log(log, start: int, length: int, T: float) -> Motion:
    """The applied velocities of a closed-loop run from step ``start`` on (e.g. a loss window)."""
    q = log["q_applied"][start : start + length]
    return Motion(log["pose"][start].copy(), float(log["theta"][start]), q, T)


def loss_motion(scenario: Scenario, steps: int, pad: bool = False) -> Motion:
    """The scenario's own applied velocities from the start of its last loss window (a closed-loop run with
    ``exact``; the start of the run if it has none): ``steps`` periods, at most the window's length, or with
    ``pad`` going on past the window and padded with rest to exactly ``steps``."""
    log = closed_loop.run(scenario, "exact")
    windows = loss_windows(log["visible"])
    start, length = windows[-1] if windows else (0, log.steps)
    if not pad:
        return motion_from_log(log, start, min(length, steps), scenario.run.sample_period)
    motion = motion_from_log(log, start, steps, scenario.run.sample_period)
    if motion.qdot.shape[0] < steps:
        motion = dataclasses.replace(motion, qdot=np.vstack([motion.qdot, np.zeros((steps - motion.qdot.shape[0], 3))]))
    return motion


def reconstruct(scenario: Scenario, estimator, motion: Motion, sources: ErrorSources, draws: int = 1,
                seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """``||s - s~||`` (px) and ``||z - z~||`` (m) after each period, shape ``(draws, K)``.

    A draw whose reconstruction puts a point behind the camera gets ``nan``
    from then on; truth that leaves the camera's half-space raises.
    """
    rng = np.random.default_rng(seed)
    K, B = motion.qdot.shape[0], draws
    geometry, f = scenario.robot.geometry, scenario.robot.f
    model, f_model = sources.calibration.apply(geometry, f)
    est = _estimators.create(estimator, geometry=model, f=f_model) if isinstance(estimator, str) else estimator
    px = scenario.robot.pixels_per_unit
    pts = scenario.scene.landmark.points
    n = scenario.scene.landmark.n

    pose = np.tile(motion.pose0, (B, 1))
    theta = np.full(B, motion.theta0)

    def features(pose, theta):
        try:
            return project(pts, pose, theta, geometry, f)  # (B, 2n), (B, n)
        except ValueError:
            raise ValueError("the motion takes a landmark point behind the camera: choose a shorter or other motion") from None

    s, z = features(pose, theta)
    psi = np.concatenate([s + rng.normal(0.0, sources.feature_noise_px / px, s.shape) if sources.feature_noise_px else s, z], axis=1)
    encoders = [Encoders(sources.encoders) for _ in range(B)]
    s_err = np.full((B, K), np.nan)
    z_err = np.full((B, K), np.nan)
    alive = np.ones(B, dtype=bool)
    for k in range(K):
        q_true = motion.qdot[k]
        q_meas = np.array([e.read_velocity(q_true, rng) for e in encoders])
        theta_meas = np.array([e.read_pan(th, rng) for e, th in zip(encoders, theta)])
        T_actual = actual_period(motion.T, sources.sample_period_jitter, rng, B)
        pose, theta = move(pose, theta, np.tile(q_true, (B, 1)), np.broadcast_to(T_actual, (B,)))
        s, z = features(pose, theta)
        if alive.any():
            try:
                psi[alive] = est.propagate(psi[alive], q_meas[alive], theta_meas[alive], motion.T)
            except DepthCrossingError as exc:
                bad = np.flatnonzero(alive)[np.unique(exc.samples)]
                alive[bad] = False
                if alive.any():
                    psi[alive] = est.propagate(psi[alive], q_meas[alive], theta_meas[alive], motion.T)
        s_err[alive, k] = np.linalg.norm(psi[alive, : 2 * n] - s[alive], axis=1) * px
        z_err[alive, k] = np.linalg.norm(psi[alive, 2 * n :] - z[alive], axis=1)
    return s_err, z_err
