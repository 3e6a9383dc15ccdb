"""Behaviour of the sonar tracking (:mod:`robot.obstacle_tracking`) that a mutation probe found untested.

Issue 29, item 7 (a-d): the motion update's sense of rotation, the distance bound when the robot
reverses, the association's distance limit and the length of the memory of a lost obstacle.
References are worked out by hand or computed here from the physics (a static point seen from a
robot that moved along an arc integrated by hand), never recorded from the code.

The ring is the one of ``tests/robot/test_obstacle_tracking.py``: 16 sensors on a robot of radius 0.2 m,
the default :class:`TrackerParams` (``join`` 0.3 m, ``switch_margin`` 0.1 m).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from robot.obstacle_tracking import ObstacleTrack, TrackerParams, advance, echo_groups, hit_points, track_obstacle

from tests.helpers import SEED

RADIUS = 0.2
BEARINGS = 2 * np.pi * np.arange(16) / 16
PARAMS = TrackerParams()
DT = 0.1


def ring(**ranges: float) -> np.ndarray:
    """16 ranges, ``inf`` but for the sensors named ``s<k>=range``."""
    r = np.full(16, np.inf)
    for name, value in ranges.items():
        r[int(name[1:])] = value
    return r


def seen_from_moved_robot(points: np.ndarray, v: float, omega: float, dt: float) -> np.ndarray:
    """Static points of ``F_M`` (robot at the origin, heading 0) seen after ``(v, omega)`` over ``dt``.

    The arc is integrated by hand (not the sinc chord of the code): ``x = v/omega sin(omega t)``,
    ``y = v/omega (1 - cos(omega t))``, ``phi = omega t``; a point ``p`` is then ``R(-phi) (p - M)``.
    """
    phi = omega * dt
    m = np.array([v / omega * math.sin(phi), v / omega * (1.0 - math.cos(phi))])
    rot_minus_phi = np.array([[math.cos(phi), math.sin(phi)], [-math.sin(phi), math.cos(phi)]])
    return (points - m) @ rot_minus_phi.T


# --------------------------------------------------------------------------------------------
# (a) the motion update turns the remembered points the right way
# --------------------------------------------------------------------------------------------

def test_a_quarter_turn_left_puts_what_was_ahead_on_the_right():
    """Turning on the spot by +90 degrees (left, counter-clockwise): a static point ahead, (1, 0),
    is then on the robot's right, (0, -1); one on its left, (0, 1), is then ahead, (1, 0); the
    obstacle's tangent turns by -90 degrees in F_M."""
    track = ObstacleTrack(np.array([[1.0, 0.0], [0.0, 1.0]]), alpha=0.0, d=0.8)
    moved = advance(track, v=0.0, omega=math.pi / 2, dt=1.0)
    # cos(pi/2) = 6e-17: a few ulps of 1
    np.testing.assert_allclose(moved.points, [[0.0, -1.0], [1.0, 0.0]], rtol=0, atol=1e-15)
    assert moved.alpha == pytest.approx(-math.pi / 2, abs=1e-15)
    assert moved.d == 0.8 and moved.missed == 0  # turning on the spot: the distance bound does not grow


def test_a_points_move_as_static_points_seen_from_the_moved_robot():
    """Random arcs (seeded): the remembered points are where static points are seen after the
    motion, computed here in the world frame from the hand-integrated arc.

    Tolerance 1e-14 m: both are exact formulas for the same arc, each a few roundings of O(1 m)
    terms (``1 - cos(omega dt)`` is exact to an ulp of 1, times ``v/omega`` <= 2.5 m); 4.4e-16 m
    observed over 20000 draws. A rotation the wrong way is off by ``2 |p| sin(omega dt)``, 1e-3 m
    and more for these points."""
    rng = np.random.default_rng(SEED)
    for _ in range(200):
        points = rng.uniform(-3.0, 3.0, (4, 2))
        v = rng.uniform(-0.5, 0.5)
        omega = rng.choice([-1.0, 1.0]) * rng.uniform(0.2, 1.5)
        track = ObstacleTrack(points, alpha=rng.uniform(-math.pi, math.pi), d=1.0)
        moved = advance(track, v, omega, DT)
        np.testing.assert_allclose(moved.points, seen_from_moved_robot(points, v, omega, DT), rtol=0, atol=1e-14)
        # the static tangent turns by -omega dt in F_M (compared as an angle: wrapped)
        assert math.remainder(moved.alpha - (track.alpha - omega * DT), 2 * math.pi) == pytest.approx(0.0, abs=1e-12)


