"""Sonar ring and camera sensor against geometry worked out by hand (issue #18).

Every expected value is written out here with plane trigonometry (perpendicular distances, edge
rays of a cone, ray-circle intersections, tangent angles of a circle, image columns
``width / 2 - focal_px tan(angle)``) and never calls the code under test. The cases sit on the
boundaries the sensors document: an echo at exactly ``max_range`` is kept, one beyond is dropped;
an obstacle at exactly the landmark's depth is not nearer than it; an obstacle as tall as the
lowest line-of-sight end counts as an occluder. Seeded, fast, nothing marked slow.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from robot.camera import PinholeCamera
from robot.geometry import RobotGeometry
from robot.landmark import Landmark
from robot.sim.sonar import SonarRing
from robot.sim.vision import CameraSensor, ImageFailure
from robot.sim.world import CircularObstacle, Wall, World

from tests.helpers import SEED

# --------------------------------------------------------------------------------------------
# sonar ring
# --------------------------------------------------------------------------------------------

R = 0.25  # robot radius (m), a power of two so that surface distances are exact
H = math.radians(12.5)  # default beam half-angle


def _wrap(a):
    return (a + math.pi) % (2 * math.pi) - math.pi


def _origin(pose, k, count=16, radius=R):
    """Sensor k's axis angle (world) and its position on the robot's surface."""
    x, y, phi = pose
    a = phi + 2 * math.pi * k / count
    return a, np.array([x + radius * math.cos(a), y + radius * math.sin(a)])


def _ray_circle(o, ang, c, rc):
    """First hit of the ray ``o + t (cos ang, sin ang)``, t >= 0, with the circle (c, rc): the quadratic."""
    u = np.array([math.cos(ang), math.sin(ang)])
    m = np.asarray(o) - np.asarray(c)
    b = float(m @ u)
    disc = b * b - (float(m @ m) - rc * rc)
    if disc < 0:
        return math.inf
    t = -b - math.sqrt(disc)
    return t if t >= 0 else math.inf


POSE = (1.5, -2.5, 0.3)
LONG_WALL = Wall((3.0, -20.0), (3.0, 20.0))  # the line x = 3, long enough for every cone's edge


def test_sonar_wall_every_sensor_off_origin():
    # Robot at (1.5, -2.5) heading 0.3 rad, radius 0.25; the wall x = 3 faces it with normal -x.
    # Sensor k's axis makes delta_k = |phi + 2 pi k / 16| with +x. Within the cone (delta <= 12.5
    # deg) the first echo is the foot of the perpendicular from its origin: 3 - o_x. Otherwise it
    # is the cone edge nearest the normal, at (3 - o_x) / cos(delta - 12.5 deg) while that edge
    # still points at the wall, nothing when it does not. Echoes beyond 3 m are dropped (sensor 3
    # at 4.83 m, sensor 11 at 12.2 m); sensor 12 is kept at 2.88 m: 7 echoes. 1e-9.
    reading = SonarRing().read(World((LONG_WALL,)), POSE, R)
    want = []
    for k in range(16):
        a, o = _origin(POSE, k)
        delta = abs(_wrap(a))
        if delta <= H:
            r = 3.0 - o[0]
        elif delta - H < math.pi / 2:
            r = (3.0 - o[0]) / math.cos(delta - H)
        else:
            r = math.inf
        want.append(r if r <= 3.0 else math.inf)
    want = np.array(want)
    assert np.isfinite(want).sum() == 7 and want[3] == math.inf and want[12] < 3.0  # the case is what it says
    np.testing.assert_allclose(reading.ranges, want, rtol=0, atol=1e-9)
    assert reading.d_coll == pytest.approx(float(want.min()), abs=1e-9)
    # sensor 15 is 5.3 deg off the normal: its perpendicular 3 - 1.5 - 0.25 cos(0.3 - pi/8) is the nearest
    assert reading.d_coll == pytest.approx(1.5 - R * math.cos(0.3 - math.pi / 8), abs=1e-9)


def test_sonar_circle_on_an_axis_and_its_neighbours():
    # Robot at (-1, 0.5) heading -0.4; a circle of radius 0.5 whose centre is 1.6 m from M on
    # sensor 3's axis: sensor 3 hears its nearest point, 1.6 - 0.5 - 0.25 from the surface.
    # Sensors 2 and 4 (22.5 deg off) have the centre outside their cones: their first echo is the
    # cone edge nearer the circle, intersected with it (the quadratic). The hit pattern is
    # symmetric about axis 3 (sensors 2, 3, 4 in the cluster), so the fitted line is
    # perpendicular to it and its normal points back along it: alpha + pi/2 = 3 pi / 8 + pi in F_M (1e-9).
    pose = (-1.0, 0.5, -0.4)
    a3, _ = _origin(pose, 3)
    c = (pose[0] + 1.6 * math.cos(a3), pose[1] + 1.6 * math.sin(a3))
    reading = SonarRing().read(World((CircularObstacle(c, 0.5),)), pose, R)
    assert reading.ranges[3] == pytest.approx(1.6 - 0.5 - R, abs=1e-9)
    for k, edge in ((2, +H), (4, -H)):
        a, o = _origin(pose, k)
        d = np.asarray(c) - o
        assert abs(_wrap(math.atan2(d[1], d[0]) - a)) > H  # centre outside this cone
        want = _ray_circle(o, a + edge, c, 0.5)
        assert want < 1.6 - 0.5 - R + 0.15  # inside the cluster
        assert reading.ranges[k] == pytest.approx(want, abs=1e-9), k
    assert np.all(np.isinf(reading.ranges[[0, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15]]))
    assert reading.d_coll == pytest.approx(1.6 - 0.5 - R, abs=1e-9)
    assert _wrap(reading.alpha + math.pi / 2 - (3 * math.pi / 8 + math.pi)) == pytest.approx(0.0, abs=1e-9)


def test_sonar_max_range_counts_from_the_surface():
    # Range measured from the surface (radius 0.25), max_range 2: the wall x = X is heard by
    # sensor 0 at X - 0.25. X = 2.2 -> 1.95 (kept), X = 2.25 -> exactly 2.0 (kept: only echoes
    # *beyond* max_range are dropped; all values are exact in binary), X = 2.3 -> 2.05 (dropped,
    # and every other sensor's echo is longer still).
    ring = SonarRing(max_range=2.0)
    for X, want in ((2.2, 2.2 - R), (2.25, 2.0)):
        reading = ring.read(World((Wall((X, -5.0), (X, 5.0)),)), (0.0, 0.0, 0.0), R)
        assert reading.ranges[0] == pytest.approx(want, abs=1e-12), X
        assert reading.d_coll == reading.ranges[0]
    assert ring.read(World((Wall((2.25, -5.0), (2.25, 5.0)),)), (0.0, 0.0, 0.0), R).ranges[0] == 2.0
    beyond = ring.read(World((Wall((2.3, -5.0), (2.3, 5.0)),)), (0.0, 0.0, 0.0), R)
    assert np.all(np.isinf(beyond.ranges)) and math.isinf(beyond.d_coll) and math.isnan(beyond.alpha)
    # the same off the origin and turned: robot at (-3, 4) heading pi/2 (sensor 0 along +y), wall y = 4 + X
    for X, want in ((2.2, 2.2 - R), (2.3, math.inf)):
        reading = ring.read(World((Wall((-8.0, 4.0 + X), (2.0, 4.0 + X)),)), (-3.0, 4.0, math.pi / 2), R)
        assert reading.ranges[0] == pytest.approx(want, abs=1e-9), X


def test_sonar_an_obstacle_out_of_range_does_not_hide_the_next():
    # A circle 10 m behind (out of range) listed first, then the wall 0.75 m ahead of the surface.
    world = World((CircularObstacle((-10.0, 0.0), 0.5), Wall((1.0, -3.0), (1.0, 3.0))))
    reading = SonarRing().read(world, (0.0, 0.0, 0.0), R)
    assert reading.ranges[0] == pytest.approx(1.0 - R, abs=1e-12)
    assert reading.d_coll == pytest.approx(1.0 - R, abs=1e-12)
    assert np.all(np.isinf(reading.ranges[5:12]))


@pytest.mark.parametrize("half", [0.15, 0.3])
def test_sonar_target_at_the_cone_edge(half):
    # A point-like target (a wall 1 mm long, radial) 1.2 m from sensor 0's origin (0.25, 0), at an
    # angle half -+ 1e-3 off its axis: inside the cone it is heard at 1.2 (1e-9), outside not at all.
    ring = SonarRing(beam_half_angle=half)
    o = np.array([R, 0.0])
    for side in (+1, -1):
        for off, seen in ((-1e-3, True), (1e-3, False)):
            ang = side * (half + off)
            p = o + 1.2 * np.array([math.cos(ang), math.sin(ang)])
            q = o + 1.201 * np.array([math.cos(ang), math.sin(ang)])
            r0 = ring.read(World((Wall(tuple(p), tuple(q)),)), (0.0, 0.0, 0.0), R).ranges[0]
            if seen:
                assert r0 == pytest.approx(1.2, abs=1e-9), (side, off)
            else:
                assert math.isinf(r0), (side, off)


def test_sonar_alpha_two_hits_line_fit():
    # The wall's normal bisects sensors 0 and 1 (angle pi / 16); the wall is 1 m from M. Both see
    # it at 1 - 0.25 cos(pi / 16) (the normal is 11.25 deg off their axes, inside the 12.5 deg cone);
    # sensors 15 and 2 (33.75 deg off) hear it along their edge, 0.09 m further: outside a
    # cluster of 0.05. The two hit points (1 / cos(pi/16) along bearings 0 and pi/8) lie on
    # the wall, so the fitted line is the wall: tangent pi/16 + pi/2 (1e-9); the single-hit rule
    # would give pi/2 instead.
    n = np.array([math.cos(math.pi / 16), math.sin(math.pi / 16)])
    t = np.array([-n[1], n[0]])
    wall = Wall(tuple(n - 3 * t), tuple(n + 3 * t))
    reading = SonarRing(cluster=0.05).read(World((wall,)), (0.0, 0.0, 0.0), R)
    near = 1.0 - R * math.cos(math.pi / 16)
    assert reading.ranges[0] == pytest.approx(near, abs=1e-9)
    assert reading.ranges[1] == pytest.approx(near, abs=1e-9)
    edge = (1.0 - R * math.cos(3 * math.pi / 16)) / math.cos(3 * math.pi / 16 - H)
    assert reading.ranges[15] == pytest.approx(edge, abs=1e-9) and edge > near + 0.05
    assert _wrap(reading.alpha - (math.pi / 16 + math.pi / 2)) == pytest.approx(0.0, abs=1e-9)


def test_sonar_alpha_wall_at_a_known_angle_turned_robot():
    # The wall's normal is along sensor 3's axis (3 pi / 8 in F_M) for a robot at (2, -1) heading
    # 0.5: the ring's pattern is symmetric about that axis, the fit gives the wall's own tangent.
    # In F_M: alpha = 3 pi / 8 + pi / 2 (1e-9); d_coll = 1.1 - 0.25 along that axis.
    pose = (2.0, -1.0, 0.5)
    a3 = 0.5 + 3 * math.pi / 8
    n = np.array([math.cos(a3), math.sin(a3)])
    t = np.array([-n[1], n[0]])
    foot = np.array(pose[:2]) + 1.1 * n
    reading = SonarRing().read(World((Wall(tuple(foot - 4 * t), tuple(foot + 4 * t)),)), pose, R)
    assert reading.d_coll == pytest.approx(1.1 - R, abs=1e-9)
    assert reading.ranges[3] == pytest.approx(1.1 - R, abs=1e-9)
    assert _wrap(reading.alpha - (3 * math.pi / 8 + math.pi / 2)) == pytest.approx(0.0, abs=1e-9)


def test_sonar_alpha_cluster_zero_takes_the_single_nearest():
    # cluster = 0: only the sensor at the minimum range, so the normal is along its axis. The wall
    # x = 1 turned slightly (normal at 0.1 rad): sensor 0 is strictly nearest (its axis is inside
    # the cone around the normal); the single-hit normal is -x_M: alpha = pi - pi/2 = pi/2 (1e-12),
    # whereas the default cluster fits a line through sensors 15, 0, 1 (not pi/2).
    n = np.array([math.cos(0.1), math.sin(0.1)])
    t = np.array([-n[1], n[0]])
    wall = Wall(tuple(n - 3 * t), tuple(n + 3 * t))
    reading = SonarRing(cluster=0.0).read(World((wall,)), (0.0, 0.0, 0.0), R)
    assert int(np.argmin(reading.ranges)) == 0
    assert reading.d_coll == pytest.approx(1.0 - R * math.cos(0.1), abs=1e-12)
    assert _wrap(reading.alpha - math.pi / 2) == pytest.approx(0.0, abs=1e-12)
    fitted = SonarRing().read(World((wall,)), (0.0, 0.0, 0.0), R)
    assert abs(_wrap(fitted.alpha - math.pi / 2)) > 0.01


def test_sonar_d_coll_is_the_true_nearest_of_several():
    # A wall 1 m ahead (0.75 from the surface) and a circle on sensor 5's axis 0.25 + 0.3 + 0.5 m
    # from M (0.5 from the surface), listed in either order: d_coll is the circle's 0.5, and alpha is
    # the circle's (normal back along axis 5: alpha + pi/2 = 5 pi / 8 + pi), not the wall's.
    a5 = 5 * math.pi / 8
    circle = CircularObstacle((1.05 * math.cos(a5), 1.05 * math.sin(a5)), 0.3)
    wall = Wall((1.0, -3.0), (1.0, 3.0))
    for obstacles in ((wall, circle), (circle, wall)):
        reading = SonarRing().read(World(obstacles), (0.0, 0.0, 0.0), R)
        assert reading.d_coll == pytest.approx(0.5, abs=1e-9)
        assert reading.ranges[5] == pytest.approx(0.5, abs=1e-9)
        assert reading.ranges[0] == pytest.approx(0.75, abs=1e-12)
        assert _wrap(reading.alpha + math.pi / 2 - (a5 + math.pi)) == pytest.approx(0.0, abs=1e-9)


def _noiseless(world, pose):
    return SonarRing().read(world, pose, R).ranges


def test_sonar_noise_statistics():
    # noise_std 0.02 on the wall 0.75 ahead (6 finite sensors a reading): over 2000 seeded readings
    # the deviations from the noiseless ranges have mean 0 (within 4 standard errors) and std 0.02
    # (5 %); within one reading the sensors' deviations are independent draws, not one offset.
    world = World((Wall((1.0, -3.0), (1.0, 3.0)),))
    exact = _noiseless(world, (0.0, 0.0, 0.0))
    finite = np.isfinite(exact)
    ring = SonarRing(noise_std=0.02)
    rng = np.random.default_rng(SEED)
    dev = []
    for _ in range(2000):
        reading = ring.read(world, (0.0, 0.0, 0.0), R, rng)
        np.testing.assert_array_equal(np.isfinite(reading.ranges), finite)
        dev.append(reading.ranges[finite] - exact[finite])
        assert reading.d_coll == reading.ranges.min()
    dev = np.array(dev)
    assert np.all(np.isfinite(dev))
    N = dev.size
    assert abs(dev.mean()) < 4 * 0.02 / math.sqrt(N)
    assert dev.std() == pytest.approx(0.02, rel=0.05)
    assert np.all(np.ptp(dev, axis=1) > 0)
    # per sensor too: each has its own draws of std 0.02
    np.testing.assert_allclose(dev.std(axis=0), 0.02, rtol=0.1)


def test_sonar_noise_never_negative():
    # A wall 5 mm from the surface with 5 cm noise: readings are clipped at 0, never below, and
    # some are exactly 0.
    world = World((Wall((R + 0.005, -3.0), (R + 0.005, 3.0)),))
    ring = SonarRing(noise_std=0.05)
    rng = np.random.default_rng(SEED)
    r0 = np.array([ring.read(world, (0.0, 0.0, 0.0), R, rng).ranges[0] for _ in range(200)])
    assert np.all(r0 >= 0.0) and np.any(r0 == 0.0) and np.any(r0 > 0.005)


def test_sonar_noise_off_draws_nothing_and_no_rng_means_no_noise():
    # noise_std = 0 with a generator: the readings are exact and the generator is left untouched
    # (the closed loop shares one generator between sensors: switching one sensor's noise off must
    # not shift the others' draws). noise_std > 0 without a generator: exact readings.
    world = World((Wall((1.0, -3.0), (1.0, 3.0)),))
    exact = _noiseless(world, (0.0, 0.0, 0.0))
    rng = np.random.default_rng(SEED)
    np.testing.assert_array_equal(SonarRing(noise_std=0.0).read(world, (0.0, 0.0, 0.0), R, rng).ranges, exact)
    assert rng.random() == np.random.default_rng(SEED).random()
    np.testing.assert_array_equal(SonarRing(noise_std=0.05).read(world, (0.0, 0.0, 0.0), R).ranges, exact)
    assert exact[0] == pytest.approx(0.75, abs=1e-12)


def test_sonar_ring_bounds():
    # accepted at the documented bounds' inside
    SonarRing(count=3)
    SonarRing(beam_half_angle=1.2)  # between pi/3 and pi/2
    SonarRing(max_range=0.5)
    SonarRing(noise_std=0.0)
    for kwargs, name in (({"count": 2}, "count"), ({"beam_half_angle": 0.0}, "beam_half_angle"),
                         ({"beam_half_angle": math.pi / 2}, "beam_half_angle"),
                         ({"beam_half_angle": -0.1}, "beam_half_angle"), ({"max_range": 0.0}, "max_range"),
                         ({"noise_std": -1e-3}, "noise_std")):
        with pytest.raises(ValueError, match=name):
            SonarRing(**kwargs)
    # a 3-sensor ring at 120 deg: sensor 0 hears the wall ahead at 1 - 0.25
    reading = SonarRing(count=3, beam_half_angle=0.5).read(World((Wall((1.0, -3.0), (1.0, 3.0)),)), (0.0, 0.0, 0.0), R)
    assert reading.ranges[0] == pytest.approx(0.75, abs=1e-12) and np.all(np.isinf(reading.ranges[1:]))


# --------------------------------------------------------------------------------------------
# camera: projection, visibility, failures, noise
# --------------------------------------------------------------------------------------------

# A robot whose lengths are all distinct from the paper-sim one and exact in binary. At pose
# (0, 0, 0), pan 0 the camera centre is C = (Dx + Cx, Cy, h) = (0.1875, 0.03125, 0.375), z_C = +x,
# y_C = +y, x_C = down: a world point P has camera coordinates (x, y, z) = (h - P_h, P_y - C_y,
# P_x - C_x), all exact, and image column 320 - focal_px y / z.
G = RobotGeometry(Dx=0.125, Cx=0.0625, Cy=0.03125, camera_height=0.375)
CX, CY, CH = 0.1875, 0.03125, 0.375
CAM = PinholeCamera()
KPX = CAM.focal_px  # pixels per unit of tan(angle), f = 1
HOME = (0.0, 0.0, 0.0)


def _col(y, z, k=KPX, width=640):
    return 0.5 * width - k * y / z


def _observe(world, points, sensor=None, pose=HOME, pan=0.0, step=0, geometry=G, rng=None, **kw):
    sensor = sensor or CameraSensor(CAM)
    rng = rng if rng is not None else np.random.default_rng(SEED)
    return sensor.observe(world, Landmark(np.asarray(points, float)), pose, pan, geometry, step, rng, **kw)


# the landmark of the occluder cases: four points at depth 4 (x = C_x + 4), 0.25 m either side of
# the optical axis, 0.75 m and 1.25 m high (above the camera: the lowest end of a line of sight is
# the camera's 0.375 m). Columns 320 -+ focal_px 0.0625.
SQUARE = [[CX + 4.0, CY + dy, hz] for hz in (0.75, 1.25) for dy in (0.25, -0.25)]
LO, HI = 320.0 - KPX * 0.0625, 320.0 + KPX * 0.0625


def _circle_cols(yc, zc, r, k=KPX):
    """Image columns of a circle's two tangents seen from the camera (camera coordinates y, z)."""
    gamma, delta = math.atan2(yc, zc), math.asin(r / math.hypot(yc, zc))
    return sorted(320.0 - k * math.tan(a) for a in (gamma - delta, gamma + delta))


