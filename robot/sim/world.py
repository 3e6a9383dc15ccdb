"""The simulated world: wall segments and circular obstacles with heights, and a cylindrical robot.

Distances are between the robot's *surface* (a disc of radius ``radius``
around M) and an obstacle's footprint, which is what the ultrasonic ring
measures and what the envelopes ``d- < d0 < d+`` of Sec. III-A refer to.

Speed without changing a digit: the sonar ring and the camera query every
obstacle every period, so the queries are batched over (obstacle, sensor)
pairs, one numpy call per operation for all walls or all circles, and what
never changes (end points, ``|ab|^2``, ``radius^2``) is computed once per
obstacle. Every batched operation is the elementwise operation the
one-obstacle methods perform, in the same order, so the results are the same
to the last bit; the products that numpy hands to BLAS (``@``, whose rounding
plain arithmetic cannot reproduce) stay ``@`` on the same shapes.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np

from robot.checks import reject_boolean_fields, require_finite
from robot.formulas import wrap_angle


def _frozen(*values) -> np.ndarray:
    arr = np.array(values, dtype=float)
    arr.flags.writeable = False
    return arr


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
        # constants of every query (not fields: equality, repr and replace see only the above)
        a, b = _frozen(*self.start), _frozen(*self.end)
        object.__setattr__(self, "_a", a)
        object.__setattr__(self, "_ab", _frozen(*(b - a)))
        object.__setattr__(self, "_ab2", self._ab @ self._ab)

    def closest_point(self, p: np.ndarray) -> np.ndarray:
        """Point of the segment nearest to ``p`` (``(..., 2)``)."""
        a, ab = self._a, self._ab
        t = np.clip(((p - a) @ ab) / self._ab2, 0.0, 1.0)
        return a + t[..., None] * ab

    def floor_point(self, x: float, y: float) -> tuple[float, float]:
        """:meth:`closest_point` of one point, in float arithmetic but for the dot product (numpy's, whose
        rounding plain arithmetic does not reproduce)."""
        (a0, a1), (e0, e1) = self.start, self._ab.tolist()
        t = min(max(float((np.array((x, y)) - self._a) @ self._ab) / self._ab2, 0.0), 1.0)
        return a0 + t * e0, a1 + t * e1

    def ray_hit(self, origin, direction):
        """Distance along unit rays ``origin + r direction`` (``(..., 2)``) to the segment, ``inf`` if missed."""
        origin, direction = np.asarray(origin, dtype=float), np.asarray(direction, dtype=float)
        out = _wall_hits(origin[..., 0], origin[..., 1], direction[..., 0], direction[..., 1], *self.start, *self._ab)
        return float(out) if out.ndim == 0 else out

    def silhouette_angles(self, centre, z_c, y_c, depth: float):
        """Bearings ``[a0, a1]`` (rad, ``atan2(y_C, z_C)``) of the wall's ends seen from a camera frame
        (:func:`robot.landmark.camera_frame`), the part behind the camera clipped; ``None`` if it is all
        behind the camera or none of it is nearer than ``depth``."""
        pts = []
        for p in (self.start, self.end):
            d = np.array(p) - centre[:2]
            pts.append((float(d @ y_c), float(d @ z_c)))
        (y0, z0), (y1, z1) = pts
        eps = 1e-3
        if z0 < eps and z1 < eps:
            return None
        if z0 < eps or z1 < eps:  # clip the part behind the camera
            t = (eps - z0) / (z1 - z0)
            yc_, zc_ = y0 + t * (y1 - y0), eps
            (y0, z0) = (yc_, zc_) if z0 < eps else (y0, z0)
            (y1, z1) = (yc_, zc_) if z1 < eps else (y1, z1)
        if min(z0, z1) >= depth:
            return None
        return [math.atan2(y0, z0), math.atan2(y1, z1)]

    def column_depths(self, c, h):
        """:func:`segment_depths` of the wall: depth along ``z_C`` where each image column's ray meets it."""
        return segment_depths(c, h, np.array(self.start), np.array(self.end))


