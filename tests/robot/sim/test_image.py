"""The rendered camera image and the image processing of Fig. 5, against the geometric camera.

References are the exact projections of :func:`robot.landmark.project` and silhouette
columns worked out here from tangent angles and wall end points (as robot/sim/vision.py
does, but recomputed, not called). Tolerances:

- centroids, 0.1 px: discs are anti-aliased (coverage clip(R + 1/2 - d, 0, 1)) and their
  coverage-weighted centroid is off the centre by at most 0.05 px for radii >= 1.5 px
  (the smallest disc here, 2.5 cm at 6.3 m, is 2.2 px); the 8-bit colour adds < 0.005 px;
- occluder borders, 1 px: edges are sampled at pixel centres, so a border column is
  within half a pixel of the geometric one;
- d_occ, 1 px: the same half pixel on the border plus the centroid error.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from experiments.sim import scenario as scenarios
from experiments.sim.closed_loop import run
from robot.camera import PinholeCamera
from robot.sim.image_pipeline import extract, observe_image
from robot.landmark import backproject, camera_coordinates, camera_frame, project
from robot.sim.render import RenderStyle, layout_of, render
from robot.sim.vision import CameraSensor, ImageFailure
from robot.sim.world import CircularObstacle, Wall, World, segment_blocked

from tests.helpers import DATA, SEED

# paper-sim's layout before issue #14 (tests/data/checks-base.toml): its start, 6 m or less from the landmark,
# and its run, partly hidden by the circle for many steps, are what these tests were worked out on
SC = scenarios.load(DATA / "checks-base.toml")
CAM = SC.camera.camera
GEO = SC.geometry
LM = SC.landmark
LAYOUT = layout_of(LM)
STYLE = RenderStyle()
PX = CAM.pixels_per_unit
EMPTY = World(())


def _aim(x, y, phi, target=(6.0, 0.0)):
    """Pan angle that points the camera's axis (roughly) at ``target`` from the robot at (x, y, phi)."""
    return math.atan2(target[1] - y, target[0] - x) - phi


def _errors_px(meas, s_true):
    return np.abs(meas.s - s_true) * PX


@pytest.fixture(scope="module")
def paper_log():
    return run(SC, "exact")


# --------------------------------------------------------------------------------------------
# centroids on clean renders
# --------------------------------------------------------------------------------------------


def _clean_poses():
    rng = np.random.default_rng(SEED)
    poses = [(SC.start_pose, SC.start_pan), (SC.goal_pose, SC.goal_pan)]
    for _ in range(8):
        x = rng.uniform(0.0, 4.9)  # camera 1 to 6 m from the landmark
        y = rng.uniform(-1.2, 1.2) * (6.0 - x) / 6.0
        phi = rng.uniform(-0.6, 0.6)
        poses.append((np.array([x, y, phi]), _aim(x, y, phi) + rng.uniform(-0.1, 0.1)))
    return poses


@pytest.mark.parametrize("k", range(10))
def test_centroids_within_a_tenth_of_a_pixel(k):
    pose, theta = _clean_poses()[k]
    s_true, z = project(LM.points, pose, theta, GEO, CAM.f)
    assert 0.9 < z.min() and z.max() < 6.5
    image = render(EMPTY, LM, pose, theta, GEO, CAM)
    assert image.shape == (480, 640, 3) and image.dtype == np.uint8
    # associated by the grid's rows and columns (no prior) and by the expected positions
    for expected in (None, s_true):
        meas = extract(image, LM.n, CAM, LAYOUT, expected=expected)
        assert meas.found and meas.visible.all()
        assert _errors_px(meas, s_true).max() < 0.1
        assert meas.d_occ == math.inf and meas.occluder_borders == ()


def test_disc_size_follows_depth():
    # the same landmark at 6 m and at 1.05 m: disc areas scale as 1/z^2
    areas = []
    for pose, theta in ((SC.start_pose, SC.start_pan), (SC.goal_pose, SC.goal_pan)):
        image = render(EMPTY, LM, pose, theta, GEO, CAM)
        # coverage read from the green channel between the target's and the point's colours
        on_target = np.abs(image.astype(int) - STYLE.target).max(axis=-1) < 1
        alpha = (STYLE.target[1] - image[..., 1].astype(float)) / (STYLE.target[1] - STYLE.point[1])
        alpha[on_target | (image[..., 0] < 150)] = 0.0
        _, z = project(LM.points, pose, theta, GEO)
        areas.append((alpha.sum() / LM.n, float(np.mean(z))))
    (a_far, z_far), (a_near, z_near) = areas
    assert a_near / a_far == pytest.approx((z_far / z_near) ** 2, rel=0.05)  # depths vary by < 2 % across the grid