def test_projection_turned_robot_other_geometry_and_focal_length():
    # Pose (1, 2, 0.4), pan 0.3, the geometry G, f = 2: camera centre by hand
    # C = M + Dx x_M + Cx x_P + Cy y_P, features X = f (h - P_h) / z, Y = f y / z with
    # y, z the components of P - C along y_C, z_C (1e-12).
    cam = PinholeCamera(f=2.0)
    pose, pan = (1.0, 2.0, 0.4), 0.3
    a = 0.4 + 0.3
    c = np.array([1.0 + 0.125 * math.cos(0.4) + 0.0625 * math.cos(a) - 0.03125 * math.sin(a),
                  2.0 + 0.125 * math.sin(0.4) + 0.0625 * math.sin(a) + 0.03125 * math.cos(a)])
    pts = np.array([[c[0] + 3.0 * math.cos(a) + 0.2 * -math.sin(a), c[1] + 3.0 * math.sin(a) + 0.2 * math.cos(a), 0.9],
                    [c[0] + 0.5 * math.cos(a) - 0.1 * -math.sin(a), c[1] + 0.5 * math.sin(a) - 0.1 * math.cos(a), 0.3]])
    obs = _observe(World(), pts, sensor=CameraSensor(cam), pose=pose, pan=pan)
    np.testing.assert_allclose(obs.z_true, [3.0, 0.5], rtol=1e-12)
    np.testing.assert_allclose(obs.s_true, [2.0 * (0.375 - 0.9) / 3.0, 2.0 * 0.2 / 3.0,
                                            2.0 * (0.375 - 0.3) / 0.5, 2.0 * -0.1 / 0.5], rtol=1e-12, atol=1e-14)
    assert obs.visible.all() and obs.image_available and not obs.failure
    np.testing.assert_array_equal(obs.s, obs.s_true)  # no noise configured


