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

from robot.checks import require_finite


def sinc(u):
    """``sin(u) / u`` with its limit 1 at 0 (numpy's ``sinc`` is normalized by pi)."""
    return np.sinc(np.asarray(u) / np.pi)


def unicycle_arc(pose, v, omega, tau) -> np.ndarray:
    """Pose ``(x, y, phi)`` after ``tau`` seconds at constant ``(v, omega)``; batched over a leading axis."""
    pose = require_finite("pose", pose)
    if pose.shape[-1] != 3:
        raise ValueError(f"pose must have shape (..., 3) = (x, y, heading), got shape {pose.shape}")
    v, omega, tau = (require_finite(n, a) for n, a in (("v", v), ("omega", omega), ("tau", tau)))
    half = 0.5 * omega * tau
    chord = v * tau * sinc(half)
    mid = pose[..., 2] + half
    return np.stack(
        [pose[..., 0] + chord * np.cos(mid), pose[..., 1] + chord * np.sin(mid), pose[..., 2] + omega * tau],
        axis=-1,
    )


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


_EPS = float(np.finfo(float).eps)


def _move_one(pose, theta, qdot, tau):
    """:func:`move` of one finite pose (the simulator's case) on Python floats, the same operations
    (``sinc`` as numpy's: ``y = pi (u / pi)``, ``eps`` for 0); ``None`` for anything else."""
    if not (type(pose) is np.ndarray and pose.shape == (3,) and pose.dtype == np.float64 and type(qdot) is np.ndarray
            and qdot.shape == (3,) and qdot.dtype == np.float64 and type(theta) is float and type(tau) is float):
        return None
    (x, y, phi), (v, omega, varpi) = pose.tolist(), qdot.tolist()
    if not math.isfinite(x + y + phi + v + omega + varpi + theta + tau):
        return None  # the checked path names the bad entry
    half = 0.5 * omega * tau
    u = math.pi * (half / math.pi)
    u = u if u != 0.0 else _EPS
    chord = v * tau * (math.sin(u) / u)
    mid = phi + half
    new_pose = np.array((x + chord * math.cos(mid), y + chord * math.sin(mid), phi + omega * tau))
    return new_pose, np.float64(theta + varpi * tau)
