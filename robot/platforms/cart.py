"""The paper's cart: a unicycle carrying a camera on a pan platform (``cart-pan``) or fixed (``cart-fixed``).

The cart's camera can only translate in its horizontal plane and turn about its vertical axis: its
twist is ``(0, V_yC, V_zC, Omega_xC, 0, 0)`` with ``(V_yC, V_zC, Omega_xC) = J_r(theta) qdot`` of
eq. (1) (:func:`robot.geometry.reduced_screw`). Without a pan motor the camera keeps the mounting
angle ``theta`` and the input is ``(v, omega)``: the pan model with ``varpi = 0``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from robot import formulas
from robot.checks import reject_boolean_fields, require_finite, require_positive
from robot.geometry import PAPER_SIM_GEOMETRY, RobotGeometry, reduced_screw
from robot.platforms.base import InputLimits, Platform


def planar_twist(screw) -> np.ndarray:
    """The 6-dof twist ``(0, V_yC, V_zC, Omega_xC, 0, 0)`` of the reduced screw ``(V_yC, V_zC, Omega_xC)`` of eq. (1)."""
    screw = np.asarray(screw, dtype=float)
    twist = np.zeros(screw.shape[:-1] + (6,))
    twist[..., 1:4] = screw
    return twist


def cart_camera_motion(u, theta, dt, geometry: RobotGeometry) -> tuple[np.ndarray, np.ndarray]:
    """The cart camera's exact displacement over ``dt`` with ``(v, omega, varpi)`` held from the pan angle ``theta``,
    as the point map ``P -> R P + p`` of camera coordinates (module :mod:`robot.geometry`'s frames).

    In the floor plane, as complex numbers, a point's horizontal camera coordinates ``w = z + i y`` and the camera
    centre ``C = M + D_x e^{i phi} + e^{i (phi + theta)} (C_x + i C_y)`` give ``w_1 = e^{-i Delta} w_0 +
    e^{-i alpha_1} (C_0 - C_1)``, with the camera's heading ``alpha = phi + theta``, ``Delta = (omega + varpi) dt``
    and ``M`` moving along the unicycle arc (:func:`robot.formulas.arc`); the vertical ``x`` does not change.
    """
    u, theta, dt = (np.asarray(a, dtype=float) for a in (u, theta, dt))
    v, w, pan = u[..., 0], u[..., 1], u[..., 2]
    zero = np.zeros(np.broadcast_shapes(v.shape, theta.shape, dt.shape))
    x1, y1, phi1 = formulas.arc(zero, zero, zero, v, w, dt, np.sin, np.cos,
                                lambda a: formulas.sinc(a, np.sin, np.where))
    theta1 = theta + pan * dt
    mount = geometry.Cx + 1j * geometry.Cy
    C0 = geometry.Dx + np.exp(1j * theta) * mount
    C1 = x1 + 1j * y1 + geometry.Dx * np.exp(1j * phi1) + np.exp(1j * (phi1 + theta1)) * mount
    offset = np.exp(-1j * (phi1 + theta1)) * (C0 - C1)
    delta = (w + pan) * dt
    c, s = np.cos(delta) + zero, np.sin(delta) + zero
    R = np.zeros(zero.shape + (3, 3))
    R[..., 0, 0] = 1.0
    R[..., 1, 1], R[..., 1, 2], R[..., 2, 1], R[..., 2, 2] = c, -s, s, c
    return R, np.stack([zero, offset.imag, offset.real], axis=-1)


def _check_speeds(max_speeds, inputs: str) -> None:
    """``max_speeds`` holds one bound > 0 per input of ``inputs``, or a ``ValueError`` naming it."""
    speeds = require_positive("max_speeds", max_speeds)
    if speeds.shape != (inputs.count(",") + 1,):
        raise ValueError(f"max_speeds must hold one value per input {inputs}, got max_speeds = {max_speeds!r}")


@dataclass(frozen=True)
class CartPan(Platform):
    """The paper's robot: ``u = (v, omega, varpi)``, ``q = (theta,)`` the pan angle; twist from eq. (1).

    The default speed bounds are those of the simulated robot (``robot.sim.platform.PlatformLimits``).
    """

    name: ClassVar[str] = "cart-pan"
    inputs: ClassVar[tuple[str, ...]] = ("v [m/s]", "omega [rad/s]", "varpi [rad/s]")
    configuration: ClassVar[tuple[str, ...]] = ("theta [rad]",)

    geometry: RobotGeometry = PAPER_SIM_GEOMETRY
    max_speeds: tuple[float, float, float] = (0.6, 1.2, 2.0)

    def __post_init__(self) -> None:
        reject_boolean_fields(self)
        if not isinstance(self.geometry, RobotGeometry):
            raise ValueError(f"geometry must be a RobotGeometry, got geometry = {self.geometry!r}")
        _check_speeds(self.max_speeds, "(v, omega, varpi)")
        object.__setattr__(self, "max_speeds", tuple(float(s) for s in self.max_speeds))

    @property
    def limits(self) -> InputLimits:
        return InputLimits.symmetric(self.max_speeds)

    def _camera_twist(self, u, q):
        return planar_twist(reduced_screw(q[..., 0], u, self.geometry))

    def _camera_motion(self, u, q, dt):
        return cart_camera_motion(u, q[..., 0], dt, self.geometry)

    def _advance(self, q, u, dt):
        # theta(t) = theta_k + varpi t, the pan motion of eq. (5)
        return q + (u[..., 2] * dt)[..., None]


@dataclass(frozen=True)
class CartFixed(Platform):
    """The cart with the camera fixed at the angle ``theta`` (rad) from the heading: ``u = (v, omega)``, no
    configuration; exactly :class:`CartPan` with ``varpi = 0`` and the pan angle held at ``theta``."""

    name: ClassVar[str] = "cart-fixed"
    inputs: ClassVar[tuple[str, ...]] = ("v [m/s]", "omega [rad/s]")
    configuration: ClassVar[tuple[str, ...]] = ()

    geometry: RobotGeometry = PAPER_SIM_GEOMETRY
    theta: float = 0.0
    max_speeds: tuple[float, float] = (0.6, 1.2)

    def __post_init__(self) -> None:
        reject_boolean_fields(self)
        if not isinstance(self.geometry, RobotGeometry):
            raise ValueError(f"geometry must be a RobotGeometry, got geometry = {self.geometry!r}")
        object.__setattr__(self, "theta", float(require_finite("theta", self.theta)))
        _check_speeds(self.max_speeds, "(v, omega)")
        object.__setattr__(self, "max_speeds", tuple(float(s) for s in self.max_speeds))

    @property
    def limits(self) -> InputLimits:
        return InputLimits.symmetric(self.max_speeds)

    def pan_input(self, u) -> np.ndarray:
        """``(v, omega, 0)``: this cart's input as the pan cart's, with ``varpi = 0``."""
        u = np.asarray(u, dtype=float)
        return np.concatenate([u, np.zeros(u.shape[:-1] + (1,))], axis=-1)

    def _camera_twist(self, u, q):
        return planar_twist(reduced_screw(np.full(u.shape[:-1], self.theta), self.pan_input(u), self.geometry))

    def _camera_motion(self, u, q, dt):
        return cart_camera_motion(self.pan_input(u), self.theta, dt, self.geometry)

    def _advance(self, q, u, dt):
        return np.broadcast_to(q, np.broadcast_shapes(q.shape[:-1], u.shape[:-1], np.shape(dt)) + (0,)).copy()
