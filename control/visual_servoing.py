"""Image-based visual servoing of the camera, eqs. (7)-(9)."""

from __future__ import annotations

import numpy as np

from robot.geometry import RobotGeometry, reduced_jacobian_inverse
from robot.interaction import interaction_matrix


def desired_interaction_pinv(s_star, z_star, f: float) -> np.ndarray:
    """``L_(s*)^+``: pseudo-inverse of eq. (3) at the desired features and depths, ``(3, 2n)``."""
    return np.linalg.pinv(interaction_matrix(s_star, z_star, f))


def task_error(s, s_star, L_star_pinv) -> np.ndarray:
    """``e_VS = L_(s*)^+ (s - s*)``, eq. (7)."""
    return L_star_pinv @ (np.asarray(s, dtype=float) - np.asarray(s_star, dtype=float))


def visual_servoing_velocity(s, s_star, L_star_pinv, theta: float, geometry: RobotGeometry, gain: float) -> np.ndarray:
    """``qdot_(s) = J_r^{-1} (-lambda_VS) L_(s*)^+ (s - s*)``, eq. (8); with estimated ``s~`` it is ``qdot_(s~)``."""
    return reduced_jacobian_inverse(theta, geometry) @ (-gain * task_error(s, s_star, L_star_pinv))


def blend_visual_servoing(q_measured, q_estimated, mu_occ: float) -> np.ndarray:
    """``qdot_VS = (1 - mu_occ) qdot_(s) + mu_occ qdot_(s~)``, eq. (9)."""
    return (1.0 - mu_occ) * np.asarray(q_measured) + mu_occ * np.asarray(q_estimated)
