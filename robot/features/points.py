"""Image points and their depths: the classical interaction matrix of a point (Chaumette & Hutchinson 2006, eq. (11)).

For a point ``P = (x, y, z)`` of the camera frame seen at ``X = f x / z``, ``Y = f y / z`` (units of
``f``), rigid motion ``dP/dt = -v - omega x P`` gives

    dX/dt = -f v_x / z + X v_z / z + X Y / f w_x - (f + X^2 / f) w_y + Y w_z
    dY/dt = -f v_y / z + Y v_z / z + (f + Y^2 / f) w_x - X Y / f w_y - X w_z
    dz/dt = -v_z + (X w_y - Y w_x) z / f

The paper's eq. (3)-(4) are its columns ``(v_y, v_z, w_x)``, the only ones a cart can drive.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from robot.checks import require_finite
from robot.features.base import Feature


class Points(Feature):
    """Points: ``s`` per point ``(X, Y)``, depth-like state the depth ``z`` (m, > 0)."""

    name: ClassVar[str] = "points"
    size: ClassVar[int] = 2
    depth_names: ClassVar[tuple[str, ...]] = ("z",)

    def interaction(self, s, depth, f: float = 1.0) -> np.ndarray:
        """``L`` of the module docstring, ``(..., 2n, 6)``; ``s`` ``(..., n, 2)``, ``depth`` ``(..., n, 1)`` or ``(..., n)``."""
        s, z = require_finite("s", s), require_finite("depth", depth)
        z = z[..., 0] if z.ndim == s.ndim else z
        X, Y = s[..., 0], s[..., 1]
        X, Y, z = np.broadcast_arrays(X, Y, z)
        L = np.zeros(X.shape + (2, 6))
        L[..., 0, 0], L[..., 0, 2] = -f / z, X / z
        L[..., 0, 3], L[..., 0, 4], L[..., 0, 5] = X * Y / f, -(f + X * X / f), Y
        L[..., 1, 1], L[..., 1, 2] = -f / z, Y / z
        L[..., 1, 3], L[..., 1, 4], L[..., 1, 5] = f + Y * Y / f, -X * Y / f, -X
        return L.reshape(L.shape[:-3] + (2 * L.shape[-3], 6))

    def rates(self, s, depth, twist, f):
        X, Y, z = s[..., 0], s[..., 1], depth[..., 0]
        vx, vy, vz, wx, wy, wz = (twist[..., k] for k in range(6))
        X_dot = -f / z * vx + X / z * vz + X * Y / f * wx - (f + X * X / f) * wy + Y * wz
        Y_dot = -f / z * vy + Y / z * vz + (f + Y * Y / f) * wx - X * Y / f * wy - X * wz
        z_dot = -vz + (X * wy - Y * wx) * z / f
        return np.stack([X_dot, Y_dot], axis=-1), z_dot[..., None]

    def check_depth(self, depth) -> None:
        z = require_finite("z", depth)
        if not (z > 0).all():
            bad = np.argwhere(~(z > 0))[0]
            raise ValueError(f"depth z must be > 0, got z[{', '.join(map(str, bad))}] = {z[tuple(bad)]}")

    @staticmethod
    def from_camera_points(P, f: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
        """``(s, depth)`` of camera-frame points ``P`` ``(..., n, 3)``: ``(f x / z, f y / z)`` and ``z``."""
        P = require_finite("P", P)
        z = P[..., 2:3]
        return f * P[..., :2] / z, z

    @staticmethod
    def to_camera_points(s, depth, f: float = 1.0) -> np.ndarray:
        """Camera-frame points ``(..., n, 3)`` of ``s`` ``(..., n, 2)`` and ``depth`` ``(..., n, 1)``."""
        s, z = np.asarray(s, dtype=float), np.asarray(depth, dtype=float)
        return np.concatenate([s * z / f, z], axis=-1)
