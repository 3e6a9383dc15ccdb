"""Features from images (issue #24, item 6): an ArUco marker rendered, detected by OpenCV, exported and replayed.

References are the exact projections of the marker's corners (:func:`robot.landmark.project`) and their
true depths. Tolerances, with what was measured (300 seeded poses, 0.86 to 4.9 m, marker 0.3 m, 640 x 480):

- corners, 0.35 px: measured max 0.29 px, rms 0.15 px. The renderer is exact down each of 8 sub-columns
  per pixel; what is left is ``CORNER_REFINE_SUBPIX``'s own bias, about 0.12 px towards the marker's
  centre (the gradient model of an L-shaped corner), and 1/16 px of the sub-columns;
- depths, 1.5 %: measured max 1.2 %, rms 0.38 % (IPPE_SQUARE on those corners; far markers are worst);
- a replay of the exported frames gives the run's own measured features bit for bit (the same renderer,
  lossless PNG, the same grey conversion), so it is compared to 1e-9 px.
"""

from __future__ import annotations

import copy
import json
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest
from tests.helpers import ROOT

cv2 = pytest.importorskip("cv2")

from experiments import cli  # noqa: E402
from experiments.logs import config as configs, images, messages  # noqa: E402
from experiments.logs.export import export_run  # noqa: E402
from experiments.logs.reader import read_log  # noqa: E402
from experiments.sim import closed_loop, overrides, scenario as scenarios  # noqa: E402
from experiments.sim.runlog import RunLog  # noqa: E402
from robot import fiducial  # noqa: E402
from robot.landmark import Landmark, project  # noqa: E402
from robot.sim.image_pipeline import extract_marker, observe_image  # noqa: E402
from robot.sim.render import render  # noqa: E402
from robot.sim.world import CircularObstacle, World  # noqa: E402

EXAMPLE = ROOT / "examples" / "exp-like-aruco.toml"
SC = scenarios.load(EXAMPLE)
CAM = SC.camera.camera
PX = CAM.pixels_per_unit
CORNER_TOL_PX = 0.35
DEPTH_TOL = 0.015


def _poses(count: int, seed: int = 3):
    """Seeded poses 1 to 5 m before the marker, the camera aimed at it within 0.25 rad."""
    rng = np.random.default_rng(seed)
    while count:
        pose = np.array([rng.uniform(0.0, 4.0), rng.uniform(-0.6, 1.8), rng.uniform(-0.4, 0.4)])
        theta = float(np.arctan2(0.55 - pose[1], 5.0 - pose[0]) - pose[2] + rng.uniform(-0.25, 0.25))
        s, z = project(SC.landmark.points, pose, theta, SC.geometry)
        if CAM.in_image(s, z).all():
            count -= 1
            yield pose, theta, s, z


def test_the_dictionary_table_is_opencvs():
    for name, (bits, count) in fiducial.DICTIONARIES.items():
        d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name))
        assert (d.markerSize, d.bytesList.shape[0]) == (bits, count), name
    cells = fiducial.marker_cells(SC.landmark.marker)
    assert cells.shape == (6, 6) and cells[0].all() and cells[-1].all() and cells[:, 0].all() and cells[:, -1].all()


def test_the_points_are_the_corners_in_arucos_order():
    pose, theta = np.array([2.0, 0.6, 0.0]), 0.0
    px = CAM.to_pixels(project(SC.landmark.points, pose, theta, SC.geometry)[0])
    tl, tr, br, bl = px
    assert tl[0] < tr[0] and bl[0] < br[0] and tl[1] < bl[1] and tr[1] < br[1]  # columns right, rows down
    np.testing.assert_allclose(np.linalg.norm(SC.landmark.points[1] - SC.landmark.points[0]), 0.3)
    with pytest.raises(ValueError, match="vertical square of side size = 0.3"):
        Landmark(SC.landmark.points[[1, 0, 2, 3]] + [0.0, 0.0, 0.01], SC.landmark.marker)


