"""The simulated world and the robot's sensors: sonar ring, camera visibility and d_occ, encoders, platform.

References are worked out by hand (distances to a wall or a circle, tangent angles of a
circle seen from the camera, segment-circle distances) and never call the code under test.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from experiments.sim import scenario as scenarios
from robot.sim.encoders import EncoderModel, Encoders
from robot.geometry import PAPER_SIM_GEOMETRY
from robot.landmark import Landmark
from robot.sim.platform import PlatformLimits
from robot.sim.sonar import SonarRing
from robot.sim.vision import CameraSensor, ImageFailure
from robot.sim.world import CircularObstacle, Wall, World, cone_range, segment_blocked

from tests.helpers import SEED

RADIUS = 0.2


def _wrap(a):
    return (a + math.pi) % (2 * math.pi) - math.pi


# --------------------------------------------------------------------------------------------
# sonar ring
# --------------------------------------------------------------------------------------------

WALL_X1 = World((Wall((1.0, -3.0), (1.0, 3.0)),))


def test_sonar_wall_ahead():
    # Sensor 0 sits at (0.2, 0) with its axis along the wall's normal: its first echo is the wall's
    # nearest point (1, 0), 0.8 m away (1e-9: one subtraction). The ring is symmetric about x_M,
    # so the fitted line is exactly vertical: its normal alpha + pi/2, pointing from the obstacle
    # to the robot, is pi (1e-6).
    reading = SonarRing().read(WALL_X1, (0.0, 0.0, 0.0), RADIUS)
    assert reading.d_coll == pytest.approx(0.8, abs=1e-9)
    assert reading.ranges[0] == pytest.approx(0.8, abs=1e-9)
    assert _wrap(reading.alpha + math.pi / 2 - math.pi) == pytest.approx(0.0, abs=1e-6)
    # sensor 1 (bearing 22.5 deg) sees the wall first along its cone edge at 10 deg
    x1 = RADIUS * math.cos(math.pi / 8)
    assert reading.ranges[1] == pytest.approx((1.0 - x1) / math.cos(math.pi / 8 - math.radians(12.5)), abs=1e-9)
    # sensors facing away get nothing
    assert np.all(np.isinf(reading.ranges[5:12]))


def test_sonar_alpha_is_relative_to_heading_exact_rotation():
    # Heading rotated by a multiple of the sensor spacing (2 pi / 16): the ring sees the same
    # pattern shifted by one sensor, so alpha rotates by exactly -phi (1e-9) and d_coll is unchanged.
    phi = 2 * math.pi / 16
    base = SonarRing().read(WALL_X1, (0.0, 0.0, 0.0), RADIUS)
    rot = SonarRing().read(WALL_X1, (0.0, 0.0, -phi), RADIUS)
    assert rot.d_coll == pytest.approx(0.8, abs=1e-9)
    assert _wrap(rot.alpha - (base.alpha + phi)) == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize("phi", [0.7, -0.7])
def test_sonar_alpha_is_relative_to_heading(phi):
    # Heading 0.7 rad: alpha (in F_M) rotates by -0.7. The hit points are placed on the sensors'
    # axes (a sonar reports no bearing) and no axis lies on the wall's normal any more, so the line
    # fit is off by a fraction of the sensor spacing (pi / 16 = 0.196 rad): observed 0.041 rad;
    # tolerance 0.06 rad. d_coll is exact: sensor 14 (resp. 2), at bearing -pi/4 (+pi/4), has the
    # wall's nearest point inside its cone (4.9 deg off its axis), at 1 - 0.2 cos(0.7 - pi/4).
    reading = SonarRing().read(WALL_X1, (0.0, 0.0, phi), RADIUS)
    assert reading.d_coll == pytest.approx(1.0 - RADIUS * math.cos(abs(phi) - math.pi / 4), abs=1e-9)
    base = SonarRing().read(WALL_X1, (0.0, 0.0, 0.0), RADIUS)
    assert abs(_wrap(reading.alpha - (base.alpha - phi))) <= 0.06
    # the world-frame normal stays pi
    assert abs(_wrap(reading.alpha + phi + math.pi / 2 - math.pi)) <= 0.06


@pytest.mark.parametrize("heading", [math.atan2(0.3, 2.0), math.atan2(0.3, 2.0) + 2 * math.pi * 3 / 16])
def test_sonar_circle_on_a_sensor_axis(heading):
    # A circle of radius 0.5 at (2, 0.3) with a sensor axis through its centre (sensor 0, then
    # sensor 13 after turning by 3 sensor spacings): the echo is the circle's nearest point to the
    # robot, hypot(2, 0.3) - 0.5 - 0.2 (1e-9); with a single nearest hit pattern symmetric about
    # that axis, the normal points along it, from the circle to the robot (1e-6).
    world = World((CircularObstacle((2.0, 0.3), 0.5),))
    reading = SonarRing().read(world, (0.0, 0.0, heading), RADIUS)
    assert reading.d_coll == pytest.approx(math.hypot(2.0, 0.3) - 0.5 - RADIUS, abs=1e-9)
    normal_world = math.atan2(-0.3, -2.0)
    assert _wrap(reading.alpha + heading + math.pi / 2 - normal_world) == pytest.approx(0.0, abs=1e-6)


def test_sonar_nothing_in_range():
    world = World((Wall((5.0, -3.0), (5.0, 3.0)), CircularObstacle((-4.0, 0.0), 0.3)))
    reading = SonarRing(max_range=3.0).read(world, (0.0, 0.0, 0.0), RADIUS)
    assert math.isinf(reading.d_coll) and math.isnan(reading.alpha)
    assert np.all(np.isinf(reading.ranges))
    # within a longer range: the wall ahead at 5 - 0.2 (sensor 0), the circle behind at
    # 4 - 0.3 - 0.2 (sensor 8, on its axis); d_coll is the nearer (1e-9)
    reading = SonarRing(max_range=6.0).read(world, (0.0, 0.0, 0.0), RADIUS)
    assert reading.ranges[0] == pytest.approx(4.8, abs=1e-9)
    assert reading.ranges[8] == pytest.approx(3.5, abs=1e-9)
    assert reading.d_coll == pytest.approx(3.5, abs=1e-9)
    empty = SonarRing().read(World(), (0.0, 0.0, 0.0), RADIUS)
    assert math.isinf(empty.d_coll) and math.isnan(empty.alpha)


def test_sonar_noise_is_seeded():
    ring = SonarRing(noise_std=0.01)
    a = ring.read(WALL_X1, (0.0, 0.0, 0.0), RADIUS, np.random.default_rng(SEED))
    b = ring.read(WALL_X1, (0.0, 0.0, 0.0), RADIUS, np.random.default_rng(SEED))
    np.testing.assert_array_equal(a.ranges, b.ranges)
    assert a.d_coll != 0.8


HALF = 0.2  # cone half-angle (rad) for the hand-made cases
ORIGIN = np.zeros((1, 2))
AXIS = np.zeros(1)


def _point_wall(angle, r=1.0, length=1e-3):
    """A short wall (1 mm) at polar (r, angle), running radially outwards: all of it at that bearing."""
    a = np.array([r * math.cos(angle), r * math.sin(angle)])
    return Wall(tuple(a), tuple(a * (1 + length / r)))


def test_cone_range_point_wall_at_the_edge():
    # a point-like wall 1e-4 rad inside the cone's edge is seen at its distance 1 (its near end,
    # exactly 1 up to the representation of cos/sin: 1e-12); 1e-4 rad outside it is not seen.
    inside = cone_range(_point_wall(HALF - 1e-4), ORIGIN, AXIS, HALF)
    assert inside[0] == pytest.approx(1.0, abs=1e-12)
    outside = cone_range(_point_wall(HALF + 1e-4), ORIGIN, AXIS, HALF)
    assert math.isinf(outside[0])
    # the same at the other edge
    assert cone_range(_point_wall(-HALF + 1e-4), ORIGIN, AXIS, HALF)[0] == pytest.approx(1.0, abs=1e-12)
    assert math.isinf(cone_range(_point_wall(-HALF - 1e-4), ORIGIN, AXIS, HALF)[0])


def test_cone_range_wall_end_inside_cone():
    # wall x = 1 from y = 0.1 (inside the cone, tan(0.2) = 0.203) to y = 2: the nearest point in the
    # cone is the end (1, 0.1), at hypot(1, 0.1) (1e-12), not the edge ray's hit at 1 / cos(0.2).
    wall = Wall((1.0, 0.1), (1.0, 2.0))
    assert cone_range(wall, ORIGIN, AXIS, HALF)[0] == pytest.approx(math.hypot(1.0, 0.1), abs=1e-12)
    # from y = 0.5 on it is outside the cone altogether
    assert math.isinf(cone_range(Wall((1.0, 0.5), (1.0, 2.0)), ORIGIN, AXIS, HALF)[0])
    # across the axis: the foot of the perpendicular, 1 (1e-12)
    assert cone_range(Wall((1.0, -2.0), (1.0, 2.0)), ORIGIN, AXIS, HALF)[0] == pytest.approx(1.0, abs=1e-12)
    # the wall x + y = 1.5 from (0.2, 1.3) to (1.5, 0): its nearest point overall (0.75, 0.75) is
    # outside the cone; inside it, distance falls towards the upper edge ray, hit at
    # r (cos 0.2 + sin 0.2) = 1.5 (1e-12)
    wall = Wall((0.2, 1.3), (1.5, 0.0))
    assert cone_range(wall, ORIGIN, AXIS, HALF)[0] == pytest.approx(1.5 / (math.cos(HALF) + math.sin(HALF)), abs=1e-12)


def test_cone_range_circle():
    # circle of radius 0.2 at distance 2 on the axis: 1.8; moved off the cone (2 rad): nothing
    circ = CircularObstacle((2.0, 0.0), 0.2)
    assert cone_range(circ, ORIGIN, AXIS, HALF)[0] == pytest.approx(1.8, abs=1e-12)
    far = CircularObstacle((2 * math.cos(1.0), 2 * math.sin(1.0)), 0.2)
    assert math.isinf(cone_range(far, ORIGIN, AXIS, HALF)[0])


def test_segment_blocked():
    a3 = np.array([0.0, 0.0, 0.5])
    b3 = np.array([[4.0, 0.0, 0.5]])
    # a 1 m tall circle on the line of sight at height 0.5: blocked; 0.3 m tall: seen over it
    assert segment_blocked(CircularObstacle((2.0, 0.0), 0.3, height=1.0), a3, b3)[0]
    assert not segment_blocked(CircularObstacle((2.0, 0.0), 0.3, height=0.3), a3, b3)[0]
    # off the line by more than its radius: not blocked, however tall
    assert not segment_blocked(CircularObstacle((2.0, 0.5), 0.3, height=5.0), a3, b3)[0]
    # beyond the end point: not blocked
    assert not segment_blocked(CircularObstacle((5.0, 0.0), 0.3, height=5.0), a3, b3)[0]
    # a rising line (0.2 -> 1.8 over 4 m, 0.4 per m) enters the circle (2, 0) r = 0.3 at x = 1.7,
    # height 0.88, and leaves at x = 2.3, height 1.12: its lowest point inside decides.
    rising = np.array([[4.0, 0.0, 1.8]])
    a_low = np.array([0.0, 0.0, 0.2])
    assert segment_blocked(CircularObstacle((2.0, 0.0), 0.3, height=0.9), a_low, rising)[0]
    assert not segment_blocked(CircularObstacle((2.0, 0.0), 0.3, height=0.85), a_low, rising)[0]
    # walls: crossed and tall, crossed and low, not crossed
    assert segment_blocked(Wall((2.0, -1.0), (2.0, 1.0), height=1.0), a3, b3)[0]
    assert not segment_blocked(Wall((2.0, -1.0), (2.0, 1.0), height=0.4), a3, b3)[0]
    assert not segment_blocked(Wall((2.0, 1.0), (2.0, 3.0), height=5.0), a3, b3)[0]
    # several end points at once
    many = np.array([[4.0, 0.0, 0.5], [4.0, 2.0, 0.5], [1.0, 0.0, 0.5]])
    np.testing.assert_array_equal(segment_blocked(CircularObstacle((2.0, 0.0), 0.3, 1.0), a3, many),
                                  [True, False, False])


def test_world_clearance():
    world = World((Wall((1.0, -3.0), (1.0, 3.0)), CircularObstacle((-2.0, 0.0), 0.5)))
    assert world.clearance((0.0, 0.0), RADIUS) == pytest.approx(0.8, abs=1e-12)
    assert world.clearance((-1.0, 0.0), RADIUS) == pytest.approx(0.3, abs=1e-12)
    assert world.clearance((-2.1, 0.0), RADIUS) < 0  # inside the cylinder


# --------------------------------------------------------------------------------------------
# camera: visibility and d_occ
# --------------------------------------------------------------------------------------------

PAPER = scenarios.load("paper-sim")
GOAL = PAPER.goal_pose
CAM = PAPER.camera.camera
K = CAM.pixels_per_unit * CAM.f  # focal length in pixels


def _centre(pose=GOAL, pan=0.0, g=PAPER_SIM_GEOMETRY):
    """Camera centre by hand: M + Dx x_M + Cx x_P + Cy y_P."""
    x, y, phi = pose
    a = phi + pan
    return np.array([x + g.Dx * math.cos(phi) + g.Cx * math.cos(a) - g.Cy * math.sin(a),
                     y + g.Dx * math.sin(phi) + g.Cx * math.sin(a) + g.Cy * math.cos(a)])


def _observe(world, landmark=PAPER.landmark, sensor=None, pose=GOAL, pan=0.0, step=0, hidden=False):
    sensor = sensor or CameraSensor(CAM)
    return sensor.observe(world, landmark, pose, pan, PAPER.geometry, step, np.random.default_rng(SEED), hidden)


def test_all_visible_at_goal():
    obs = _observe(PAPER.world)
    assert obs.visible.all() and obs.image_available and not obs.failure
    assert math.isinf(obs.d_occ)
    # at the goal (heading 0, pan 0) the camera frame is the world's: X = -(h - 0.5) / depth,
    # Y = (y - y_C) / depth with depth = 6 - x_C (1e-12)
    c = _centre()
    pts = PAPER.landmark.points
    depth = pts[:, 0] - c[0]
    np.testing.assert_allclose(obs.z_true, depth, rtol=1e-12)
    np.testing.assert_allclose(obs.s_true[1::2], (pts[:, 1] - c[1]) / depth, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(obs.s_true[0::2], -(pts[:, 2] - 0.5) / depth, rtol=1e-12, atol=1e-15)


def _dist_point_segment(p, a, b):
    ab = b - a
    t = min(max(float((p - a) @ ab / (ab @ ab)), 0.0), 1.0)
    return float(np.hypot(*(p - (a + t * ab))))


def test_tall_circle_hides_the_points_behind_it():
    # A thin tall cylinder half-way to the landmark, on the line of sight of the column y = +0.2:
    # by plane geometry, the points hidden are those whose floor segment from the camera passes
    # within the radius of its centre (the cylinder is 2 m tall, above every line of sight).
    c = _centre()
    pts = PAPER.landmark.points
    target = pts[np.argmax(pts[:, 1])]  # a point of the column y = +0.2
    frac = 0.5
    centre = c + frac * (target[:2] - c)
    circle = CircularObstacle(tuple(centre), 0.03, height=2.0)
    obs = _observe(World((circle,)))
    want = np.array([_dist_point_segment(centre, c, p[:2]) > 0.03 for p in pts])
    np.testing.assert_array_equal(obs.visible, want)
    assert want.sum() == 6 and not want[np.isclose(pts[:, 1], target[1])].any()
    assert not obs.image_available
    # d_occ is measured from the features still seen (columns y = 0 and y = -0.2) to the
    # occluder's right border (it sits at smaller columns, to their left): 1e-9 px
    cols = 320.0 - K * (pts[want, 1] - c[1]) / (pts[want, 0] - c[0])
    left, right = _circle_columns(centre, 0.03, c)
    assert obs.d_occ == pytest.approx(cols.min() - right, abs=1e-9)
    assert obs.d_occ > 10.0


def test_point_outside_field_of_view():
    # 30 deg horizontal half field of view: a point at 1.05 m depth and 5 m to the side is outside,
    # one 0.3 m to the side (16 deg) inside; a point behind the camera is not seen either.
    c = _centre()
    lm = Landmark(np.array([[6.0, 0.3, 0.5], [6.0, 5.0, 0.5], [6.0, -0.3, 0.6], [c[0] - 1.0, 0.0, 0.5]]))
    obs = _observe(World(), landmark=lm)
    np.testing.assert_array_equal(obs.visible, [True, False, True, False])
    # at the border: columns 0..640 map to Y in [-320 / K, 320 / K]
    y_edge = 320.0 / K * (6.0 - c[0])
    lm = Landmark(np.array([[6.0, c[1] + 0.999 * y_edge, 0.5], [6.0, c[1] + 1.001 * y_edge, 0.5]]))
    np.testing.assert_array_equal(_observe(World(), landmark=lm).visible, [True, False])


def test_scheduled_failure_hides_exactly_its_steps():
    sensor = CameraSensor(CAM, failures=(ImageFailure(7, 4),))
    seen = {k: _observe(World(), sensor=sensor, step=k) for k in range(4, 14)}
    for k, obs in seen.items():
        lost = 7 <= k <= 10
        assert obs.failure == lost, k
        assert (not obs.visible.any()) if lost else obs.visible.all(), k
    with pytest.raises(ValueError):
        ImageFailure(3, 0)
    with pytest.raises(ValueError):
        ImageFailure(-1, 5)


def test_hidden_hides_everything():
    obs = _observe(World(), hidden=True)
    assert not obs.visible.any()
    assert not obs.failure


def _circle_columns(centre_xy, r, cam_centre):
    """Columns 320 - K tan(gamma -+ delta) of a circle's tangents, camera looking along +x."""
    d = np.asarray(centre_xy) - cam_centre
    yc, zc = d[1], d[0]
    gamma, delta = math.atan2(yc, zc), math.asin(r / math.hypot(yc, zc))
    return sorted(320.0 - K * math.tan(a) for a in (gamma - delta, gamma + delta))


