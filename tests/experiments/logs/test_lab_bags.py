"""Replay on bags recorded as a lab records them, by an independent program (``tests/recorder.py``: its own
DOP853 simulation of the cart, plain ``rosbags``): odometry at 50 Hz, joint states at 100 Hz, features at
25 Hz on an offset, jittered clocks, dropped messages, header stamps before the record times, a NaN loss
and a silent one, /tf, /rosout and an image beside them.

The references are the recorder's truth and the paper's ranking, never replay's own output: noise-free,
``exact`` must score near its floor (the true mean velocities give 1.4e-4 px; measured 3.3e-4 px; the
issue's bar is well under 0.01 px), every window of a silent tracker or of a loss goes unscored, filters must carry what they
learnt, each layout must work or be refused in one line naming its config key, and a convention mistake
must be said with its likely causes.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from experiments import cli
from experiments.logs import config as configs
from experiments.logs.config import LogError
from experiments.logs.reader import read_log
from experiments.logs.replay import convention_checks, replay
from tests import recorder  # the independent recorder

G = recorder.Geometry()


def _cfg(path: Path, **tables) -> dict:
    """The replay configuration a lab writes for the recorder's bags: its topics and geometry."""
    cfg = configs.load(None, path)
    cfg["topics"]["features"] = recorder.TOPICS["features"]
    cfg["geometry"].update(Dx=G.Dx, Cx=G.Cx, Cy=G.Cy, f=G.f)
    for table, fields in tables.items():
        cfg.setdefault(table, {}).update(fields)
    return configs._check(cfg)


def _medians(rows: list[dict]) -> dict[str, float]:
    names = {r["estimator"] for r in rows if r["estimator"]}
    return {n: float(np.median([r["rms_s_error_px"] for r in rows if r["estimator"] == n and r["status"] == "ok"]))
            for n in names}


def _record(tmp_path_factory, name: str, **kw):
    fmt = kw.get("fmt", "ros2")
    path = tmp_path_factory.mktemp(name) / ("lab.bag" if fmt == "ros1" else "lab")
    return path, recorder.record(path, **kw)


@pytest.fixture(scope="module", params=["ros2", "ros1"])
def noise_free(request, tmp_path_factory):
    path, truth = _record(tmp_path_factory, f"clean-{request.param}", fmt=request.param)
    cfg = _cfg(path)
    rec = read_log(path, cfg)
    rows, curves = replay(rec, cfg, ["exact", "euler", "rk4", "hold-last"], show=False)
    return path, truth, cfg, rec, rows, curves


def test_exact_scores_near_its_floor_on_a_lab_bag(noise_free):
    _, _, _, _, rows, _ = noise_free
    med = _medians(rows)
    assert med["exact"] < 0.001, med  # measured 0.00033 px (ROS 2 and ROS 1 alike), 2.4x the floor
    assert med["hold-last"] > 5.0  # the robot moves: the windows test something
    ok = [r for r in rows if r["status"] == "ok"]
    assert len({r["window"] for r in ok}) >= 10
    # the paper's ranking holds in every window: the exact flow beats Euler's first order
    by = {(r["window"], r["estimator"]): r["rms_s_error_px"] for r in ok}
    assert all(by[w, "exact"] < by[w, "euler"] for w, name in by if name == "exact")


def test_the_last_sample_before_each_frame_is_the_costly_rule(noise_free):
    """Taking each input's last sample before the frame (``stamped``: right only for a log whose message carries
    the period's mean, as export's) is first order in the 20-40 ms offsets between the clocks."""
    path, _, cfg, rec, rows, _ = noise_free
    old = _cfg(path, velocity={"mean": "stamped"}, pan={"rate": "stamped"})
    old_rows, _ = replay(read_log(path, old), old, ["exact"], show=False)
    assert _medians(old_rows)["exact"] > 300 * _medians(rows)["exact"]  # measured 0.41 against 0.00033 px


def test_no_window_straddles_a_loss_or_a_silent_tracker(noise_free):
    _, truth, _, rec, rows, curves = noise_free
    (s0, s1), (n0, n1) = truth.silent_loss, truth.nan_loss
    start = truth.seconds(truth.stamps[recorder.TOPICS["features"]][0])  # the bag's first frame, on truth's clock
    for c in curves:
        t0 = rec.t[c["start_step"] - 1] + start
        t1 = t0 + c["t_s"][-1]
        assert t1 < s0 or t0 > s1, (c["window"], t0, t1)
        assert t1 < n0 or t0 > n1 + 0.05, (c["window"], t0, t1)
    silent = [r for r in rows if r["status"].startswith("no truth (the tracker published nothing")]
    assert any(0.95 < float(r["status"].split("for ")[1].split(" s")[0]) < 1.1 for r in silent)
    assert any(r["status"] == "no truth (the log lost the image)" for r in rows)
    assert rec.silent.sum() >= 1 and not rec.gaps.any()