def test_points_on_and_behind_the_camera_plane():
    # Depth exactly 0 (x = C_x), behind (-1 m), 0.5 m and 2 m in front: the first two have no
    # projection (nan) and no depth (nan) and are not seen; the others project at y / z.
    pts = [[CX, CY + 0.1, 0.375], [CX - 1.0, CY, 0.375], [CX + 0.5, CY + 0.1, 0.375], [CX + 2.0, CY - 0.5, 0.875]]
    obs = _observe(World(), pts)
    assert np.isnan(obs.s_true[:4]).all() and np.isnan(obs.z_true[:2]).all()
    np.testing.assert_array_equal(obs.z_true[2:], [0.5, 2.0])
    np.testing.assert_allclose(obs.s_true[4:], [0.0, 0.2, -0.25, -0.25], rtol=1e-15, atol=0)
    np.testing.assert_array_equal(obs.visible, [False, False, True, True])
    # d_occ measured from the features that are seen only (no occluder: inf)
    assert math.isinf(obs.d_occ)


def test_hidden_defaults_to_false():
    obs = CameraSensor(CAM).observe(World(), Landmark(np.array(SQUARE)), HOME, 0.0, G, 0, np.random.default_rng(SEED))
    assert obs.visible.all() and obs.image_available


@pytest.mark.parametrize("with_obstacle", [False, True])
def test_field_of_view_each_side(with_obstacle):
    # Half fields of view: 30 deg horizontally (columns 0..640 <-> |y / z| <= 320 / focal_px) and
    # atan(240 / focal_px) vertically. Points 0.1 % inside / outside each of the four borders at
    # depth 3; with a tall obstacle elsewhere in the world (behind the camera, blocking nothing)
    # the answer is the same.
    ty, tx = 320.0 / KPX, 240.0 / KPX
    pts = []
    for s in (0.999, 1.001):
        pts += [[CX + 3.0, CY + s * ty * 3.0, 0.375], [CX + 3.0, CY - s * ty * 3.0, 0.375],
                [CX + 3.0, CY, 0.375 - s * tx * 3.0], [CX + 3.0, CY, 0.375 + s * tx * 3.0]]
    world = World((CircularObstacle((-2.0, 0.0), 0.3, height=3.0),)) if with_obstacle else World()
    obs = _observe(world, pts)
    np.testing.assert_array_equal(obs.visible, [True] * 4 + [False] * 4)


