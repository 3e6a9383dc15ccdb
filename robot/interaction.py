"""Interaction matrix of eq. (3), depth row of eq. (4) and the right-hand side of eq. (5).

Every function works on one sample or on a leading batch axis.
"""

from __future__ import annotations

import numpy as np

from robot.geometry import PAPER_SIM_GEOMETRY, RobotGeometry, reduced_screw


def point_interaction_matrix(X, Y, z, f: float = 1.0) -> np.ndarray:
    """``L_(P)`` of eq. (3) for one point: shape ``X.shape + (2, 3)``, columns ``(V_yC, V_zC, Omega_xC)``."""
    X, Y, z = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (X, Y, z)))
    L = np.empty(X.shape + (2, 3))
    L[..., 0, 0] = 0.0
    L[..., 0, 1] = X / z
    L[..., 0, 2] = X * Y / f
    L[..., 1, 0] = -f / z
    L[..., 1, 1] = Y / z
    L[..., 1, 2] = f + Y * Y / f
    return L


def interaction_matrix(s, z, f: float = 1.0) -> np.ndarray:
    """``L_(s)`` of eq. (3) for n points stacked: ``(..., 2n, 3)``."""
    s, z = np.asarray(s, dtype=float), np.asarray(z, dtype=float)
    L = point_interaction_matrix(s[..., 0::2], s[..., 1::2], z, f)
    return L.reshape(L.shape[:-3] + (2 * L.shape[-3], 3))


def depth_row(Y, z, f: float = 1.0) -> np.ndarray:
    """``L_(z) = (0, -1, -z Y / f)``, the sign that eq. (4) uses.

    The sentence before eq. (4) prints ``+z Y / f``; rigid motion
    (``dp/dt = -V - Omega x p``) gives eq. (4) and so this sign.
    """
    Y, z = np.broadcast_arrays(np.asarray(Y, dtype=float), np.asarray(z, dtype=float))
    row = np.empty(Y.shape + (3,))
    row[..., 0] = 0.0
    row[..., 1] = -1.0
    row[..., 2] = -z * Y / f
    return row


def psi_dot(psi, qdot, theta, geometry: RobotGeometry = PAPER_SIM_GEOMETRY, f: float = 1.0) -> np.ndarray:
    """Right-hand side of eq. (4)-(5): ``d psi / dt = L_(psi) J_r(theta) qdot``.

    ``psi`` is ``(..., 3n)``, ``qdot`` ``(..., 3)``, ``theta`` ``(...)`` (broadcast together).
    """
    psi = np.asarray(psi, dtype=float)
    n = psi.shape[-1] // 3
    X, Y, z = psi[..., 0 : 2 * n : 2], psi[..., 1 : 2 * n : 2], psi[..., 2 * n :]
    screw = reduced_screw(theta, qdot, geometry)
    Vy, Vz, Wx = (screw[..., k : k + 1] for k in range(3))
    out = np.empty(np.broadcast_shapes(psi.shape, screw.shape[:-1] + (1,)))
    out[..., 0 : 2 * n : 2], out[..., 1 : 2 * n : 2], out[..., 2 * n :] = point_rates(X, Y, z, Vy, Vz, Wx, f)
    return out


def point_rates(X, Y, z, Vy, Vz, Wx, f: float = 1.0):
    """``(dX/dt, dY/dt, dz/dt)`` of eq. (3)-(4) for points ``(X, Y, z)`` under the camera screw ``(V_y, V_z,
    Omega_x)``: plain arithmetic, so numpy arrays and CasADi's symbols alike."""
    dX = X / z * Vz + X * Y / f * Wx
    dY = -f / z * Vy + Y / z * Vz + (f + Y * Y / f) * Wx
    dz = -Vz - z * Y / f * Wx
    return dX, dY, dz
