"""Closed-loop runs: simulator + switching controller + any estimator, logged step by step.

Each period ``k``: the camera and the sonar ring observe the true state, the
controller updates its estimate with what is seen and computes a command,
the platform applies it within its limits and moves exactly over ``T_s``,
the encoders report the applied velocity, and the estimator predicts the
features at ``k + 1`` from them (eq. 5), over the nominal period while the
platform moves over the actual (possibly jittered) one. The errors
``||s - s~||`` and ``||z - z~||`` are those of the estimate the controller
used at step ``k``. A run ends when the controller's features (measured, or
estimated while hidden) stay within ``stop_threshold_px`` of ``s*`` for 10
steps, counting only the part of the error in the range of ``L(s*)`` (what
eq. (7) regulates); it succeeds if the true features are then within
``success_threshold_px`` and nothing collided.

Depth (the scenario's ``depth``): while the landmark is seen the estimator
is given the true depths (``"oracle"``), the user's constant guess
``depth_guess`` (``"fixed"``), or the running estimate of a companion EKF
(``"ekf"``; :func:`depth_filter`) that starts from ``depth_guess``, is
updated with the same features and predicted with the same encoder
velocities; an estimator that learns depth itself (a filter declaring
``learns_depth``, created here by name) is given none and starts from
``depth_guess``.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import estimators as _estimators
from estimators.base import DepthCrossingError, Measurement
from control.controller import SensorInput, SwitchingController
from experiments.scenario import Scenario, to_config
from robot.encoders import Encoders
from robot.interaction import interaction_matrix
from robot.platform import PlatformState

#: Steps with the image available and the feature error under the threshold that end a run as a success.
SETTLE_STEPS = 10


@dataclass
class RunLog:
    """Arrays indexed by step (first axis), plus the run's identity."""

    scenario: str
    estimator: str
    seed: int
    arrays: dict[str, np.ndarray]
    timing: dict[str, float]
    aborted: str | None = None  # why the run stopped early without success, if it did

    def __getitem__(self, key: str) -> np.ndarray:
        return self.arrays[key]

    @property
    def steps(self) -> int:
        return int(self.arrays["t"].size)

    def save(self, path: Path, config: dict | None = None) -> Path:
        """``.npz`` of the arrays, with the configuration and seed as JSON beside it (``.json``)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(path, **self.arrays)
        meta = {"scenario": self.scenario, "estimator": self.estimator, "seed": self.seed,
                "timing": self.timing, "aborted": self.aborted, "config": config or {}}
        path.with_suffix(".json").write_text(json.dumps(meta, indent=2, default=_json_default))
        return path

    @classmethod
    def load(cls, path: Path) -> "RunLog":
        path = Path(path)
        meta = json.loads(path.with_suffix(".json").read_text())
        with np.load(path) as data:
            arrays = {k: data[k] for k in data.files}
        return cls(meta["scenario"], meta["estimator"], meta["seed"], arrays, meta["timing"], meta.get("aborted"))


def _json_default(obj):
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.floating, np.integer, np.bool_)):
        return obj.item()
    raise TypeError(f"not JSON serializable: {type(obj).__name__}")


def filter_options(scenario: Scenario) -> dict:
    """Noise options for a filter (``ekf``/``ukf``) from the scenario's sensors (the depth filter's tuning)."""
    return {"velocity_noise_std": tuple(scenario.encoders.velocity_noise_std),
            "delay_fraction": scenario.encoders.delay_fraction,
            "period_jitter_std": scenario.sample_period_jitter,
            # a noise-free camera still needs R > 0: 0.1 px
            "feature_noise_px": scenario.camera.feature_noise_px or 0.1,
            "pixels_per_unit": scenario.camera.camera.pixels_per_unit}


def depth_filter(scenario: Scenario):
    """The companion EKF of ``depth = "ekf"``: the robot's model, the scenario's sensors, ``depth_guess``."""
    return create_estimator(scenario, "ekf")


def create_estimator(scenario: Scenario, name: str, **options):
    """The estimator ``name`` as a run of ``scenario`` uses it: the robot's model geometry; a filter tuned to
    the scenario's sensors and, if it learns depth under ``depth = "ekf"``, started from ``depth_guess``.
    ``options`` override any of these."""
    spec = _estimators.spec(name)
    model, f_model = scenario.model_geometry()  # what the robot believes (calibration errors)
    defaults = {"geometry": model, "f": f_model}
    if spec["provides_covariance"]:
        defaults.update(filter_options(scenario))
    if scenario.depth == "ekf" and spec["learns_depth"]:
        defaults["depth_guess"] = scenario.depth_guess
    return spec.create(**{**defaults, **options})


def run(scenario: Scenario, estimator="exact", seed: int | None = None, progress: bool = False) -> RunLog:
    """One closed-loop run of ``scenario`` with ``estimator`` (a registered name or an instance)."""
    seed = scenario.seed if seed is None else seed
    rng = np.random.default_rng(seed)
    geometry, T = scenario.geometry, scenario.sample_period
    model, f_model = scenario.model_geometry()  # what the robot believes (calibration errors)
    est = create_estimator(scenario, estimator) if isinstance(estimator, str) else estimator
    learns = scenario.depth == "ekf" and getattr(est, "learns_depth", False)
    companion = depth_filter(scenario) if scenario.depth == "ekf" and not learns else None
    companion_state = None
    label = estimator if isinstance(estimator, str) else (type(est).name or type(est).__name__)
    s_star, z_star = scenario.desired_features()
    controller = SwitchingController(est, s_star, z_star, model, f_model, scenario.control)
    servoable = interaction_matrix(s_star, z_star, f_model) @ controller.L_star_pinv  # projector on range(L(s*))
    cstate = controller.initial_state()
    platform = PlatformState(scenario.start_pose.astype(float), float(scenario.start_pan), np.zeros(3))
    encoders = Encoders(scenario.encoders)
    px = scenario.camera.camera.pixels_per_unit
    n = scenario.landmark.n

    rows: dict[str, list] = {k: [] for k in (
        "t", "pose", "theta", "s", "z", "s_est", "z_est", "visible", "failure", "mu_coll", "mu_occ", "d_coll",
        "alpha", "d_occ", "clearance", "q_cmd", "q_unsat", "q_applied", "q_measured", "saturated", "pan_guarded",
        "feature_error_px")}
    t_est = t_ctl = t_sim = 0.0
    settled = 0
    t = 0.0
    engaged_once, hand_from = False, None
    aborted = None
    iterator = range(scenario.max_steps)
    if progress:
        from tqdm import tqdm

        iterator = tqdm(iterator, desc=f"{scenario.name}/{label}", unit="step", leave=False)
    if scenario.measurement == "image":
        from robot.image_pipeline import observe_image as observe
    else:
        observe = type(scenario.camera).observe
    for k in iterator:
        c0 = time.perf_counter()
        hidden = hand_from is not None and k >= hand_from
        obs = observe(scenario.camera, scenario.world, scenario.landmark, platform.pose, platform.theta, geometry, k, rng, hidden)
        if not (obs.z_true > 0).all():
            # A landmark point went behind the camera: it has no image any more, the task is lost.
            aborted = f"step {k}: a landmark point is behind the camera"
            break
        sonar = scenario.sonar.read(scenario.world, platform.pose, scenario.limits.radius, rng)
        theta_meas = encoders.read_pan(platform.theta, rng)
        if companion is not None:
            seen = Measurement(obs.s, obs.visible)
            if companion_state is None:
                companion_state = companion.reset(seen)
            elif obs.visible.any():
                companion_state = companion.update(companion_state, seen)
        if not obs.visible.any() or learns:
            depth = None
        elif scenario.depth == "fixed":
            depth = np.full(n, scenario.depth_guess)
        elif companion is not None:
            depth = companion_state.psi[2 * n :].copy()
        else:
            depth = obs.z_true
        sensors = SensorInput(obs.s, obs.visible, depth, sonar.d_coll, sonar.alpha, obs.d_occ, theta_meas)
        c1 = time.perf_counter()
        out, cstate = controller.command(cstate, sensors, T)
        c2 = time.perf_counter()
        applied = scenario.limits.apply(out.command, platform.qdot, T)
        clearance = scenario.world.clearance(platform.pose[:2], scenario.limits.radius)
        psi_est = cstate.estimate.psi
        err_px = float(np.linalg.norm(obs.s_true - s_star) * px)
        for key, value in (
            ("t", t), ("pose", platform.pose), ("theta", platform.theta), ("s", obs.s_true), ("z", obs.z_true),
            ("s_est", psi_est[: 2 * n]), ("z_est", psi_est[2 * n :]), ("visible", obs.visible), ("failure", obs.failure),
            ("mu_coll", out.mu_coll), ("mu_occ", out.mu_occ), ("d_coll", sonar.d_coll), ("alpha", sonar.alpha),
            ("d_occ", obs.d_occ), ("clearance", clearance), ("q_cmd", out.command), ("q_unsat", out.unsaturated),
            ("q_applied", applied), ("saturated", out.saturated), ("pan_guarded", out.pan_guarded),
            ("feature_error_px", err_px),
        ):
            rows[key].append(np.array(value, copy=True) if isinstance(value, np.ndarray) else value)
        if clearance <= 0:
            rows["q_measured"].append(np.full(3, np.nan))
            break

        c3 = time.perf_counter()
        # The actual period jitters around the nominal one, which is all the estimator knows.
        T_actual = T + float(rng.normal(0.0, scenario.sample_period_jitter)) if scenario.sample_period_jitter else T
        platform = platform.advance(applied, T_actual)
        q_meas = encoders.read_velocity(applied, rng)
        t += T_actual
        rows["q_measured"].append(q_meas)
        c4 = time.perf_counter()
        try:
            cstate = controller.propagate(cstate, q_meas, theta_meas, T)
            if companion is not None:
                companion_state = companion.predict(companion_state, q_meas, theta_meas, T)
        except DepthCrossingError as exc:
            # The reconstruction put a point behind the camera: the task cannot go on from it.
            aborted = f"step {k}: {exc}"
            break
        c5 = time.perf_counter()
        t_sim += (c1 - c0) + (c4 - c3)
        t_ctl += (c2 - c1)
        t_est += (c5 - c4)
        if scenario.hand_occlusion is not None and hand_from is None:
            # Fig. 6: the hand comes as the control switches back from the avoidance.
            engaged_once |= out.mu_coll >= 0.5
            if engaged_once and out.mu_coll < 0.5:
                hand_from = k + 1 + scenario.hand_occlusion.delay_steps
        # The robot stops when it believes the task done (its estimate at s*); success is then
        # judged on the true features, which differ under a hand occlusion by the estimation error.
        # Only the part of the error in the range of L(s*) can be servoed away (eq. 7): noise in the
        # last measurement leaves a residual outside it that no camera motion removes.
        believed_px = float(np.linalg.norm(servoable @ (psi_est[: 2 * n] - s_star)) * px)
        stop_px = scenario.stop_threshold_px or scenario.success_threshold_px
        settled = settled + 1 if believed_px < stop_px else 0
        if settled >= SETTLE_STEPS:
            break
    arrays = {k: np.asarray(v) for k, v in rows.items()}
    steps = arrays["t"].size
    timing = {"simulator_us_per_step": 1e6 * t_sim / steps, "controller_us_per_step": 1e6 * t_ctl / steps,
              "estimator_us_per_step": 1e6 * t_est / steps}
    return RunLog(scenario.name, label, seed, arrays, timing, aborted)


def loss_windows(visible: np.ndarray) -> list[tuple[int, int]]:
    """``(start_step, length_steps)`` of each run of steps where the image is not fully available."""
    lost = ~np.asarray(visible, dtype=bool).all(axis=1)
    windows, start = [], None
    for k, flag in enumerate(lost):
        if flag and start is None:
            start = k
        elif not flag and start is not None:
            windows.append((start, k - start))
            start = None
    if start is not None:
        windows.append((start, lost.size - start))
    return windows


def estimation_errors(log: RunLog, pixels_per_unit: float) -> tuple[np.ndarray, np.ndarray]:
    """``||s - s~||`` in pixels and ``||z - z~||`` in metres, per step."""
    s_err = np.linalg.norm(log["s"] - log["s_est"], axis=1) * pixels_per_unit
    z_err = np.linalg.norm(np.nan_to_num(log["z"], nan=0.0) - log["z_est"], axis=1)
    return s_err, z_err


def metrics(log: RunLog, scenario: Scenario) -> dict:
    """The run's figures of merit (the keys of ``metrics.json``)."""
    px = scenario.camera.camera.pixels_per_unit
    s_err, z_err = estimation_errors(log, px)
    collided = bool(log["clearance"].min() <= 0)
    final = float(log["feature_error_px"][-1])

    windows = []
    for start, length in loss_windows(log["visible"]):
        se, ze = s_err[start : start + length], z_err[start : start + length]
        windows.append({
            "start_step": int(start), "length_steps": int(length),
            "max_s_error_px": float(se.max()), "rms_s_error_px": float(math.sqrt(np.mean(se**2))),
            "final_s_error_px": float(se[-1]),
            "max_z_error_m": float(ze.max()), "rms_z_error_m": float(math.sqrt(np.mean(ze**2))),
        })
    env = scenario.control.collision
    return {
        "scenario": log.scenario,
        "estimator": log.estimator,
        "seed": log.seed,
        "success": bool(not collided and log.aborted is None and final < scenario.success_threshold_px),
        "aborted": log.aborted,
        "final_feature_error_px": final,
        "min_clearance_m": float(log["clearance"].min()),
        "collided": collided,
        "entered_d_minus": bool(log["clearance"].min() < env.minus),
        "steps": log.steps,
        "saturated_steps": int(log["saturated"].any(axis=1).sum()),
        "pan_guard_steps": int(log["pan_guarded"].sum()),
        "loss_windows": windows,
        "timing": log.timing,
    }


def save_run(log: RunLog, scenario: Scenario, out: Path) -> dict:
    """Write ``log.npz`` (+ ``log.json``) and ``metrics.json`` into ``out``; returns the metrics."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    log.save(out / "log.npz", to_config(scenario))
    m = metrics(log, scenario)
    (out / "metrics.json").write_text(json.dumps(m, indent=2, default=_json_default))
    return m