def test_tall_obstacle_in_front_hides_behind_the_landmark_does_not():
    # A 2 m tall thin cylinder (r = 0.02) half-way along the line of sight to the first point
    # (depth 2, lateral 0.125) hides exactly the two points of that column (floor projections
    # coincide; the cylinder is above both lines of sight): the other column's lines of sight pass
    # >= 0.12 m from its centre. The same cylinder 1 m behind the landmark on that line (depth 5, lateral
    # 0.3125) hides nothing and, being farther than the landmark, is no occluder: d_occ = inf.
    front = CircularObstacle((CX + 2.0, CY + 0.125), 0.02, height=2.0)
    obs = _observe(World((front,)), SQUARE)
    np.testing.assert_array_equal(obs.visible, [False, True, False, True])
    # d_occ: the seen features are at column HI; the cylinder's silhouette, tangents of
    # (y, z) = (0.125, 2), r = 0.02, lies at column LO: d_occ = HI - its right border (1e-9)
    left, right = _circle_cols(0.125, 2.0, 0.02)
    assert left < LO < right < HI
    assert obs.d_occ == pytest.approx(HI - right, abs=1e-9)
    behind = CircularObstacle((CX + 5.0, CY + 0.3125), 0.02, height=2.0)
    obs = _observe(World((behind,)), SQUARE)
    assert obs.visible.all() and math.isinf(obs.d_occ)


