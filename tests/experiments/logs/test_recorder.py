"""Self-tests of the independent bag recorder (tests/recorder.py, issue #24).

Each test reads the bags back with rosbags' AnyReader alone, never with visloss's reader.
"""
import math

import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from tests import recorder
from tests.recorder import Geometry, Habits, record, truth_features

NOETIC_MD5 = {"sensor_msgs/msg/CameraInfo": "c9a58c1b0b154e0e6da7578cb991d214",
              "tf2_msgs/msg/TFMessage": "94810edda583a504dfda3829e70d7eec",
              "nav_msgs/msg/Odometry": "cd5e73d190d741a2f92e81eda573aca7",
              "sensor_msgs/msg/JointState": "3066dcd76a6cfaef579bd0f34173e9fd",
              "sensor_msgs/msg/PointCloud2": "1158d486dd51d683ce2f1be655c3c181"}
BAG_NAMES = {"ros2": "run", "mcap": "run", "ros1": "run.bag"}


def read_all(path):
    """{topic: [(record time ns, msgtype, message)]} of one bag."""
    out = {}
    with AnyReader([path]) as reader:
        for conn, timestamp, raw in reader.messages():
            out.setdefault(conn.topic, []).append((timestamp, conn.msgtype, reader.deserialize(raw, conn.msgtype)))
    return out


def stamp_ns(msg):
    header = msg.header
    return header.stamp.sec * 10**9 + header.stamp.nanosec


def cloud_columns(msg):
    """{field name: float64 column} of a PointCloud2, parsed from its PointFields."""
    types = {7: "<f4", 8: "<f8"}
    dtype = np.dtype({"names": [f.name for f in msg.fields], "formats": [types[f.datatype] for f in msg.fields],
                      "offsets": [f.offset for f in msg.fields], "itemsize": msg.point_step})
    rows = np.frombuffer(bytes(msg.data), dtype=dtype, count=msg.width * msg.height)
    return {name: rows[name].astype(np.float64) for name in dtype.names}


@pytest.fixture(scope="module", params=["ros2", "mcap", "ros1"])
def full_bag(request, tmp_path_factory):
    """A 30 s bag at the default rates and habits, with a non-centred principal point."""
    path = tmp_path_factory.mktemp(request.param) / BAG_NAMES[request.param]
    truth = record(path, fmt=request.param, geometry=Geometry(cx=318.5, cy=243.2), seed=3)
    return truth, read_all(path)


def test_bag_has_the_topics_at_their_rates_with_drops(full_bag):
    truth, messages = full_bag
    assert set(messages) == {"/odom", "/joint_states", "/tracker/features", "/camera/camera_info",
                             "/camera/image_raw", "/tf", "/rosout"}
    hb, T = truth.habits, truth.duration
    silent = truth.silent_loss[1] - truth.silent_loss[0]
    expected = {"/odom": hb.odometry_hz * T, "/joint_states": hb.joints_hz * T, "/tf": hb.tf_hz * T,
                "/tracker/features": hb.features_hz * (T - silent), "/camera/image_raw": hb.image_hz * T}
    for topic, nominal in expected.items():
        count = len(messages[topic])
        assert count == len(truth.stamps[topic])
        # 1.5 % dropped at random (binomial sd ~0.3 %) and jittered clocks: between 95 % of nominal and one more than it
        assert 0.95 * nominal <= count <= nominal + 1, (topic, count, nominal)
    assert len(messages["/camera/camera_info"]) == 1
    assert len(messages["/rosout"]) == len(truth.stamps["/rosout"]) > 25
    log_type = "rosgraph_msgs/msg/Log" if truth.fmt == "ros1" else "rcl_interfaces/msg/Log"
    assert {msgtype for _, msgtype, _ in messages["/rosout"]} == {log_type}


def test_header_stamps_precede_record_times(full_bag):
    truth, messages = full_bag
    for topic, rows in messages.items():
        if topic == "/rosout" and truth.fmt != "ros1":
            lags = [t - (m.stamp.sec * 10**9 + m.stamp.nanosec) for t, _, m in rows]
        elif topic == "/tf":
            lags = [t - stamp_ns(tf) for t, _, m in rows for tf in m.transforms]
        else:
            lags = [t - stamp_ns(m) for t, _, m in rows]
        assert min(lags) > 0 and max(lags) <= 5_000_000, topic  # 0.2-5 ms, in ns
        assert [t for t, _, _ in rows] == sorted(t for t, _, _ in rows)