# --------------------------------------------------------------------------------------------
# (b) the distance bound grows by |v| dt, also when the robot reverses
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("v", [0.2, -0.2])
def test_b_the_distance_bound_grows_by_speed_times_period_either_way(v):
    """Item 4: the distance to a static obstacle changes by at most |v| dt per period, whichever way
    the robot drives: 0.5 + 0.2 * 0.1 = 0.52 m forwards and backwards."""
    track = ObstacleTrack(np.array([[0.7, 0.0]]), alpha=math.pi / 2, d=0.5)
    assert advance(track, v, 0.0, DT).d == pytest.approx(0.52, abs=1e-15)


def test_b_reversing_away_the_reported_distance_is_never_below_the_true_one():
    """The robot backs straight away from an obstacle dead ahead (sensor 0) at 0.2 m/s: the true
    range grows by 0.02 m a period, 0.50, 0.52, ..., 0.60. A sonar's first echo is never nearer than
    the truth and the bound is min(r_k, d_{k-1} + |v| dt) = r_k here: d_coll is the true range each
    period, never below it (a bound shrinking by v dt < 0 would give 0.48, 0.46, ...: an obstacle
    coming closer while the robot leaves it)."""
    v, track = -0.2, None
    for k in range(6):
        true_range = 0.5 + 0.02 * k
        seen, track = track_obstacle(track, ring(s0=true_range), BEARINGS, RADIUS, PARAMS, DT)
        assert seen.d_coll == pytest.approx(true_range, abs=1e-12), f"period {k}"
        assert track.missed == 0  # the moved points match the new echo: the same obstacle
        track = advance(track, v, 0.0, DT)


# --------------------------------------------------------------------------------------------
# (c) the association has a distance limit: join
# --------------------------------------------------------------------------------------------

def _tracking_ahead(ranges_ahead: float = 1.0) -> ObstacleTrack:
    """The track of an obstacle ahead seen by sensors 0 and 1 at ``ranges_ahead``, tangent pi/2."""
    pts = hit_points(ring(s0=ranges_ahead, s1=ranges_ahead), BEARINGS, RADIUS)[[0, 1]]
    return ObstacleTrack(pts, alpha=math.pi / 2, d=ranges_ahead)


def test_c_a_far_echo_is_not_the_tracked_obstacle():
    """Tracking an obstacle ahead (1.0 m); this period it gives no echo and only an obstacle behind
    (sensors 8-9, 0.95 m) does. Its hit points are about 2.3 m from the remembered ones, far beyond
    join = 0.3 m: it is another obstacle, and not nearer by the margin (0.95 > 1.0 - 0.1). So the
    remembered points stand in: d_coll 1.0, tangent and points kept, one miss counted."""
    track = _tracking_ahead()
    seen, new = track_obstacle(track, ring(s8=0.95, s9=0.95), BEARINGS, RADIUS, PARAMS, DT)
    assert seen.d_coll == pytest.approx(1.0, abs=1e-12)
    assert seen.alpha == math.pi / 2 and new.alpha == math.pi / 2
    assert new.missed == 1
    np.testing.assert_array_equal(new.points, track.points)


@pytest.mark.parametrize("shift, same", [(0.25, True), (0.35, False)])
def test_c_an_echo_is_the_same_obstacle_only_within_join(shift, same):
    """The tracked obstacle's echo comes back ``shift`` further along the same two axes: hit points
    ``shift`` from the remembered ones. Within join (0.25 <= 0.3) it is the same obstacle (followed,
    no miss, its new points kept, d_coll bounded by the track's 1.0); beyond (0.35 > 0.3) it is
    another one, not nearer, so the memory stands in (one miss, old points)."""
    track = _tracking_ahead()
    ranges = ring(s0=1.0 + shift, s1=1.0 + shift)
    seen, new = track_obstacle(track, ranges, BEARINGS, RADIUS, PARAMS, DT)
    assert seen.d_coll == pytest.approx(1.0, abs=1e-12)  # min(range, bound 1.0) either way
    if same:
        assert new.missed == 0
        np.testing.assert_array_equal(new.points, hit_points(ranges, BEARINGS, RADIUS)[[0, 1]])
    else:
        assert new.missed == 1
        np.testing.assert_array_equal(new.points, track.points)


