"""Exact motion of the cart and pan-platform over one period with held ``(v, omega, varpi)``.

The cart is a unicycle: over ``tau`` with constant ``v`` and ``omega`` the
reference point M moves along a circular arc (a segment when ``omega = 0``).
Writing the chord with ``sinc`` keeps the formula exact and finite at and
near ``omega = 0``:

    x(tau) = x + v tau sinc(omega tau / 2) cos(phi + omega tau / 2)
    y(tau) = y + v tau sinc(omega tau / 2) sin(phi + omega tau / 2)
    phi(tau) = phi + omega tau,     theta(tau) = theta + varpi tau

with ``sinc(u) = sin(u) / u``.
"""

from __future__ import annotations

import math

import numpy as np

from robot import formulas
from robot.checks import require_finite


def sinc(u):
    """``sin(u) / u`` with its limit 1 at 0, as numpy's library ``np.sinc(u / pi)`` evaluates it.

    The simulated robot's true motion goes through numpy's library sinc on purpose: an evaluation
    independent of the model's :func:`robot.formulas.sinc` (which the estimators and the obstacle
    tracker use), so that the tests' references do not share the code they check. The two differ
    by an ulp or two for ``|u| <= 1``.
    """
    return np.sinc(np.asarray(u) / np.pi)


def _sinc_as_numpy(u: float) -> float:
    """:func:`sinc` on one Python float with numpy's rounding: its argument rescaled, ``pi (u / pi)``."""
    return formulas.sinc(math.pi * (u / math.pi))


def unicycle_arc(pose, v, omega, tau) -> np.ndarray:
    """Pose ``(x, y, phi)`` after ``tau`` seconds at constant ``(v, omega)``; batched over a leading axis."""
    pose = require_finite("pose", pose)
    if pose.shape[-1] != 3:
        raise ValueError(f"pose must have shape (..., 3) = (x, y, heading), got shape {pose.shape}")
    v, omega, tau = (require_finite(n, a) for n, a in (("v", v), ("omega", omega), ("tau", tau)))
    return np.stack(formulas.arc(pose[..., 0], pose[..., 1], pose[..., 2], v, omega, tau, np.sin, np.cos, sinc), axis=-1)


def move(pose, theta, qdot, tau) -> tuple[np.ndarray, np.ndarray]:
    """Robot pose and pan angle after ``tau`` with held ``qdot = (v, omega, varpi)``."""
    one = _move_one(pose, theta, qdot, tau)
    if one is not None:
        return one
    qdot = require_finite("qdot", qdot)
    if qdot.shape[-1] != 3:
        raise ValueError(f"qdot must have shape (..., 3) = (v, omega, varpi), got shape {qdot.shape}")
    new_pose = unicycle_arc(pose, qdot[..., 0], qdot[..., 1], tau)
    return new_pose, np.asarray(theta, dtype=float) + qdot[..., 2] * np.asarray(tau, dtype=float)


def _move_one(pose, theta, qdot, tau):
    """:func:`move` of one finite pose (the simulator's case) on Python floats, through the same
    :func:`robot.formulas.arc` and numpy's rounding of :func:`sinc`; ``None`` for anything else."""
    if not (type(pose) is np.ndarray and pose.shape == (3,) and pose.dtype == np.float64 and type(qdot) is np.ndarray
            and qdot.shape == (3,) and qdot.dtype == np.float64 and type(theta) is float and type(tau) is float):
        return None
    (x, y, phi), (v, omega, varpi) = pose.tolist(), qdot.tolist()
    if not math.isfinite(x + y + phi + v + omega + varpi + theta + tau):
        return None  # the checked path names the bad entry
    new_pose = np.array(formulas.arc(x, y, phi, v, omega, tau, math.sin, math.cos, _sinc_as_numpy))
    return new_pose, np.float64(theta + varpi * tau)
