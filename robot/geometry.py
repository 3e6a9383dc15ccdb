"""Geometry of the cart, pan-platform and camera, and the reduced Jacobian of eq. (1).

Frames (Fig. 1(a)), all right-handed, ``k`` the world's upward vertical:

- ``F_M``: robot reference point ``M``, ``x_M`` along the cart's heading ``phi``.
- ``F_P``: pan-platform centre ``P = M + D_x x_M``, ``x_P`` at angle ``theta``
  (the pan angle) from ``x_M``, ``y_P = k x x_P``.
- ``F_C``: camera centre ``C = P + C_x x_P + C_y y_P``; optical axis
  ``z_C = x_P``, ``y_C = y_P`` (horizontal), ``x_C = -k`` (vertical, down).

With these frames the camera's velocity, written in ``F_C``, is exactly
``(V_yC, V_zC, Omega_xC) = J_r(theta) (v, omega, varpi)`` of eq. (1); this
is checked in the tests by differentiating the camera pose numerically.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from robot.checks import reject_boolean_fields, require_finite


@dataclass(frozen=True)
class RobotGeometry:
    """Lengths of Fig. 1(a), in metres.

    Dx: distance from the robot reference point M to the pan centre P.
    Cx, Cy: coordinates of the camera centre C along x_P and y_P.
    camera_height: height of C above the floor (the camera moves in a horizontal plane).
    """

    Dx: float = 0.1
    Cx: float = 0.05
    Cy: float = 0.02
    camera_height: float = 0.5

    def __post_init__(self) -> None:
        reject_boolean_fields(self)
        for name in ("Dx", "Cx", "Cy", "camera_height"):
            value = getattr(self, name)
            if not isinstance(value, (int, float, np.floating, np.integer)) or not np.isfinite(value):
                raise ValueError(f"{name} must be a finite number, got {name} = {value!r}")
            object.__setattr__(self, name, float(value))


#: The robot of the paper-sim scenario (the paper does not give these values).
PAPER_SIM_GEOMETRY = RobotGeometry(Dx=0.1, Cx=0.05, Cy=0.02)


def reduced_jacobian(theta, geometry: RobotGeometry = PAPER_SIM_GEOMETRY) -> np.ndarray:
    """Reduced robot Jacobian ``J_r(theta)`` of eq. (1); shape ``theta.shape + (3, 3)``.

    Rows give ``(V_yC, V_zC, Omega_xC)``, columns multiply ``(v, omega, varpi)``.
    """
    if type(theta) is float and math.isfinite(theta):
        # One angle, the controller's case: the same entries from floats (math's sin and cos are numpy's).
        c, s = math.cos(theta), math.sin(theta)
        Dx, Cx, Cy = geometry.Dx, geometry.Cx, geometry.Cy
        return np.array(((-s, Dx * c + Cx, Cx), (c, Dx * s - Cy, -Cy), (0.0, -1.0, -1.0)))
    theta = require_finite("theta", theta)
    c, s = np.cos(theta), np.sin(theta)
    one = np.ones_like(theta)
    zero = np.zeros_like(theta)
    Dx, Cx, Cy = geometry.Dx, geometry.Cx, geometry.Cy
    rows = [
        [-s, Dx * c + Cx, Cx * one],
        [c, Dx * s - Cy, -Cy * one],
        [zero, -one, -one],
    ]
    return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)


def reduced_screw(theta, qdot, geometry: RobotGeometry = PAPER_SIM_GEOMETRY) -> np.ndarray:
    """``(V_yC, V_zC, Omega_xC) = J_r(theta) qdot`` of eq. (1), without forming ``J_r``; shape ``(..., 3)``.

    ``theta`` ``(...)`` and ``qdot`` ``(..., 3)`` broadcast together.
    """
    qdot = np.asarray(qdot, dtype=float)
    theta = np.asarray(theta, dtype=float)
    screw = screw_components(qdot[..., 0], qdot[..., 1], qdot[..., 2], theta, geometry.Dx, geometry.Cx, geometry.Cy,
                             np.sin, np.cos)
    return np.stack(np.broadcast_arrays(*screw), axis=-1)


def screw_components(v, w, p, theta, Dx, Cx, Cy, sin, cos):
    """``(V_yC, V_zC, Omega_xC)`` of eq. (1) from ``(v, omega, varpi)``, the math functions passed in
    (numpy here, CasADi's symbols in ``casadi-cvodes``)."""
    c, s = cos(theta), sin(theta)
    Vy = -s * v + (Dx * c + Cx) * w + Cx * p
    Vz = c * v + (Dx * s - Cy) * w - Cy * p
    return Vy, Vz, -(w + p)


def reduced_jacobian_inverse(theta, geometry: RobotGeometry = PAPER_SIM_GEOMETRY) -> np.ndarray:
    """Closed-form inverse of ``J_r(theta)`` of eq. (1), used by eq. (8).

    ``det J_r = D_x`` for every pan angle, so the inverse exists iff
    ``D_x != 0``; with ``D_x = 0`` the cart cannot produce a lateral camera
    velocity independently of its rotation, and visual servoing of eq. (8)
    is undefined.
    """
    if geometry.Dx == 0.0:
        raise ValueError("Dx must be nonzero for J_r to be invertible (det J_r = Dx), got Dx = 0.0")
    Dx, Cx, Cy = geometry.Dx, geometry.Cx, geometry.Cy
    if type(theta) is float and math.isfinite(theta):
        c, s = math.cos(theta), math.sin(theta)  # one angle: the entries below from floats
        return np.array(((-Dx * s, Dx * c, -Dx * (Cy * c + Cx * s)), (c, s, Cx * c - Cy * s),
                         (-c, -s, -Dx + Cy * s - Cx * c))) / Dx
    theta = require_finite("theta", theta)
    c, s = np.cos(theta), np.sin(theta)
    # adj(J_r) / det(J_r), cofactors worked out by hand; J_r @ inverse = I is tested.
    inv = np.empty(np.shape(theta) + (3, 3))
    inv[..., 0, 0] = -Dx * s
    inv[..., 0, 1] = Dx * c
    inv[..., 0, 2] = -Dx * (Cy * c + Cx * s)
    inv[..., 1, 0] = c
    inv[..., 1, 1] = s
    inv[..., 1, 2] = Cx * c - Cy * s
    inv[..., 2, 0] = -c
    inv[..., 2, 1] = -s
    inv[..., 2, 2] = -Dx + Cy * s - Cx * c
    return inv / Dx