def test_detected_corners_and_depths_against_the_truth():
    errors, depth_errors = [], []
    for pose, theta, s, z in _poses(12):
        img = render(SC.world, SC.landmark, pose, theta, SC.geometry, CAM)
        m = extract_marker(img, SC.landmark.marker, CAM)
        assert m.found and m.visible.all()
        e = (m.s - s) * PX
        errors.append(np.hypot(e[0::2], e[1::2]))
        depth_errors.append(np.abs(m.depth / z - 1))
    assert np.max(errors) < CORNER_TOL_PX and np.sqrt(np.mean(np.square(errors))) < 0.2
    assert np.max(depth_errors) < DEPTH_TOL


def test_the_rendered_black_area_is_the_markers():
    """Facing the marker, the image's black coverage is the black cells' area (a check of the inverse mapping)."""
    pose, theta = np.array([2.85, 0.6, 0.0]), 0.0  # 2 m in front of it, camera axis through its centre's column
    img = render(SC.world, SC.landmark, pose, theta, SC.geometry, CAM).astype(float)
    target, dark = np.array([240.0, 240.0, 232.0]), np.array([16.0, 16.0, 16.0])
    s, z = project(SC.landmark.points, pose, theta, SC.geometry)
    (c0, r0), (c1, r1) = np.floor(CAM.to_pixels(s).min(axis=0)).astype(int) - 1, np.ceil(CAM.to_pixels(s).max(axis=0)).astype(int) + 1
    box = img[r0:r1, c0:c1]  # the marker and a pixel of its quiet zone around
    coverage = ((target - box) @ (target - dark)) / ((target - dark) @ (target - dark))
    side_px = CAM.focal_px * 0.3 / z.mean()
    cells = fiducial.marker_cells(SC.landmark.marker)
    expected = cells.mean() * side_px**2
    assert np.clip(coverage, 0, 1).sum() == pytest.approx(expected, rel=0.005)


def test_a_marker_partly_hidden_is_not_seen():
    """A cylinder over the left half of the black border: ArUco still decodes the marker, its left side the
    cylinder's edge, 9.5 px off; the pipeline calls it cut. Over more of it, ArUco finds nothing."""
    pose, theta = np.array([3.3, 0.6, 0.0]), 0.0
    for centre, found in (((4.2, 0.72), True), ((4.2, 0.66), False)):
        world = World((CircularObstacle(centre, 0.05, 2.0),))
        obs, img, meas = observe_image(SC.camera, world, SC.landmark, pose, theta, SC.geometry, 1, return_image=True)
        assert meas.found is found and bool(meas.partial.all()) is found and meas.occluder_borders
        assert not obs.visible.any() and np.isnan(obs.s).all() and obs.d_occ == 0.0
    clear = observe_image(SC.camera, SC.world, SC.landmark, pose, theta, SC.geometry, 1)
    assert clear.visible.all()


def test_scenario_marker_fields_are_checked():
    def refused(pattern, **changes):
        data = copy.deepcopy(SC.source)
        for key, value in changes.items():
            overrides.set_path(data, key, value)
        with pytest.raises(scenarios.ScenarioError, match=pattern):
            scenarios.from_dict(data)

    refused(r"^\[landmark\.marker\] has no field 'colour'; valid fields: dictionary, id$", **{"landmark.marker.colour": 1})
    refused(r"^\[landmark\.marker\]: dictionary must be one of OpenCV's DICT_4X4_50, .*got dictionary = 'DICT_9X9'",
            **{"landmark.marker.dictionary": "DICT_9X9"})
    refused(r"^\[landmark\.marker\]: id must be an integer in \[0, 50\)", **{"landmark.marker.id": 50})
    refused(r"^landmark\.marker\.id must be an integer, got", **{"landmark.marker.id": "zero"})
    refused(r"landmark\.rows and landmark\.cols must be 2, got rows = 3", **{"landmark.rows": 3})
    refused(r"landmark\.width and landmark\.height are the marker's side.*width = 0.3, height = 0.2",
            **{"landmark.height": 0.2})
    data = copy.deepcopy(SC.source)
    data["landmark"] = {"points": [[5.0, 0.6, 0.5]], "marker": {"id": 0}}
    with pytest.raises(scenarios.ScenarioError, match=r"needs the grid form of \[landmark\]"):
        scenarios.from_dict(data)
    assert overrides.apply(SC.source, ["landmark.marker.id=7"]).landmark.marker.id == 7
    plain = copy.deepcopy(SC.source)
    del plain["landmark"]["marker"]
    assert scenarios.from_dict(plain).landmark.marker is None  # no marker: the discs, as before


