"""The sonar tracking of :mod:`robot.obstacle_tracking` on hand-made rings: grouping, hysteresis, checks.

A 16-sensor ring (radius 0.2 m) sees two obstacles: sensors 0-1 ahead and sensors 8-9 behind. The
expected groups and hand-overs follow from the module docstring's rules, worked out by hand here.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from robot.obstacle_tracking import ObstacleTrack, TrackerParams, _associate, echo_groups, hit_points, track_obstacle

RADIUS = 0.2
BEARINGS = 2 * np.pi * np.arange(16) / 16
PARAMS = TrackerParams()  # join 0.3 m, switch_margin 0.1 m


def ring(ahead: float, behind: float) -> np.ndarray:
    r = np.full(16, np.inf)
    r[[0, 1]], r[[8, 9]] = ahead, behind
    return r


def test_two_obstacles_two_groups():
    # neighbours 0-1 at 1 m: hit points 2 (1.2) sin(11.25 deg) = 0.468 m apart <= 0.3 + tan(22.5 deg) 1.0
    groups = echo_groups(ring(1.0, 0.5), BEARINGS, RADIUS, PARAMS.join)
    assert sorted(sorted(g.tolist()) for g in groups) == [[0, 1], [8, 9]]


def test_a_new_track_takes_the_nearest_obstacle():
    seen, track = track_obstacle(None, ring(1.0, 0.5), BEARINGS, RADIUS, PARAMS, 0.05)
    assert seen.d_coll == 0.5
    np.testing.assert_array_equal(track.points, hit_points(ring(1.0, 0.5), BEARINGS, RADIUS)[[8, 9]])


@pytest.mark.parametrize("behind, d_coll", [(0.95, 1.0), (0.85, 0.85)])
def test_another_obstacle_takes_over_only_when_nearer_by_the_margin(behind, d_coll):
    """Tracking the obstacle ahead (1 m): one behind at 0.95 m is not 0.1 m nearer, so the track stays;
    at 0.85 m it is, and d_coll drops to it at once."""
    ranges = ring(1.0, behind)
    ahead = ObstacleTrack(hit_points(ranges, BEARINGS, RADIUS)[[0, 1]], alpha=math.pi / 2, d=1.0)
    seen, track = track_obstacle(ahead, ranges, BEARINGS, RADIUS, PARAMS, 0.05)
    assert seen.d_coll == d_coll and track.d == d_coll


def test_a_remembered_point_that_is_not_finite_matches_no_group():
    ranges = ring(1.0, 0.5)
    pts = hit_points(ranges, BEARINGS, RADIUS)
    groups = echo_groups(ranges, BEARINGS, RADIUS, PARAMS.join)
    lost = ObstacleTrack(np.array([[np.nan, 0.0], [1.2, 0.0]]), alpha=0.0, d=1.0)
    assert _associate(lost, groups, pts, PARAMS.join) is None
    found = ObstacleTrack(np.array([[1.2, 0.0]]), alpha=0.0, d=1.0)
    assert sorted(groups[_associate(found, groups, pts, PARAMS.join)].tolist()) == [0, 1]


@pytest.mark.parametrize("call", [lambda r, b: echo_groups(r, b, RADIUS, 0.3),
                                  lambda r, b: track_obstacle(None, r, b, RADIUS, PARAMS, 0.05)])
def test_ranges_and_bearings_of_different_sizes_are_refused_by_name(call):
    with pytest.raises(ValueError, match=r"ranges and bearings must be 1-D of one size, got shapes \(16,\), \(15,\)"):
        call(ring(1.0, 0.5), BEARINGS[:15])
