"""The mobile platform: a Super Scout II-like cylinder with velocity and acceleration limits.

Commands are held over each period (zero-order hold, as on the robot); the
platform applies them within its limits and moves exactly
(:func:`robot.kinematics.move`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from robot.checks import reject_boolean_fields, require_positive_fields
from robot.kinematics import move


@dataclass(frozen=True)
class PlatformLimits:
    """Robot radius (m), velocity limits ``(v, omega, varpi)`` and acceleration limits (per second)."""

    radius: float = 0.2
    v_max: float = 0.6
    w_max: float = 1.2
    varpi_max: float = 2.0
    a_v: float = 1.0
    a_w: float = 3.0
    a_varpi: float = 6.0

    def __post_init__(self) -> None:
        reject_boolean_fields(self)
        require_positive_fields(self, ("radius", "v_max", "w_max", "varpi_max", "a_v", "a_w", "a_varpi"))

    def apply(self, command, previous, dt: float) -> np.ndarray:
        """The velocity the platform achieves over the period: rate- then magnitude-limited."""
        command, previous = np.asarray(command, dtype=float), np.asarray(previous, dtype=float)
        if command.shape == previous.shape == (3,) and type(dt) is float:
            # one command (the closed loop's): np.clip's min and max on floats, which round nothing
            out = []
            for c, p, a, vmax in zip(command.tolist(), previous.tolist(), (self.a_v, self.a_w, self.a_varpi),
                                     (self.v_max, self.w_max, self.varpi_max)):
                step = a * dt
                q = p + min(max(c - p, -step), step)
                out.append(min(max(q, -vmax), vmax))
            if math.isfinite(sum(out)):
                return np.array(out)
        step = np.array([self.a_v, self.a_w, self.a_varpi]) * dt
        q = previous + np.clip(command - previous, -step, step)
        vmax = np.array([self.v_max, self.w_max, self.varpi_max])
        return np.clip(q, -vmax, vmax)


@dataclass(frozen=True)
class PlatformState:
    pose: np.ndarray  # (x, y, heading)
    theta: float  # pan angle
    qdot: np.ndarray  # velocity applied over the last period

    def advance(self, qdot, dt: float) -> "PlatformState":
        pose, theta = move(self.pose, self.theta, qdot, dt)
        return PlatformState(pose, float(theta), np.asarray(qdot, dtype=float))
