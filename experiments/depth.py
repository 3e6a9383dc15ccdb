"""Depth at the start of a loss, and the filters' consistency (``depth_study``).

- Where the depth comes from (the scenario's ``depth``): ``oracle`` (the
  simulator's truth, the paper's assumption), ``fixed`` (a user's guess
  ``depth_guess``), ``ekf`` (a companion EKF's running estimate, learnt from
  the features while the landmark is seen; the ``ekf``/``ukf`` estimators
  learn it themselves). :func:`depth_study` runs exp-like with every
  estimator under each option, the guess 50 % off the true depth at the start.
- How fast the EKF's depth converges from that guess (:func:`convergence_time`).
- Whether the EKF's covariance is honest: the NEES of ``psi`` over the loss
  window against the simulator's truth, and the NIS of the visible-phase
  innovations, averaged over seeded runs and compared with the two-sided
  95 % chi-square interval (:func:`consistency`).

Writes ``depth.json``, ``depth.csv`` (one row per depth option x estimator)
and ``depth.png``/``depth.pdf`` (error against time with the EKF's 3-sigma
band, the depth's convergence, the NEES) into ``out``.
"""

from __future__ import annotations

import copy
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

import estimators as _estimators
from estimators.base import EstimatorState
from experiments import closed_loop, scenario as scenarios
from experiments.closed_loop import loss_windows
from robot.landmark import camera_coordinates

DEPTH_OPTIONS = ("oracle", "fixed", "ekf")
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
    return float(camera_coordinates(sc.landmark.points, sc.start_pose, sc.start_pan, sc.geometry)[:, 2].mean())


class RecordingFilter:
    """Wraps an estimator for a closed-loop run and keeps, per step, the estimate the controller used.

    ``states[k]`` is the :class:`EstimatorState` at step ``k`` (what ``predict``
    received), ``nis`` the ``(nis, dof)`` of each update. Experiments only: the
    estimator itself stays pure.
    """

    name = "recording"

    def __init__(self, inner):
        self.inner = inner
        self.name = inner.name
        self.learns_depth = getattr(inner, "learns_depth", False)
        self.states: list[EstimatorState] = []
        self.nis: list[tuple[float, int]] = []

    def reset(self, measurement, z=None):
        return self.inner.reset(measurement, z)

    def update(self, state, measurement):
        out = self.inner.update(state, measurement)
        if "nis" in out.memory and out is not state:
            self.nis.append((float(out.memory["nis"]), int(out.memory["nis_dof"])))
        return out

    def predict(self, state, qdot, theta, dt):
        self.states.append(state)
        return self.inner.predict(state, qdot, theta, dt)

    def propagate(self, psi, qdot, theta, dt):
        return self.inner.propagate(psi, qdot, theta, dt)


@dataclass
class FilterRun:
    """One closed-loop run of a filter with what the consistency checks need."""

    log: closed_loop.RunLog
    cov: np.ndarray  # (steps, 3n, 3n): the covariance of the estimate used at each step
    nees: np.ndarray  # (loss steps,) of the first loss window
    nis: np.ndarray  # (updates, 2): nis, dof
    window: tuple[int, int] | None
    extra: dict = field(default_factory=dict)


def filter_run(data: dict, seed: int, estimator: str = "ekf", **options) -> FilterRun:
    """Closed-loop run of ``data`` (a scenario dict) with a filter wrapped in :class:`RecordingFilter`."""
    sc = scenarios.from_dict(data)
    rec = RecordingFilter(closed_loop.create_estimator(sc, estimator, **options))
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


def convergence_time(log: closed_loop.RunLog, tol: float = CONVERGED) -> float:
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


def _loss_errors(log, px) -> dict:
    s_err, z_err = closed_loop.estimation_errors(log, px)
    out = {"max_s_error_px": math.nan, "rms_s_error_px": math.nan, "final_s_error_px": math.nan,
           "max_z_error_m": math.nan, "z_error_at_loss_m": math.nan}
    w = loss_windows(log["visible"])
    if w:
        a, L = w[0]
        se, ze = s_err[a : a + L], z_err[a : a + L]
        out.update(max_s_error_px=float(se.max()), rms_s_error_px=float(np.sqrt(np.mean(se**2))),
                   final_s_error_px=float(se[-1]), max_z_error_m=float(ze.max()), z_error_at_loss_m=float(ze[0]))
    return out