def test_camera_info_gives_focal_and_the_principal_point(full_bag):
    truth, messages = full_bag
    (_, _, info), = messages["/camera/camera_info"]
    k = info.K if truth.fmt == "ros1" else info.k
    g = truth.geometry
    assert list(k) == [g.focal, 0.0, 318.5, 0.0, g.focal, 243.2, 0.0, 0.0, 1.0]
    assert (info.width, info.height) == (640, 480)


def test_ros1_bag_carries_noetic_md5_sums(tmp_path):
    path = tmp_path / "run.bag"
    record(path, fmt="ros1", duration=2.0)
    with AnyReader([path]) as reader:
        digests = {c.msgtype: c.digest for c in reader.connections}
        (odom, _, raw), = [next(reader.messages(connections=[c])) for c in reader.connections if c.topic == "/odom"]
        header = reader.deserialize(raw, "nav_msgs/msg/Odometry").header
    assert digests["sensor_msgs/msg/CameraInfo"] == "c9a58c1b0b154e0e6da7578cb991d214"
    assert {k: digests[k] for k in NOETIC_MD5} == NOETIC_MD5
    assert hasattr(header, "seq")


def test_features_equal_the_truth_at_their_header_stamps(full_bag):
    truth, messages = full_bag
    g = truth.geometry
    rows = messages["/tracker/features"]
    t = truth.seconds([stamp_ns(m) for _, _, m in rows])
    s, z = truth_features(truth, t)
    columns = [cloud_columns(m) for _, _, m in rows]
    got = np.array([np.stack((c["x"], c["y"]), axis=-1).ravel() for c in columns])
    depth = np.array([c["depth"] for c in columns])
    visible = np.array([c["visible"] for c in columns])
    in_nan_loss = (t >= truth.nan_loss[0]) & (t < truth.nan_loss[1])
    assert in_nan_loss.sum() > 30
    assert np.isnan(got[in_nan_loss]).all() and (visible[in_nan_loss] == 0).all()
    assert (visible[~in_nan_loss] == 1).all()
    # float64 fields, no noise: the same numbers, so to round-off (1e-9 px is far above it)
    assert np.abs(got[~in_nan_loss] - s[~in_nan_loss] * g.focal / g.f).max() < 1e-9
    assert np.abs(depth[~in_nan_loss] - z[~in_nan_loss]).max() < 1e-12


def test_the_silent_loss_has_no_features_for_a_second(full_bag):
    truth, messages = full_bag
    t = truth.seconds([stamp_ns(m) for _, _, m in messages["/tracker/features"]])
    gaps = np.diff(t)
    longest = int(np.argmax(gaps))
    assert gaps[longest] >= 0.95
    assert truth.silent_loss[0] - 0.1 <= t[longest] < truth.silent_loss[0] <= truth.silent_loss[1] <= t[longest + 1]
    assert np.sort(gaps)[-2] < 0.5  # the other gaps are drops, a few periods at most


@pytest.mark.parametrize("form", ["pixels_raw", "normalized"])
def test_other_feature_forms(tmp_path, form):
    g = Geometry(cx=318.5, cy=243.2)
    truth = record(tmp_path / "run", features=form, geometry=g, duration=2.0)
    rows = read_all(tmp_path / "run")["/tracker/features"]
    s, _ = truth_features(truth, truth.seconds([stamp_ns(m) for _, _, m in rows]))
    X, Y = s[:, 0::2], s[:, 1::2]
    c = [cloud_columns(m) for _, _, m in rows]
    if form == "pixels_raw":  # u right, v down from the image's corner
        u, v = np.array([ci["u"] for ci in c]), np.array([ci["v"] for ci in c])
        assert np.abs(u - (g.cx - g.focal * Y / g.f)).max() < 1e-9
        assert np.abs(v - (g.cy + g.focal * X / g.f)).max() < 1e-9
    else:
        x, y = np.array([ci["x"] for ci in c]), np.array([ci["y"] for ci in c])
        assert np.abs(x - X / g.f).max() < 1e-12 and np.abs(y - Y / g.f).max() < 1e-12


def test_float32_features_round_to_float32(tmp_path):
    truth = record(tmp_path / "run", feature_dtype="float32", duration=2.0)
    rows = read_all(tmp_path / "run")["/tracker/features"]
    assert {f.datatype for _, _, m in rows for f in m.fields} == {7}  # PointField.FLOAT32
    s, _ = truth_features(truth, truth.seconds([stamp_ns(m) for _, _, m in rows]))
    x = np.array([cloud_columns(m)["x"] for _, _, m in rows])
    assert np.abs(x - s[:, 0::2] * truth.geometry.focal).max() < 1e-4  # |x| < 100 px, float32 eps 6e-8


