"""Closed-loop runs: simulator + switching controller + any estimator, logged step by step.

Each period ``k``: the camera and the sonar ring observe the true state, the
controller updates its estimate with what is seen and computes a command,
the platform applies it within its limits and moves exactly over ``T_s``,
the encoders report the applied velocity, and the controller predicts its
estimate at ``k + 1`` from them (eq. 5), over the nominal period while the
platform moves over the actual (possibly jittered) one. The errors
``||s - s~||`` and ``||z - z~||`` are those of the estimate the controller
used at step ``k``. A run ends when the controller's features (measured, or
estimated while hidden) stay within ``stop_threshold_px`` of ``s*`` for 10
steps, counting only the part of the error in the range of ``L(s*)`` (what
eq. (7) regulates); it succeeds if the true features are then within
``success_threshold_px`` and nothing collided.

Who owns what: the controller owns the task estimator's lifecycle (``reset``
and ``update`` in :meth:`SwitchingController.command`, ``predict`` in
:meth:`SwitchingController.predict`); the depth source
(:class:`experiments.sim.depth_source.DepthSource`) owns its companion filter; this
module only moves the world and records.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from control.controller import SensorInput, SwitchingController
from estimators.base import DepthCrossingError
from experiments import provenance
from experiments.sim.depth_source import DepthSource
from experiments.sim.metrics import run_metrics
from experiments.sim.runlog import LOG_KEYS, RunLog
from experiments.sim.scenario import Scenario, to_config
from experiments.sim.estimator_setup import create_estimator
from robot.interaction import interaction_matrix
from robot.landmark import split_psi
from robot.obstacle_tracking import advance as advance_track, track_obstacle
from robot.sim.clock import actual_period
from robot.sim.encoders import Encoders
from robot.sim.platform import PlatformState

#: Steps with the image available and the feature error under the threshold that end a run as a success.
SETTLE_STEPS = 10


class _Loop:
    """The moving parts of one run: the platform, its sensors, the controller and the bookkeeping."""

    def __init__(self, scenario: Scenario, est, rng: np.random.Generator):
        self.sc, self.rng = scenario, rng
        model, f_model = scenario.model_geometry()  # what the robot believes (calibration errors)
        self.s_star, z_star = scenario.desired_features()
        self.controller = SwitchingController(est, self.s_star, z_star, model, f_model, scenario.controller.control)
        # One untimed propagate, as the loop will call it (propagate is pure): a first call's one-off
        # cost (JAX compiling its kernel, ~1 s) is not the estimator's time per step.
        self.controller.estimator.propagate(np.concatenate([self.s_star, z_star]), np.zeros(3),
                                            float(scenario.scene.start_pan), float(scenario.run.sample_period))
        # the projector on range(L(s*)): the part of the error eq. (7) can servo away
        self.servoable = interaction_matrix(self.s_star, z_star, f_model) @ self.controller.L_star_pinv
        self.cstate = self.controller.initial_state()
        start = scenario.scene
        self.platform = PlatformState(start.start_pose.astype(float), float(start.start_pan), np.zeros(3))
        self.encoders = Encoders(scenario.robot.encoders)
        self.track = None  # the obstacle being avoided, from the sonar ranges and the odometry only
        self.tracker = scenario.robot.sonar.tracker()
        self.depth = DepthSource(scenario, bool(getattr(est, "learns_depth", False)))
        self.px = scenario.robot.pixels_per_unit
        if scenario.run.measurement.renders:
            from robot.sim.image_pipeline import observe_image as observe
        else:
            observe = type(scenario.robot.camera).observe
        self.observe = observe
        self.rows: dict[str, list] = {k: [] for k in LOG_KEYS}
        self.times = {"simulator": 0.0, "controller": 0.0, "estimator": 0.0}
        self.t, self.settled, self.engaged_once, self.hand_from, self.aborted = 0.0, 0, False, None, None

    def sense(self, k: int):
        """The camera, the sonar ring and the pan encoder read the true state; the depth source answers."""
        sc, p = self.sc, self.platform
        robot, scene = sc.robot, sc.scene
        hidden = self.hand_from is not None and k >= self.hand_from
        obs = self.observe(robot.camera, scene.world, scene.landmark, p.pose, p.theta, robot.geometry, k, self.rng,
                           hidden)
        if not (obs.z_true > 0).all():
            # A landmark point went behind the camera: it has no image any more, the task is lost.
            self.aborted = f"step {k}: a landmark point is behind the camera"
            return None
        sonar = robot.sonar.read(scene.world, p.pose, robot.limits.radius, self.rng)
        seen, self.track = track_obstacle(self.track, sonar.ranges, robot.sonar.bearings(), robot.limits.radius,
                                          self.tracker, sc.run.sample_period)
        theta_meas = self.encoders.read_pan(p.theta, self.rng)
        depth = self.depth.observe(obs)
        return obs, seen, SensorInput(obs.s, obs.visible, depth, seen.d_coll, seen.alpha, obs.d_occ, theta_meas)

    def record(self, obs, sonar, out, applied, clearance, theta_meas: float) -> None:
        s_est, z_est = split_psi(self.cstate.estimate.psi)
        values = {"t": self.t, "pose": self.platform.pose, "theta": self.platform.theta, "s": obs.s_true,
                  "z": obs.z_true, "s_est": s_est, "z_est": z_est, "visible": obs.visible, "failure": obs.failure,
                  "mu_coll": out.mu_coll, "mu_occ": out.mu_occ, "d_coll": sonar.d_coll, "alpha": sonar.alpha,
                  "d_occ": obs.d_occ, "clearance": clearance, "q_cmd": out.command, "q_unsat": out.unsaturated,
                  "q_applied": applied, "saturated": out.saturated, "pan_guarded": out.pan_guarded,
                  "feature_error_px": float(np.linalg.norm(obs.s_true - self.s_star) * self.px),
                  "s_meas": np.where(np.repeat(obs.visible, 2), obs.s, np.nan), "theta_meas": theta_meas}
        for key, value in values.items():
            self.rows[key].append(np.array(value, copy=True) if isinstance(value, np.ndarray) else value)

    def move(self, applied, theta_meas: float, k: int) -> bool:
        """The platform moves over the actual period; the encoders report; estimates are predicted.

        Returns False when a reconstruction put a point behind the camera (the run aborts).
        """
        sc, T = self.sc, self.sc.run.sample_period
        # The actual period jitters around the nominal one, which is all the estimator knows.
        T_actual = actual_period(T, sc.run.sample_period_jitter, self.rng)
        self.platform = self.platform.advance(applied, T_actual)
        q_meas = self.encoders.read_velocity(applied, self.rng)
        self.t += T_actual
        self.rows["q_measured"].append(q_meas)
        # the tracked obstacle's points, moved as the odometry says the robot moved (nominal period)
        self.track = advance_track(self.track, float(q_meas[0]), float(q_meas[1]), T)
        c0 = time.perf_counter()
        try:
            self.cstate = self.controller.predict(self.cstate, q_meas, theta_meas, T)
            self.depth.predict(q_meas, theta_meas, T)
        except DepthCrossingError as exc:
            # The reconstruction put a point behind the camera: the task cannot go on from it.
            self.aborted = f"step {k}: {exc}"
            return False
        self.times["estimator"] += time.perf_counter() - c0
        return True

    def finished(self, k: int, mu_coll: float, s_est: np.ndarray) -> bool:
        """The hand occlusion's trigger (Fig. 6), then whether the robot believes the task done from the
        features ``s_est`` it used this step."""
        sc = self.sc
        if sc.scene.hand_occlusion is not None and self.hand_from is None:
            # Fig. 6: the hand comes as the control switches back from the avoidance.
            self.engaged_once |= mu_coll >= 0.5
            if self.engaged_once and mu_coll < 0.5:
                self.hand_from = k + 1 + sc.scene.hand_occlusion.delay_steps
        # The robot stops when it believes the task done (its estimate at s*); success is then judged on
        # the true features, which differ under a hand occlusion by the estimation error. Only the part
        # of the error in the range of L(s*) can be servoed away (eq. 7): noise in the last measurement
        # leaves a residual outside it that no camera motion removes.
        believed_px = float(np.linalg.norm(self.servoable @ (s_est - self.s_star)) * self.px)
        stop_px = sc.controller.stop_threshold_px or sc.run.success_threshold_px
        self.settled = self.settled + 1 if believed_px < stop_px else 0
        return self.settled >= SETTLE_STEPS

    def step(self, k: int) -> bool:
        """One period; False when the run ends (collision, abort or settled)."""
        sc = self.sc
        c0 = time.perf_counter()
        sensed = self.sense(k)
        if sensed is None:
            return False
        obs, sonar, sensors = sensed
        c1 = time.perf_counter()
        out, self.cstate = self.controller.command(self.cstate, sensors, sc.run.sample_period)
        s_est = split_psi(self.cstate.estimate.psi)[0]  # the estimate used this step (predict replaces it)
        c2 = time.perf_counter()
        applied = sc.robot.limits.apply(out.command, self.platform.qdot, sc.run.sample_period)
        clearance = sc.scene.world.clearance(self.platform.pose[:2], sc.robot.limits.radius)
        self.record(obs, sonar, out, applied, clearance, sensors.theta)
        if clearance <= 0:
            self.rows["q_measured"].append(np.full(3, np.nan))
            return False
        c3 = time.perf_counter()
        if not self.move(applied, sensors.theta, k):
            return False
        self.times["simulator"] += (c1 - c0) + (time.perf_counter() - c3)
        self.times["controller"] += c2 - c1
        return not self.finished(k, out.mu_coll, s_est)

    def log(self, label: str, seed: int) -> RunLog:
        arrays = {k: np.asarray(v) for k, v in self.rows.items()}
        steps = arrays["t"].size
        timing = {f"{k}_us_per_step": 1e6 * v / steps for k, v in self.times.items()}
        return RunLog(self.sc.run.name, label, seed, arrays, timing, self.aborted)


def run(scenario: Scenario, estimator="exact", seed: int | None = None, progress: bool = False) -> RunLog:
    """One closed-loop run of ``scenario`` with ``estimator`` (a registered name or an instance)."""
    seed = scenario.run.seed if seed is None else seed
    est = create_estimator(scenario, estimator) if isinstance(estimator, str) else estimator
    label = estimator if isinstance(estimator, str) else (type(est).name or type(est).__name__)
    loop = _Loop(scenario, est, np.random.default_rng(seed))
    steps = range(scenario.run.max_steps)
    if progress:
        from tqdm import tqdm

        steps = tqdm(steps, desc=f"{scenario.run.name}/{label}", unit="step", leave=False)
    for k in steps:
        if not loop.step(k):
            break
    return loop.log(label, seed)


def save_run(log: RunLog, scenario: Scenario, out: Path) -> dict:
    """Write ``log.npz`` (+ ``log.json``) and ``metrics.json`` into ``out``; returns the metrics."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    log.save(out / "log.npz", to_config(scenario))
    m = run_metrics(log, scenario)
    provenance.write_json(out / "metrics.json", m)
    return m
