"""A free-flying camera: its input is its own twist (classical IBVS; a drone, an arm's end effector
under velocity control). The twist needs no configuration, so over a period of constant input the
camera's motion is the screw motion of :mod:`robot.platforms.rigid_motion`, exactly."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from robot.checks import reject_boolean_fields, require_positive
from robot.platforms.base import InputLimits, Platform
from robot.platforms.rigid_motion import point_motion


@dataclass(frozen=True)
class FreeCamera(Platform):
    """``u = (v_x, v_y, v_z, omega_x, omega_y, omega_z)`` in the camera frame; ``camera_twist(u, q) = u``.

    max_linear (m/s) and max_angular (rad/s): bounds on each entry of ``v`` and of ``omega``.
    """

    name: ClassVar[str] = "free-camera"
    inputs: ClassVar[tuple[str, ...]] = ("v_x [m/s]", "v_y [m/s]", "v_z [m/s]", "omega_x [rad/s]", "omega_y [rad/s]",
                                         "omega_z [rad/s]")
    configuration: ClassVar[tuple[str, ...]] = ()

    max_linear: float = 1.0
    max_angular: float = 1.0

    def __post_init__(self) -> None:
        reject_boolean_fields(self)
        for name in ("max_linear", "max_angular"):
            object.__setattr__(self, name, float(require_positive(name, getattr(self, name))))

    @property
    def limits(self) -> InputLimits:
        return InputLimits.symmetric((self.max_linear,) * 3 + (self.max_angular,) * 3)

    def _camera_twist(self, u, q):
        return np.broadcast_to(u, np.broadcast_shapes(u.shape, q.shape[:-1] + (6,))).copy()

    def _advance(self, q, u, dt):
        return np.broadcast_to(q, np.broadcast_shapes(q.shape[:-1], u.shape[:-1], np.shape(dt)) + (0,)).copy()

    def _camera_motion(self, u, q, dt):
        # a constant twist: the screw motion, exactly
        return point_motion(u, dt)