def test_occluder_depth_uses_the_near_side():
    # Occluders are obstacles nearer than the landmark (depth 4): a circle's nearest depth is
    # z_c - r. A tall circle at lateral 2 m, centre at depth 4.125, r = 0.25: centre beyond the
    # landmark but near side at 3.875 -> an occluder, off every line of sight; d_occ = LO minus
    # its right border column (tangents by hand). At depth 4.25 its near side is exactly 4.0
    # (binary-exact): not nearer -> inf; at 4.75 wholly behind -> inf.
    circle = CircularObstacle((CX + 4.125, CY + 2.0), 0.25, height=2.0)
    obs = _observe(World((circle,)), SQUARE)
    assert obs.visible.all()
    left, right = _circle_cols(2.0, 4.125, 0.25)
    assert 0 < right < LO
    assert obs.d_occ == pytest.approx(LO - right, abs=1e-9)
    for zc in (4.25, 4.75):
        obs = _observe(World((CircularObstacle((CX + zc, CY + 2.0), 0.25, height=2.0),)), SQUARE)
        assert obs.visible.all() and math.isinf(obs.d_occ), zc


def test_occluder_height_at_the_lowest_line_of_sight_end():
    # A circle off to the left (lateral 1, depth 2, r 0.2), not on any line of sight. It counts as an
    # occluder when its top is at or above the lowest of the camera (0.375) and the landmark's points
    # (0.75): at 0.375 yes (d_occ = LO - right border), at 0.37 no (inf).
    left, right = _circle_cols(1.0, 2.0, 0.2)
    for height, want in ((0.375, LO - right), (0.37, math.inf), (2.0, LO - right)):
        obs = _observe(World((CircularObstacle((CX + 2.0, CY + 1.0), 0.2, height=height),)), SQUARE)
        assert obs.visible.all()
        assert obs.d_occ == pytest.approx(want, abs=1e-9), height
    # a landmark below the camera: the lowest end is then the landmark's (0.25)
    low = [[p[0], p[1], 0.25] for p in SQUARE]
    for height, occ in ((0.25, True), (0.24, False)):
        obs = _observe(World((CircularObstacle((CX + 2.0, CY + 1.0), 0.2, height=height),)), low)
        assert obs.visible.all()
        assert math.isfinite(obs.d_occ) == occ, height