@pytest.mark.parametrize("side", [+1, -1])
def test_d_occ_circle_off_to_one_side(side):
    # A tall circle 0.55 m ahead of the camera and 0.33 m to the side, not on any line of sight:
    # d_occ is the column gap between the features' extreme column (320 - K Y) and the circle's
    # nearer border (320 - K tan(gamma -+ delta)): hand computation, 1e-9 px.
    c = _centre()
    centre = (c[0] + 0.55, c[1] + side * 0.33)
    circle = CircularObstacle(centre, 0.05, height=2.0)
    obs = _observe(World((circle,)))
    assert obs.visible.all()
    pts = PAPER.landmark.points
    cols = 320.0 - K * (pts[:, 1] - c[1]) / (pts[:, 0] - c[0])
    left, right = _circle_columns(centre, 0.05, c)
    want = (cols.min() - right) if side > 0 else (left - cols.max())
    assert want > 100.0
    assert obs.d_occ == pytest.approx(want, abs=1e-9)


def test_d_occ_without_occluder_in_view():
    c = _centre()
    # out of the field of view (74 deg to the side), behind the camera, or behind the landmark
    for centre in ((c[0] + 0.55, c[1] + 2.0), (c[0] - 1.0, c[1]), (7.0, 0.0)):
        obs = _observe(World((CircularObstacle(centre, 0.1, height=2.0),)))
        assert math.isinf(obs.d_occ), centre
        assert obs.visible.all()
    assert math.isinf(_observe(World()).d_occ)