# --------------------------------------------------------------------------------------------
# occluder borders
# --------------------------------------------------------------------------------------------


def _column(angle):
    """Image column of a horizontal direction at ``angle`` (rad, to the left) from the optical axis."""
    return 0.5 * CAM.width - CAM.focal_px * math.tan(angle)


def _circle_columns(ob, pose, theta):
    centre, z_c, y_c = camera_frame(np.asarray(pose, float), theta, GEO)
    d = np.array(ob.center) - centre[:2]
    gamma = math.atan2(d @ y_c, d @ z_c)
    delta = math.asin(ob.radius / math.hypot(*d))
    return sorted((_column(gamma + delta), _column(gamma - delta)))


def _wall_columns(ob, pose, theta):
    centre, z_c, y_c = camera_frame(np.asarray(pose, float), theta, GEO)
    cols = []
    for p in (ob.start, ob.end):
        d = np.array(p) - centre[:2]
        cols.append(_column(math.atan2(d @ y_c, d @ z_c)))
    return sorted(cols)


@pytest.mark.parametrize("case", ["circle", "wall", "both"])
def test_occluder_borders_within_a_pixel(case):
    circle = CircularObstacle((3.0, 0.6), 0.25, 1.2)
    wall = Wall((3.5, -0.9), (4.0, -0.4), 1.0)
    pose, theta = np.array([0.5, 0.1, 0.05]), _aim(0.5, 0.1, 0.05)
    obstacles = {"circle": (circle,), "wall": (wall,), "both": (circle, wall)}[case]
    image = render(World(obstacles), LM, pose, theta, GEO, CAM)
    meas = extract(image, LM.n, CAM, LAYOUT)
    want = []
    for ob in obstacles:
        want.append(_circle_columns(ob, pose, theta) if isinstance(ob, CircularObstacle) else _wall_columns(ob, pose, theta))
    want.sort()
    assert len(meas.occluder_borders) == len(want)
    got = np.array(sorted(meas.occluder_borders))
    assert np.abs(got - np.array(want)).max() <= 1.0
    # the landmark stays in view and whole; d_occ is the gap to the nearest border
    s_true, _ = project(LM.points, pose, theta, GEO)
    assert meas.visible.all()
    cols = CAM.to_pixels(s_true)[:, 0]
    gap = min(max(left - cols.max(), cols.min() - right, 0.0) for left, right in want)
    assert meas.d_occ == pytest.approx(gap, abs=1.0)


def test_short_wall_below_the_landmark_is_no_occluder():
    # paper-sim's 0.25 m wall is lower than every point: it is in the image, but d_occ ignores it
    world = World((Wall((2.4, -0.3), (2.2, 1.8), 0.25),))
    meas = extract(render(world, LM, SC.start_pose, SC.start_pan, GEO, CAM), LM.n, CAM, LAYOUT)
    assert len(meas.occluder_borders) == 1 and meas.visible.all()
    assert meas.band_borders == () and meas.d_occ == math.inf


# --------------------------------------------------------------------------------------------
# partial and total occlusion, discs cut by the image border
# --------------------------------------------------------------------------------------------


def _disc_state(world, pose, theta, style=STYLE, margin_px=2.0):
    """Per point: 1 if its whole disc (plus a margin) is seen, 0 if the disc's centre and rim are all hidden,
    -1 if borderline (centre and rim disagree), from the geometry alone."""
    cam = camera_coordinates(LM.points, pose, theta, GEO)
    z = cam[:, 2]
    s, _ = project(LM.points, pose, theta, GEO, CAM.f)
    centre = camera_frame(np.asarray(pose, float), theta, GEO)[0]
    R = CAM.f * (style.point_radius + margin_px * z / CAM.focal_px) / z  # rim radius in units of f
    out = []
    for a in [None] + list(np.linspace(0, 2 * np.pi, 16, endpoint=False)):
        sa = s.copy()
        if a is not None:
            sa[0::2] += R * np.cos(a)
            sa[1::2] += R * np.sin(a)
        pts = backproject(sa, z, pose, theta, GEO, CAM.f)
        seen = CAM.in_image(sa)
        for ob in world.obstacles:
            seen &= ~segment_blocked(ob, centre, pts)
        out.append(seen)
    out = np.array(out)
    return np.where(out.all(axis=0), 1, np.where(~out.any(axis=0), 0, -1))