def test_d_occ_looks_past_skipped_obstacles():
    # The world lists, before the real occluder (the circle above), a low one (0.1 m: skipped), one
    # behind the camera and one beyond the landmark (not in the image / not nearer): d_occ is still
    # the real occluder's gap.
    left, right = _circle_cols(1.0, 2.0, 0.2)
    world = World((CircularObstacle((CX + 2.0, CY - 1.0), 0.2, height=0.1),
                   CircularObstacle((CX - 2.0, CY), 0.2, height=2.0),
                   CircularObstacle((CX + 6.0, CY - 1.0), 0.2, height=2.0),
                   CircularObstacle((CX + 2.0, CY + 1.0), 0.2, height=2.0)))
    obs = _observe(world, SQUARE)
    assert obs.visible.all()
    assert obs.d_occ == pytest.approx(LO - right, abs=1e-9)


def test_occluder_depth_is_the_mean_depth_of_points_in_front():
    # The landmark's depth is the mean of its points in front of the camera: points at 0.5 and 3.5
    # (mean 2) plus one exactly on the camera plane (depth 0, not counted). A tall circle off to
    # the left (lateral 1, r = 0.25) with near side at 1.5 is an occluder, at 2.5 it is not.
    pts = [[CX + 0.5, CY, 0.5], [CX + 3.5, CY, 0.75], [CX, CY + 0.1, 0.75]]
    col_pts = 320.0  # both seen points are on the optical axis
    for near, occ in ((1.5, True), (2.5, False)):
        zc = near + 0.25
        obs = _observe(World((CircularObstacle((CX + zc, CY + 1.0), 0.25, height=2.0),)), pts)
        np.testing.assert_array_equal(obs.visible, [True, True, False])
        if occ:
            _, right = _circle_cols(1.0, zc, 0.25)
            assert 0 < right < 320
            assert obs.d_occ == pytest.approx(col_pts - right, abs=1e-9)
        else:
            assert math.isinf(obs.d_occ)
    # a landmark nearer than 1 m (depth 0.75): a circle whose near side is at 1.5 is behind it (in view)
    near_pts = [[CX + 0.75, CY + 0.05, 0.5], [CX + 0.75, CY - 0.05, 0.5]]
    obs = _observe(World((CircularObstacle((CX + 1.75, CY + 1.0), 0.25, height=2.0),)), near_pts)
    assert obs.visible.all() and math.isinf(obs.d_occ)


def test_d_occ_zero_when_nothing_is_seen():
    # documented: d_occ = 0 when no feature is visible (hidden, or a failure)
    obs = _observe(World(), SQUARE, hidden=True)
    assert not obs.visible.any() and obs.d_occ == 0.0
    obs = _observe(World(), SQUARE, sensor=CameraSensor(CAM, failures=(ImageFailure(0, 1),)))
    assert not obs.visible.any() and obs.d_occ == 0.0 and obs.failure


