"""The obstacle being avoided, tracked from the ultrasonic ranges and the odometry alone (Sec. III-A).

Sec. III-A computes ``d_coll`` and ``alpha`` "from the embedded ultrasonic
sensors". Taken afresh each period from the shortest range, both jump: a
sonar's cone misses an obstacle's edge on one period and sees it on the next,
so ``d_coll`` alternates between two obstacles, and a line fitted through
whichever hits are near the minimum changes its set of points from one
period to the next. The potential field (eq. 10) turns each jump into a jump
of ``(v, omega)``. This module keeps what a Super Scout's computer can know:

1. *Echo groups*: each finite range is a hit point on its sensor's axis, in
   the robot frame ``F_M``. Circularly adjacent sensors whose hit points are
   within ``join + r tan(2 pi / count)`` of each other (``r`` the larger
   range: neighbouring axes diverge) see the same obstacle (a wall, a cylinder).
2. *Track with hysteresis*: the obstacle being avoided is remembered by its
   hit points in ``F_M``, moved each period by the encoders' ``(v, omega)``
   (:func:`advance`; the obstacle is static). A group whose points lie within
   ``join`` of the remembered ones is the same obstacle. Another group takes
   over only if it is nearer by more than ``switch_margin`` (its range at once,
   its tangent through the filter of item 4); the reported
   ``d_coll`` is therefore never more than ``switch_margin`` above the
   shortest range. When the tracked obstacle gives no echo (it fell between
   two cones), its remembered points stand in for ``memory_steps`` periods.
3. *A consistent fit*: ``alpha`` is the tangent of the normal given by the
   sensor axes of the tracked group weighted by ``exp(-((r - r_min) /
   spread)^2)``: continuous in the ranges, so a sensor entering or leaving
   the group moves it by a negligible amount.
4. *Filter where the physics allows*: the obstacle is static, so its tangent
   turns in ``F_M`` by ``-omega dt`` per period (plus the slow turn of a curved
   obstacle's tangent as the robot slides along it). The tangent is predicted
   with the encoders and corrected towards the fit with the gain
   ``dt / (tau_alpha + dt)``: the staircase a 16-sonar ring gives as the robot
   turns is smoothed without lagging the robot's own rotation. ``d_coll`` is
   bounded, not smoothed: a sonar's first echo is never nearer than the true
   distance (the nearest point inside its cone is at least as far as the
   nearest point overall), and the distance from the robot's surface to a
   static obstacle grows by at most ``|v| dt`` per period. So
   ``d_k = min(r_k, d_{k-1} + |v| dt)`` is still never below the true
   distance, but it does not jump up when the nearest point falls between two
   cones for a period.

Pure functions on a small frozen :class:`ObstacleTrack`; ``None`` is "no track".
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from robot.checks import reject_boolean_fields
from robot.formulas import arc, wrap_angle


@dataclass(frozen=True)
class TrackerParams:
    """Grouping distance ``join`` (m), ``switch_margin`` (m), ``memory_steps``, ``spread`` (m), ``tau_alpha`` (s)."""

    join: float = 0.3
    switch_margin: float = 0.1
    memory_steps: int = 10
    spread: float = 0.05
    tau_alpha: float = 0.3

    def __post_init__(self) -> None:
        reject_boolean_fields(self)
        for name in ("join", "spread"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0 metres, got {name} = {getattr(self, name)!r}")
        if not self.switch_margin >= 0:
            raise ValueError(f"switch_margin must be >= 0 metres, got switch_margin = {self.switch_margin!r}")
        if not self.tau_alpha >= 0:
            raise ValueError(f"tau_alpha must be >= 0 seconds, got tau_alpha = {self.tau_alpha!r}")
        if isinstance(self.memory_steps, bool) or not isinstance(self.memory_steps, int) or self.memory_steps < 0:
            raise ValueError(f"memory_steps must be an integer >= 0, got memory_steps = {self.memory_steps!r}")


@dataclass(frozen=True)
class ObstacleTrack:
    """The tracked obstacle: its hit points (``(k, 2)`` in ``F_M``), the filtered tangent ``alpha`` and misses."""

    points: np.ndarray
    alpha: float
    d: float  # the bound on the distance of item 4 (m)
    missed: int = 0


@dataclass(frozen=True)
class Perception:
    """What the controller reads: ``d_coll`` (m, ``inf`` if nothing) and ``alpha`` (rad in ``F_M``, nan if nothing)."""

    d_coll: float
    alpha: float


def echo_groups(ranges: np.ndarray, bearings: np.ndarray, radius: float, join: float,
                points: np.ndarray | None = None) -> list[np.ndarray]:
    """Indices of the sensors of each obstacle: circularly adjacent finite ranges with hit points within ``join``.

    ``points``: the :func:`hit_points` of these ranges, if the caller has them already.
    """
    ranges, bearings = _ring_arrays(ranges, bearings)
    n = ranges.size
    finite = np.isfinite(ranges).tolist()
    if not any(finite):
        return []
    # as Python floats: the per-sensor tests below are scalar work, slow on numpy scalars
    pts = (hit_points(ranges, bearings, radius) if points is None else points).tolist()
    r = ranges.tolist()
    # Neighbouring axes diverge: on one surface seen obliquely, hits at range r lie up to about
    # r tan(spacing) apart, so the join distance grows with the range.
    spread = math.tan(2.0 * math.pi / n)
    linked = [bool(finite[i] and finite[(i + 1) % n]
                   and math.dist(pts[i], pts[(i + 1) % n]) <= join + spread * max(r[i], r[(i + 1) % n]))
              for i in range(n)]
    if all(linked):
        return [np.arange(n)]
    # start just after a break, so that no group is split by the wrap-around
    start = (linked.index(False) + 1) % n
    groups, current = [], []
    for j in range(n):
        i = (start + j) % n
        if finite[i]:
            current.append(i)
        if not linked[i] and current:
            groups.append(np.array(current))
            current = []
    return groups


def _ring_arrays(ranges, bearings) -> tuple[np.ndarray, np.ndarray]:
    ranges, bearings = np.asarray(ranges, dtype=float), np.asarray(bearings, dtype=float)
    if ranges.shape != bearings.shape or ranges.ndim != 1:
        raise ValueError(f"ranges and bearings must be 1-D of one size, got shapes {ranges.shape}, {bearings.shape}")
    return ranges, bearings


def hit_points(ranges: np.ndarray, bearings: np.ndarray, radius: float) -> np.ndarray:
    """Each range as a point of ``F_M`` on its sensor's axis (a sonar reports no bearing); ``inf`` ranges give nan."""
    reach = np.where(np.isfinite(ranges), radius + ranges, np.nan)
    return np.column_stack([reach * np.cos(bearings), reach * np.sin(bearings)])


