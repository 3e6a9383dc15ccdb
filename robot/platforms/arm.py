"""An eye-in-hand arm: joint velocities in, the camera at the flange (or a fixed hand-eye transform).

The kinematics come from Peter Corke's Robotics Toolbox for Python (``roboticstoolbox-python``,
``pip install "visloss[arm]"``), imported only when an arm is built: the camera's twist is the
end-effector Jacobian in the end-effector frame, ``nu_e = J_e(q) qdot`` (``Robot.jacobe``), carried
to the camera frame ``c`` by the adjoint of the hand-eye transform ``T_ec``:

    nu_c = Ad(T_ec^-1) nu_e,   Ad(T_ec^-1) = [[R^T, -R^T [p]_x], [0, R^T]],   T_ec = (R, p).

The twist changes with ``q`` inside a period, but with the joint rates held the arm ends the period
exactly at ``q + qdot dt``: the camera's displacement ``inv(T(q + qdot dt)) T(q)`` (forward kinematics
``T = fkine(q) T_ec``) is exact, and so is the flow of a static scene's features.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from robot.checks import require_finite
from robot.platforms.base import InputLimits, Platform
from robot.platforms.rigid_motion import cross_matrix


def _toolbox():
    try:
        return importlib.import_module("roboticstoolbox")
    except ImportError as exc:
        raise ImportError("an arm platform needs roboticstoolbox-python: pip install \"visloss[arm]\"") from exc


def hand_eye_adjoint(hand_eye) -> np.ndarray:
    """``Ad(T_ec^-1)`` (6x6) of the module docstring, which maps a twist of the end-effector frame to the camera's."""
    T = require_finite("hand_eye", hand_eye)
    if T.shape != (4, 4) or not np.allclose(T[3], (0.0, 0.0, 0.0, 1.0)):
        raise ValueError(f"hand_eye must be a 4x4 homogeneous transform, got shape {T.shape}")
    R, p = T[:3, :3], T[:3, 3]
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-9) or np.linalg.det(R) <= 0:
        raise ValueError("hand_eye's rotation (its upper-left 3x3 block) must be orthonormal with det +1")
    Ad = np.zeros((6, 6))
    Ad[:3, :3] = Ad[3:, 3:] = R.T
    Ad[:3, 3:] = -R.T @ cross_matrix(p)
    return Ad


@dataclass(frozen=True)
class Arm(Platform):
    """A serial arm of the Robotics Toolbox (``model``, a name in ``roboticstoolbox.models``, default the
    Franka Panda) with the camera at its end effector: ``u`` the joint velocities, ``q`` the joint angles."""

    name: ClassVar[str] = "panda"
    inputs: ClassVar[tuple[str, ...]] = tuple(f"qdot_{i} [rad/s]" for i in range(1, 8))
    configuration: ClassVar[tuple[str, ...]] = tuple(f"q_{i} [rad]" for i in range(1, 8))

    model: str = "Panda"
    hand_eye: Any = None
    _robot: Any = field(init=False, repr=False, compare=False)
    _adjoint: np.ndarray = field(init=False, repr=False, compare=False)
    _hand_eye: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        models = _toolbox().models
        if not isinstance(self.model, str) or not hasattr(models, self.model):
            raise ValueError(f"model must name a roboticstoolbox model, got model = {self.model!r}")
        robot = getattr(models, self.model)()
        if robot.n != len(self.inputs):
            raise ValueError(f"model {self.model!r} has {robot.n} joints; platform {self.name!r} declares "
                             f"{len(self.inputs)}: subclass Arm with inputs and configuration of that size")
        object.__setattr__(self, "_robot", robot)
        hand_eye = np.eye(4) if self.hand_eye is None else np.asarray(self.hand_eye, dtype=float)
        object.__setattr__(self, "_adjoint", hand_eye_adjoint(hand_eye))
        object.__setattr__(self, "_hand_eye", hand_eye)

    @property
    def robot(self):
        """The toolbox's robot object (its ``fkine``, ``jacobe``, ``qr`` and the rest)."""
        return self._robot

    @property
    def limits(self) -> InputLimits:
        return InputLimits.symmetric(np.asarray(self._robot.qdlim, dtype=float)[: self._robot.n])

    def jacobian(self, q) -> np.ndarray:
        """The camera Jacobian ``Ad(T_ec^-1) J_e(q)``, ``q.shape[:-1] + (6, n)``."""
        q = require_finite("q", q)
        flat = q.reshape(-1, q.shape[-1])
        J = np.stack([self._adjoint @ self._robot.jacobe(row) for row in flat])
        return J.reshape(q.shape[:-1] + J.shape[-2:])

    def camera_pose(self, q) -> np.ndarray:
        """The camera's pose in the robot's base frame, ``fkine(q) T_ec``: ``q.shape[:-1] + (4, 4)``."""
        q = require_finite("q", q)
        flat = q.reshape(-1, q.shape[-1])
        T = np.stack([np.asarray(self._robot.fkine(row).A) @ self._hand_eye for row in flat])
        return T.reshape(q.shape[:-1] + (4, 4))

    def _camera_motion(self, u, q, dt):
        # joints at constant rates end exactly at q + u dt; a static scene's features depend on the relative
        # pose only, inv(T(q + u dt)) T(q), not on the path between
        u, q = np.broadcast_arrays(u, q)
        relative = np.linalg.inv(self.camera_pose(self._advance(q, u, dt))) @ self.camera_pose(q)
        return relative[..., :3, :3], relative[..., :3, 3]

    def _camera_twist(self, u, q):
        u, q = np.broadcast_arrays(u, q)
        return np.einsum("...ij,...j->...i", self.jacobian(q), u)

    def _advance(self, q, u, dt):
        # joint velocities held: each joint turns at a constant rate
        return q + u * np.asarray(dt)[..., None]