def test_failure_windows_at_their_bounds():
    # ImageFailure(0, 1) covers step 0 only; ImageFailure(3, 1) step 3 only; ImageFailure(2, 2)
    # steps 2 and 3. The features are still computed during a failure, only not delivered as seen.
    for fl, steps in ((ImageFailure(0, 1), {0}), (ImageFailure(3, 1), {3}), (ImageFailure(2, 2), {2, 3})):
        sensor = CameraSensor(CAM, failures=(fl,))
        for k in range(6):
            obs = _observe(World(), SQUARE, sensor=sensor, step=k)
            assert obs.failure == (k in steps), (fl, k)
            assert obs.visible.any() != (k in steps), (fl, k)
            assert np.isfinite(obs.s_true).all()
    for start, length in ((-1, 1), (0, 0)):
        with pytest.raises(ValueError, match="image failure"):
            ImageFailure(start, length)


def test_feature_noise_mean_std_independence():
    # 2 px of noise: over 500 seeded observations the deviations (in pixels) have mean 0 (within 4
    # standard errors) and std 2 (5 %); within one observation they are independent draws.
    sensor = CameraSensor(CAM, feature_noise_px=2.0)
    rng = np.random.default_rng(SEED)
    dev = []
    for k in range(500):
        obs = _observe(World(), SQUARE, sensor=sensor, step=k, rng=rng)
        d = (obs.s - obs.s_true) * CAM.pixels_per_unit
        assert np.ptp(d) > 0
        dev.append(d)
    dev = np.array(dev)
    assert abs(dev.mean()) < 4 * 2.0 / math.sqrt(dev.size)
    assert dev.std() == pytest.approx(2.0, rel=0.05)
    np.testing.assert_allclose(dev.std(axis=0), 2.0, rtol=0.15)
    # no noise configured: s is exact and the shared generator is not drawn from
    rng = np.random.default_rng(SEED)
    obs = _observe(World(), SQUARE, rng=rng)
    np.testing.assert_array_equal(obs.s, obs.s_true)
    assert rng.random() == np.random.default_rng(SEED).random()


# --------------------------------------------------------------------------------------------
# camera: silhouettes of walls, of obstacles beside the camera, at the image borders
# --------------------------------------------------------------------------------------------

def test_wall_occluder_in_front():
    # A wall wholly in front, to the left: from (y, z) = (1.5, 2) to (0.75, 3), 2 m tall, crossing
    # no line of sight. Its silhouette spans the columns of its two ends; d_occ = LO minus the
    # nearer (right) one, 320 - focal_px 0.75 / 3 (1e-9). Listed with its ends swapped: the same.
    for a, b in (((1.5, 2.0), (0.75, 3.0)), ((0.75, 3.0), (1.5, 2.0))):
        wall = Wall((CX + a[1], CY + a[0]), (CX + b[1], CY + b[0]), height=2.0)
        obs = _observe(World((wall,)), SQUARE)
        assert obs.visible.all()
        assert obs.d_occ == pytest.approx(LO - _col(0.75, 3.0), abs=1e-9)
    # the mirror image, to the right: HI to the left end's column, 320 + focal_px 0.75 / 3
    wall = Wall((CX + 2.0, CY - 1.5), (CX + 3.0, CY - 0.75), height=2.0)
    assert _observe(World((wall,)), SQUARE).d_occ == pytest.approx(_col(-0.75, 3.0) - HI, abs=1e-9)


@pytest.mark.parametrize("behind_first", [True, False])
def test_wall_partly_behind_the_camera(behind_first):
    # A long wall passing the robot on its left, 5.7 deg off the heading: from (y, z) = (0.6, 3)
    # ahead to (-0.3, -6) behind; it crosses the camera plane z = 0 at y = 0.3 (to the left), so
    # the part in front fills the image from its far end's column 320 - focal_px 0.2 leftwards to
    # the border. The features, right of it, are at d_occ = LO - (320 - 0.2 focal_px) (1e-9). Its
    # far end behind the camera is on the *right*: taken unclipped it would put the silhouette on
    # the wrong side. 0.375 m tall (the camera's height): under every rising line of sight.
    ahead, back = (CX + 3.0, CY + 0.6), (CX - 6.0, CY - 0.3)
    wall = Wall(back, ahead, height=0.375) if behind_first else Wall(ahead, back, height=0.375)
    obs = _observe(World((wall,)), SQUARE)
    assert obs.visible.all()
    assert obs.d_occ == pytest.approx(LO - _col(0.6, 3.0), abs=1e-9)
    # the silhouette runs right to the border: features far to the left (y / z = 0.45, column 71,
    # seen over the wall) are under it, d_occ = 0
    far_left = [[CX + 4.0, CY + 1.8 + dy, hz] for hz in (0.75, 1.25) for dy in (0.0, 0.1)]
    obs = _observe(World((wall,)), far_left)
    assert obs.visible.all() and obs.d_occ == 0.0
    # a wall nearly along the axis, on the left at both ends: (0.5, -3) behind to (0.3, 3) ahead;
    # the silhouette runs from 320 - focal_px 0.1 leftwards: d_occ = LO - that column (1e-9)
    ahead, back = (CX + 3.0, CY + 0.3), (CX - 3.0, CY + 0.5)
    wall = Wall(back, ahead, height=0.375) if behind_first else Wall(ahead, back, height=0.375)
    obs = _observe(World((wall,)), SQUARE)
    assert obs.visible.all()
    assert obs.d_occ == pytest.approx(LO - _col(0.3, 3.0), abs=1e-9)
    # wholly behind the camera: nothing
    wall = Wall((CX - 1.0, CY + 0.6), (CX - 6.0, CY - 0.3), height=2.0)
    assert math.isinf(_observe(World((wall,)), SQUARE).d_occ)


