"""Obstacle avoidance with a rotative potential field, eqs. (10)-(13)."""

from __future__ import annotations

import math

import numpy as np

from robot.geometry import RobotGeometry, reduced_jacobian
from robot.interaction import point_interaction_matrix


def rotative_potential(d: float, d_plus: float, k1: float, k2: float) -> float:
    """``U(d) = k1/2 (1/d - 1/d+)^2 + k2/2 (d - d+)^2`` for ``d <= d+``, else 0 (Sec. III-C)."""
    if d > d_plus:
        return 0.0
    return 0.5 * k1 * (1.0 / d - 1.0 / d_plus) ** 2 + 0.5 * k2 * (d - d_plus) ** 2


def repulsive_force(d: float, d_plus: float, k1: float, k2: float) -> float:
    """Modulus ``F = -dU/dd = k1 (1/d - 1/d+) / d^2 + k2 (d+ - d)`` (>= 0), Sec. III-C."""
    if d > d_plus:
        return 0.0
    if d <= 0.0:
        raise ValueError(f"d_coll must be > 0 for the potential, got d_coll = {d!r} (the robot touches the obstacle)")
    return k1 * (1.0 / d - 1.0 / d_plus) / (d * d) + k2 * (d_plus - d)


def force_direction(alpha: float, d: float, d0: float, sense: int = 1) -> float:
    """``beta = alpha - (pi / (2 d0)) d + pi/2`` wrt ``F_M`` (Sec. III-C), mirrored for ``sense = -1``.

    ``alpha`` is the obstacle's tangent with its normal ``alpha + pi/2``
    pointing at the robot: ``beta`` is that normal at ``d = 0``, the tangent
    at ``d0`` and turns towards the obstacle beyond. ``sense = -1`` goes round
    the other way (tangent ``alpha + pi``), so the robot can keep its
    direction of travel.
    """
    if sense == 1:
        return alpha - math.pi / (2.0 * d0) * d + math.pi / 2.0
    normal = alpha + math.pi / 2.0
    return normal + math.pi / (2.0 * d0) * d


def base_avoidance_velocity(F: float, beta: float, kv: float, kw: float, Dx: float) -> np.ndarray:
    """``(v_coll, omega_coll) = (k_v F cos(beta), k_omega / D_x F sin(beta))``, eq. (10)."""
    return np.array([kv * F * math.cos(beta), kw / Dx * F * math.sin(beta)])


def pan_tracking_velocity(Y_gc: float, Y_gc_star: float, z_gc: float, q_mb, theta: float,
                          geometry: RobotGeometry, f: float, gain: float, guard: float = 1e-3) -> tuple[float, bool]:
    """``varpi_coll = -(lambda_gc e_gc + L_(Y_gc) J_mb qdot_mb) / (L_(Y_gc) J_varpi)``, eq. (11).

    With an estimated ``Y_gc`` it is eq. (12). ``L_(Y_gc)`` is the second row of
    eq. (3). Where ``|L J_varpi| < guard`` the denominator is held at
    ``guard`` with its sign; returns the rate and whether the guard acted.
    """
    if type(Y_gc) is float and type(z_gc) is float:
        L = np.array((-f / z_gc, Y_gc / z_gc, f + Y_gc * Y_gc / f))  # row 2 of point_interaction_matrix
    else:
        L = point_interaction_matrix(0.0, Y_gc, z_gc, f)[1]
    J = reduced_jacobian(theta, geometry)
    J_mb, J_pan = J[:, :2], J[:, 2]
    denom = float(L @ J_pan)
    guarded = abs(denom) < guard
    if guarded:
        denom = math.copysign(guard, denom if denom != 0 else 1.0)
    return -(gain * (Y_gc - Y_gc_star) + float(L @ J_mb @ np.asarray(q_mb, dtype=float))) / denom, guarded


def avoidance_velocity(v_coll: float, w_coll: float, pan_measured: float, pan_estimated: float, mu_occ: float) -> np.ndarray:
    """``qdot_coll = (v_coll, omega_coll, (1 - mu_occ) varpi_coll + mu_occ varpi~_coll)``, eq. (13)."""
    return np.array([v_coll, w_coll, (1.0 - mu_occ) * pan_measured + mu_occ * pan_estimated])