def test_partly_hidden_by_a_tall_circle():
    # a thin pole in front of the landmark's right-hand column (as seen from the start side)
    pose, theta = np.array([2.0, 0.0, 0.0]), 0.0
    world = World((CircularObstacle((4.0, -0.1), 0.08, 1.2),))
    state = _disc_state(world, pose, theta)
    assert (state == 1).any() and (state == 0).any() and (state >= 0).all()  # not borderline
    obs_geo = CameraSensor(CAM).observe(world, LM, pose, theta, GEO, 0, np.random.default_rng(SEED))
    meas = extract(render(world, LM, pose, theta, GEO, CAM), LM.n, CAM, LAYOUT, expected=obs_geo.s_true)
    assert meas.found
    np.testing.assert_array_equal(meas.visible, state == 1)
    np.testing.assert_array_equal(meas.visible, obs_geo.visible)
    assert np.isnan(meas.s[np.repeat(~meas.visible, 2)]).all()
    assert _errors_px(meas, obs_geo.s_true)[np.repeat(meas.visible, 2)].max() < 0.1
    assert meas.d_occ == pytest.approx(obs_geo.d_occ, abs=1.0)


def test_disc_half_behind_an_occluder_is_not_whole():
    # move the pole sideways until its silhouette edge crosses one disc's centre
    pose, theta = np.array([2.0, 0.0, 0.0]), 0.0
    s, _ = project(LM.points, pose, theta, GEO)
    cols = CAM.to_pixels(s)[:, 0]
    j = int(np.argmax(cols))  # a right-hand point
    centre = camera_frame(pose, theta, GEO)[0]
    # the pole (radius r, D metres away) whose left silhouette edge (angle gamma + delta) is the point's direction
    a = math.atan((0.5 * CAM.width - cols[j]) / CAM.focal_px)
    r, D = 0.08, 2.0
    gamma = a - math.asin(r / D)
    cy, yc = centre[0] + D * math.cos(gamma), centre[1] + D * math.sin(gamma)
    world = World((CircularObstacle((cy, yc), r, 1.2),))
    state = _disc_state(world, pose, theta)
    assert state[j] == -1
    meas = extract(render(world, LM, pose, theta, GEO, CAM), LM.n, CAM, LAYOUT, expected=s)
    assert not meas.visible[j] and meas.partial[j]


def test_wholly_hidden_is_not_found():
    pose, theta = np.array([2.0, 0.0, 0.0]), 0.0
    world = World((CircularObstacle((3.5, 0.0), 0.6, 1.2),))
    assert (_disc_state(world, pose, theta) == 0).all()
    meas = extract(render(world, LM, pose, theta, GEO, CAM), LM.n, CAM, LAYOUT)
    assert not meas.found and not meas.visible.any() and meas.d_occ == 0.0
    assert len(meas.occluder_borders) == 1


@pytest.mark.parametrize("side", ["left", "right", "top"])
def test_disc_cut_by_the_image_border_is_not_whole(side):
    # choose the pan (or, for the top border, the distance) so that one point projects inside the
    # image but closer to the border than its disc's radius
    if side == "top":
        # top row of points at row ~ R/2: the vertical position only depends on the depth
        h_top = LM.points[:, 2].max() - GEO.camera_height
        x = None
        for d in np.linspace(0.4, 1.5, 2001):
            row = 0.5 * CAM.height - CAM.focal_px * h_top / d
            R = CAM.focal_px * STYLE.point_radius / d
            if 0.25 * R < row < 0.6 * R:
                x = 6.0 - d - GEO.Dx - GEO.Cx
                break
        assert x is not None
        pose, theta = np.array([x, 0.02, 0.0]), 0.0
    else:
        pose = np.array([3.5, 0.0, 0.0])
        sign = 1.0 if side == "left" else -1.0
        theta = None
        for th in np.linspace(0.0, 0.6, 6001) * -sign:
            s, z = project(LM.points, pose, th, GEO)
            px = CAM.to_pixels(s)[:, 0]
            R = CAM.focal_px * STYLE.point_radius / z
            edge = px.min() if side == "left" else CAM.width - px.max()
            k = int(np.argmin(px) if side == "left" else np.argmax(px))
            if 0.25 * R[k] < edge < 0.6 * R[k]:
                theta = th
                break
        assert theta is not None
    s, _ = project(LM.points, pose, theta, GEO)
    geo = CameraSensor(CAM).observe(EMPTY, LM, pose, theta, GEO, 0, np.random.default_rng(SEED))
    cut = (_disc_state(EMPTY, pose, theta, margin_px=0.0) == -1)
    assert cut.any() and geo.visible[cut].all()  # centres inside the image: the geometric camera sees them
    meas = extract(render(EMPTY, LM, pose, theta, GEO, CAM), LM.n, CAM, LAYOUT, expected=s)
    assert meas.found
    assert not meas.visible[cut].any() and meas.partial[cut].all()
    whole = _disc_state(EMPTY, pose, theta) == 1
    assert meas.visible[whole].all()