def _wall_hits(o0, o1, u0, u1, a0, a1, e0, e1):
    """:meth:`Wall.ray_hit` on components, broadcast over rays and walls (``e = b - a``)."""
    denom = u1 * e0 - u0 * e1
    d0, d1 = a0 - o0, a1 - o1
    with np.errstate(divide="ignore", invalid="ignore"):
        r = (d1 * e0 - d0 * e1) / denom
        u = (u0 * d1 - u1 * d0) / denom
    hit = (np.abs(denom) > 1e-15) & (r >= 0) & (u >= 0) & (u <= 1)
    return np.where(hit, r, np.inf)


def _circle_hits(o0, o1, u0, u1, c0, c1, r2):
    """:meth:`CircularObstacle.ray_hit` on components, broadcast over rays and circles (``r2 = radius**2``)."""
    m0, m1 = o0 - c0, o1 - c1
    b = m0 * u0 + m1 * u1
    disc = b * b - ((m0 * m0 + m1 * m1) - r2)
    sq = np.sqrt(np.maximum(disc, 0.0))
    near, far = -b - sq, -b + sq
    r = np.where(near >= 0, near, np.where(far >= 0, far, np.inf))
    return np.where(disc >= 0, r, np.inf)


def _circle_closest(p0, p1, c0, c1, radius):
    """:meth:`CircularObstacle.closest_point` on components, broadcast over points and circles."""
    d0, d1 = p0 - c0, p1 - c1
    norm = np.sqrt(d0 * d0 + d1 * d1)
    norm = np.where(norm > 0, norm, 1.0)
    return c0 + radius * d0 / norm, c1 + radius * d1 / norm


def _in_cone(vec, axis, half_angle):
    ang = np.arctan2(vec[..., 1], vec[..., 0]) - axis
    return np.abs(wrap_angle(ang)) <= half_angle


@dataclass(frozen=True)
class _Pack:
    """The constants of a set of obstacles, walls and circles apart, as ``(count, 1, 1)`` arrays."""

    walls: tuple
    circles: tuple
    wall_a: tuple  # (a0, a1, e0, e1), e = end - start
    circle_c: tuple  # (c0, c1, radius, radius**2)
    heights: np.ndarray  # walls then circles


@functools.lru_cache(maxsize=256)
def _pack(obstacles: tuple) -> _Pack:
    walls = tuple(ob for ob in obstacles if isinstance(ob, Wall))
    circles = tuple(ob for ob in obstacles if isinstance(ob, CircularObstacle))

    def col(values):
        return np.array(values, dtype=float).reshape(-1, 1, 1)

    wall_a = tuple(col([w.start[i] for w in walls]) for i in (0, 1)) + tuple(col([w._ab[i] for w in walls]) for i in (0, 1))
    circle_c = tuple(col([c.center[i] for c in circles]) for i in (0, 1))
    circle_c += (col([c.radius for c in circles]), col([c.radius**2 for c in circles]))
    return _Pack(walls, circles, wall_a, circle_c, col([ob.height for ob in walls + circles]))


def cone_ranges(obstacles, origin, axis, half_angle) -> np.ndarray:
    """The minimum of :func:`cone_range` over ``obstacles``, batched over (obstacle, sensor) pairs."""
    origin = np.asarray(origin, dtype=float)
    axis = np.asarray(axis, dtype=float)
    pack = _pack(tuple(obstacles))
    edges = axis[None, :] + np.array([-half_angle, half_angle])[:, None]  # (2, k)
    u0, u1 = np.cos(edges), np.sin(edges)
    o0, o1 = origin[..., 0], origin[..., 1]
    a0, a1, e0, e1 = pack.wall_a
    c0, c1, radius, r2 = pack.circle_c
    hits = np.minimum(_wall_hits(o0, o1, u0, u1, a0, a1, e0, e1).min(axis=(0, 1), initial=np.inf),
                      _circle_hits(o0, o1, u0, u1, c0, c1, r2).min(axis=(0, 1), initial=np.inf))
    # Candidates for the nearest point inside each cone: each footprint's nearest point, a wall's ends.
    k = origin.shape[0]
    cand = np.empty((3 * len(pack.walls) + c0.shape[0], k, 2))
    for i, wall in enumerate(pack.walls):
        cand[3 * i] = wall.closest_point(origin)
        cand[3 * i + 1], cand[3 * i + 2] = wall.start, wall.end
    q0, q1 = _circle_closest(o0, o1, c0[:, :, 0], c1[:, :, 0], radius[:, :, 0])
    cand[3 * len(pack.walls):, :, 0], cand[3 * len(pack.walls):, :, 1] = q0, q1
    vec = cand - origin  # (c, k, 2)
    dist = np.where(_in_cone(vec, axis, half_angle), np.hypot(vec[..., 0], vec[..., 1]), np.inf).min(axis=0, initial=np.inf)
    return np.minimum(hits, dist)


