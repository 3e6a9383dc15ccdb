"""A landmark of n 3-D points and its projection into the paper's features ``(s, z)``.

World frame: ``(x, y)`` horizontal, third coordinate the height above the
floor. For a robot pose ``(x, y, phi)`` and pan angle ``theta``, the camera
frame is the one of :mod:`robot.geometry` (``z_C`` along the pan direction
``phi + theta``, ``y_C`` to its left, ``x_C`` down). A point at camera
coordinates ``(x_c, y_c, z_c)`` has features ``X = f x_c / z_c``,
``Y = f y_c / z_c`` and depth ``z = z_c`` (eq. (3)).

Projecting after the exact motion of :mod:`robot.kinematics` is a ground
truth for propagation that never uses eq. (4): see :func:`geometric_flow`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from robot.checks import require_finite, require_positive
from robot.fiducial import Marker
from robot.geometry import PAPER_SIM_GEOMETRY, RobotGeometry
from robot.kinematics import move


@dataclass(frozen=True)
class Landmark:
    """n >= 1 points, array of shape ``(n, 3)``: world ``x``, ``y`` and height.

    marker: the fiducial the points are the corners of (:mod:`robot.fiducial`), or ``None`` (discs); with
    one, the 4 points are its outer corners in ArUco's order, a vertical square of side ``marker.size``.
    """

    points: np.ndarray
    marker: Marker | None = None

    def __post_init__(self) -> None:
        pts = require_finite("points", self.points)
        if pts.ndim != 2 or pts.shape[1] != 3 or pts.shape[0] < 1:
            raise ValueError(f"points must have shape (n, 3) with n >= 1, got shape {pts.shape}")
        pts = pts.copy()
        pts.flags.writeable = False
        object.__setattr__(self, "points", pts)
        if self.marker is not None:
            _check_marker_corners(pts, self.marker)

    @property
    def n(self) -> int:
        return self.points.shape[0]

    @classmethod
    def grid(cls, center, width: float, height: float, rows: int, cols: int, normal_angle: float) -> "Landmark":
        """A planar ``rows x cols`` grid on a vertical plane through ``center`` facing ``normal_angle``."""
        center = require_finite("center", center)
        t = np.array([-np.sin(normal_angle), np.cos(normal_angle)])
        us = np.linspace(-0.5, 0.5, cols) * width if cols > 1 else np.zeros(1)
        hs = np.linspace(-0.5, 0.5, rows) * height if rows > 1 else np.zeros(1)
        pts = [[center[0] + u * t[0], center[1] + u * t[1], center[2] + h] for h in hs for u in us]
        return cls(np.array(pts))

    @classmethod
    def of_marker(cls, center, normal_angle: float, marker: Marker) -> "Landmark":
        """The outer corners of ``marker`` (top-left, top-right, bottom-right, bottom-left, as seen facing it) on
        a vertical plane through ``center`` facing ``normal_angle``: :meth:`grid`'s 2 x 2 points, reordered."""
        g = cls.grid(center, marker.size, marker.size, 2, 2, normal_angle).points  # bottom row first, left to right
        return cls(g[[2, 3, 1, 0]], marker)


def _check_marker_corners(pts: np.ndarray, marker: Marker) -> None:
    """The points of a marker's landmark are its corners: 4 of them, a vertical square of side ``marker.size``."""
    if pts.shape[0] != 4:
        raise ValueError(f"a marker's landmark has its 4 corners as points, got {pts.shape[0]} points")
    tl, tr, br, bl = pts
    tol = 1e-6 * max(1.0, marker.size)
    side = float(np.linalg.norm(tr[:2] - tl[:2]))
    square = (abs(tl[2] - tr[2]) < tol and abs(bl[2] - br[2]) < tol and abs(tl[2] - bl[2] - marker.size) < tol
              and np.allclose(tl[:2], bl[:2], atol=tol) and np.allclose(tr[:2], br[:2], atol=tol)
              and abs(side - marker.size) < tol)
    if not square:
        raise ValueError(f"a marker's points must be its corners (top-left, top-right, bottom-right, bottom-left), "
                         f"a vertical square of side size = {marker.size:g} m, got {pts.round(4).tolist()}")


