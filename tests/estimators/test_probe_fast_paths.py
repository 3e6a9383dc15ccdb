"""Every one-sample fast path (a Python-float twin of an array function) against its array path, and
the float path of ``J_r^-1`` against eq. (1) (issue 29, item 7, g-h).

The closed loop calls each function with one sample (a float angle, a ``(3,)`` pose), and each
function then takes a path on Python floats written beside its numpy one. The other tests mostly
call the array paths, so a slip in a float twin (a sign, a swapped term) survived them. Here every
twin is compared with its array path at seeded random inputs, for both test geometries of
``helpers.GEOMETRIES`` (every length different, a negative ``C_x``, ``f != 1``).

Tolerances, and why:

- twins without transcendental functions (clips, products and sums in the same order, numpy's own
  dot product in both): **bit for bit**, as each IEEE operation is correctly rounded;
- twins that call ``math.sin``/``math.cos`` where the array path calls ``np.sin``/``np.cos``: both are
  within an ulp of the true value but need not agree bit for bit on every CPU (numpy's SIMD loops),
  so **4 ulps of the entries' scale** (``ULPS * eps * scale``). They agree to the bit on the machine
  these tests were written on; a wrong sign or term is off by ``C_x``, ``C_y``, ``D_x`` or more
  (>= 2e-2 here), twelve orders of magnitude above.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from control.avoidance import pan_tracking_velocity
from robot.camera import PinholeCamera
from robot.geometry import RobotGeometry, reduced_jacobian, reduced_jacobian_inverse, reduced_screw
from robot.interaction import point_interaction_matrix
from robot.kinematics import move
from robot.landmark import Landmark, camera_frame, project
from robot.obstacle_tracking import ObstacleTrack, _associate, echo_groups, hit_points
from robot.sim.platform import PlatformLimits
from robot.sim.vision import CameraSensor
from robot.sim.world import Wall, World

from tests.helpers import GEOMETRIES, SEED

EPS = float(np.finfo(float).eps)
ULPS = 4
DRAWS = 300


def assert_within_ulps(fast, array, scale: float, what: str) -> None:
    np.testing.assert_allclose(fast, array, rtol=0, atol=ULPS * EPS * scale, err_msg=what)


def hand_jacobian(theta: float, g: RobotGeometry) -> np.ndarray:
    """``J_r(theta)`` of eq. (1), written here from the paper (rows ``(V_yC, V_zC, Omega_xC)``)."""
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[-s, g.Dx * c + g.Cx, g.Cx], [c, g.Dx * s - g.Cy, -g.Cy], [0.0, -1.0, -1.0]])


def random_poses(rng: np.random.Generator) -> np.ndarray:
    """DRAWS poses ``(x, y, phi)``: positions in [-5, 5] m, headings in [-pi, pi]."""
    xy = rng.uniform(-5, 5, (DRAWS, 2))
    return np.column_stack([xy, rng.uniform(-math.pi, math.pi, DRAWS)])


geometries = pytest.mark.parametrize("geometry, f", GEOMETRIES.values(), ids=GEOMETRIES.keys())


# --------------------------------------------------------------------------------------------
# (g) the float path of J_r^-1 is the inverse of eq. (1)
# --------------------------------------------------------------------------------------------

def test_g_jacobian_inverse_float_path_at_a_quarter_turn_by_hand():
    """theta = pi/2 (c = 0, s = 1), D_x = 0.1, C_x = 0.05, C_y = 0.02: the adjugate over det = D_x is
    ``[[-Dx, 0, -Dx Cx], [0, 1, -Cy], [0, -1, -Dx + Cy]] / Dx = [[-1, 0, -0.05], [0, 10, -0.2],
    [0, -10, -0.8]]`` (cos(pi/2) = 6e-17 leaves a few ulps)."""
    inv = reduced_jacobian_inverse(math.pi / 2, RobotGeometry(Dx=0.1, Cx=0.05, Cy=0.02))
    np.testing.assert_allclose(inv, [[-1.0, 0.0, -0.05], [0.0, 10.0, -0.2], [0.0, -10.0, -0.8]], rtol=0, atol=1e-14)


@geometries
def test_g_jacobian_inverse_float_path_inverts_eq1(geometry, f):
    """For float angles (the controller's case): ``J_r^-1 J_r = J_r J_r^-1 = I`` with ``J_r`` of eq. (1)
    written in the test. Entries of the inverse are O(1/D_x): 1e-13 / |D_x| is a few roundings."""
    rng = np.random.default_rng(SEED)
    for theta in rng.uniform(-math.pi, math.pi, DRAWS).tolist():
        J, inv = hand_jacobian(theta, geometry), reduced_jacobian_inverse(theta, geometry)
        np.testing.assert_allclose(inv @ J, np.eye(3), rtol=0, atol=1e-13 / abs(geometry.Dx), err_msg=f"theta {theta}")
        np.testing.assert_allclose(J @ inv, np.eye(3), rtol=0, atol=1e-13 / abs(geometry.Dx), err_msg=f"theta {theta}")


# --------------------------------------------------------------------------------------------
# (h) every float fast path against its array path
# --------------------------------------------------------------------------------------------

@geometries
def test_h_reduced_jacobian_and_its_inverse_float_paths_are_the_array_paths(geometry, f):
    """robot.geometry: a float angle against the same angles batched (trig: 4 ulps of the largest
    entry, 1 + |D_x| + |C_x| for J_r, that over |D_x| for its inverse)."""
    rng = np.random.default_rng(SEED)
    thetas = rng.uniform(-2 * math.pi, 2 * math.pi, DRAWS)
    J_batch, inv_batch = reduced_jacobian(thetas, geometry), reduced_jacobian_inverse(thetas, geometry)
    scale = 1.0 + abs(geometry.Dx) + abs(geometry.Cx) + abs(geometry.Cy)
    for k, theta in enumerate(thetas.tolist()):
        assert_within_ulps(reduced_jacobian(theta, geometry), J_batch[k], scale, f"J_r, theta {theta}")
        assert_within_ulps(reduced_jacobian_inverse(theta, geometry), inv_batch[k], scale / abs(geometry.Dx),
                           f"J_r^-1, theta {theta}")


@geometries
def test_h_reduced_screw_is_the_jacobian_times_the_velocity(geometry, f):
    """robot.geometry: ``reduced_screw`` (J_r q without forming J_r) against J_r q, J_r of eq. (1)
    written here (the same terms summed by matmul: 4 ulps of |J| |q|)."""
    rng = np.random.default_rng(SEED)
    for _ in range(DRAWS):
        theta, q = float(rng.uniform(-math.pi, math.pi)), rng.uniform(-1.0, 1.0, 3)
        J = hand_jacobian(theta, geometry)
        assert_within_ulps(reduced_screw(theta, q, geometry), J @ q, float(np.abs(J).sum(axis=1).max()),
                           f"theta {theta}, q {q}")


def test_h_move_one_sample_is_the_batched_arc():
    """robot.kinematics: ``move`` of one float pose (``_move_one``) against the same draws batched,
    including omega = 0 and omega near 0 (the sinc's limit): 4 ulps of 6 + pi (positions up to 5 m plus
    a chord of 0.2 m, headings up to pi plus 0.2 rad)."""
    rng = np.random.default_rng(SEED)
    poses = random_poses(rng)
    qdots = rng.uniform(-1.0, 1.0, (DRAWS, 3))
    qdots[:20, 1] = 0.0
    qdots[20:40, 1] = rng.choice([-1, 1], 20) * 10.0 ** rng.uniform(-12, -6, 20)
    thetas, taus = rng.uniform(-math.pi, math.pi, DRAWS), rng.uniform(0.0, 0.2, DRAWS)
    batch_pose, batch_theta = move(poses, thetas, qdots, taus)
    for k in range(DRAWS):
        pose, theta = move(poses[k], float(thetas[k]), qdots[k], float(taus[k]))
        assert pose.shape == (3,)
        assert_within_ulps(pose, batch_pose[k], 6.0 + math.pi, f"draw {k}")
        assert float(theta) == batch_theta[k]  # theta + varpi tau: one product and one sum in both


@geometries
def test_h_camera_frame_one_pose_is_the_batched_frame(geometry, f):
    """robot.landmark: ``camera_frame`` of one float pose against the batch (centre up to 5 m)."""
    rng = np.random.default_rng(SEED)
    poses = random_poses(rng)
    thetas = rng.uniform(-math.pi, math.pi, DRAWS)
    centres, z_cs, y_cs = camera_frame(poses, thetas, geometry)
    for k in range(DRAWS):
        centre, z_c, y_c = camera_frame(poses[k], float(thetas[k]), geometry)
        assert_within_ulps(centre, centres[k], 6.0, f"centre, draw {k}")
        assert_within_ulps(z_c, z_cs[k], 1.0, f"z_C, draw {k}")
        assert_within_ulps(y_c, y_cs[k], 1.0, f"y_C, draw {k}")


#: 3x3 landmark 2.5 m ahead of the origin, facing the robot. The poses below (within 0.5 m of the
#: origin) see its points within atan(1.0 / 1.85) = 0.5 rad of x, and turn the camera by up to 1 rad:
#: every point stays in front (under pi/2 off the axis), some leave the 60 degree field of view.
LANDMARK = Landmark.grid([2.5, 0.1, 0.5], 0.8, 0.4, 3, 3, math.pi)


@geometries
def test_h_camera_sensor_projection_and_visibility_are_the_camera_models(geometry, f):
    """robot.sim.vision: the sensor's own projection (``s_true``, depths), pixels (``_pixels``) and
    visibility, against :func:`robot.landmark.project` on the batched path (a numpy angle), the
    camera's :meth:`to_pixels` and :meth:`in_image` (no obstacle). Features O(1): 4 ulps of 2 f;
    pixels: the same operations, bit for bit."""
    sensor = CameraSensor(PinholeCamera(f=f))
    rng = np.random.default_rng(SEED)
    world, seen_some, missed_some = World(), False, False
    for k in range(DRAWS // 3):
        pose = np.array([rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5)])
        theta = float(rng.uniform(-0.5, 0.5))
        obs = sensor.observe(world, LANDMARK, pose, theta, geometry, k, rng)
        s, z = project(LANDMARK.points, pose, np.float64(theta), geometry, f)
        assert_within_ulps(obs.s_true, s, 2.0 * f, f"s, draw {k}")
        assert_within_ulps(obs.z_true, z, 4.0, f"z, draw {k}")
        cols, rows = sensor._pixels(obs.s_true)
        np.testing.assert_array_equal(np.column_stack([cols, rows]), sensor.camera.to_pixels(obs.s_true))
        np.testing.assert_array_equal(obs.visible, sensor.camera.in_image(obs.s_true, obs.z_true))
        seen_some |= bool(obs.visible.any())
        missed_some |= bool((~obs.visible).any())
    assert seen_some and missed_some  # both branches of the visibility were drawn


def test_h_platform_limits_one_command_is_the_array_clip():
    """robot.sim.platform: ``apply`` on floats (min/max) against the array path (np.clip, taken for a
    numpy period): clips round nothing, the rest is the same product and sum: bit for bit."""
    limits = PlatformLimits()
    rng = np.random.default_rng(SEED)
    for k in range(DRAWS):
        command, previous = rng.uniform(-3.0, 3.0, 3), rng.uniform(-2.5, 2.5, 3)
        dt = float(rng.uniform(0.001, 0.3))
        fast, array = limits.apply(command, previous, dt), limits.apply(command, previous, np.float64(dt))
        np.testing.assert_array_equal(fast, array, err_msg=f"draw {k}")


@geometries
def test_h_pan_law_float_row_is_the_interaction_matrix_row(geometry, f):
    """control.avoidance: eq. (11) with float ``Y_gc, z_gc`` (the row ``L_(Y_gc)`` written out) against
    numpy scalars (``point_interaction_matrix``'s row, and J_r's array path). Draws with
    |L J_varpi| < 0.05 are skipped (a small denominator magnifies round-off; the guard is tested in
    test_control): 1e-13 relative is then a few roundings of both."""
    rng = np.random.default_rng(SEED)
    checked = 0
    for _ in range(DRAWS):
        Y, Y_star, z = rng.uniform(-0.6, 0.6), rng.uniform(-0.3, 0.3), rng.uniform(0.5, 4.0)
        q_mb, theta = rng.uniform(-1.0, 1.0, 2), float(rng.uniform(-math.pi, math.pi))
        row = point_interaction_matrix(0.0, Y, z, f)[1]
        if abs(row @ reduced_jacobian(np.float64(theta), geometry)[:, 2]) < 0.05:
            continue
        fast = pan_tracking_velocity(float(Y), float(Y_star), float(z), q_mb, theta, geometry, f, 2.0)
        array = pan_tracking_velocity(np.float64(Y), float(Y_star), np.float64(z), q_mb, np.float64(theta), geometry, f,
                                      2.0)
        assert fast[1] is False and array[1] is False  # the guard did not act
        assert fast[0] == pytest.approx(array[0], rel=1e-13, abs=1e-15)
        checked += 1
    assert checked > DRAWS // 2


def test_h_wall_floor_point_is_the_closest_point():
    """robot.sim.world: ``floor_point`` (floats, numpy's dot) against ``closest_point`` (arrays):
    the same clip, dot, quotient and sum: bit for bit, inside and beyond both ends."""
    rng = np.random.default_rng(SEED)
    for k in range(DRAWS // 10):
        wall = Wall(tuple(rng.uniform(-3, 3, 2)), tuple(rng.uniform(-3, 3, 2)))
        for p in rng.uniform(-5, 5, (10, 2)):
            np.testing.assert_array_equal(np.array(wall.floor_point(*p.tolist())), wall.closest_point(p),
                                          err_msg=f"wall {k}, point {p}")


def _associate_reference(track_points, groups, pts, join):
    """The group whose hit points come nearest the remembered ones, within ``join``; numpy's norm."""
    gaps = [np.min(np.linalg.norm(pts[idx][:, None, :] - track_points[None, :, :], axis=-1)) for idx in groups]
    best = [g for g, gap in enumerate(gaps) if gap <= join]
    return min(best, key=lambda g: (gaps[g], -g)) if best else None  # a tie: the later group, as in the code


def test_h_tracking_association_on_floats_is_numpys_norm():
    """robot.obstacle_tracking: ``_associate`` on Python floats against the same rule on numpy's norm
    (random rings of obstacles, remembered points jittered by up to 0.4 m around join 0.3 m, so
    that both answers, a group and none, are drawn). sqrt(dx dx + dy dy) rounds as numpy's norm
    over two entries does: the answer is the same group."""
    rng = np.random.default_rng(SEED)
    bearings = 2 * np.pi * np.arange(16) / 16
    found = lost = 0
    for k in range(DRAWS):
        ranges = np.where(rng.random(16) < 0.5, rng.uniform(0.1, 2.5, 16), np.inf)
        pts = hit_points(ranges, bearings, 0.2)
        groups = echo_groups(ranges, bearings, 0.2, 0.3, points=pts)
        if not groups:
            continue
        source = groups[rng.integers(len(groups))]
        remembered = pts[source] + rng.uniform(-0.4, 0.4, (source.size, 2))
        got = _associate(ObstacleTrack(remembered, 0.0, 1.0), groups, pts, 0.3)
        assert got == _associate_reference(remembered, groups, pts, 0.3), f"draw {k}"
        found, lost = found + (got is not None), lost + (got is None)
    assert found > 20 and lost > 20


def _groups_reference(ranges, bearings, radius, join):
    """echo_groups' rule on numpy: sensors i and i + 1 (circularly) are linked when both ranges are
    finite and their hit points are within ``join + r tan(2 pi / n)`` (r the larger range); the
    groups are the connected components of the finite sensors under these links (a union-find)."""
    n = ranges.size
    pts = hit_points(ranges, bearings, radius)
    nxt = (np.arange(n) + 1) % n
    with np.errstate(invalid="ignore"):
        reach = join + math.tan(2 * math.pi / n) * np.maximum(ranges, ranges[nxt])
        linked = np.isfinite(ranges) & np.isfinite(ranges[nxt]) & (np.linalg.norm(pts - pts[nxt], axis=1) <= reach)
    parent = list(range(n))

    def root(i):
        while parent[i] != i:
            i = parent[i]
        return i

    for i in np.flatnonzero(linked).tolist():
        parent[root(i)] = root(int(nxt[i]))
    groups: dict[int, list[int]] = {}
    for i in np.flatnonzero(np.isfinite(ranges)).tolist():
        groups.setdefault(root(i), []).append(i)
    return list(groups.values())


def test_h_echo_groups_on_floats_are_numpys_links():
    """robot.obstacle_tracking: ``echo_groups`` (math.dist on Python floats, runs walked from a break)
    against the same rule on numpy (norm over the axis of 2, a union-find): the same sets of sensors.
    math.dist and numpy's norm may round the last bit differently, so draws within 1e-12 m of a
    link's threshold are skipped (none is expected among continuous draws)."""
    rng = np.random.default_rng(SEED)
    bearings = 2 * np.pi * np.arange(16) / 16
    compared = 0
    for k in range(DRAWS):
        ranges = np.where(rng.random(16) < 0.7, rng.uniform(0.1, 2.5, 16), np.inf)
        pts = hit_points(ranges, bearings, 0.2)
        nxt = np.roll(np.arange(16), -1)
        with np.errstate(invalid="ignore"):
            margin = np.abs(np.linalg.norm(pts - pts[nxt], axis=1)
                            - (0.3 + math.tan(2 * math.pi / 16) * np.maximum(ranges, ranges[nxt])))
        if np.nanmin(margin, initial=np.inf) < 1e-12:
            continue
        got = sorted(sorted(g.tolist()) for g in echo_groups(ranges, bearings, 0.2, 0.3))
        assert got == sorted(sorted(g) for g in _groups_reference(ranges, bearings, 0.2, 0.3)), f"draw {k}"
        compared += 1
    assert compared > DRAWS * 0.9