# --------------------------------------------------------------------------------------------
# the adapter against the geometric camera, along a paper-sim run
# --------------------------------------------------------------------------------------------


def test_observe_image_matches_the_geometric_camera(paper_log):
    rng = np.random.default_rng(SEED)
    sensor = SC.camera
    K = paper_log["t"].size
    compared = partial = 0
    # every 7th step, and every 2nd one around the occlusion by the circle (steps 327-488)
    for k in sorted(set(range(0, K, 7)) | set(range(300, min(K, 520), 2))):
        pose, theta = paper_log["pose"][k], float(paper_log["theta"][k])
        geo = sensor.observe(SC.world, LM, pose, theta, GEO, k, rng)
        img = observe_image(sensor, SC.world, LM, pose, theta, GEO, k, rng)
        np.testing.assert_array_equal(img.s_true, geo.s_true)
        np.testing.assert_array_equal(img.z_true, geo.z_true)
        assert img.failure == geo.failure
        if geo.failure:
            assert not img.visible.any() and img.d_occ == geo.d_occ == 0.0
            continue
        state = _disc_state(SC.world, pose, theta)
        if (state == -1).any():
            continue  # a disc within its radius (+ 2 px) of an occluder's edge or of the image border
        compared += 1
        np.testing.assert_array_equal(img.visible, geo.visible, err_msg=f"step {k}")
        if geo.visible.any():
            partial += not geo.visible.all()
            assert _errors_px(img, geo.s_true)[np.repeat(img.visible, 2)].max() < 0.1, f"step {k}"
            if math.isinf(geo.d_occ):
                assert math.isinf(img.d_occ), f"step {k}"
            else:
                assert img.d_occ == pytest.approx(geo.d_occ, abs=1.0), f"step {k}"
        else:
            assert img.d_occ == 0.0
    assert compared > 150 and partial > 10  # the run's partial occlusion by the circle was compared


def test_observe_image_failure_and_hidden():
    sensor = CameraSensor(CAM, failures=(ImageFailure(3, 2),))
    rng = np.random.default_rng(SEED)
    for step, hidden, lost in ((2, False, False), (3, False, True), (4, False, True), (5, True, True)):
        obs = observe_image(sensor, EMPTY, LM, SC.start_pose, SC.start_pan, GEO, step, rng, hidden)
        assert obs.visible.all() != lost
        assert obs.failure == (step in (3, 4))
        if lost:
            assert obs.d_occ == 0.0 and np.isnan(obs.s).all()


def test_observe_image_adds_no_noise():
    noisy = dataclasses.replace(SC.camera, feature_noise_px=5.0)
    a = observe_image(noisy, EMPTY, LM, SC.start_pose, SC.start_pan, GEO, 0, np.random.default_rng(1))
    b = observe_image(noisy, EMPTY, LM, SC.start_pose, SC.start_pan, GEO, 0, np.random.default_rng(2))
    np.testing.assert_array_equal(a.s, b.s)
    assert np.abs(a.s - a.s_true).max() * PX < 0.1


def test_extract_checks_its_image():
    with pytest.raises(ValueError, match="uint8"):
        extract(np.zeros((480, 640, 3)), LM.n, CAM, LAYOUT)
    with pytest.raises(ValueError, match="480, 640, 3"):
        extract(np.zeros((10, 10, 3), np.uint8), LM.n, CAM, LAYOUT)


def test_other_camera_size():
    cam = PinholeCamera(f=1.5, width=320, height=240, focal_px=300.0)
    image = render(EMPTY, LM, SC.start_pose, SC.start_pan, GEO, cam)
    assert image.shape == (240, 320, 3)
    s_true, _ = project(LM.points, SC.start_pose, SC.start_pan, GEO, cam.f)
    meas = extract(image, LM.n, cam, LAYOUT)
    assert meas.visible.all()
    assert np.abs(meas.s - s_true).max() * cam.pixels_per_unit < 0.1


def test_frames_figure_and_animation(paper_log, tmp_path):
    from experiments.plots.frames import animate, default_steps, frames_figure

    steps = default_steps(paper_log)
    assert len(steps) >= 3
    paths = frames_figure(SC, paper_log, steps[:2], tmp_path / "frames")
    assert [p.suffix for p in paths] == [".png", ".pdf"] and all(p.stat().st_size > 0 for p in paths)
    short = dataclasses.replace(paper_log, arrays={k: v[:12] for k, v in paper_log.arrays.items()})
    gif = animate(SC, short, tmp_path / "run.gif", every=6)
    assert gif is None or gif.stat().st_size > 0