def camera_frame(pose, theta, geometry: RobotGeometry = PAPER_SIM_GEOMETRY):
    """Camera centre ``(..., 3)`` and the horizontal axes ``z_C``, ``y_C`` ``(..., 2)`` in the world."""
    if type(pose) is np.ndarray and pose.shape == (3,) and pose.dtype == np.float64 and type(theta) is float:
        # One pose, the closed loop's case: on Python floats, numpy's per-call cost dominating there.
        x, y, phi = pose.tolist()
        if math.isfinite(x + y + phi + theta):
            cx, cy, cp, sp = camera_position(x, y, phi, theta, geometry, math.sin, math.cos)
            return np.array((cx, cy, geometry.camera_height)), np.array((cp, sp)), np.array((-sp, cp))
    pose = require_finite("pose", pose)
    if pose.shape[-1] != 3:
        raise ValueError(f"pose must have shape (..., 3) = (x, y, heading), got shape {pose.shape}")
    theta = require_finite("theta", theta)
    cx, cy, cp, sp = camera_position(pose[..., 0], pose[..., 1], pose[..., 2], theta, geometry, np.sin, np.cos)
    z_c = np.empty(np.shape(cp) + (2,))
    z_c[..., 0], z_c[..., 1] = cp, sp
    y_c = np.empty_like(z_c)
    y_c[..., 0], y_c[..., 1] = -sp, cp
    centre = np.empty(np.shape(cp) + (3,))
    centre[..., 0], centre[..., 1], centre[..., 2] = cx, cy, geometry.camera_height
    return centre, z_c, y_c


def camera_position(x, y, phi, theta, geometry: RobotGeometry, sin, cos):
    """Horizontal position ``(c_x, c_y)`` of the camera centre and ``(cos, sin)`` of the pan direction
    ``phi + theta``, for a cart at ``(x, y, phi)``: the frames of :mod:`robot.geometry`."""
    pan = phi + theta
    cp, sp = cos(pan), sin(pan)
    cx = x + geometry.Dx * cos(phi) + geometry.Cx * cp - geometry.Cy * sp
    cy = y + geometry.Dx * sin(phi) + geometry.Cx * sp + geometry.Cy * cp
    return cx, cy, cp, sp


def camera_coordinates(points, pose, theta, geometry: RobotGeometry = PAPER_SIM_GEOMETRY) -> np.ndarray:
    """World points ``(n, 3)`` (or one set per pose, ``(..., n, 3)``) in the camera frame, as ``(x_c, y_c, z_c)``."""
    return frame_coordinates(require_finite("points", points), camera_frame(pose, theta, geometry))


def frame_coordinates(points: np.ndarray, frame) -> np.ndarray:
    """:func:`camera_coordinates` of checked float ``points`` from a :func:`camera_frame` already computed."""
    centre, z_c, y_c = frame
    d = points - centre[..., None, :]
    out = np.empty(d.shape)  # filled column by column: np.stack's checks cost more than the copies
    np.negative(d[..., 2], out=out[..., 0])
    out[..., 1] = np.einsum("...nk,...k->...n", d[..., :2], y_c)
    out[..., 2] = np.einsum("...nk,...k->...n", d[..., :2], z_c)
    return out


def project(points, pose, theta, geometry: RobotGeometry = PAPER_SIM_GEOMETRY, f: float = 1.0):
    """Features ``s = [X1, Y1, ..., Xn, Yn]`` ``(..., 2n)`` and depths ``z`` ``(..., n)`` of world points.

    Points at or behind the camera have no projection: they raise, naming the point.
    """
    cam = camera_coordinates(points, pose, theta, geometry)
    require_positive("z (depth of the projected points)", cam[..., 2])
    return image_features(cam, f), cam[..., 2]


