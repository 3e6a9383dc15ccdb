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

import numpy as np

from robot._checks import require_finite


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
    qdot = require_finite("qdot", qdot)
    if qdot.shape[-1] != 3:
        raise ValueError(f"qdot must have shape (..., 3) = (v, omega, varpi), got shape {qdot.shape}")
    new_pose = unicycle_arc(pose, qdot[..., 0], qdot[..., 1], tau)
    return new_pose, np.asarray(theta, dtype=float) + qdot[..., 2] * np.asarray(tau, dtype=float)