# --------------------------------------------------------------------------------------------
# (d) a lost obstacle is remembered for exactly memory_steps periods
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("memory_steps", [0, 1, 3, 10])
def test_d_a_silent_obstacle_stands_in_for_exactly_memory_steps_periods(memory_steps):
    """Seen once at 1.0 m, then silent (every range inf): its remembered points stand in for the
    periods 1..memory_steps (d_coll 1.0, misses 1..memory_steps); on the next it is lost (inf, nan,
    no track)."""
    params = TrackerParams(memory_steps=memory_steps)
    seen, track = track_obstacle(None, ring(s0=1.0, s1=1.0), BEARINGS, RADIUS, params, DT)
    assert seen.d_coll == 1.0
    for k in range(1, memory_steps + 1):
        seen, track = track_obstacle(advance(track, 0.0, 0.0, DT), ring(), BEARINGS, RADIUS, params, DT)
        assert seen.d_coll == pytest.approx(1.0, abs=1e-12), f"period {k}"
        assert track is not None and track.missed == k
    seen, track = track_obstacle(advance(track, 0.0, 0.0, DT), ring(), BEARINGS, RADIUS, params, DT)
    assert seen.d_coll == math.inf and math.isnan(seen.alpha) and track is None


def test_d_an_echo_restarts_the_memory():
    """memory_steps = 2: seen, silent twice (kept), seen again (misses back to 0), silent twice
    (kept), silent a third time (lost). Expected d_coll per period, by hand."""
    params = TrackerParams(memory_steps=2)
    echo, silence = ring(s0=1.0, s1=1.0), ring()
    periods = [echo, silence, silence, echo, silence, silence, silence]
    expected = [(1.0, 0), (1.0, 1), (1.0, 2), (1.0, 0), (1.0, 1), (1.0, 2), (math.inf, None)]
    track = None
    for k, (ranges, (d_coll, missed)) in enumerate(zip(periods, expected)):
        seen, track = track_obstacle(advance(track, 0.0, 0.0, DT), ranges, BEARINGS, RADIUS, params, DT)
        assert seen.d_coll == pytest.approx(d_coll, abs=1e-12), f"period {k}"
        assert (track.missed if track is not None else None) == missed, f"period {k}"


# --------------------------------------------------------------------------------------------
# the tangent: the weighted fit of item 3 and the filter of item 4 (for the mutation group)
# --------------------------------------------------------------------------------------------

#: sensors 0 and 1 see an obstacle at equal ranges: the normal towards the robot bisects their axes
#: (pi/16) and points back (+pi), so the tangent is pi + pi/16 - pi/2 = pi/2 + pi/16.
FIT_AHEAD = math.pi / 2 + math.pi / 16


@pytest.mark.parametrize("tau_alpha, gain", [(0.3, 0.25), (0.0, 1.0)])
def test_the_tangent_moves_towards_the_fit_by_the_filter_gain(tau_alpha, gain):
    """Item 4: alpha <- alpha + dt / (tau_alpha + dt) (fit - alpha): with dt = 0.1, tau 0.3 gives a
    quarter of the way, tau 0 the fit itself. Tracked tangent pi/2, fit pi/2 + pi/16 (hand)."""
    params = TrackerParams(tau_alpha=tau_alpha)
    seen, new = track_obstacle(_tracking_ahead(), ring(s0=1.0, s1=1.0), BEARINGS, RADIUS, params, DT)
    want = math.pi / 2 + gain * (FIT_AHEAD - math.pi / 2)
    assert seen.alpha == pytest.approx(want, abs=1e-14) and new.alpha == seen.alpha


def test_the_tangent_filter_turns_the_short_way_across_pi():
    """A tracked tangent pi + 0.1 rad from the fit (as angles: pi - 0.1 the other way round): the
    filter turns it by a quarter of pi - 0.1 the short way, not of pi + 0.1 the long way."""
    alpha0 = FIT_AHEAD - math.pi - 0.1
    track = ObstacleTrack(_tracking_ahead().points, alpha=alpha0, d=1.0)
    seen, _ = track_obstacle(track, ring(s0=1.0, s1=1.0), BEARINGS, RADIUS, PARAMS, DT)
    want = math.remainder(alpha0 - 0.25 * (math.pi - 0.1), 2 * math.pi)
    assert seen.alpha == pytest.approx(want, abs=1e-14)