def test_low_obstacle_is_not_an_occluder():
    # 0.2 m tall, below the camera (0.5 m) and the landmark's lowest points (0.3 m), right under
    # the lines of sight (which stay above 0.37 m over its footprint): neither hides nor counts.
    c = _centre()
    centre = (c[0] + 0.55, c[1])
    obs = _observe(World((CircularObstacle(centre, 0.1, height=0.2),)))
    assert obs.visible.all()
    assert math.isinf(obs.d_occ)


def test_d_occ_zero_when_overlapping_features():
    # The same footprint 0.35 m tall: still under every line of sight (>= 0.376 m over it), so every
    # point is seen, but its top is above the landmark's lowest points (0.3 m): an occluder, whose
    # silhouette covers the features' columns, so d_occ = 0.
    c = _centre()
    obs = _observe(World((CircularObstacle((c[0] + 0.55, c[1]), 0.1, height=0.35),)))
    assert obs.visible.all()
    assert obs.d_occ == 0.0


def test_feature_noise_is_seeded_and_sized():
    # 1 px of noise: measured - true, in pixels, has std 1 px over 9 x 2 x 400 draws (10 %)
    sensor = CameraSensor(CAM, feature_noise_px=1.0)
    rng = np.random.default_rng(SEED)
    diffs = []
    for k in range(400):
        obs = sensor.observe(World(), PAPER.landmark, GOAL, 0.0, PAPER.geometry, k, rng)
        diffs.append((obs.s - obs.s_true) * CAM.pixels_per_unit)
    assert np.std(diffs) == pytest.approx(1.0, rel=0.1)
    a = sensor.observe(World(), PAPER.landmark, GOAL, 0.0, PAPER.geometry, 0, np.random.default_rng(1))
    b = sensor.observe(World(), PAPER.landmark, GOAL, 0.0, PAPER.geometry, 0, np.random.default_rng(1))
    np.testing.assert_array_equal(a.s, b.s)


