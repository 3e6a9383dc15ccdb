"""Replay on bags a lab may have that the recorder does not write: inputs that start late or end early, a NaN in a
velocity, an organised cloud with padded rows, windows beyond the log, too few frames, duplicate stamps.

Each bag is written by hand with ``rosbags`` (features at 25 Hz, odometry at 50 Hz, the pan joint at 100 Hz, all
from t = 0 unless a test says otherwise); the references are what docs/logs.md promises, never replay's output.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from experiments.logs import align, config as configs, messages
from experiments.logs.config import LogError
from experiments.logs.reader import read_log
from experiments.logs.replay import replay

T0 = 1_000_000_000
TS = messages.typestore()


def _write(path: Path, records: list[tuple[int, str, object]]) -> Path:
    """A ROS 2 bag of ``(record ns, topic, message)``, in record order."""
    from rosbags.rosbag2 import Writer

    with Writer(path, version=9) as w:
        conns = {}
        for record_ns, topic, msg in sorted(records, key=lambda r: r[0]):
            if topic not in conns:
                conns[topic] = w.add_connection(topic, msg.__msgtype__, typestore=TS)
            w.write(conns[topic], record_ns, TS.serialize_cdr(msg, msg.__msgtype__))
    return path


def _records(frames=40, odometry=(0.0, math.inf), pan=(0.0, math.inf), v=lambda k: 0.1, feature=None):
    """Features at 25 Hz, odometry at 50 Hz and the pan at 100 Hz, each kept only inside its ``(start, end)`` s."""
    duration = frames / 25
    out = []
    for k in range(frames):
        s = T0 + 40_000_000 * k
        out.append((s, "/visloss/features", feature(s) if feature else
                    messages.features(TS, s, np.full(4, 10.0), np.ones(2, bool), np.full(2, 2.0))))
    for k in range(int(duration * 50) + 1):
        if odometry[0] <= k / 50 <= odometry[1]:
            s = T0 + 20_000_000 * k
            out.append((s, "/odom", messages.odometry(TS, s, (0, 0, 0), v(k), 0.0)))
    for k in range(int(duration * 100) + 1):
        if pan[0] <= k / 100 <= pan[1]:
            s = T0 + 10_000_000 * k
            out.append((s, "/joint_states", messages.joint_state(TS, s, "pan", 0.1 + 0.01 * k, 1.0)))
    return out


def _cfg(**tables) -> dict:
    cfg = configs.load(None, Path("/nonexistent"))
    cfg["geometry"]["focal_px"] = 500.0
    cfg["windows"].update(lengths=[5, 10], per_length=3)
    for table, fields in tables.items():
        cfg.setdefault(table, {}).update(fields)
    return configs._check(cfg)


# --- align: a NaN sample spoils its own periods, not the rest of the log ------------------------------------

def test_a_nan_velocity_sample_spoils_only_the_periods_that_reach_it():
    """The integral behind a period's mean was a cumulative sum from the first sample: one NaN twist made every
    later period NaN, so every later period was a gap and no window after it was scored."""
    ts = np.arange(5.0)
    values = np.array([1.0, np.nan, 3.0, 5.0, 5.0])
    t = np.array([0.0, 0.5, 1.0, 1.5, 2.0, 3.0, 4.0])  # query times on sample times too
    got = align.period_means(ts, values, t)[:, 0]
    assert np.isnan(got[:6]).all()  # every period whose cubic (its slopes: one sample further) meets t = 1 s
    assert abs(got[6] - 5.0) < 1e-14  # the plateau (5, 5): PCHIP's slope is 0 at both ends, no overshoot
    # PCHIP by hand (Fritsch-Carlson): slopes d0 = 1 (end formula: (3 * 1 - 1) / 2), d1 = 1, d2 = 4/3 (harmonic
    # mean of 1 and 2), d3 = 0 (the data turn flat), d4 = 0; a Hermite cubic's mean over [a, a + h] is
    # (y_a + y_b) / 2 + h (d_a - d_b) / 12
    clean = align.period_means(ts, np.array([1.0, 2.0, 3.0, 5.0, 5.0]), t)[:, 0]
    np.testing.assert_allclose(clean[1:3], [1.25, 1.75], rtol=1e-14)  # [0, 1] is the straight line
    np.testing.assert_allclose((clean[3] + clean[4]) / 2, 2.5 + (1 - 4 / 3) / 12, rtol=1e-14)
    np.testing.assert_allclose(clean[5:], [4.0 + (4 / 3) / 12, 5.0], rtol=1e-14)


def test_a_nan_twist_in_the_bag_is_a_gap_of_its_periods_only(tmp_path):
    path = _write(tmp_path / "b", _records(v=lambda k: math.nan if k == 10 else 0.1))  # odometry at t = 0.2 s
    rec = read_log(path, _cfg())
    assert np.flatnonzero(rec.gaps).tolist() == [5, 6]  # (0.16, 0.2] and (0.2, 0.24]: both reach it
    np.testing.assert_allclose(rec.qdot[7:, 0], 0.1, rtol=1e-12)
    rows, _ = replay(rec, _cfg(), ["exact"], show=False)
    assert sum(r["status"] == "ok" for r in rows) == 6


# --- inputs that do not span the features: gaps, named -------------------------------------------------------

@pytest.mark.parametrize("where, gapped, words", [
    ({"odometry": (0.3, math.inf)}, range(1, 9), "odometry '/odom': no message before t = 0.300 s, after the first "
                                                 "frame's t = 0.000 s"),
    ({"pan": (0.0, 1.0)}, range(26, 40), "pan joint 'pan': no message after t = 1.000 s, before the last frame's "
                                         "t = 1.560 s")])
def test_an_input_that_starts_late_or_ends_early_is_a_named_gap(tmp_path, where, gapped, words):
    """docs/logs.md: a period an input does not cover is a gap of that input, *named* in the console and in
    manifest.json; such periods were gaps but the notes (input_gaps) were empty: "0 input gaps"."""
    rec = read_log(_write(tmp_path / "b", _records(**where)), _cfg())
    assert np.flatnonzero(rec.gaps).tolist() == list(gapped)
    assert rec.notes == (words,)
    rows, _ = replay(rec, _cfg(), ["exact", "hold-last"], show=False)
    scored = [r for r in rows if r["status"] == "ok"]
    assert scored and all(math.isfinite(r["rms_s_error_px"]) for r in scored)
    assert all(not set(range(r["start_step"], r["start_step"] + r["length_steps"])) & set(gapped) for r in scored)


def test_inputs_covering_the_features_have_no_note(tmp_path):
    rec = read_log(_write(tmp_path / "b", _records()), _cfg())
    assert rec.notes == () and not rec.gaps.any()


# --- windows --------------------------------------------------------------------------------------------------

def test_an_explicit_window_beyond_the_log_says_so(tmp_path):
    """It was "not scorable (the log did not see every point, an input gap, or the tracker silent)" on a log that
    saw every point, without a gap: the wrong reason."""
    cfg = _cfg(windows={"explicit": [[35, 10], [1, 39], [1, 40]]})
    rows, _ = replay(read_log(_write(tmp_path / "b", _records()), cfg), cfg, ["exact"], show=False)
    assert [r["status"] for r in rows] == [
        "not scorable (steps 35 .. 44 are not all inside the log's steps 1 .. 39 (windows.explicit))", "ok",
        "not scorable (steps 1 .. 40 are not all inside the log's steps 1 .. 39 (windows.explicit))"]


@pytest.mark.parametrize("frames", [1, 2, 3])
def test_a_log_of_a_few_frames_scores_nothing_and_says_nothing_wrong(tmp_path, frames):
    rec = read_log(_write(tmp_path / "b", _records(frames=frames)), _cfg())
    assert rec.steps == frames and not rec.gaps.any() and not rec.silent.any()
    assert replay(rec, _cfg(), ["exact", "ekf"], show=False) == ([], [])


@pytest.mark.parametrize("visible", [(False, False), (True, False)])
def test_a_log_that_never_sees_every_point_is_one_loss(tmp_path, visible):
    def hidden(stamp):
        vis = np.array(visible)
        return messages.features(TS, stamp, np.full(4, 10.0), vis, np.full(2, 2.0))

    rec = read_log(_write(tmp_path / "b", _records(feature=hidden)), _cfg())
    rows, curves = replay(rec, _cfg(), ["exact", "ekf"], show=False)
    assert curves == [] and [r["status"] for r in rows] == ["no truth (the log lost the image)"]
    assert (rows[0]["start_step"], rows[0]["length_steps"]) == (0, 40)


# --- PointCloud2 layouts ----------------------------------------------------------------------------------------

def _cloud(points, dtype, height=1, point_pad=0, row_pad=0, data_bytes=None):
    """A PointCloud2 of ``points`` (x, y, visible, depth), ``height`` rows, each point and row padded."""
    T = TS.types
    item, width = np.dtype(dtype).itemsize, len(points) // height
    step = 4 * item + point_pad
    data = bytearray()
    for r in range(height):
        for p in points[r * width : (r + 1) * width]:
            data += np.array(p, dtype=dtype).tobytes() + b"\xab" * point_pad
        data += b"\xcd" * row_pad
    data = bytes(data[:data_bytes])
    fields = [T["sensor_msgs/msg/PointField"](name=name, offset=i * item, datatype=8 if item == 8 else 7, count=1)
              for i, name in enumerate(("x", "y", "visible", "depth"))]
    return T["sensor_msgs/msg/PointCloud2"](
        header=messages._header(TS, T0, "camera"), height=height, width=width, fields=fields,
        is_bigendian=np.dtype(dtype).byteorder == ">", point_step=step, row_step=step * width + row_pad,
        data=np.frombuffer(data, dtype=np.uint8), is_dense=False)


POINTS = [(10.0, 20.0, 1.0, 2.0), (30.0, 40.0, 1.0, 2.5), (50.0, 60.0, 0.0, 3.0), (70.0, 80.0, 1.0, 3.5)]


@pytest.mark.parametrize("kw", [dict(dtype=">f4"), dict(dtype="<f8", point_pad=4), dict(dtype=">f8", height=2),
                                # an organised cloud whose rows end in padding: its second row was read 8 bytes early
                                dict(dtype="<f4", height=2, row_pad=8), dict(dtype=">f4", height=4, row_pad=3)])
def test_every_cloud_layout_reads_the_same_points(kw):
    s, visible, depth = messages.read_features(_cloud(POINTS, **kw))
    np.testing.assert_array_equal(s, [10, 20, 30, 40, 50, 60, 70, 80])
    assert visible.tolist() == [True, True, False, True] and depth.tolist() == [2.0, 2.5, 3.0, 3.5]


def test_a_cloud_shorter_than_its_layout_is_one_line_naming_the_topic(tmp_path):
    """It was numpy's TypeError "buffer is too small for requested array", a traceback."""
    short = _cloud(POINTS, "<f8", data_bytes=100)
    path = _write(tmp_path / "b", _records(feature=lambda stamp: short))
    with pytest.raises(LogError) as info:
        read_log(path, _cfg())
    words = str(info.value)
    assert words.startswith("/visloss/features: features field 'x' of point 3 ends at byte 104, past the "
                            "message's 100 bytes of data") and "topics.features" in words and "\n" not in words