def fitted_alpha(ranges: np.ndarray, bearings: np.ndarray, spread: float) -> float:
    """Tangent ``alpha`` of a group (normal ``alpha + pi/2`` towards the robot) from its range-weighted axes (item 3)."""
    w = np.exp(-(((ranges - ranges.min()) / spread) ** 2))
    towards = -np.array([w @ np.cos(bearings), w @ np.sin(bearings)])  # from the obstacle to the robot
    return wrap_angle(math.atan2(towards[1], towards[0]) - math.pi / 2)


def _remembered_range(points: np.ndarray, radius: float) -> float:
    return float(np.min(np.hypot(points[:, 0], points[:, 1]))) - radius


def _associate(track: ObstacleTrack, groups: list[np.ndarray], pts: np.ndarray, join: float) -> int | None:
    """The group seen where the tracked obstacle is remembered (within ``join``), or None."""
    best, best_gap = None, join
    # on Python floats: sqrt(dx dx + dy dy) rounds as numpy's norm over an axis of 2 does (one product
    # each, one sum, a correctly rounded root), at a tenth of the cost on these few points
    remembered, seen = track.points.tolist(), pts.tolist()
    for g, idx in enumerate(groups):
        gaps = [math.sqrt((p[0] - q[0]) * (p[0] - q[0]) + (p[1] - q[1]) * (p[1] - q[1]))
                for p in (seen[i] for i in idx.tolist()) for q in remembered]
        gap = math.nan if any(math.isnan(x) for x in gaps) else min(gaps)  # numpy's min: a nan wins
        if gap <= best_gap:
            best, best_gap = g, gap
    return best


