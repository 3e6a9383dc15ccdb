"""Is a filter's covariance honest? NEES over a loss and NIS while seen, and the depth's convergence.

- :func:`convergence_time`: how fast a learnt depth converges from a wrong guess.
- :func:`consistency`: the NEES of ``psi`` over the loss window against the
  simulator's truth, and the NIS of the visible-phase innovations, averaged
  over seeded closed-loop runs and compared with the two-sided 95 %
  chi-square interval (:func:`chi2_interval`).
- :func:`open_loop_consistency`: the same on a known motion, without the
  controller (a light Monte Carlo, cheap enough for the tests).

:mod:`experiments.studies.depth` runs them in ``visloss study depth``.
"""

from __future__ import annotations

import copy
import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

import estimators as _estimators
from estimators.base import Estimator, EstimatorState, Measurement
from experiments.sim import closed_loop, scenario as scenarios
from experiments.sim.metrics import loss_windows
from experiments.sim.parts import DepthMode
from experiments.sim.runlog import RunLog
from experiments.sim.estimator_setup import create_estimator
from experiments.sim.open_loop import synthetic_motion
from robot.kinematics import move
from robot.landmark import camera_coordinates, join_psi, project, split_psi
from robot.sim.clock import actual_period
from robot.sim.encoders import Encoders

#: The wrong start guess of the study: the true mean depth at the start times this.
GUESS_FACTOR = 1.5
#: (label, filter, depth option, filter options) whose NEES/NIS the study measures: the filter learning depth,
#: given it, the UKF, and the same EKF carrying z instead of 1/z, all else equal.
CONSISTENCY_CASES = (
    ("ekf, depth=ekf", "ekf", "ekf", {}),
    ("ekf, depth=oracle", "ekf", "oracle", {}),
    ("ukf, depth=ekf", "ukf", "ekf", {}),
    ("ekf in z, depth=ekf", "ekf", "ekf", {"parametrization": "depth"}),
)
#: Tolerance of "converged": every point's depth within 5 % of the truth.
CONVERGED = 0.05


def exp_like_source(**top) -> dict:
    """exp-like's TOML as a dict, with top-level fields replaced."""
    data = copy.deepcopy(scenarios.load("exp-like").source)
    data.update(top)
    return data


def start_depth(sc: scenarios.Scenario) -> float:
    """Mean true depth of the landmark's points at the start pose (m)."""
    scene = sc.scene
    z = camera_coordinates(scene.landmark.points, scene.start_pose, scene.start_pan, sc.robot.geometry)[:, 2]
    return float(z.mean())


class RecordingFilter(Estimator):
    """An estimator that wraps a filter and keeps, per step, the estimate the controller used.

    ``states[k]`` is the :class:`EstimatorState` at step ``k`` (what ``predict``
    received), ``nis`` the ``(nis, dof)`` of each update. It declares what the
    wrapped filter declares; the filter itself stays pure.
    """

    def __init__(self, inner: Estimator):
        super().__init__(inner.geometry, f=inner.f)
        self.inner = inner
        for key, value in inner.properties().items():  # instance values shadow the class data
            setattr(self, key, value)
        self.states: list[EstimatorState] = []
        self.nis: list[tuple[float, int]] = []

    def reset(self, measurement, z=None):
        return self.inner.reset(measurement, z)

    def update(self, state, measurement):
        out = self.inner.update(state, measurement)
        nis = getattr(out.memory, "nis", None)
        if nis is not None and out is not state:
            self.nis.append((float(nis), int(out.memory.nis_dof)))
        return out

    def predict(self, state, qdot, theta, dt):
        self.states.append(state)
        return self.inner.predict(state, qdot, theta, dt)

    def _propagate(self, psi, qdot, theta, dt):
        return self.inner.propagate(psi, qdot, theta, dt)


@dataclass
class FilterRun:
    """One closed-loop run of a filter with what the consistency checks need."""

    log: RunLog
    cov: np.ndarray  # (steps, 3n, 3n): the covariance of the estimate used at each step
    nees: np.ndarray  # (loss steps,) of the first loss window
    nis: np.ndarray  # (updates, 2): nis, dof
    window: tuple[int, int] | None
    extra: dict = field(default_factory=dict)