def test_without_opencv_the_error_names_the_extra(short, monkeypatch, tmp_path, capsys):
    run, _ = short
    monkeypatch.setitem(sys.modules, "cv2", None)
    with pytest.raises(fiducial.OpenCVMissing, match=r'pip install "visloss\[images\]"'):
        fiducial.opencv()
    capsys.readouterr()
    assert cli.main(["export", str(run), "--out", str(tmp_path / "bag"), "--images"]) != 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and 'pip install "visloss[images]"' in err[0]
    assert not (tmp_path / "bag").exists()


def _short_run(tmp_path: Path) -> Path:
    """``visloss run`` of the example, 60 steps on images, with a failure at steps 40 to 44."""
    text = EXAMPLE.read_text().replace("max_steps = 1500", "max_steps = 60")
    text += "\n[[failures]]\nstart_step = 40\nlength_steps = 5\n"
    path = tmp_path / "short-aruco.toml"
    path.write_text(text)
    out = tmp_path / "run"
    if not out.exists():
        assert cli.main(["run", str(path), "--estimator", "exact", "--measurement", "image", "--out", str(out),
                         "--no-figures", "--no-progress"]) == 0
    return out


@pytest.fixture(scope="module")
def short(tmp_path_factory):
    base = tmp_path_factory.mktemp("aruco")
    run = _short_run(base)
    bag = base / "bag-mcap"
    assert cli.main(["export", str(run), "--out", str(bag), "--format", "mcap", "--images"]) == 0
    return run, bag


def test_the_closed_loop_runs_on_the_markers_corners(short):
    run, _ = short
    log = RunLog.load(run / "log.npz")
    assert json.loads((run / "metrics.json").read_text())["steps"] == 60
    seen = log["visible"].all(axis=1)
    np.testing.assert_array_equal(seen, ~np.isin(np.arange(60), np.arange(40, 45)))  # only the failure hides it
    e = (log["s_meas"][seen] - log["s"][seen]) * PX
    assert np.hypot(e[:, 0::2], e[:, 1::2]).max() < CORNER_TOL_PX
    from experiments.plots.frames import frame  # the --frames figure measures as the run did

    sc = scenarios.from_dict(json.loads((run / "log.json").read_text())["config"])
    np.testing.assert_array_equal(frame(sc, log, 10)[1].s, log["s_meas"][10])


def _image_config(bag: Path, tmp_path: Path) -> Path:
    """The sidecar with features.source = "image" and a features topic the bag does not have."""
    doc = tomllib.loads(configs.sidecar(bag).read_text())
    doc["features"]["source"] = "image"
    doc["topics"]["features"] = "/not/in/the/bag"
    doc["windows"] = {"lengths": [10, 20], "per_length": 2, "seed": 0}
    path = tmp_path / "images.toml"
    path.write_text(configs.dumps(doc))
    return path


def test_export_images_and_replay_features_from_them(short, tmp_path):
    run, bag = short
    side = tomllib.loads(configs.sidecar(bag).read_text())
    assert side["marker"] == {"dictionary": "DICT_4X4_50", "id": 0, "size_m": 0.3}
    assert (side["geometry"]["cx"], side["geometry"]["cy"]) == (319.5, 239.5)
    cfg_path = _image_config(bag, tmp_path)
    rec = read_log(bag, configs.load(cfg_path, bag))
    log = RunLog.load(run / "log.npz")
    np.testing.assert_array_equal(rec.visible, log["visible"])  # black frames: no point seen
    seen = rec.visible.all(axis=1)
    np.testing.assert_allclose(rec.s[seen] * PX, log["s_meas"][seen] * PX, rtol=0, atol=1e-9)
    true = (rec.s[seen] - log["s"][seen]) * PX
    assert np.hypot(true[:, 0::2], true[:, 1::2]).max() < CORNER_TOL_PX
    assert np.abs(rec.depth[seen] / log["z"][seen] - 1).max() < DEPTH_TOL
    out = tmp_path / "replay"
    assert cli.main(["replay", str(bag), "--config", str(cfg_path), "--estimators", "exact", "hold-last",
                     "--out", str(out), "--no-progress"]) == 0
    rows = json.loads((out / "summary.json").read_text())
    rows = rows["rows"] if isinstance(rows, dict) else rows
    ok = [r for r in rows if r["status"] == "ok"]
    assert {r["estimator"] for r in ok} == {"exact", "hold-last"} and len(ok) >= 4
    by = {(r["window"], r["estimator"]): r["rms_s_error_px"] for r in ok}
    # measured: exact 0.30 and 0.36 px RMS over the 10-step windows, 1.38 and 1.42 px over the 20-step ones
    # (steps 6 to 27, the robot speeding up); holding the last features 1.0 to 1.8 px
    assert all(by[w, "exact"] < by[w, "hold-last"] for w, _ in by) and max(by[w, "exact"] for w, _ in by) < 1.6


