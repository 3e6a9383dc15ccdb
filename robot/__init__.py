"""Robot model of Folio & Cadenat (IROS 2008): cart, pan-platform, camera and landmark geometry."""

from robot.camera import PinholeCamera
from robot.geometry import PAPER_SIM_GEOMETRY, RobotGeometry, reduced_jacobian, reduced_jacobian_inverse, reduced_screw
from robot.interaction import depth_row, interaction_matrix, point_interaction_matrix, psi_dot
from robot.kinematics import move, sinc, unicycle_arc
from robot.landmark import (
    Landmark,
    backproject,
    camera_coordinates,
    camera_frame,
    geometric_flow,
    join_psi,
    project,
    split_psi,
)

__all__ = [
    "PAPER_SIM_GEOMETRY",
    "Landmark",
    "PinholeCamera",
    "RobotGeometry",
    "backproject",
    "camera_coordinates",
    "camera_frame",
    "depth_row",
    "geometric_flow",
    "interaction_matrix",
    "join_psi",
    "move",
    "point_interaction_matrix",
    "project",
    "psi_dot",
    "reduced_jacobian",
    "reduced_jacobian_inverse",
    "reduced_screw",
    "sinc",
    "split_psi",
    "unicycle_arc",
]