def filter_run(data: dict, seed: int, estimator: str = "ekf", **options) -> FilterRun:
    """Closed-loop run of ``data`` (a scenario dict) with a filter wrapped in :class:`RecordingFilter`."""
    sc = scenarios.from_dict(data)
    rec = RecordingFilter(create_estimator(sc, estimator, **options))
    log = closed_loop.run(sc, rec, seed=seed)
    log.estimator = estimator
    steps = log.steps
    cov = np.array([st.cov for st in rec.states[:steps]])
    windows = loss_windows(log["visible"])
    nees = np.zeros(0)
    window = windows[0] if windows else None
    if window is not None:
        a, L = window
        ks = [k for k in range(a, a + L) if k < len(rec.states)]
        nees = np.array([_nees(np.concatenate([log["s"][k], log["z"][k]]) - rec.states[k].psi, rec.states[k].cov)
                         for k in ks])
    return FilterRun(log, cov, nees, np.array(rec.nis).reshape(-1, 2), window)


def _nees(e: np.ndarray, P: np.ndarray) -> float:
    return float(e @ np.linalg.solve(P, e))


def chi2_interval(dof: float, runs: int, level: float = 0.95) -> tuple[float, float]:
    """Two-sided interval of the average of ``runs`` independent chi-square(dof) values."""
    from scipy.stats import chi2

    a = (1.0 - level) / 2
    return float(chi2.ppf(a, dof * runs) / runs), float(chi2.ppf(1 - a, dof * runs) / runs)