def test_a_new_track_fits_the_range_weighted_axes():
    """Item 3: the axes weighted by exp(-((r - r_min) / spread)^2). Sensor 0 at 1.0 m (weight 1),
    sensor 1 at 1.075 m (weight exp(-(0.075 / 0.05)^2) = exp(-2.25) with spread 0.05): the normal
    towards the robot points back along the weighted mean of the two axes, computed here (1e-13:
    1.075 - 1.0 is not exactly 0.075 in binary, 1e-15 of the weight)."""
    w1 = math.exp(-2.25)
    towards = math.atan2(-(w1 * math.sin(math.pi / 8)), -(1.0 + w1 * math.cos(math.pi / 8)))
    seen, track = track_obstacle(None, ring(s0=1.0, s1=1.075), BEARINGS, RADIUS, PARAMS, DT)
    assert seen.d_coll == 1.0
    assert seen.alpha == pytest.approx(math.remainder(towards - math.pi / 2, 2 * math.pi), abs=1e-13)
    assert track.alpha == seen.alpha and track.missed == 0


@pytest.mark.parametrize("field, bad", [("join", 0.0), ("join", math.nan), ("spread", 0.0), ("spread", -1.0),
                                        ("switch_margin", -1e-12), ("switch_margin", math.nan),
                                        ("tau_alpha", -1e-12), ("tau_alpha", math.nan), ("memory_steps", -1),
                                        ("memory_steps", 1.0), ("memory_steps", True), ("join", True)])
def test_tracker_params_refuse_a_bad_value_by_name(field, bad):
    with pytest.raises(ValueError, match=field):
        TrackerParams(**{field: bad})


def test_tracker_params_accept_their_bounds():
    """join, spread > 0; switch_margin, tau_alpha >= 0; memory_steps an integer >= 0."""
    p = TrackerParams(join=1e-12, spread=1e-12, switch_margin=0.0, tau_alpha=0.0, memory_steps=0)
    assert (p.join, p.spread, p.switch_margin, p.tau_alpha, p.memory_steps) == (1e-12, 1e-12, 0.0, 0.0, 0)


# --------------------------------------------------------------------------------------------
# the survivors of the tracking group's first mutation run (each test names the rule it pins)
# --------------------------------------------------------------------------------------------

def test_hit_points_lie_on_each_sensors_axis_at_radius_plus_range():
    """``hit_points``: sensor 2 (45 degrees) at 0.8 m is 1.0 m from the centre, at (sqrt(1/2), sqrt(1/2));
    sensor 4 (90 degrees) at 0.3 m is at (0, 0.5); sensor 12 (270 degrees) at 1.3 m at (0, -1.5);
    a sensor without an echo gives nan. Tolerance 1e-15 m: one product of O(1) values (cos(pi/2) is
    6e-17, not 0)."""
    pts = hit_points(ring(s2=0.8, s4=0.3, s12=1.3), BEARINGS, RADIUS)
    h = math.sqrt(0.5)
    np.testing.assert_allclose(pts[[2, 4, 12]], [[h, h], [0.0, 0.5], [0.0, -1.5]], rtol=0, atol=1e-15)
    assert np.isnan(np.delete(pts, [2, 4, 12], axis=0)).all()


def test_a_ring_seeing_one_obstacle_all_round_is_one_group():
    """Inside a round enclosure every sonar sees the wall at 1.0 m: neighbouring hit points are
    2 (1.2) sin(pi/16) = 0.47 m apart <= 0.3 + tan(pi/8) 1.0 = 0.71 m, so all 16 sensors are one
    obstacle (no break to start from: the whole ring); d_coll is the range, 1.0 m."""
    ranges = np.full(16, 1.0)
    (group,) = echo_groups(ranges, BEARINGS, RADIUS, PARAMS.join)
    assert sorted(group.tolist()) == list(range(16))
    seen, track = track_obstacle(None, ranges, BEARINGS, RADIUS, PARAMS, DT)
    assert seen.d_coll == 1.0 and track.points.shape == (16, 2)