@pytest.fixture(scope="module")
def noisy(tmp_path_factory):
    path, truth = _record(tmp_path_factory, "noisy", habits=recorder.Habits(feature_noise_px=0.5))
    cfg = _cfg(path, filter={"feature_noise_px": 0.5})
    rec = read_log(path, cfg)
    return rec, cfg, *replay(rec, cfg, ["exact", "ekf"], show=False)


def test_a_filter_updates_through_the_log_and_carries_it_into_the_loss(noisy):
    """Reset once and updated while seen, the EKF enters each window with filtered features: it beats exact,
    which takes the last noisy measurement as it is (measured 1.4 against 2.0 px at 0.5 px of noise). Reset
    before each window, as the first replay did, it would equal exact in every window."""
    _, _, rows, curves = noisy
    med = _medians(rows)
    assert med["ekf"] < 0.85 * med["exact"], med
    by = {(c["window"], c["estimator"]): np.array(c["error_px"]) for c in curves}
    assert all(np.abs(by[w, "ekf"] - by[w, "exact"]).max() > 0.05 for w, name in by if name == "exact")


# --- the layouts labs record -------------------------------------------------------------------------------

WHEELS = {"velocity": {"source": "wheels"},
          "wheels": {"left": "left_wheel", "right": "right_wheel", "radius": G.wheel_radius, "track": G.track}}
LAYOUTS = {
    "twist-stamped": ({"layout": "twist_stamped"}, {"topics": {"odometry": "/cmd_vel"}}, 0.002),
    # no header: stamped with the record time, 0.2-5 ms after publication (that lag is the error)
    "twist": ({"layout": "twist"}, {"topics": {"odometry": "/cmd_vel"}}, 0.5),
    "wheels": ({"layout": "wheels"}, WHEELS, 0.002),
    "wheels-without-velocity": ({"layout": "wheels", "joint_velocities": False}, WHEELS, 0.002),
    "pan-own-topic": ({"pan": "own_topic"}, {"pan": {"topic": "/pan/joint_states"}}, 0.002),
    "pan-among-others-no-velocity": ({"pan": "among_others", "joint_velocities": False}, {}, 0.002),
    "pan-degrees-reversed": ({"pan_degrees": True, "pan_reversed": True}, {"pan": {"unit": "deg", "reversed": True}}, 0.002),
    "pan-velocity": ({}, {"pan": {"rate": "velocity"}}, 0.002),
    "raw-pixels": ({"features": "pixels_raw"}, {"features": {"layout": "image_px"}}, 0.002),
    "normalized": ({"features": "normalized"}, {"features": {"layout": "camera_normalized"}}, 0.002),
    "float32-mcap": ({"feature_dtype": "float32", "fmt": "mcap"}, {}, 0.05),
    "odometry-poses": ({}, {"velocity": {"mean": "pose"}}, 0.002),
}


@pytest.mark.parametrize("name", sorted(LAYOUTS))
def test_each_layout_replays(tmp_path_factory, name):
    kw, tables, bar = LAYOUTS[name]
    path, _ = _record(tmp_path_factory, name, duration=15.0, **kw)
    cfg = _cfg(path, **tables)
    rows, _ = replay(read_log(path, cfg), cfg, ["exact"], show=False)
    med = _medians(rows)["exact"]
    assert med < bar, (name, med)


def test_principal_point_comes_from_camera_info(tmp_path_factory):
    """Raw pixels are read about CameraInfo's (cx, cy), here off the image centre; the configuration's own
    cx, cy win over it, and the image centre instead costs accuracy."""
    path = tmp_path_factory.mktemp("pp") / "lab"
    recorder.record(path, duration=15.0, features="pixels_raw", geometry=recorder.Geometry(cx=318.5, cy=243.2))
    cfg = _cfg(path, features={"layout": "image_px"})
    right = _medians(replay(read_log(path, cfg), cfg, ["exact"], show=False)[0])["exact"]
    assert right < 0.01
    cfg["geometry"].update(cx=320.0, cy=240.0)
    wrong = _medians(replay(read_log(path, cfg), cfg, ["exact"], show=False)[0])["exact"]
    assert wrong > 3 * right, (right, wrong)


@pytest.fixture(scope="module")
def short_bag(tmp_path_factory):
    return _record(tmp_path_factory, "short", duration=15.0)[0]