def image_features(cam: np.ndarray, f: float = 1.0) -> np.ndarray:
    """Features ``s = [X1, Y1, ...]`` ``(..., 2n)`` of camera coordinates ``cam`` ``(..., n, 3)``, eq. (3):
    ``X = f x_c / z_c``, ``Y = f y_c / z_c``. Not checked: a depth at or behind the camera gives inf, nan
    or a mirrored point (:func:`project` raises instead)."""
    z = cam[..., 2]
    s = np.empty(z.shape[:-1] + (2 * z.shape[-1],))
    s[..., 0::2] = f * cam[..., 0] / z
    s[..., 1::2] = f * cam[..., 1] / z
    return s


def backproject(s, z, pose, theta, geometry: RobotGeometry = PAPER_SIM_GEOMETRY, f: float = 1.0) -> np.ndarray:
    """World points ``(..., n, 3)`` whose projection from ``(pose, theta)`` is ``(s, z)``."""
    s, z = require_finite("s", s), require_positive("z", z)
    centre, z_c, y_c = camera_frame(pose, theta, geometry)
    x_cam = s[..., 0::2] * z / f
    y_cam = s[..., 1::2] * z / f
    xy = centre[..., None, :2] + y_cam[..., None] * y_c[..., None, :] + z[..., None] * z_c[..., None, :]
    height = centre[..., None, 2] - x_cam
    return np.concatenate([xy, height[..., None]], axis=-1)


def split_psi(psi):
    """``psi = [X1, Y1, ..., Xn, Yn, z1, ..., zn]`` into ``(s, z)``; works on a leading batch axis."""
    psi = np.asarray(psi, dtype=float)
    n = psi.shape[-1] // 3
    return psi[..., : 2 * n], psi[..., 2 * n :]


def join_psi(s, z) -> np.ndarray:
    """Inverse of :func:`split_psi`."""
    return np.concatenate([np.asarray(s, dtype=float), np.asarray(z, dtype=float)], axis=-1)


def geometric_flow(psi, qdot, theta, dt, geometry: RobotGeometry = PAPER_SIM_GEOMETRY, f: float = 1.0) -> np.ndarray:
    """Ground-truth ``psi`` after ``dt``: back-project, move the robot exactly, project again.

    Independent of eq. (4)-(6): it uses only the frames of :mod:`robot.geometry`
    and the unicycle arcs of :mod:`robot.kinematics`. The robot starts at the
    world origin (the result does not depend on where it starts).
    """
    psi = require_finite("psi", psi)
    s, z = split_psi(psi)
    pose0 = np.zeros(psi.shape[:-1] + (3,))
    theta = np.broadcast_to(np.asarray(theta, dtype=float), psi.shape[:-1])
    qdot = np.broadcast_to(np.asarray(qdot, dtype=float), psi.shape[:-1] + (3,))
    dt = np.broadcast_to(np.asarray(dt, dtype=float), psi.shape[:-1])
    points = backproject(s, z, pose0, theta, geometry, f)
    pose1, theta1 = move(pose0, theta, qdot, dt)
    return join_psi(*project(points, pose1, theta1, geometry, f))


def geometric_depths(psi, qdot, theta, taus, geometry: RobotGeometry = PAPER_SIM_GEOMETRY, f: float = 1.0) -> np.ndarray:
    """True depths ``(len(taus), n)`` of the points of one sample ``psi`` at times ``taus`` into the period.

    Unlike :func:`geometric_flow` it does not project, so depths at or behind
    the camera are returned rather than raised: it diagnoses a crossing.
    """
    s, z = split_psi(require_finite("psi", psi))
    points = backproject(s, z, np.zeros(3), theta, geometry, f)
    taus = np.asarray(taus, dtype=float)
    poses, thetas = move(np.zeros((taus.size, 3)), np.full(taus.size, float(theta)),
                         np.broadcast_to(np.asarray(qdot, dtype=float), (taus.size, 3)), taus)
    return camera_coordinates(points, poses, thetas, geometry)[..., 2]