def test_neighbours_exactly_at_the_join_distance_are_one_obstacle():
    """Item 1: hit points *within* ``join + r tan(2 pi / count)`` are linked, the bound included.
    Two sensors of a 16-sensor array aimed along the same axis (bearing 0, so every coordinate is
    exact in binary), radius 0.25 m, ranges 0.5 and 1.0 m: hit points 0.75 and 1.25 m, 0.5 m apart.
    With ``join = 0.5 - tan(pi/8)`` the bound is 0.5 m exactly (the subtraction is exact, Sterbenz):
    one group; with the bound one ulp below 0.5 m: two."""
    ranges = np.full(16, np.inf)
    ranges[[0, 1]] = 0.5, 1.0
    bearings = np.zeros(16)
    t = math.tan(2 * math.pi / 16)
    join = 0.5 - t
    assert join + t * 1.0 == 0.5  # the bound is the gap, exactly
    assert [g.tolist() for g in echo_groups(ranges, bearings, 0.25, join)] == [[0, 1]]
    below = math.nextafter(0.5, 0.0) - t
    assert below + t * 1.0 < 0.5
    split = echo_groups(ranges, bearings, 0.25, below)
    assert sorted(g.tolist() for g in split) == [[0], [1]]


@pytest.mark.parametrize("ahead, behind", [(0.5, 1.0), (1.0, 0.5)])
def test_a_new_track_starts_on_the_nearest_obstacle_whichever_sensors_see_it(ahead, behind):
    """No track yet, two obstacles (sensors 0-1 and 8-9): the track starts on the nearer one, in
    either order round the ring: d_coll is the shorter range, the points are that group's."""
    ranges = ring(s0=ahead, s1=ahead, s8=behind, s9=behind)
    seen, track = track_obstacle(None, ranges, BEARINGS, RADIUS, PARAMS, DT)
    assert seen.d_coll == min(ahead, behind)
    nearer = [0, 1] if ahead < behind else [8, 9]
    np.testing.assert_array_equal(track.points, hit_points(ranges, BEARINGS, RADIUS)[nearer])


def test_driving_straight_moves_the_points_back_by_v_dt():
    """``advance`` with omega = 0 (the limit of the chord: v dt, straight ahead): at 0.5 m/s for
    0.1 s static points come 0.05 m nearer along x, y unchanged; the tangent is unchanged, the
    distance bound grows by 0.05 m. Tolerance 1e-15 (m, rad): one subtraction of O(1) values (the
    tangent's wrap to [-pi, pi) adds and takes away pi: a few ulps)."""
    track = ObstacleTrack(np.array([[1.0, 0.0], [0.5, -0.5]]), alpha=0.3, d=0.6)
    moved = advance(track, v=0.5, omega=0.0, dt=DT)
    np.testing.assert_allclose(moved.points, [[0.95, 0.0], [0.45, -0.5]], rtol=0, atol=1e-15)
    assert moved.alpha == pytest.approx(0.3, abs=1e-15) and moved.d == pytest.approx(0.65, abs=1e-15)


def test_a_silent_obstacle_approached_is_reported_nearer_by_its_moved_points():
    """Item 2: an obstacle without an echo stands in by its remembered points. Seen by sensor 0 at
    1.0 m (hit point 1.2 m from the centre), the robot drives 0.02 m towards it (0.2 m/s, 0.1 s),
    then it gives no echo: its point is 1.18 m from the centre, 0.98 m from the surface, below the
    bound 1.0 + 0.02: d_coll 0.98 m (not the bound, which only limits how far d may rise)."""
    _, track = track_obstacle(None, ring(s0=1.0), BEARINGS, RADIUS, PARAMS, DT)
    seen, track = track_obstacle(advance(track, 0.2, 0.0, DT), ring(), BEARINGS, RADIUS, PARAMS, DT)
    assert seen.d_coll == pytest.approx(0.98, abs=1e-12) and track.missed == 1


def test_the_tracked_obstacle_seen_nearer_is_reported_at_its_new_range():
    """Item 2, the same obstacle seen again: its echo, 0.1 m nearer than remembered (within join),
    gives d_coll 0.9 m at once (min(range, bound)), not the remembered 1.0 m."""
    seen, new = track_obstacle(_tracking_ahead(), ring(s0=0.9, s1=0.9), BEARINGS, RADIUS, PARAMS, DT)
    assert new.missed == 0 and seen.d_coll == 0.9 and new.d == 0.9