# --- duplicate stamps ---------------------------------------------------------------------------------------------

def test_two_odometry_messages_with_one_stamp_are_one_line_naming_the_topic(tmp_path):
    records = _records()
    stamp = T0 + 20_000_000 * 3
    records.append((stamp + 1, "/odom", messages.odometry(TS, stamp, (0, 0, 0), 0.2, 0.0)))
    with pytest.raises(LogError, match=r"^/odom: stamps do not increase at 1060000000 ns \(after 1060000000 ns\)$"):
        read_log(_write(tmp_path / "b", records), _cfg())


# --- JointState arrays left empty (ROS's rule: every array the size of name, or empty) ----------------------------

def _joint_state(stamp: int, names, position=(), velocity=()):
    return TS.types["sensor_msgs/msg/JointState"](header=messages._header(TS, stamp, ""), name=list(names),
                                                  position=np.array(position, dtype=float),
                                                  velocity=np.array(velocity, dtype=float), effort=np.array([]))


def _split_joints(with_positions: bool = True):
    """The pan's angle in one JointState (with a wheel's name beside it, no velocities) and its velocity in another,
    5 ms later, on one topic: it was an IndexError on the empty position array, a traceback."""
    out = [r for r in _records() if r[1] != "/joint_states"]
    for k in range(170):
        s = T0 + 10_000_000 * k
        if with_positions:
            out.append((s, "/joint_states", _joint_state(s, ["pan", "left_wheel"], [0.1 + 0.01 * k, 3.0])))
        out.append((s + 5_000_000, "/joint_states", _joint_state(s + 5_000_000, ["pan"], velocity=[1.0])))
    return out