# --------------------------------------------------------------------------------------------
# encoders and platform
# --------------------------------------------------------------------------------------------

def _applied(i):
    return np.array([0.1 * i, -0.05 * i, 0.02 * i + 0.01])


@pytest.mark.parametrize("k", [0, 1, 3])
def test_encoder_delay(k):
    enc = Encoders(EncoderModel(delay_steps=k))
    rng = np.random.default_rng(SEED)
    for i in range(10):
        q = enc.read_velocity(_applied(i), rng)
        # the velocity applied k periods ago (the first one until k periods have passed)
        np.testing.assert_array_equal(q, _applied(max(i - k, 0)))


def test_encoder_delay_fraction():
    # a delay of 0.4 period: 0.6 of the newest plus 0.4 of the one before (1e-15)
    enc = Encoders(EncoderModel(delay_fraction=0.4))
    rng = np.random.default_rng(SEED)
    enc.read_velocity(_applied(0), rng)
    for i in range(1, 5):
        np.testing.assert_allclose(enc.read_velocity(_applied(i), rng), 0.6 * _applied(i) + 0.4 * _applied(i - 1),
                                   rtol=1e-15, atol=1e-16)


def test_encoder_drift_is_a_velocity_bias():
    # drift: a constant bias on each velocity, so the odometry (the integral) drifts by drift * t
    drift = np.array([0.002, -0.001, 0.0005])
    enc = Encoders(EncoderModel(drift=tuple(drift)))
    rng = np.random.default_rng(SEED)
    T, total = 0.05, np.zeros(3)
    for i in range(40):
        q = enc.read_velocity(_applied(i), rng)
        np.testing.assert_allclose(q, _applied(i) + drift, rtol=1e-15, atol=1e-16)
        total += (q - _applied(i)) * T
    np.testing.assert_allclose(total, drift * 40 * T, rtol=1e-12)


