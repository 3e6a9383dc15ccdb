"""Pinhole camera: focal length, image-plane units and pixels of a 640x480 sensor.

The model works in image-plane units of the focal length ``f`` (``X = f x/z``,
``Y = f y/z``, eq. (3)); pixels are for display and for the error metrics.
``X`` is the vertical coordinate (``x_C`` points down), ``Y`` the horizontal
one (``y_C`` points to the left of the optical axis), so a pixel's row grows
with ``X`` and its column shrinks with ``Y``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from robot.checks import reject_boolean_fields, require_finite


@dataclass(frozen=True)
class PinholeCamera:
    """A pinhole camera.

    f: focal length in the model's image-plane units (1.0: normalized coordinates).
    width, height: sensor size in pixels.
    focal_px: focal length in pixels; the default gives a 60 degree horizontal field of view.
    """

    f: float = 1.0
    width: int = 640
    height: int = 480
    focal_px: float = 320.0 / math.tan(math.radians(30.0))

    def __post_init__(self) -> None:
        reject_boolean_fields(self)
        if not (math.isfinite(self.f) and self.f > 0):
            raise ValueError(f"f must be a finite number > 0, got f = {self.f!r}")
        if not (math.isfinite(self.focal_px) and self.focal_px > 0):
            raise ValueError(f"focal_px must be a finite number > 0, got focal_px = {self.focal_px!r}")
        for name in ("width", "height"):
            if int(getattr(self, name)) <= 0:
                raise ValueError(f"{name} must be a positive pixel count, got {name} = {getattr(self, name)!r}")

    @property
    def pixels_per_unit(self) -> float:
        """Pixels per image-plane unit: multiply an error in X, Y by this to get pixels."""
        return self.focal_px / self.f

    @property
    def field_of_view(self) -> tuple[float, float]:
        """Full (horizontal, vertical) field of view in radians."""
        return (
            2.0 * math.atan(0.5 * self.width / self.focal_px),
            2.0 * math.atan(0.5 * self.height / self.focal_px),
        )

    def to_pixels(self, s) -> np.ndarray:
        """Features ``s = [X1, Y1, ...]`` (shape ``(..., 2n)``) to pixels ``[(col1, row1), ...]`` ``(..., n, 2)``."""
        s = require_finite("s", s)
        if s.shape[-1] % 2:
            raise ValueError(f"s must have 2n entries on its last axis, got shape {s.shape}")
        return np.stack(self.pixel_coordinates(s), axis=-1)

    def pixel_coordinates(self, s) -> tuple[np.ndarray, np.ndarray]:
        """Columns and rows ``(..., n)`` of features ``s`` (``(..., 2n)`` float array, not checked: a nan
        gives a nan); the one formula of :meth:`to_pixels`."""
        k = self.pixels_per_unit
        return 0.5 * self.width - k * s[..., 1::2], 0.5 * self.height + k * s[..., 0::2]

    def from_pixels(self, pixels) -> np.ndarray:
        """Inverse of :meth:`to_pixels`: ``(..., n, 2)`` pixels to ``(..., 2n)`` features."""
        pixels = require_finite("pixels", pixels)
        k = self.pixels_per_unit
        X = (pixels[..., 1] - 0.5 * self.height) / k
        Y = (0.5 * self.width - pixels[..., 0]) / k
        out = np.empty(pixels.shape[:-2] + (2 * pixels.shape[-2],))
        out[..., 0::2], out[..., 1::2] = X, Y
        return out

    def in_image(self, s, z=None) -> np.ndarray:
        """Per point: does it project inside the sensor (and lie in front, if ``z`` is given)?"""
        px = self.to_pixels(s)
        inside = self.contains(px[..., 0], px[..., 1])
        if z is not None:
            inside &= np.asarray(z) > 0
        return inside

    def contains(self, col, row) -> np.ndarray:
        """Is pixel ``(col, row)`` on the sensor (borders included)? A nan is not."""
        return (col >= 0) & (col <= self.width) & (row >= 0) & (row <= self.height)

    def column_slope(self, col):
        """``y_C / z_C`` of the rays through pixel column ``col`` (the inverse of the column of :meth:`to_pixels`
        for a ray, in units of the focal length in pixels)."""
        return (0.5 * self.width - col) / self.focal_px

    def row_slope(self, row):
        """``x_C / z_C`` of the rays through pixel row ``row`` (``x_C`` points down)."""
        return (row - 0.5 * self.height) / self.focal_px