def test_wall_depth_test_uses_its_nearest_end():
    # A wall to the left from (y, z) = (1.5, zn) to (1.0, 6): an occluder while its nearest end zn
    # is nearer than the landmark (4); zn = 4 exactly is not nearer (inf).
    for zn, occ in ((3.5, True), (4.0, False)):
        wall = Wall((CX + zn, CY + 1.5), (CX + 6.0, CY + 1.0), height=2.0)
        obs = _observe(World((wall,)), SQUARE)
        assert obs.visible.all()
        if occ:
            assert obs.d_occ == pytest.approx(LO - _col(1.0, 6.0), abs=1e-9)
        else:
            assert math.isinf(obs.d_occ)


def test_circle_beside_the_camera_fills_to_the_border():
    # A circle beside the camera on the left, its centre level with it (y, z) = (1, 0), r = 0.95:
    # the tangent nearer the axis is at gamma - delta = pi/2 - asin(0.95) = 18.2 deg; the other one
    # (> 90 deg) is behind the camera, so the silhouette runs from 320 - focal_px tan(18.2 deg) to
    # the left border. 0.375 m tall: under the lines of sight. d_occ = LO - that column (1e-9).
    circle = CircularObstacle((CX, CY + 1.0), 0.95, height=0.375)
    obs = _observe(World((circle,)), SQUARE)
    assert obs.visible.all()
    right = 320.0 - KPX * math.tan(math.pi / 2 - math.asin(0.95))
    assert 0 < right < LO
    assert obs.d_occ == pytest.approx(LO - right, abs=1e-9)


def test_wide_angle_silhouette_reaches_the_border():
    # A wide-angle camera (focal 100 px: 72.6 deg half field of view). The circle beside the
    # camera above covers every column left of 320 - 100 tan(18.2 deg) = 287; features far to the
    # left (at 65 deg, column 320 - 100 tan 65 deg = 105.5) are under it: d_occ = 0.
    cam = PinholeCamera(focal_px=100.0)
    ty = math.tan(math.radians(65.0))
    pts = [[CX + 1.0, CY + ty, 0.75], [CX + 1.0, CY + ty, 1.0], [CX + 2.0, CY + 2.0 * ty, 1.0]]
    circle = CircularObstacle((CX, CY + 1.0), 0.95, height=0.375)
    obs = _observe(World((circle,)), pts, sensor=CameraSensor(cam))
    assert obs.visible.all()
    assert obs.d_occ == 0.0
    # the circle moved away (out of the image behind the camera): no occluder
    obs = _observe(World((CircularObstacle((CX - 3.0, CY + 1.0), 0.95, height=0.375),)), pts, sensor=CameraSensor(cam))
    assert obs.visible.all() and math.isinf(obs.d_occ)


def test_silhouette_just_inside_the_left_border():
    # A tall circle on the left whose right tangent is at column 0.5 (inside the image: counted),
    # and one whose right tangent is at column -0.5 (outside: inf). Tangent angle
    # atan((320 - col) / focal_px), circle r = 0.1 at distance 2 on the ray at that angle + asin(0.05).
    for col, occ in ((0.5, True), (-0.5, False)):
        a = math.atan((320.0 - col) / KPX) + math.asin(0.05)
        circle = CircularObstacle((CX + 2.0 * math.cos(a), CY + 2.0 * math.sin(a)), 0.1, height=2.0)
        obs = _observe(World((circle,)), SQUARE)
        assert obs.visible.all()
        if occ:
            assert obs.d_occ == pytest.approx(LO - col, abs=1e-6)
        else:
            assert math.isinf(obs.d_occ)
    # and the right border: left tangent at column 639.5 (counted) or 640.5 (inf)
    for col, occ in ((639.5, True), (640.5, False)):
        a = math.atan((320.0 - col) / KPX) - math.asin(0.05)
        circle = CircularObstacle((CX + 2.0 * math.cos(a), CY + 2.0 * math.sin(a)), 0.1, height=2.0)
        obs = _observe(World((circle,)), SQUARE)
        if occ:
            assert obs.d_occ == pytest.approx(col - HI, abs=1e-6)
        else:
            assert math.isinf(obs.d_occ)


def test_silhouette_columns_scale_with_focal_px_not_f():
    # f = 2 (image-plane units of 2 focal lengths): pixel columns are still 320 - focal_px tan(angle).
    cam = PinholeCamera(f=2.0)
    circle = CircularObstacle((CX + 2.0, CY + 1.0), 0.2, height=2.0)
    obs = _observe(World((circle,)), SQUARE, sensor=CameraSensor(cam))
    _, right = _circle_cols(1.0, 2.0, 0.2, k=cam.focal_px)
    assert obs.d_occ == pytest.approx(LO - right, abs=1e-9)