def test_wheels_layout_gives_v_and_omega_from_wheel_rates(tmp_path):
    truth = record(tmp_path / "run", layout="wheels", duration=3.0)
    messages = read_all(tmp_path / "run")
    assert "/odom" not in messages and "/cmd_vel" not in messages
    rows = messages["/joint_states"]
    assert all(list(m.name) == ["left_wheel", "right_wheel", "pan"] for _, _, m in rows)
    t = truth.seconds([stamp_ns(m) for _, _, m in rows])
    wl, wr = (np.array([m.velocity[i] for _, _, m in rows]) for i in (0, 1))
    r, b = 0.1, 0.4
    v, omega, varpi = truth.inputs(t).T
    assert np.abs(r * (wl + wr) / 2 - v).max() < 1e-12 and np.abs(r * (wr - wl) / b - omega).max() < 1e-12
    angles = np.array([m.position[:2] for _, _, m in rows])
    assert np.abs(angles - truth.state(t)[:, 4:6]).max() < 1e-12
    assert np.abs(np.array([m.position[2] for _, _, m in rows]) - truth.theta(t)).max() < 1e-12
    assert np.abs(np.array([m.velocity[2] for _, _, m in rows]) - varpi).max() < 1e-12


@pytest.mark.parametrize("pan, names", [("own_topic", ["pan"]), ("among_others", ["tilt", "pan", "gripper"])])
def test_pan_joint_placements_degrees_reversed_and_no_velocity(tmp_path, pan, names):
    truth = record(tmp_path / "run", pan=pan, pan_degrees=True, pan_reversed=True, joint_velocities=False,
                   duration=2.0)
    messages = read_all(tmp_path / "run")
    topic = "/pan/joint_states" if pan == "own_topic" else "/joint_states"
    assert ("/joint_states" in messages) == (pan != "own_topic")
    rows = messages[topic]
    assert all(list(m.name) == names and len(m.velocity) == 0 for _, _, m in rows)
    t = truth.seconds([stamp_ns(m) for _, _, m in rows])
    position = np.array([m.position[names.index("pan")] for _, _, m in rows])
    assert np.abs(position - (-np.degrees(truth.theta(t)))).max() < 1e-10
    assert 60 < -position.mean() < 110  # the camera looks left at the landmark


@pytest.mark.parametrize("fmt", ["ros2", "ros1"])
@pytest.mark.parametrize("layout", ["twist", "twist_stamped"])
def test_cmd_vel_layouts(tmp_path, fmt, layout):
    path = tmp_path / BAG_NAMES[fmt]
    noisy = Habits(odometry_noise=(0.01, 0.02))
    truth = record(path, fmt=fmt, layout=layout, duration=2.0, habits=noisy)
    messages = read_all(path)
    assert "/odom" not in messages
    rows = messages["/cmd_vel"]
    msgtype = "geometry_msgs/msg/Twist" if layout == "twist" else "geometry_msgs/msg/TwistStamped"
    assert {t for _, t, _ in rows} == {msgtype}
    twists = [m if layout == "twist" else m.twist for _, _, m in rows]
    published = truth.stamps["/cmd_vel"]
    assert (np.array([t for t, _, _ in rows]) > published).all()  # recorded after being published
    if layout == "twist_stamped":
        assert [stamp_ns(m) for _, _, m in rows] == list(published)
    error = np.array([tw.linear.x for tw in twists]) - truth.inputs(truth.seconds(published))[:, 0]
    assert 0.003 < error.std() < 0.03  # the odometry noise, sd 0.01 m/s


def test_projection_conventions():
    """X is down, Y is left, z forward; the camera centre sits at Dx, Cx, Cy from the robot's point."""
    g = Geometry()
    ahead_left_low = np.array([[3.0 + 0.15, 0.5 + 0.02, 0.2]])  # 3 m ahead of the camera centre
    s, z = recorder.project(ahead_left_low, (0.0, 0.0, 0.0), 0.0, g)
    assert z[0] == pytest.approx(3.0) and s[1] == pytest.approx(0.5 / 3.0) and s[0] == pytest.approx(0.3 / 3.0)
    s, z = recorder.project(ahead_left_low, (0.0, 0.0, 0.0), math.pi / 2, g)  # panned left: now to its right
    assert s[1] < 0 < z[0]