@pytest.mark.parametrize("rate", ["angle", "velocity"])
def test_a_pan_joint_whose_messages_leave_an_array_empty_replays(tmp_path, rate):
    rec = read_log(_write(tmp_path / "b", _split_joints()), _cfg(pan={"rate": rate}))
    late = rate == "velocity"  # the velocities start 5 ms after the first frame: its period is theirs to cover
    assert np.flatnonzero(rec.gaps).tolist() == ([1] if late else [])
    assert rec.notes == (("pan joint 'pan' velocity: no message before t = 0.005 s, after the first frame's "
                          "t = 0.000 s",) if late else ())
    np.testing.assert_allclose(rec.theta, 0.1 + rec.t, rtol=1e-12)  # 0.01 rad every 10 ms, from t = 0
    np.testing.assert_allclose(rec.qdot[1 + late:, 2], 1.0, rtol=1e-12)
    assert sum(r["status"] == "ok" for r in replay(rec, _cfg(), ["exact"], show=False)[0]) == 6


def test_a_pan_joint_without_positions_is_one_line_naming_the_key(tmp_path):
    with pytest.raises(LogError, match=r"^the pan joint 'pan' has no positions in its JointState messages: a replay "
                                       r"needs its angle; set pan\.joint \(and pan\.topic\)"):
        read_log(_write(tmp_path / "b", _split_joints(with_positions=False)), _cfg())


