"""What the camera delivers each period: which points are seen, where, and how close an occluder is.

A point is seen when it lies in front of the camera, projects inside the
sensor, and the segment from the camera to it crosses no obstacle at a
height below the obstacle's top (:func:`robot.sim.world.segment_blocked`).
Scheduled image-processing failures (from step ``start`` for ``length``
steps) make the whole image unavailable, as in Sec. III-E.

``d_occ`` (Fig. 2(b)) is the horizontal image distance, in pixels, between
the visible features and the nearest border of an occluding object (0 when
they overlap, ``inf`` when no occluder is in the image). An occluder is an
obstacle nearer than the landmark and tall enough to hide it (its top at or
above the lowest of the camera and the landmark's points); its left and
right borders are the image columns of its silhouette.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from robot.checks import reject_boolean_fields

from robot.camera import PinholeCamera
from robot.geometry import RobotGeometry
from robot.landmark import Landmark, camera_frame, frame_coordinates, image_features
from robot.sim.world import World, segments_blocked


@dataclass(frozen=True)
class ImageFailure:
    """The image processing fails from ``start_step`` for ``length_steps`` periods."""

    start_step: int
    length_steps: int

    def __post_init__(self) -> None:
        reject_boolean_fields(self)
        if self.start_step < 0 or self.length_steps < 1:
            raise ValueError(
                f"an image failure needs start_step >= 0 and length_steps >= 1, got {self.start_step!r}, {self.length_steps!r}"
            )

    def covers(self, step: int) -> bool:
        return self.start_step <= step < self.start_step + self.length_steps


@dataclass(frozen=True)
class Observation:
    s_true: np.ndarray  # (2n,) exact projections, nan for points at or behind the camera
    z_true: np.ndarray  # (n,)
    s: np.ndarray  # (2n,) measured (noise added); meaningful where visible
    visible: np.ndarray  # (n,) bool
    d_occ: float  # pixels
    failure: bool

    @property
    def image_available(self) -> bool:
        """All points measured: the pure visual-servoing law (8) can be computed."""
        return bool(self.visible.all())


@dataclass(frozen=True)
class CameraSensor:
    camera: PinholeCamera = field(default_factory=PinholeCamera)
    feature_noise_px: float = 0.0
    failures: tuple[ImageFailure, ...] = ()

    def __post_init__(self) -> None:
        reject_boolean_fields(self)
        if self.feature_noise_px < 0:
            raise ValueError(f"feature_noise_px must be >= 0, got feature_noise_px = {self.feature_noise_px!r}")

    def observe(self, world: World, landmark: Landmark, pose, theta: float, geometry: RobotGeometry,
                step: int, rng: np.random.Generator, hidden: bool = False) -> Observation:
        """What the camera delivers at ``step``; ``hidden`` hides the whole landmark (e.g. a hand over it)."""
        f = self.camera.f
        frame = camera_frame(pose, theta, geometry)  # pose checked and made float there
        cam = frame_coordinates(landmark.points, frame)  # the landmark's points are checked at construction
        z = cam[:, 2]
        front = z > 0
        if front.all():
            s_true = image_features(cam, f)
        else:
            with np.errstate(divide="ignore", invalid="ignore"):
                s_true = image_features(cam, f)
            s_true[0::2][~front] = s_true[1::2][~front] = np.nan  # no projection at or behind the camera
        failure = any(fl.covers(step) for fl in self.failures)
        # in the image: a nan (a point not in front) compares False, as front does
        col, row = self._pixels(s_true)
        visible = front & self.camera.contains(col, row)
        if world.obstacles:
            visible &= ~segments_blocked(world.obstacles, frame[0], landmark.points)
        if failure or hidden:
            visible[:] = False
        s = s_true.copy()
        if self.feature_noise_px > 0:
            s += rng.normal(0.0, self.feature_noise_px / self.camera.pixels_per_unit, s.shape)
        d_occ = self.occlusion_distance(world, landmark, frame, geometry, s_true, visible, z, columns=col)
        return Observation(s_true, np.where(front, z, np.nan), s, visible, d_occ, failure)

    def _pixels(self, s_true: np.ndarray):
        """Columns and rows of ``s_true`` as :meth:`robot.camera.PinholeCamera.to_pixels` computes them."""
        with np.errstate(invalid="ignore"):
            return self.camera.pixel_coordinates(s_true)

    def occlusion_distance(self, world, landmark, frame, geometry, s_true, visible, z, columns=None) -> float:
        """``d_occ`` in pixels (module docstring); 0 if no feature is visible. ``columns``: the image columns
        of ``s_true`` (:meth:`_pixels`), if already computed."""
        if not visible.any():
            return 0.0
        cols = (self._pixels(s_true)[0] if columns is None else columns)[visible]
        lo, hi = float(cols.min()), float(cols.max())
        lowest = min(geometry.camera_height, float(landmark.points[:, 2].min()))
        depth = float(np.mean(z[z > 0]))  # a visible feature is in front: z > 0 somewhere
        best = math.inf
        for ob in world.obstacles:
            if ob.height < lowest:
                continue
            border = self._silhouette_columns(ob, frame, depth)
            if border is None:
                continue
            left, right = border
            best = min(best, max(left - hi, lo - right, 0.0))
        return best

    def _silhouette_columns(self, ob, frame, depth):
        """Pixel columns ``(left, right)`` of an obstacle nearer than ``depth``, or ``None`` if not in the image.

        ``frame`` is the camera's ``(centre, z_C, y_C)`` of :func:`robot.landmark.camera_frame`.
        """
        angles = ob.silhouette_angles(*frame, depth)
        if angles is None:
            return None
        half = math.pi / 2 - 1e-6
        angles = [min(max(a, -half), half) for a in angles]
        k = self.camera.pixels_per_unit * self.camera.f
        cols = sorted(0.5 * self.camera.width - k * math.tan(a) for a in angles)
        if cols[1] < 0 or cols[0] > self.camera.width:
            return None
        return cols[0], cols[1]