def track_obstacle(track: ObstacleTrack | None, ranges, bearings, radius: float, params: TrackerParams,
                   dt: float) -> tuple[Perception, ObstacleTrack | None]:
    """``d_coll`` and ``alpha`` of the obstacle being avoided, and the new track (module docstring, items 1-4).

    ``track`` must already be moved to this period by :func:`advance`.
    """
    ranges, bearings = _ring_arrays(ranges, bearings)
    pts = hit_points(ranges, bearings, radius)
    groups = echo_groups(ranges, bearings, radius, params.join, points=pts)
    r = ranges.tolist()
    shortest = [min(r[i] for i in idx.tolist()) for idx in groups]  # each group's shortest range
    nearest = min(range(len(groups)), key=shortest.__getitem__) if groups else None
    if track is not None:
        same = _associate(track, groups, pts, params.join)
        d_same = min(shortest[same] if same is not None else _remembered_range(track.points, radius), track.d)
        lost = same is None and track.missed >= params.memory_steps
        other_nearer = nearest is not None and nearest != same and shortest[nearest] < d_same - params.switch_margin
        if not lost and not other_nearer:
            if same is None:  # no echo this period: the remembered points stand in
                return Perception(d_same, track.alpha), ObstacleTrack(track.points, track.alpha, d_same, track.missed + 1)
            return _follow(track, groups[same], d_same, ranges, bearings, pts, params, dt)
    if nearest is None:
        return Perception(math.inf, math.nan), None
    idx = groups[nearest]
    d = shortest[nearest]
    if track is not None:
        # Another obstacle takes over: d_coll drops at once (safety), the tangent turns to the new
        # obstacle's through the filter of item 4, so that the force of eq. (10) turns, not jumps.
        return _follow(ObstacleTrack(track.points, track.alpha, d), idx, d, ranges, bearings, pts, params, dt)
    alpha = fitted_alpha(ranges[idx], bearings[idx], params.spread)
    return Perception(d, alpha), ObstacleTrack(pts[idx], alpha, d)


def _follow(track: ObstacleTrack, idx: np.ndarray, d: float, ranges, bearings, pts, params: TrackerParams,
            dt: float) -> tuple[Perception, ObstacleTrack]:
    """The tracked obstacle seen again: its bounded range ``d``, and its tangent corrected towards the fit (item 4)."""
    measured = fitted_alpha(ranges[idx], bearings[idx], params.spread)
    gain = dt / (params.tau_alpha + dt)
    alpha = wrap_angle(track.alpha + gain * wrap_angle(measured - track.alpha))
    return Perception(float(d), alpha), ObstacleTrack(pts[idx], alpha, float(d))


def advance(track: ObstacleTrack | None, v: float, omega: float, dt: float) -> ObstacleTrack | None:
    """The track one period later: static points seen from a robot that moved by ``(v, omega)`` over ``dt``.

    The robot's displacement is the exact unicycle arc (chord ``v dt sinc(omega dt / 2)`` along
    ``omega dt / 2``), so the points move by its inverse and turn by ``-omega dt``, as does ``alpha``;
    the distance bound grows by ``|v| dt`` (item 4).
    """
    if track is None:
        return None
    dx, dy, turn = arc(0.0, 0.0, 0.0, v, omega, dt)
    shifted = track.points - np.array([dx, dy])
    c, s = math.cos(-turn), math.sin(-turn)
    rotated = shifted @ np.array([[c, s], [-s, c]])
    return ObstacleTrack(rotated, wrap_angle(track.alpha - turn), track.d + abs(v) * dt, track.missed)