def test_raw_image_messages_and_their_encodings(short):
    ts = messages.typestore()
    pose, theta, s, _ = next(_poses(1))
    rgb = render(SC.world, SC.landmark, pose, theta, SC.geometry, CAM)
    grey = fiducial.grey(rgb)
    Image = ts.types["sensor_msgs/msg/Image"]
    Header = ts.types["std_msgs/msg/Header"]
    stamp = ts.types["builtin_interfaces/msg/Time"](sec=0, nanosec=0)

    def msg(encoding, pixels):
        ch = 1 if pixels.ndim == 2 else pixels.shape[2]
        pad = np.zeros((pixels.shape[0], 8), dtype=np.uint8)  # a step longer than a row, as drivers align them
        data = np.hstack([pixels.reshape(pixels.shape[0], -1), pad])
        return Image(header=Header(stamp=stamp, frame_id="camera"), height=pixels.shape[0], width=pixels.shape[1],
                     encoding=encoding, is_bigendian=0, step=pixels.shape[1] * ch + 8, data=data.ravel())

    for encoding, pixels in (("rgb8", rgb), ("bgr8", rgb[..., ::-1].copy()), ("mono8", grey)):
        np.testing.assert_array_equal(images.decode(msg(encoding, pixels), "/cam"), grey)
    corners = images.detect(msg("mono8", grey), "/cam", SC.landmark.marker)
    e = (CAM.from_pixels((corners + 0.5)[None])[0] - s) * PX
    assert np.hypot(e[0::2], e[1::2]).max() < CORNER_TOL_PX
    with pytest.raises(configs.LogError, match=r"/cam: Image encoding 'yuv422' is not read; a replay reads mono8"):
        images.decode(msg("yuv422", grey), "/cam")


def test_replay_and_export_refusals(short, tmp_path):
    run, bag = short
    base = {**configs.DEFAULTS, "features": {"source": "image", "layout": "camera_px"}}
    with pytest.raises(configs.LogError, match="features.source = 'image' needs marker.size_m"):
        configs._check(copy.deepcopy(base))
    with pytest.raises(configs.LogError, match="marker.dictionary must be one of"):
        configs._check({**copy.deepcopy(base), "marker": {"dictionary": "DICT_9", "size_m": 0.3}})
    with pytest.raises(configs.LogError, match="marker.size_m must be a finite side > 0"):
        configs._check({**copy.deepcopy(base), "marker": {"size_m": -1.0}})
    with pytest.raises(configs.LogError, match="features.layout = 'image_px'"):
        configs._check({**copy.deepcopy(base), "features": {"source": "image", "layout": "image_px"},
                        "marker": {"size_m": 0.3}})
    with pytest.raises(configs.LogError, match=r"--images .* needs a bag .*got --format csv"):
        export_run(run, tmp_path / "run.csv", "csv", with_images=True)
    plain = tmp_path / "plain"
    small = scenarios.with_fields(scenarios.load("exp-like"), max_steps=5)
    closed_loop.save_run(closed_loop.run(small, "exact"), small, plain)
    with pytest.raises(configs.LogError, match=r"--images: the run's scenario 'exp-like' has no \[landmark.marker\]"):
        export_run(plain, tmp_path / "plain-bag", "ros2", with_images=True)
    cfg = tomllib.loads(_image_config(bag, tmp_path).read_text())
    cfg["marker"]["id"] = 3
    path = tmp_path / "wrong-id.toml"
    path.write_text(configs.dumps(cfg))
    with pytest.raises(configs.LogError, match="marker 3 of DICT_4X4_50 is found in none of its 60 frames"):
        read_log(bag, configs.load(path, bag))