def cone_range(obstacle, origin, axis, half_angle):
    """Distance from ``origin`` (``(k, 2)``) to the nearest point of ``obstacle`` inside the cone of
    half-angle ``half_angle`` about the directions ``axis`` (``(k,)``): a sonar's first echo; ``inf`` if none.

    The part of the footprint inside the cone is bounded by the cone's edge rays and,
    for a wall, its end points; its nearest point is one of those or the
    footprint's nearest point overall, whichever lies in the cone.
    """
    return cone_ranges((obstacle,), origin, axis, half_angle)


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
        p = np.asarray(p, dtype=float)
        q0, q1 = _circle_closest(p[..., 0], p[..., 1], *self.center, self.radius)
        return np.stack([q0, q1], axis=-1)

    def floor_point(self, x: float, y: float) -> tuple[float, float]:
        """:meth:`closest_point` of one point, in float arithmetic (the same operations)."""
        (c0, c1), r = self.center, self.radius
        d0, d1 = x - c0, y - c1
        norm = math.sqrt(d0 * d0 + d1 * d1)
        norm = norm if norm > 0 else 1.0
        return c0 + r * d0 / norm, c1 + r * d1 / norm

    def ray_hit(self, origin, direction):
        """Distance along unit rays ``origin + r direction`` (``(..., 2)``) to the circle, ``inf`` if missed."""
        origin, direction = np.asarray(origin, dtype=float), np.asarray(direction, dtype=float)
        out = _circle_hits(origin[..., 0], origin[..., 1], direction[..., 0], direction[..., 1], *self.center,
                           self.radius**2)
        return float(out) if out.ndim == 0 else out

    def silhouette_angles(self, centre, z_c, y_c, depth: float):
        """Bearings ``[a0, a1]`` (rad, ``atan2(y_C, z_C)``) of the cylinder's two tangent rays seen from a
        camera frame (:func:`robot.landmark.camera_frame`); ``None`` if the camera is inside it or none of
        it is nearer than ``depth``."""
        d = np.array(self.center) - centre[:2]
        yc, zc = float(d @ y_c), float(d @ z_c)
        dist = math.hypot(yc, zc)
        if dist <= self.radius or zc - self.radius >= depth:
            return None
        gamma, delta = math.atan2(yc, zc), math.asin(self.radius / dist)
        return [gamma - delta, gamma + delta]

    def column_depths(self, c, h):
        """:func:`cylinder_depths` of the cylinder: depth along ``z_C`` of each image column's ray's first crossing."""
        return cylinder_depths(c, h, np.array(self.center), self.radius)


Obstacle = Wall | CircularObstacle


def segment_blocked(obstacle: Obstacle, a3, b3) -> np.ndarray:
    """Do the 3-D segments from ``a3`` (``(3,)``) to each of ``b3`` (``(..., 3)``) pass through the obstacle?

    The obstacle is a vertical prism over its footprint; a segment is blocked
    where its floor projection crosses the footprint at a height at or below
    the obstacle's top.
    """
    return segments_blocked((obstacle,), a3, b3)


