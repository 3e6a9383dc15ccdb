"""Ultrasonic ring: 16 range sensors around the cylindrical robot (Super Scout II).

Each sensor sits on the robot's surface at bearing ``2 pi k / 16`` from the
heading and returns the distance to the nearest obstacle point inside its
beam cone (the first echo, :func:`robot.sim.world.cone_range`), or ``inf``
beyond ``max_range``. From the readings:

- ``d_coll``: the shortest range (distance from the robot's surface);
- ``alpha``: the obstacle's orientation relative to ``x_M`` (Fig. 2(a)),
  taken as the tangent of the nearest obstacle, oriented so that the
  normal ``alpha + pi/2`` points from the obstacle to the robot. The hit
  points of the sensors within ``cluster`` of the shortest range (each at
  its cone's axis, as a real sonar reports no bearing) are fitted by a line;
  a single hit gives the normal along that sensor's axis.

These raw values jump from period to period; the controller reads those of
:func:`robot.obstacle_tracking.track_obstacle` instead, whose parameters are
the ring's ``join``, ``switch_margin``, ``memory_steps``, ``spread`` and
``tau_alpha`` (:meth:`SonarRing.tracker`).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np

from robot.checks import reject_boolean_fields
from robot.obstacle_tracking import TrackerParams
from robot.sim.world import World, cone_ranges


@dataclass(frozen=True)
class SonarReading:
    """The ranges and the shortest; ``alpha`` (radians wrt ``x_M``, nan when nothing is in range) is fitted
    when first read: the closed loop reads the tracked obstacle's instead (:mod:`robot.obstacle_tracking`)."""

    ranges: np.ndarray
    d_coll: float
    ring: "SonarRing" = field(repr=False, compare=False, default=None)
    robot_radius: float = field(repr=False, compare=False, default=0.0)

    @functools.cached_property
    def alpha(self) -> float:
        if not math.isfinite(self.d_coll):
            return math.nan
        return self.ring._alpha(self.ranges, self.d_coll, self.robot_radius)


@dataclass(frozen=True)
class SonarRing:
    """16 sensors by default; ``beam_half_angle`` in radians; ``noise_std`` in metres (0: off)."""

    count: int = 16
    beam_half_angle: float = math.radians(12.5)
    max_range: float = 3.0
    noise_std: float = 0.0
    cluster: float = 0.15
    # the obstacle tracking's parameters, flat so that [sonar] names them; defaults are TrackerParams'
    join: float = TrackerParams.join
    switch_margin: float = TrackerParams.switch_margin
    memory_steps: int = TrackerParams.memory_steps
    spread: float = TrackerParams.spread
    tau_alpha: float = TrackerParams.tau_alpha

    def __post_init__(self) -> None:
        reject_boolean_fields(self)
        self.tracker()  # checks the tracking parameters, naming the bad one
        if self.count < 3:
            raise ValueError(f"count must be >= 3 sensors, got count = {self.count!r}")
        if not 0 < self.beam_half_angle < math.pi / 2:
            raise ValueError(f"beam_half_angle must be in (0, pi/2), got {self.beam_half_angle!r}")
        if not self.max_range > 0:
            raise ValueError(f"max_range must be > 0, got max_range = {self.max_range!r}")
        for name in ("noise_std", "cluster"):  # `not >=`: NaN fails too
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {name} = {value!r}")

    def tracker(self) -> TrackerParams:
        """The parameters of the obstacle tracking (:mod:`robot.obstacle_tracking`)."""
        return TrackerParams(self.join, self.switch_margin, self.memory_steps, self.spread, self.tau_alpha)

    def bearings(self) -> np.ndarray:
        """The sensors' bearings from the heading, ``2 pi k / count`` (read-only: computed once per ring)."""
        return _bearings(self.count)

    def read(self, world: World, pose, robot_radius: float, rng: np.random.Generator | None = None) -> SonarReading:
        x, y, phi = (float(c) for c in pose)
        axes = phi + self.bearings()  # (count,)
        origins = np.array([x, y]) + robot_radius * np.column_stack([np.cos(axes), np.sin(axes)])
        # No echo from an obstacle wholly beyond the range: skip the cone geometry.
        near = tuple(ob for ob in world.obstacles if math.dist(ob.floor_point(x, y), (x, y)) - robot_radius <= self.max_range)
        ranges = cone_ranges(near, origins, axes, self.beam_half_angle) if near else np.full(self.count, np.inf)
        ranges[ranges > self.max_range] = np.inf
        if self.noise_std > 0 and rng is not None:
            finite = np.isfinite(ranges)
            ranges[finite] = np.maximum(ranges[finite] + rng.normal(0.0, self.noise_std, finite.sum()), 0.0)
        return SonarReading(ranges, float(ranges.min()), self, robot_radius)

    def _alpha(self, ranges: np.ndarray, d_coll: float, robot_radius: float) -> float:
        """Tangent orientation (robot frame) of the nearest obstacle from the clustered hit points."""
        near = np.nonzero(ranges <= d_coll + self.cluster)[0]
        b = self.bearings()[near]
        reach = robot_radius + ranges[near]
        pts = np.column_stack([reach * np.cos(b), reach * np.sin(b)])  # robot frame, origin at M
        if len(near) >= 2:
            centred = pts - pts.mean(axis=0)
            direction = np.linalg.svd(centred)[2][0]  # rows of V^T: the principal direction first
            normal = np.array([-direction[1], direction[0]])
            if normal @ (-pts.mean(axis=0)) < 0:  # point from the obstacle towards the robot
                normal = -normal
        else:
            normal = -np.array([math.cos(b[0]), math.sin(b[0])])
        return float(math.atan2(normal[1], normal[0]) - math.pi / 2)


@functools.lru_cache(maxsize=16)
def _bearings(count: int) -> np.ndarray:
    out = 2 * np.pi * np.arange(count) / count
    out.flags.writeable = False
    return out