def test_encoder_noise_std():
    # 20000 seeded draws: the sample std of each component is within 5 % of the configured one
    # (its standard error is 1 / sqrt(2 N) = 0.5 %) and the mean within 4 standard errors of 0.
    std = np.array([0.01, 0.02, 0.005])
    enc = Encoders(EncoderModel(velocity_noise_std=tuple(std), pan_noise_std=0.003))
    rng = np.random.default_rng(SEED)
    N = 20000
    q = np.array([enc.read_velocity(np.zeros(3), rng) for _ in range(N)])
    np.testing.assert_allclose(q.std(axis=0), std, rtol=0.05)
    assert np.all(np.abs(q.mean(axis=0)) < 4 * std / math.sqrt(N))
    pans = np.array([enc.read_pan(0.3, rng) for _ in range(N)])
    assert np.std(pans) == pytest.approx(0.003, rel=0.05)
    assert abs(np.mean(pans) - 0.3) < 4 * 0.003 / math.sqrt(N)
    # no noise: exact
    assert Encoders().read_pan(0.3, rng) == 0.3


def test_encoder_model_rejects_bad_values():
    for kwargs, name in (({"delay_steps": -1}, "delay_steps"), ({"delay_steps": 1.5}, "delay_steps"),
                         ({"velocity_noise_std": (0.1, -0.1, 0.0)}, "velocity_noise_std"),
                         ({"pan_noise_std": -1.0}, "pan_noise_std"), ({"drift": (0.0, 0.0)}, "drift")):
        with pytest.raises(ValueError, match=name):
            EncoderModel(**kwargs)