def segments_blocked(obstacles, a3, b3) -> np.ndarray:
    """Does any of ``obstacles`` block the segments of :func:`segment_blocked`? Batched over obstacles:
    the segments' directions, lengths and slopes are shared; each obstacle adds its crossing interval."""
    a3, b3 = np.asarray(a3, dtype=float), np.asarray(b3, dtype=float)
    pack = _pack(tuple(obstacles))
    a = a3[:2]
    d = b3[..., :2] - a
    length = np.hypot(d[..., 0], d[..., 1])
    safe = np.where(length > 0, length, 1.0)
    u = d / safe[..., None]
    flat, lf = u.reshape(-1, 2), length.reshape(-1)
    slope = ((b3[..., 2] - a3[2]) / safe).reshape(-1)
    blocked = np.zeros(lf.shape, dtype=bool)
    if pack.walls:
        a0, a1, e0, e1 = (x[:, :, 0] for x in pack.wall_a)  # (walls, 1)
        r = _wall_hits(a[0], a[1], flat[:, 0], flat[:, 1], a0, a1, e0, e1)
        r = np.where(r <= lf, r, np.nan)
        # a wall is crossed at one point: its height there (nan: not crossed, which compares False)
        blocked |= (a3[2] + slope * r <= pack.heights[: len(pack.walls), :, 0]).any(axis=0)
    if pack.circles:
        # the part of the segment inside each disc is [r0, r1]; its lowest end decides
        m = [a - np.array(c.center) for c in pack.circles]
        bb = np.array([flat @ mi for mi in m])  # BLAS products, on the shapes they always had
        mm = np.array([mi @ mi for mi in m])[:, None]
        disc = bb * bb - (mm - pack.circle_c[3][:, :, 0])
        sq = np.sqrt(np.maximum(disc, 0.0))
        r0, r1 = np.maximum(-bb - sq, 0.0), np.minimum(-bb + sq, lf)
        inside = (disc >= 0) & (r0 <= r1)
        r0, r1 = np.where(inside, r0, np.nan), np.where(inside, r1, np.nan)
        blocked |= _below_top(a3[2], slope, r0, r1, pack.heights[len(pack.walls):, :, 0])
    return (length > 0) & blocked.reshape(length.shape)


def _below_top(height0, slope, r0, r1, tops):
    """Does the segment cross any footprint (over ``[r0, r1]``, nan: not at all) at or below its top?"""
    h = np.fmin(height0 + slope * r0, height0 + slope * r1)
    return (h <= tops).any(axis=0)


@dataclass(frozen=True)
class World:
    """Obstacles of the scene (the landmark is part of the scenario, not of the world)."""

    obstacles: tuple[Obstacle, ...] = field(default_factory=tuple)

    def nearest(self, p) -> tuple[float, np.ndarray, int]:
        """Distance from floor point ``p`` to the nearest obstacle footprint, that point, and its index."""
        x, y = (float(c) for c in np.asarray(p, dtype=float))
        points = [ob.floor_point(x, y) for ob in self.obstacles]
        gaps = [(x - ob.center[0], y - ob.center[1]) for ob in self.obstacles if isinstance(ob, CircularObstacle)]
        # numpy's hypot (not math.hypot, which rounds differently), in one call for every obstacle
        dist = np.hypot(*np.array([(x - q0, y - q1) for q0, q1 in points] + gaps).reshape(-1, 2).T).tolist()
        best, j = (math.inf, np.full(2, np.nan), -1), len(points)
        for i, ob in enumerate(self.obstacles):
            d = dist[i]
            if isinstance(ob, CircularObstacle):
                d, j = (-d if dist[j] < ob.radius else d), j + 1  # negative inside the cylinder
            if d < best[0]:
                best = (d, np.array(points[i]), i)
        return best

    def clearance(self, position, robot_radius: float) -> float:
        """Distance from the robot's surface (disc around ``position``) to the nearest obstacle."""
        return self.nearest(position)[0] - robot_radius


def _cross(a, b):
    return a[0] * b[1] - a[1] * b[0]


def segment_depths(c, h, a, b):
    """Depth ``t`` (along ``z_C``) where each column's ray ``c + t h`` (``h``: ``(2, W)``) meets the
    segment ``a``-``b``; inf if it misses."""
    e = b - a
    denom = _cross(h, e)
    ac = a - c
    with np.errstate(divide="ignore", invalid="ignore"):
        t = _cross(ac, e) / denom
        u = (ac[0] * h[1] - ac[1] * h[0]) / denom
    ok = (np.abs(denom) > 1e-12) & (t > 1e-6) & (u >= 0.0) & (u <= 1.0)
    return np.where(ok, t, np.inf)


def cylinder_depths(c, h, centre, radius):
    """Depth of the first crossing of each column's ray ``c + t h`` with the cylinder's side; inf if it misses."""
    m = c - centre
    cc = m @ m - radius * radius
    if cc <= 0:  # the camera is inside the cylinder: nothing sensible to draw
        return np.full(h.shape[1], np.inf)
    a = h[0] * h[0] + h[1] * h[1]
    b = h[0] * m[0] + h[1] * m[1]
    disc = b * b - a * cc
    with np.errstate(invalid="ignore"):
        t = (-b - np.sqrt(disc)) / a
    return np.where((disc >= 0) & (t > 1e-6), t, np.inf)