@pytest.mark.parametrize("tables, words", [
    ({"topics": {"odometry": "/wheel_odom"}}, "topic '/wheel_odom' (odometry) is not in the log (set topics.odometry)"),
    ({"pan": {"joint": "pan_joint"}}, "no joint named 'pan_joint' in the pan joint states (names seen: pan); set pan.joint"),
    ({"topics": {"features": "/odom"}}, "topic '/odom' (features) carries nav_msgs/msg/Odometry; a replay reads "
                                        "sensor_msgs/msg/PointCloud2 there (set topics.features)"),
    ({"velocity": {"source": "wheels"}, "wheels": {"left": "left_wheel", "right": "right_wheel", "radius": 0.1,
                                                    "track": 0.4}},
     "no joint named 'left_wheel' in the wheel joint states (names seen: pan); set wheels.left"),
])
def test_a_layout_that_does_not_match_is_one_line_naming_the_key(short_bag, tables, words):
    cfg = configs.load(None, short_bag)
    cfg["topics"]["features"] = recorder.TOPICS["features"]
    for table, fields in tables.items():
        cfg.setdefault(table, {}).update(fields)
    with pytest.raises(LogError) as info:
        read_log(short_bag, cfg)
    assert str(info.value).startswith(words) and "\n" not in str(info.value), str(info.value)


def test_pose_means_need_poses_and_joint_rates_need_velocities(tmp_path_factory):
    path, _ = _record(tmp_path_factory, "ts", duration=15.0, layout="twist_stamped", joint_velocities=False)
    with pytest.raises(LogError, match=r"velocity\.mean = 'pose' needs nav_msgs/Odometry poses; '/cmd_vel' carries "
                                       r"geometry_msgs/msg/TwistStamped \(set velocity\.mean = \"twist\"\)"):
        read_log(path, _cfg(path, topics={"odometry": "/cmd_vel"}, velocity={"mean": "pose"}))
    with pytest.raises(LogError, match=r"the pan joint 'pan' has no velocities; set pan\.rate = \"angle\""):
        read_log(path, _cfg(path, topics={"odometry": "/cmd_vel"}, pan={"rate": "velocity"}))


def test_wheels_need_their_geometry():
    with pytest.raises(LogError, match=r"velocity\.source = 'wheels' needs wheels\.left, wheels\.right, wheels\.radius, "
                                       r"wheels\.track"):
        configs._check({**configs.DEFAULTS, "velocity": {"source": "wheels", "mean": "twist"}})


# --- conventions mistaken: said, with the likely causes ----------------------------------------------------

@pytest.mark.parametrize("kw, what", [({"features": "pixels_raw"}, "features.layout"),
                                      ({"pan_degrees": True}, "pan.unit")])
def test_a_convention_mistake_is_said(tmp_path_factory, kw, what):
    path, _ = _record(tmp_path_factory, "wrong", duration=15.0, **kw)
    cfg = _cfg(path)  # the defaults: centred pixels along X, Y and radians, which this bag is not
    rec = read_log(path, cfg)
    rows, _ = replay(rec, cfg, ["exact", "rk4"], show=False)
    findings = convention_checks(rec, cfg, rows)
    assert findings and all(what in f for f in findings), findings


def test_a_right_configuration_raises_no_finding(noise_free):
    _, _, cfg, rec, rows, _ = noise_free
    assert convention_checks(rec, cfg, rows) == []


def test_the_cli_says_a_finding_on_stderr(tmp_path_factory, capsys):
    path, _ = _record(tmp_path_factory, "cli", duration=15.0, features="pixels_raw")
    side = configs.sidecar(path)
    side.write_text(f'[topics]\nfeatures = "{recorder.TOPICS["features"]}"\n')
    out = path.parent / "r"
    assert cli.main(["replay", str(path), "--estimators", "exact", "hold-last", "--no-progress", "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "visloss: warning: holding the last image beats every reconstruction" in err and "features.layout" in err
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["checks"] and manifest["input_gaps"] == []


# --- ROS 1: the real Noetic definitions, written and read ---------------------------------------------------

NOETIC_MD5 = {"sensor_msgs/msg/CameraInfo": "c9a58c1b0b154e0e6da7578cb991d214"}


def test_export_ros1_writes_noetic_definitions(tmp_path):
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    run = tmp_path / "run"
    assert cli.main(["run", "exp-like", "--no-figures", "--no-progress", "--set", "max_steps=30", "--out", str(run)]) == 0
    bag = tmp_path / "x.bag"
    assert cli.main(["export", str(run), "--out", str(bag), "--format", "ros1"]) == 0
    noetic = get_typestore(Stores.ROS1_NOETIC)
    with AnyReader([bag]) as reader:
        digests = {c.msgtype: c.digest for c in reader.connections}
        (info,) = [c for c in reader.connections if c.msgtype == "sensor_msgs/msg/CameraInfo"]
        msg = reader.deserialize(next(reader.messages(connections=[info]))[2], info.msgtype)
    assert digests["sensor_msgs/msg/CameraInfo"] == NOETIC_MD5["sensor_msgs/msg/CameraInfo"]
    for msgtype, digest in digests.items():  # every type: Noetic's own md5, as rosbag's tools check it
        assert digest == noetic.generate_msgdef(msgtype, ros_version=1)[1], msgtype
    assert hasattr(msg, "K") and hasattr(msg.header, "seq")
