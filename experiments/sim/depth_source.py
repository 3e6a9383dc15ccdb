"""Where the estimator's depths come from while the landmark is seen: the scenario's ``depth``.

- ``"oracle"``: the simulator's true depths (the paper's assumption);
- ``"fixed"``: the user's constant guess ``depth_guess`` for every point;
- ``"ekf"``: the running estimate of a companion EKF that starts from
  ``depth_guess``, is updated with the same features and predicted with the
  same encoder velocities as the task's estimator. An estimator that learns
  depth itself (declaring ``learns_depth``) is given none and starts from the
  guess; no companion is run for it.

The depth source owns its companion filter's lifecycle, as a sensor would;
the task's estimator belongs to the controller.
"""

from __future__ import annotations

import numpy as np

from estimators.base import Measurement
from experiments.sim.parts import DepthMode
from experiments.sim.estimator_setup import create_estimator
from robot.landmark import split_psi

class DepthSource:
    """The depths handed to the controller each step, and the companion EKF behind ``depth = "ekf"``."""

    def __init__(self, scenario, learns_depth: bool):
        self.kind = DepthMode(scenario.controller.depth)
        self.guess = scenario.controller.depth_guess
        self.n = scenario.scene.landmark.n
        self.learns = self.kind.learns and learns_depth
        self.companion = create_estimator(scenario, "ekf") if self.kind.learns and not self.learns else None
        self.state = None

    def observe(self, obs) -> np.ndarray | None:
        """Fold the observation into the companion (if any); the depths to give, or ``None`` for none."""
        if self.companion is not None:
            seen = Measurement(obs.s, obs.visible)
            if self.state is None:
                self.state = self.companion.reset(seen)
            elif obs.visible.any():
                self.state = self.companion.update(self.state, seen)
        if not obs.visible.any() or self.learns:
            return None
        if self.kind is DepthMode.FIXED:
            return np.full(self.n, self.guess)
        if self.companion is not None:
            return split_psi(self.state.psi)[1].copy()
        return obs.z_true

    def predict(self, qdot_measured, theta_measured: float, dt: float) -> None:
        """Advance the companion over the period with the encoders' velocities."""
        if self.companion is not None:
            self.state = self.companion.predict(self.state, qdot_measured, theta_measured, dt)