def depth_study(out: Path, quick: bool = False) -> dict:
    """exp-like under each depth option with every estimator, the EKF's 3-sigma band, its depth convergence
    from a 50 % wrong guess, and its NEES/NIS over seeded runs; writes data and a figure into ``out``.

    ``quick``: 400 steps with an image failure at step 250 for 100 steps (instead of the hand
    occlusion), 4 estimators and 4 consistency runs instead of every estimator and 50.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    base = exp_like_source()
    if quick:
        base.pop("hand_occlusion", None)
        base.update(max_steps=400, failures=[{"start_step": 250, "length_steps": 100}])
    sc0 = scenarios.from_dict(base)
    guess = GUESS_FACTOR * start_depth(sc0)
    names = ["exact", "ekf", "ukf", "rk4"] if quick else [n for n in _estimators.names()]
    px = sc0.camera.camera.pixels_per_unit
    rows, logs = [], {}
    for depth in DEPTH_OPTIONS:
        data = dict(base, depth=depth, depth_guess=guess)
        sc = scenarios.from_dict(data)
        for name in names:
            log = closed_loop.run(sc, name)
            logs[(depth, name)] = log
            m = closed_loop.metrics(log, sc)
            row = {"depth": depth, "estimator": name, **_loss_errors(log, px),
                   "depth_convergence_s": convergence_time(log) if depth == "ekf" or name in ("ekf", "ukf") else math.nan,
                   "success": m["success"], "aborted": m["aborted"], "steps": m["steps"],
                   "us_per_step": float(log.timing["estimator_us_per_step"])}
            rows.append(row)
    # The EKF's own covariance: one recorded run per depth option (3-sigma bands), then the Monte Carlo.
    bands = {d: filter_run(dict(base, depth=d, depth_guess=guess), sc0.seed, "ekf") for d in ("oracle", "ekf")}
    seeds = range(4) if quick else range(50)
    cons = {label: consistency(dict(base, depth=d, depth_guess=guess), seeds, est, **opts)
            for label, est, d, opts in CONSISTENCY_CASES}
    data = {"guess_factor": GUESS_FACTOR, "depth_guess_m": guess, "true_start_depth_m": start_depth(sc0),
            "quick": quick, "rows": rows, "consistency": cons,
            "ekf_depth_convergence_s": convergence_time(bands["ekf"].log), "elapsed_s": time.perf_counter() - t0}
    fig = _figure(logs, bands, cons, sc0, px, names)
    _write(out, data, rows, fig)
    return data


def _figure(logs, bands, cons, sc, px, names):
    from experiments.studies import _pyplot

    plt = _pyplot()
    fig, axes = plt.subplots(2, 2, figsize=(11, 7.5))
    n = sc.landmark.n
    # (a) feature error of point 0, Y, with the EKF's 3-sigma band, oracle and ekf depth
    for ax, comp, unit, scale, label in ((axes[0, 0], 1, "px", px, "Y_1"), (axes[0, 1], 2 * n, "m", 1.0, "z_1")):
        for depth, style in (("oracle", "-"), ("ekf", "--")):
            r = bands[depth]
            log = r.log
            t = log["t"]
            truth = np.concatenate([log["s"], log["z"]], axis=1)[:, comp]
            est = np.concatenate([log["s_est"], log["z_est"]], axis=1)[:, comp]
            sig = np.sqrt(r.cov[:, comp, comp]) * scale
            k = min(t.size, sig.size)
            (line,) = ax.plot(t[:k], (est - truth)[:k] * scale, style, lw=1, label=f"ekf, depth={depth}")
            ax.fill_between(t[:k], -3 * sig[:k], 3 * sig[:k], color=line.get_color(), alpha=0.15)
            for name in ("exact",):
                lg = logs.get((depth, name))
                if lg is not None:
                    tr = np.concatenate([lg["s"], lg["z"]], axis=1)[:, comp]
                    es = np.concatenate([lg["s_est"], lg["z_est"]], axis=1)[:, comp]
                    ax.plot(lg["t"], (es - tr) * scale, style, lw=1, color="k", alpha=0.6, label=f"exact, depth={depth}")
        ax.set_xlabel("t [s]")
        ax.set_ylabel(f"error of {label} [{unit}]")
        ax.set_title(f"{label}: estimate - truth, EKF with its 3-sigma band")
        w = loss_windows(bands["oracle"].log["visible"])
        for a, L in w:
            ax.axvspan(bands["oracle"].log["t"][a], bands["oracle"].log["t"][min(a + L, bands["oracle"].log.steps) - 1],
                       color="grey", alpha=0.1)
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
    # (b) depth convergence of the EKF from the wrong guess (visible phase)
    ax = axes[1, 0]
    log = bands["ekf"].log
    rel = np.max(np.abs(log["z_est"] - log["z"]) / log["z"], axis=1)
    ax.semilogy(log["t"], rel, label="ekf (depth learnt), max over points")
    for name in names:
        lg = logs.get(("fixed", name))
        if name == "exact" and lg is not None:
            ax.semilogy(lg["t"], np.max(np.abs(lg["z_est"] - lg["z"]) / lg["z"], axis=1), "k:", label="exact, depth=fixed")
    ax.axhline(CONVERGED, color="r", lw=0.8, label="5 %")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("|z~ - z| / z")
    ax.set_title(f"Depth from a guess {GUESS_FACTOR:.1f} x the true start depth")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3, which="both")
    # (c) NEES over the loss window
    ax = axes[1, 1]
    for label, c in cons.items():
        ax.plot(np.arange(len(c["nees_per_step"])) * sc.sample_period, c["nees_per_step"], lw=1, label=label)
    lo, hi = next(iter(cons.values()))["nees_interval"]
    ax.axhspan(lo, hi, color="g", alpha=0.1)
    ax.axhline(3 * n, color="g", lw=0.8)
    ax.set_xlabel("time since the loss [s]")
    ax.set_ylabel(f"average NEES (dof {3 * n})")
    ax.set_title(f"NEES over {next(iter(cons.values()))['runs']} runs, 95 % interval shaded")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    return fig


def _write(out: Path, data: dict, rows: list[dict], fig) -> list[Path]:
    from experiments.studies import _write as write_study

    return write_study(out, "depth", data, rows, fig)


def open_loop_consistency(runs: int = 20, visible_steps: int = 200, loss_steps: int = 100, depth: str = "oracle",
                          estimator: str = "ekf", seed: int = 0, delay_fraction: float = 0.0,
                          drift=(0.0, 0.0, 0.0), guess_factor: float = GUESS_FACTOR, jitter: float | None = None,
                          **options) -> dict:
    """NEES over a loss and NIS while seen, on a known motion (no controller): a light Monte Carlo for tests.

    exp-like's landmark, camera noise, encoder noise and period jitter (encoder delay and drift as given),
    the drive of :func:`experiments.open_loop.synthetic_motion` from 1 m behind exp-like's start; the filter
    (its defaults but ``delay_fraction``) is updated with every point for ``visible_steps``, then predicts
    only for ``loss_steps``. ``depth``: ``"oracle"`` (true depths given while seen) or ``"ekf"`` (learnt from
    ``guess_factor`` times the true start depth).
    """
    import dataclasses

    from estimators.base import Measurement
    from experiments.open_loop import synthetic_motion
    from robot.encoders import Encoders
    from robot.kinematics import move

    sc = scenarios.load("exp-like")
    jitter = sc.sample_period_jitter if jitter is None else float(jitter)
    options.setdefault("period_jitter_std", jitter)
    rng = np.random.default_rng(seed)
    T, px, n = sc.sample_period, sc.camera.camera.pixels_per_unit, sc.landmark.n
    enc_model = dataclasses.replace(sc.encoders, delay_fraction=delay_fraction, drift=tuple(drift))
    motion = synthetic_motion(T, (visible_steps + loss_steps) * T, pose0=(-1.0, 0.3, 0.0), theta0=0.0)

    def truth(pose, theta):
        cam = camera_coordinates(sc.landmark.points, pose, theta, sc.geometry)
        return np.concatenate([np.column_stack([cam[:, 0], cam[:, 1]]).ravel() / np.repeat(cam[:, 2], 2), cam[:, 2]])

    nees, nis, conv = [], [], []
    for r in range(runs):
        est = _estimators.create(estimator, geometry=sc.geometry, f=sc.f, delay_fraction=delay_fraction,
                                 depth_guess=guess_factor * float(truth(motion.pose0, motion.theta0)[2 * n :].mean()),
                                 **options)
        enc = Encoders(enc_model)
        pose, theta = motion.pose0.copy(), motion.theta0
        state, e_run, converged_at = None, [], None
        for k in range(visible_steps + loss_steps):
            psi = truth(pose, theta)
            if k < visible_steps:
                meas = Measurement(s=psi[: 2 * n] + rng.normal(0.0, sc.camera.feature_noise_px / px, 2 * n),
                                   z=psi[2 * n :] if depth == "oracle" else None)
                if state is None:
                    state = est.reset(meas)
                else:
                    state = est.update(state, meas)
                    nis.append((state.memory["nis"], state.memory["nis_dof"]))
                rel = np.max(np.abs(state.psi[2 * n :] - psi[2 * n :]) / psi[2 * n :])
                converged_at = None if rel >= CONVERGED else (converged_at if converged_at is not None else k * T)
            else:
                e = psi - state.psi
                e_run.append(_nees(e, state.cov))
            q = motion.qdot[k]
            q_meas = enc.read_velocity(q, rng)
            T_actual = T + float(rng.normal(0.0, jitter)) if jitter else T
            state = est.predict(state, q_meas, theta, T)
            pose, theta = move(pose, theta, q, T_actual)
        nees.append(e_run)
        conv.append(converged_at if converged_at is not None else math.nan)
    A = np.array(nees)
    nis = np.array(nis)
    dof_nis = float(nis[:, 1].mean())
    return {"runs": runs, "nees_dof": 3 * n, "nees_per_step": A.mean(axis=0), "nees_mean": float(A.mean()),
            "nees_interval": chi2_interval(3 * n, runs), "nis_mean": float(nis[:, 0].mean()), "nis_dof": dof_nis,
            "nis_interval": chi2_interval(dof_nis, nis.shape[0]), "convergence_s": conv}