# --- wrapped angles: a continuous joint's driver may report its angle modulo a turn --------------------------

@pytest.mark.parametrize("unit, turn", [("rad", 2 * math.pi), ("deg", 360.0)])
def test_a_pan_angle_wrapped_by_its_driver_is_unwrapped(tmp_path, unit, turn):
    """The pan turns at 1 rad/s through +-pi (or +-180 degrees); its driver wraps the angle. Each period's
    varpi must stay 1 rad/s (a period across the wrap read about -2 pi / dt before)."""
    scale = 180.0 / math.pi if unit == "deg" else 1.0
    out = [r for r in _records() if r[1] != "/joint_states"]
    for k in range(170):
        s = T0 + 10_000_000 * k
        angle = (3.0 + 0.01 * k) * scale  # passes pi at k = 15
        wrapped = (angle + turn / 2) % turn - turn / 2
        out.append((s, "/joint_states", messages.joint_state(TS, s, "pan", wrapped, 1.0 * scale)))
    rec = read_log(_write(tmp_path / "b", out), _cfg(pan={"unit": unit}))
    np.testing.assert_allclose(rec.qdot[1:, 2], 1.0, rtol=1e-9)
    np.testing.assert_allclose(rec.theta, 3.0 + rec.t, rtol=1e-12)


def test_wrapped_wheel_angles_are_unwrapped(tmp_path):
    """Both wheels turn at 2 rad/s (r = 0.1 m: v = 0.2 m/s, omega = 0), their angles wrapped to +-pi."""
    out = [r for r in _records() if r[1] != "/odom"]
    for k in range(90):
        s = T0 + 20_000_000 * k
        a = (2.0 + 2.0 * 0.02 * k + math.pi) % (2 * math.pi) - math.pi  # passes pi at t = 0.57 s
        out.append((s, "/wheels", _joint_state(s, ["left_wheel", "right_wheel"], [a, a], [2.0, 2.0])))
    cfg = _cfg(velocity={"source": "wheels"}, wheels={"left": "left_wheel", "right": "right_wheel", "radius": 0.1,
                                                       "track": 0.4, "topic": "/wheels"})
    rec = read_log(_write(tmp_path / "b", out), cfg)
    np.testing.assert_allclose(rec.qdot[1:, :2], np.tile([0.2, 0.0], (rec.steps - 1, 1)), atol=1e-12)


# --- the interpolant: exact on lines, third order on smooth inputs, never overshooting ----------------------

def test_period_means_are_exact_on_lines_and_near_exact_on_smooth_signals():
    """Against closed-form integrals: a line at uneven stamps is exact; a sine sampled near 50 Hz, averaged over
    periods on an offset, is within 1e-5 in the median and 1e-4 at worst (near its extrema, where PCHIP's
    slopes are limited); a linear interpolant's trapezoid errs by about h^2 f'' / 12 = 3e-4 there."""
    rng = np.random.default_rng(0)
    ts = np.cumsum(rng.uniform(0.015, 0.025, 400))
    t = np.linspace(ts[3], ts[-4], 150) + 0.007
    line = align.period_means(ts, 0.3 - 2.0 * ts, t)[1:, 0]
    np.testing.assert_allclose(line, 0.3 - (t[1:] + t[:-1]), rtol=1e-12)
    got = align.period_means(ts, np.sin(3 * ts), t)[1:, 0]
    want = (np.cos(3 * t[:-1]) - np.cos(3 * t[1:])) / (3 * np.diff(t))
    assert np.median(np.abs(got - want)) < 1e-5 and np.abs(got - want).max() < 1e-4
    theta = align.interpolate(ts, np.sin(3 * ts), t)
    # an angle's value: a linear interpolant errs by up to h^2 f'' / 8 = 7e-4 (h = 25 ms)
    assert np.median(np.abs(theta - np.sin(3 * t))) < 3e-5 and np.abs(theta - np.sin(3 * t)).max() < 4e-4


def test_a_velocity_that_stops_is_not_overshot():
    """A robot at 0.3 m/s that stops at once: no period's mean leaves [0, 0.3], and once stopped it is 0."""
    ts = np.arange(0.0, 2.0, 0.02)
    v = np.where(ts < 1.0, 0.3, 0.0)
    got = align.period_means(ts, v, np.arange(0.007, 1.99, 0.04))[1:, 0]
    assert got.min() >= -1e-15 and got.max() <= 0.3 + 1e-15
    np.testing.assert_allclose(got[-20:], 0.0, atol=1e-15)
    np.testing.assert_allclose(got[:20], 0.3, rtol=1e-14)
