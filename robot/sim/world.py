"""The simulated world: wall segments and circular obstacles with heights, and a cylindrical robot.

Distances are between the robot's *surface* (a disc of radius ``radius``
around M) and an obstacle's footprint, which is what the ultrasonic ring
measures and what the envelopes ``d- < d0 < d+`` of Sec. III-A refer to.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from robot._checks import reject_boolean_fields, require_finite


@dataclass(frozen=True)
class Wall:
    """A wall: the segment ``start``-``end`` on the floor, ``height`` metres tall."""

    start: tuple[float, float]
    end: tuple[float, float]
    height: float = 1.0

    def __post_init__(self) -> None:
        reject_boolean_fields(self)
        a, b = require_finite("start", self.start), require_finite("end", self.end)
        if a.shape != (2,) or b.shape != (2,):
            raise ValueError(f"start and end must be (x, y) pairs, got start = {self.start!r}, end = {self.end!r}")
        if np.allclose(a, b):
            raise ValueError(f"wall start and end must differ, got start = end = {self.start!r}")
        if not self.height > 0:
            raise ValueError(f"height must be > 0, got height = {self.height!r}")
        object.__setattr__(self, "start", tuple(map(float, a)))
        object.__setattr__(self, "end", tuple(map(float, b)))

    def closest_point(self, p: np.ndarray) -> np.ndarray:
        """Point of the segment nearest to ``p`` (``(..., 2)``)."""
        a, b = np.array(self.start), np.array(self.end)
        ab = b - a
        t = np.clip(((p - a) @ ab) / (ab @ ab), 0.0, 1.0)
        return a + t[..., None] * ab

    def ray_hit(self, origin, direction):
        """Distance along unit rays ``origin + r direction`` (``(..., 2)``) to the segment, ``inf`` if missed."""
        origin, direction = np.asarray(origin, dtype=float), np.asarray(direction, dtype=float)
        a, b = np.array(self.start), np.array(self.end)
        e = b - a
        denom = direction[..., 1] * e[0] - direction[..., 0] * e[1]
        d = a - origin
        with np.errstate(divide="ignore", invalid="ignore"):
            r = (d[..., 1] * e[0] - d[..., 0] * e[1]) / denom
            u = (direction[..., 0] * d[..., 1] - direction[..., 1] * d[..., 0]) / denom
        hit = (np.abs(denom) > 1e-15) & (r >= 0) & (u >= 0) & (u <= 1)
        out = np.where(hit, r, np.inf)
        return float(out) if out.ndim == 0 else out


def _in_cone(vec, axis, half_angle):
    ang = np.arctan2(vec[..., 1], vec[..., 0]) - axis
    return np.abs((ang + np.pi) % (2 * np.pi) - np.pi) <= half_angle


def cone_range(obstacle, origin, axis, half_angle):
    """Distance from ``origin`` (``(k, 2)``) to the nearest point of ``obstacle`` inside the cone of
    half-angle ``half_angle`` about the directions ``axis`` (``(k,)``): a sonar's first echo; ``inf`` if none.

    The part of the footprint inside the cone is bounded by the cone's edge rays and,
    for a wall, its end points; its nearest point is one of those or the
    footprint's nearest point overall, whichever lies in the cone.
    """
    origin = np.asarray(origin, dtype=float)
    axis = np.asarray(axis, dtype=float)
    edges = axis[None, :] + np.array([-half_angle, half_angle])[:, None]  # (2, k)
    hits = obstacle.ray_hit(origin, np.stack([np.cos(edges), np.sin(edges)], axis=-1)).min(axis=0)
    candidates = [obstacle.closest_point(origin)]
    if isinstance(obstacle, Wall):
        candidates += [np.broadcast_to(np.array(obstacle.start), origin.shape), np.broadcast_to(np.array(obstacle.end), origin.shape)]
    vec = np.stack(candidates) - origin  # (c, k, 2)
    dist = np.where(_in_cone(vec, axis, half_angle), np.hypot(vec[..., 0], vec[..., 1]), np.inf).min(axis=0)
    return np.minimum(hits, dist)


@dataclass(frozen=True)
class CircularObstacle:
    """A vertical cylinder: ``center`` on the floor, ``radius``, ``height``."""

    center: tuple[float, float]
    radius: float
    height: float = 1.0

    def __post_init__(self) -> None:
        reject_boolean_fields(self)
        c = require_finite("center", self.center)
        if c.shape != (2,):
            raise ValueError(f"center must be an (x, y) pair, got center = {self.center!r}")
        if not self.radius > 0:
            raise ValueError(f"radius must be > 0, got radius = {self.radius!r}")
        if not self.height > 0:
            raise ValueError(f"height must be > 0, got height = {self.height!r}")
        object.__setattr__(self, "center", tuple(map(float, c)))

    def closest_point(self, p: np.ndarray) -> np.ndarray:
        c = np.array(self.center)
        d = p - c
        norm = np.linalg.norm(d, axis=-1, keepdims=True)
        return c + self.radius * d / np.where(norm > 0, norm, 1.0)

    def ray_hit(self, origin, direction):
        """Distance along unit rays ``origin + r direction`` (``(..., 2)``) to the circle, ``inf`` if missed."""
        origin, direction = np.asarray(origin, dtype=float), np.asarray(direction, dtype=float)
        m = origin - np.array(self.center)
        b = np.sum(m * direction, axis=-1)
        disc = b * b - (np.sum(m * m, axis=-1) - self.radius**2)
        sq = np.sqrt(np.maximum(disc, 0.0))
        near, far = -b - sq, -b + sq
        r = np.where(near >= 0, near, np.where(far >= 0, far, np.inf))
        out = np.where(disc >= 0, r, np.inf)
        return float(out) if out.ndim == 0 else out


Obstacle = Wall | CircularObstacle


def segment_blocked(obstacle: Obstacle, a3, b3) -> np.ndarray:
    """Do the 3-D segments from ``a3`` (``(3,)``) to each of ``b3`` (``(..., 3)``) pass through the obstacle?

    The obstacle is a vertical prism over its footprint; a segment is blocked
    where its floor projection crosses the footprint at a height at or below
    the obstacle's top.
    """
    a3, b3 = np.asarray(a3, dtype=float), np.asarray(b3, dtype=float)
    a = a3[:2]
    d = b3[..., :2] - a
    length = np.hypot(d[..., 0], d[..., 1])
    u = d / np.where(length > 0, length, 1.0)[..., None]
    if isinstance(obstacle, Wall):
        r = np.asarray(obstacle.ray_hit(a, u))
        r0 = r1 = np.where(r <= length, r, np.nan)
    else:
        m = a - np.array(obstacle.center)
        bb = u @ m
        disc = bb * bb - (m @ m - obstacle.radius**2)
        sq = np.sqrt(np.maximum(disc, 0.0))
        # the part of the segment inside the disc is [r0, r1]; its lowest end decides
        r0, r1 = np.maximum(-bb - sq, 0.0), np.minimum(-bb + sq, length)
        inside = (disc >= 0) & (r0 <= r1)
        r0, r1 = np.where(inside, r0, np.nan), np.where(inside, r1, np.nan)
    slope = (b3[..., 2] - a3[2]) / np.where(length > 0, length, 1.0)
    h = np.fmin(a3[2] + slope * r0, a3[2] + slope * r1)
    return (length > 0) & (h <= obstacle.height)


@dataclass(frozen=True)
class World:
    """Obstacles of the scene (the landmark is part of the scenario, not of the world)."""

    obstacles: tuple[Obstacle, ...] = field(default_factory=tuple)

    def nearest(self, p) -> tuple[float, np.ndarray, int]:
        """Distance from floor point ``p`` to the nearest obstacle footprint, that point, and its index."""
        p = np.asarray(p, dtype=float)
        best = (math.inf, np.full(2, np.nan), -1)
        for i, ob in enumerate(self.obstacles):
            q = ob.closest_point(p)
            d = float(np.hypot(*(p - q)))
            if isinstance(ob, CircularObstacle) and np.hypot(*(p - np.array(ob.center))) < ob.radius:
                d = -d  # inside the cylinder
            if d < best[0]:
                best = (d, q, i)
        return best

    def clearance(self, position, robot_radius: float) -> float:
        """Distance from the robot's surface (disc around ``position``) to the nearest obstacle."""
        return self.nearest(position)[0] - robot_radius