def test_platform_limits_apply_by_hand():
    lim = PlatformLimits(v_max=0.6, w_max=1.2, varpi_max=2.0, a_v=1.0, a_w=3.0, a_varpi=6.0)
    dt = 0.1  # steps per period: 0.1 m/s, 0.3 rad/s, 0.6 rad/s
    # v: 0.55 + min(0.45, 0.1) = 0.65, then clipped to 0.6; omega: 0 - 0.3; varpi: reached (0.05)
    np.testing.assert_allclose(lim.apply([1.0, -2.0, 0.05], [0.55, 0.0, 0.0], dt), [0.6, -0.3, 0.05], rtol=1e-15)
    # order: acceleration first, then velocity. From v = 0.9 (beyond v_max) commanding 0.9:
    # rate-limit gives 0.9, then clip 0.6 (velocity-first would give 0.8).
    np.testing.assert_allclose(lim.apply([0.9, 0.0, 0.0], [0.9, 0.0, 0.0], dt), [0.6, 0.0, 0.0], rtol=1e-15)
    # negative side: -0.5 -> -0.6 (rate) -> -0.6; omega -1.1 -> -1.4 (rate) -> -1.2 (clip)
    np.testing.assert_allclose(lim.apply([-0.7, -2.0, -3.0], [-0.5, -1.1, -1.9], dt), [-0.6, -1.2, -2.0], rtol=1e-15)
    # within every limit: unchanged
    np.testing.assert_allclose(lim.apply([0.31, 0.2, -0.4], [0.3, 0.1, -0.1], dt), [0.31, 0.2, -0.4], rtol=1e-15)