def consistency(data: dict, seeds, estimator: str = "ekf", **options) -> dict:
    """Average NEES over the loss window and NIS over the visible phase across seeded runs.

    NEES: per step, the average over runs (independent) is compared with the
    interval of chi2(runs * 3n) / runs; ``nees_mean`` pools steps and runs,
    ``nees_fraction_inside`` is the share of steps whose run-average is inside.
    NIS: each run's time-average (updates are nearly independent: the
    innovations of a consistent filter are white) is averaged over runs, with
    the interval of chi2(runs * updates * dof) / (runs * updates).
    """
    seeds = list(seeds)
    runs = [filter_run(data, s, estimator, **options) for s in seeds]
    L = min(r.nees.size for r in runs)
    A = np.array([r.nees[:L] for r in runs])
    n3 = runs[0].cov.shape[1]
    lo, hi = chi2_interval(n3, len(runs))
    per_step = A.mean(axis=0)
    nis = np.concatenate([r.nis for r in runs])
    dof = float(nis[:, 1].mean())
    m_nis = nis.shape[0]
    nis_lo, nis_hi = chi2_interval(dof, m_nis)
    return {
        "estimator": estimator, "runs": len(runs), "seeds": seeds, "loss_steps": int(L), "nees_dof": int(n3),
        "nees_mean": float(A.mean()), "nees_interval": (lo, hi),
        "nees_fraction_inside": float(np.mean((per_step > lo) & (per_step < hi))),
        "nees_per_step": per_step.tolist(),
        "nees_first_last_quarter": (float(per_step[: L // 4].mean()), float(per_step[-(L // 4):].mean())),
        "nis_mean": float(nis[:, 0].mean()), "nis_dof": dof, "nis_updates": int(m_nis),
        "nis_interval": (nis_lo, nis_hi),
    }


def convergence_time(log: RunLog, tol: float = CONVERGED) -> float:
    """Time (s) from the start after which every point's depth estimate stays within ``tol`` of the truth
    until the first loss (``nan`` if it never does)."""
    windows = loss_windows(log["visible"])
    end = windows[0][0] if windows else log.steps
    rel = np.max(np.abs(log["z_est"][:end] - log["z"][:end]) / log["z"][:end], axis=1)
    bad = np.flatnonzero(rel >= tol)
    if bad.size == 0:
        return 0.0
    k = int(bad[-1]) + 1
    return float(log["t"][k]) if k < end else math.nan


def open_loop_consistency(runs: int = 20, visible_steps: int = 200, loss_steps: int = 100, depth: str = "oracle",
                          estimator: str = "ekf", seed: int = 0, delay_fraction: float = 0.0,
                          drift=(0.0, 0.0, 0.0), guess_factor: float = GUESS_FACTOR, jitter: float | None = None,
                          **options) -> dict:
    """NEES over a loss and NIS while seen, on a known motion (no controller): a light Monte Carlo for tests.

    exp-like's landmark, camera noise, encoder noise and period jitter (encoder delay and drift as given),
    the drive of :func:`experiments.sim.open_loop.synthetic_motion` from 1 m behind exp-like's start; the filter
    (its defaults but ``delay_fraction``) is updated with every point for ``visible_steps``, then predicts
    only for ``loss_steps``. ``depth``: ``"oracle"`` (true depths given while seen) or ``"ekf"`` (learnt from
    ``guess_factor`` times the true start depth).
    """
    sc = scenarios.load("exp-like")
    jitter = sc.run.sample_period_jitter if jitter is None else float(jitter)
    options.setdefault("period_jitter_std", jitter)
    rng = np.random.default_rng(seed)
    T, n = sc.run.sample_period, sc.scene.landmark.n
    enc_model = dataclasses.replace(sc.robot.encoders, delay_fraction=delay_fraction, drift=tuple(drift))
    motion = synthetic_motion(T, (visible_steps + loss_steps) * T, pose0=(-1.0, 0.3, 0.0), theta0=0.0)
    guess = guess_factor * float(_truth(sc, motion.pose0, motion.theta0)[2 * n :].mean())
    nees, nis, conv = [], [], []
    for _ in range(runs):
        est = _estimators.create(estimator, geometry=sc.robot.geometry, f=sc.robot.f, delay_fraction=delay_fraction,
                                 depth_guess=guess, **options)
        e_run, converged_at = _open_loop_run(sc, est, motion, Encoders(enc_model), rng, visible_steps, DepthMode(depth),
                                             jitter, nis)
        nees.append(e_run)
        conv.append(converged_at if converged_at is not None else math.nan)
    A = np.array(nees)
    nis = np.array(nis)
    dof_nis = float(nis[:, 1].mean())
    return {"runs": runs, "nees_dof": 3 * n, "nees_per_step": A.mean(axis=0), "nees_mean": float(A.mean()),
            "nees_interval": chi2_interval(3 * n, runs), "nis_mean": float(nis[:, 0].mean()), "nis_dof": dof_nis,
            "nis_interval": chi2_interval(dof_nis, nis.shape[0]), "convergence_s": conv}


def _truth(sc, pose, theta) -> np.ndarray:
    return join_psi(*project(sc.scene.landmark.points, pose, theta, sc.robot.geometry, sc.robot.f))


def _open_loop_run(sc, est, motion, enc, rng, visible_steps: int, depth: DepthMode, jitter: float, nis: list):
    """One run of :func:`open_loop_consistency`: the NEES of each lost step and when the depth converged;
    appends each update's ``(nis, dof)`` to ``nis``."""
    T, n = sc.run.sample_period, sc.scene.landmark.n
    noise = sc.robot.camera.feature_noise_px / sc.robot.pixels_per_unit
    pose, theta = motion.pose0.copy(), motion.theta0
    state, e_run, converged_at = None, [], None
    for k in range(motion.qdot.shape[0]):
        psi = _truth(sc, pose, theta)
        s, z = split_psi(psi)
        if k < visible_steps:
            meas = Measurement(s=s + rng.normal(0.0, noise, 2 * n), z=z if depth is DepthMode.ORACLE else None)
            if state is None:
                state = est.reset(meas)
            else:
                state = est.update(state, meas)
                nis.append((state.memory.nis, state.memory.nis_dof))
            rel = np.max(np.abs(split_psi(state.psi)[1] - z) / z)
            converged_at = None if rel >= CONVERGED else (converged_at if converged_at is not None else k * T)
        else:
            e_run.append(_nees(psi - state.psi, state.cov))
        q = motion.qdot[k]
        q_meas = enc.read_velocity(q, rng)
        T_actual = actual_period(T, jitter, rng)
        state = est.predict(state, q_meas, theta, T)
        pose, theta = move(pose, theta, q, T_actual)
    return e_run, converged_at