def test_another_obstacle_nearer_by_exactly_the_margin_does_not_take_over():
    """Item 2: another group takes over only if nearer by *more than* switch_margin. Margin 0.25 m
    (binary-exact), tracked obstacle ahead at 1.0 m: one behind at 0.75 m (1.0 - 0.25 exactly)
    does not take over (d_coll 1.0, the tracked points kept); one ulp nearer does (d_coll its range)."""
    params = TrackerParams(switch_margin=0.25)
    track = _tracking_ahead()
    seen, new = track_obstacle(track, ring(s0=1.0, s1=1.0, s8=0.75, s9=0.75), BEARINGS, RADIUS, params, DT)
    assert seen.d_coll == 1.0
    np.testing.assert_array_equal(new.points, track.points)
    nearer = math.nextafter(0.75, 0.0)
    seen, new = track_obstacle(track, ring(s0=1.0, s1=1.0, s8=nearer, s9=nearer), BEARINGS, RADIUS, params, DT)
    assert seen.d_coll == nearer


def test_an_echo_exactly_join_from_the_remembered_points_is_the_same_obstacle():
    """Item 2: a group whose points lie *within* join of the remembered ones is the same obstacle,
    the bound included. Radius 0.25 m, join 0.5 m, sensor 0 (bearing 0): remembered at 1.25 m, the
    echo at 1.5 m is at 1.75 m, exactly 0.5 m away: followed (no miss, new point). One ulp further:
    another obstacle (not nearer), so the memory stands in (one miss, old point)."""
    params = TrackerParams(join=0.5)
    _, track = track_obstacle(None, ring(s0=1.0), BEARINGS, 0.25, params, DT)
    np.testing.assert_array_equal(track.points, [[1.25, 0.0]])
    _, new = track_obstacle(track, ring(s0=1.5), BEARINGS, 0.25, params, DT)
    assert new.missed == 0
    np.testing.assert_array_equal(new.points, [[1.75, 0.0]])
    _, new = track_obstacle(track, ring(s0=math.nextafter(1.5, 2.0)), BEARINGS, 0.25, params, DT)
    assert new.missed == 1
    np.testing.assert_array_equal(new.points, [[1.25, 0.0]])


def test_an_undefined_remembered_point_matches_no_echo_in_either_order():
    """The association's gap is the least distance between seen and remembered points, and an
    undefined (nan) remembered point makes it undefined, as numpy's min does: no echo is then the
    same obstacle, whichever place the nan has among the points (a minimum that skipped a nan only
    after a number would depend on that order)."""
    good = _tracking_ahead().points[0]
    for points in ([good, [np.nan, np.nan]], [[np.nan, np.nan], good]):
        track = ObstacleTrack(np.array(points), alpha=math.pi / 2, d=1.0)
        _, new = track_obstacle(track, ring(s0=1.0, s1=1.0), BEARINGS, RADIUS, PARAMS, DT)
        assert new.missed == 1, points
        np.testing.assert_array_equal(new.points, track.points)


@pytest.mark.parametrize("which", ["ranges", "bearings", "both"])
def test_float32_readings_are_read_as_float64(which):
    """A driver may report ranges in float32 (a ROS ``sensor_msgs/Range`` is): they are converted to
    float64 first, so the result is the one of the same values given as float64, bit for bit (a
    computation left in float32 moves the fitted tangent by about 1e-8 rad). Two sensors at unequal
    ranges (a weighted fit), followed over one period."""
    r64 = ring(s0=1.0, s1=1.075).astype(np.float32).astype(float)
    b64 = BEARINGS.astype(np.float32).astype(float)
    r_in = r64.astype(np.float32) if which in ("ranges", "both") else r64
    b_in = b64.astype(np.float32) if which in ("bearings", "both") else b64
    want_seen, want_track = track_obstacle(None, r64, b64, RADIUS, PARAMS, DT)
    got_seen, got_track = track_obstacle(None, r_in, b_in, RADIUS, PARAMS, DT)
    assert (got_seen.d_coll, got_seen.alpha) == (want_seen.d_coll, want_seen.alpha)
    assert got_track.points.dtype == np.float64
    np.testing.assert_array_equal(got_track.points, want_track.points)
    moved = advance(want_track, 0.1, 0.2, DT)
    r64 = ring(s0=0.99, s1=1.06).astype(np.float32).astype(float)
    want_seen, _ = track_obstacle(moved, r64, b64, RADIUS, PARAMS, DT)
    got_seen, _ = track_obstacle(moved, r64.astype(r_in.dtype), b_in, RADIUS, PARAMS, DT)
    assert (got_seen.d_coll, got_seen.alpha) == (want_seen.d_coll, want_seen.alpha)