def test_platform_limits_reject_bad_values():
    with pytest.raises(ValueError, match="a_v"):
        PlatformLimits(a_v=0.0)
    with pytest.raises(ValueError, match="radius"):
        PlatformLimits(radius=-0.2)


def test_each_obstacle_gives_its_own_silhouette_and_column_depths():
    """The camera and the renderer ask the obstacle (no dispatch on its type): a cylinder of radius 0.5 at
    2 m straight ahead spans +-asin(1/4); a wall across the axis at 3 m is 3 m deep along every column."""
    centre, z_c, y_c = np.array([0.0, 0.0, 0.5]), np.array([1.0, 0.0]), np.array([0.0, 1.0])
    delta = math.asin(0.25)
    np.testing.assert_allclose(CircularObstacle((2.0, 0.0), 0.5).silhouette_angles(centre, z_c, y_c, 10.0),
                               [-delta, delta], rtol=0, atol=1e-15)
    assert CircularObstacle((2.0, 0.0), 0.5).silhouette_angles(centre, z_c, y_c, 1.0) is None  # not nearer
    wall = Wall((3.0, -1.0), (3.0, 1.0))
    np.testing.assert_allclose(wall.silhouette_angles(centre, z_c, y_c, 10.0),
                               [math.atan2(-1.0, 3.0), math.atan2(1.0, 3.0)], rtol=0, atol=1e-15)
    assert Wall((-3.0, -1.0), (-3.0, 1.0)).silhouette_angles(centre, z_c, y_c, 10.0) is None  # behind
    h = np.array([[1.0, 1.0, 1.0], [-0.2, 0.0, 0.2]])  # three columns' rays per unit depth
    np.testing.assert_allclose(wall.column_depths(centre[:2], h), [3.0, 3.0, 3.0], rtol=0, atol=1e-15)
    np.testing.assert_allclose(CircularObstacle((2.0, 0.0), 0.5).column_depths(centre[:2], h)[1], 1.5, atol=1e-15)
