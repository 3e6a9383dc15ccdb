"""An independent recorder of ROS bags: a cart with a pan camera, logged the way a lab's robot logs it.

This module is an outside reference for visloss's bag reader and replay (issue #24). It imports
nothing from visloss (estimators/, robot/, control/, experiments/): the physics below is written
again from the conventions, and the bags are written with ``rosbags`` directly.

Conventions (SI units, radians unless said otherwise)
- World frame (x, y) horizontal, third coordinate the height. Robot pose (x, y, phi), unicycle:
  dx/dt = v cos phi, dy/dt = v sin phi, dphi/dt = omega. Pan angle theta, counterclockwise
  (to the left) positive, dtheta/dt = varpi.
- Camera centre = (x, y) + Dx (cos phi, sin phi) + Cx (cos a, sin a) + Cy (-sin a, cos a), at
  height h_cam, with a = phi + theta. Camera axes: z_C = (cos a, sin a, 0) forward,
  y_C = (-sin a, cos a, 0) left, x_C = (0, 0, -1) down.
- A world point P, d = P - centre: x_c = -d_height, y_c = d . y_C, z_c = d . z_C. Features in units
  of f: X = f x_c / z_c (vertical, down), Y = f y_c / z_c (horizontal, left); depth z = z_c.
  ``s = [X1, Y1, ..., Xn, Yn]``, ``z = [z1, ..., zn]``.
- Truth: the continuous motion integrated with scipy's DOP853 (rtol = atol = 1e-12), dense output.
  State (x, y, phi, theta, left wheel angle, right wheel angle). True inputs: v(t), omega(t) sums of
  sines (v in 0.22-0.34 m/s, omega in -0.09..0.26 rad/s); varpi = -omega + 2 * (bearing of the landmark's
  centroid in the camera) + a small wobble, a servo that keeps the landmark in view. The robot starts
  at (0, 0, 0); the landmark, n = 4 or 9 points on a vertical plane, is 3.2 m to its left; the camera
  starts panned at it (theta ~ +pi/2) and the robot circles it counterclockwise (over 30 s: depths
  2.5-3.4 m, theta 1.2-1.85 rad, every point in the image).
- Time: t in seconds since the start; a stamp in ns is ``epoch_ns + round(t * 1e9)`` and the truth is
  evaluated at ``(stamp_ns - epoch_ns) * 1e-9`` (``Truth.seconds``).

Recording habits (``Habits``): each sensor on its own clock (its periods jittered, accumulating),
messages dropped at random, header stamps 0.2-5 ms before the bag's record time (the time given to
``writer.write``), in ROS 1 a ``Header.seq`` that counts dropped messages too. Beside the data: /tf
(odom->base_link, base_link->pan_link), /rosout, and an 8x8 mono8 image at 5 Hz.

Topics and fields (``record(..., layout=..., pan=..., features=...)``)
- layout "odometry": /odom nav_msgs/Odometry, pose = true pose, twist.linear.x = v,
  twist.angular.z = omega at the header stamp. "twist": /cmd_vel geometry_msgs/Twist (no header:
  its value is the truth at the publish time, ``Truth.stamps['/cmd_vel']``, recorded a lag later).
  "twist_stamped": /cmd_vel geometry_msgs/TwistStamped. "wheels": "left_wheel", "right_wheel" in
  /joint_states, positions = wheel angles, velocities = wheel rates, wl = (v - omega b / 2) / r,
  wr = (v + omega b / 2) / r (r = 0.1 m, b = 0.4 m), no odometry. 50 Hz, JointStates 100 Hz.
- pan "joint_states": joint "pan" in /joint_states (with the wheels in "wheels"); "own_topic":
  alone in /pan/joint_states; "among_others": /joint_states named ["tilt", "pan", "gripper"]
  (with wheels: ["left_wheel", "tilt", "right_wheel", "pan", "gripper"]). Position = theta at the
  header stamp (degrees with ``pan_degrees``, -theta with ``pan_reversed``), velocity = varpi
  (same units and sign); ``joint_velocities=False`` leaves every velocity array empty.
- /tracker/features sensor_msgs/PointCloud2 (height 1, width n, fields of one dtype, float64 or
  float32): "pixels_centered" fields x, y, visible, depth with x = X focal / f, y = Y focal / f
  (pixels from the principal point along the camera's X (down) and Y (left) axes); "pixels_raw"
  fields u, v, visible, depth with u = cx - focal Y / f (right), v = cy + focal X / f (down);
  "normalized" fields x, y, visible, depth with x = X / f, y = Y / f. visible = 1 when z > 0 and the
  pixel lies in the image; else 0 with x, y, depth NaN. During the NaN loss every point is NaN with
  visible = 0; during the silent loss nothing is published.
- /camera/camera_info sensor_msgs/CameraInfo at t = 0 (and at ``camera_info_hz`` if > 0):
  ROS 2 ``k`` / ROS 1 ``K`` = [fx, 0, cx, 0, fy, cy, 0, 0, 1], fx = fy = focal.
- fmt "ros2" (rosbag2 sqlite3), "mcap" (rosbag2 MCAP), both with Stores.ROS2_HUMBLE; "ros1"
  (rosbag1, Stores.ROS1_NOETIC: real Noetic definitions and md5 sums; /rosout is
  rosgraph_msgs/Log in ROS 1 and rcl_interfaces/msg/Log in ROS 2).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from rosbags.rosbag1 import Writer as Ros1Writer
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Ros2Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from scipy.integrate import solve_ivp

FORMATS = ("ros2", "mcap", "ros1")
LAYOUTS = ("odometry", "twist", "twist_stamped", "wheels")
PAN_PLACES = ("joint_states", "own_topic", "among_others")
FEATURE_FORMS = ("pixels_centered", "pixels_raw", "normalized")
TOPICS = {"odometry": "/odom", "cmd_vel": "/cmd_vel", "joints": "/joint_states", "pan": "/pan/joint_states",
          "features": "/tracker/features", "camera_info": "/camera/camera_info", "image": "/camera/image_raw",
          "tf": "/tf", "rosout": "/rosout"}
LANDMARK_CENTRE = (0.0, 3.2, 0.5)
LANDMARK_NORMAL_ANGLE = -0.25  # the plane faces the middle of the robot's arc around it


@dataclass(frozen=True)
class Geometry:
    """The cart, its wheels and its camera (m, pixels)."""

    Dx: float = 0.1
    Cx: float = 0.05
    Cy: float = 0.02
    h_cam: float = 0.5
    f: float = 1.0
    focal: float = 554.26
    width: int = 640
    height: int = 480
    cx: float = 320.0
    cy: float = 240.0
    wheel_radius: float = 0.1
    track: float = 0.4


@dataclass(frozen=True)
class Habits:
    """How the lab's robot records: rates (Hz), clocks and lags (s), losses (s since start), noise."""

    odometry_hz: float = 50.0
    joints_hz: float = 100.0
    features_hz: float = 25.0
    features_offset: float = 0.007
    image_hz: float = 5.0
    tf_hz: float = 50.0
    rosout_hz: float = 1.0
    camera_info_hz: float = 0.0
    period_jitter: float = 0.0015
    drop_rate: float = 0.015
    lag_range: tuple[float, float] = (0.0002, 0.005)
    nan_loss: tuple[float, float] | None = (12.0, 13.5)
    silent_loss: tuple[float, float] | None = (20.0, 21.0)
    feature_noise_px: float = 0.0
    odometry_noise: tuple[float, float] = (0.0, 0.0)  # std of the published v (m/s) and omega (rad/s)


def _choose(name, value, options):
    if value not in options:
        raise ValueError(f"{name} must be one of {', '.join(options)}; got {value!r}")
    return value


def landmark_points(n: int = 4) -> np.ndarray:
    """``(n, 3)`` points on the vertical plane through LANDMARK_CENTRE: 2 x 2 or 3 x 3, heights 0.3-0.7 m."""
    if n not in (4, 9):
        raise ValueError(f"n (landmark points) must be 4 or 9, got n = {n}")
    across, heights = ((-0.2, 0.2), (0.35, 0.65)) if n == 4 else ((-0.25, 0.0, 0.25), (0.3, 0.5, 0.7))
    a = LANDMARK_NORMAL_ANGLE
    tangent = np.array((-math.sin(a), math.cos(a)))
    cx, cy, _ = LANDMARK_CENTRE
    return np.array([(cx + u * tangent[0], cy + u * tangent[1], h) for h in heights for u in across])


def camera_frame(pose, theta, geometry: Geometry):
    """Camera centre ``(..., 3)`` and the horizontal unit axes z_C (forward), y_C (left) ``(..., 2)``."""
    pose = np.asarray(pose, dtype=float)
    x, y, phi = pose[..., 0], pose[..., 1], pose[..., 2]
    a = phi + np.asarray(theta, dtype=float)
    z_c = np.stack((np.cos(a), np.sin(a)), axis=-1)
    y_c = np.stack((-np.sin(a), np.cos(a)), axis=-1)
    cx = x + geometry.Dx * np.cos(phi) + geometry.Cx * z_c[..., 0] + geometry.Cy * y_c[..., 0]
    cy = y + geometry.Dx * np.sin(phi) + geometry.Cx * z_c[..., 1] + geometry.Cy * y_c[..., 1]
    return np.stack((cx, cy, np.full_like(cx, geometry.h_cam)), axis=-1), z_c, y_c


def project(points, pose, theta, geometry: Geometry):
    """Features ``s = [X1, Y1, ...]`` ``(..., 2n)`` and depths ``z`` ``(..., n)`` of world points ``(n, 3)``."""
    centre, z_c, y_c = camera_frame(pose, theta, geometry)
    d = np.asarray(points, dtype=float) - centre[..., None, :]
    x_cam = -d[..., 2]
    y_cam = np.einsum("...nk,...k->...n", d[..., :2], y_c)
    z = np.einsum("...nk,...k->...n", d[..., :2], z_c)
    s = np.empty(z.shape[:-1] + (2 * z.shape[-1],))
    s[..., 0::2] = geometry.f * x_cam / z
    s[..., 1::2] = geometry.f * y_cam / z
    return s, z


def true_velocity(t):
    """The true (v, omega) at time t: sums of sines; omega crosses zero."""
    t = np.asarray(t, dtype=float)
    v = 0.28 + 0.06 * np.sin(2 * np.pi * t / 11.0) + 0.02 * np.sin(2 * np.pi * t / 3.7 + 0.5)
    omega = 0.085 + 0.15 * np.sin(2 * np.pi * t / 8.0 + 0.4) + 0.03 * np.sin(2 * np.pi * t / 2.9)
    return v, omega


def true_pan_rate(t, state, geometry: Geometry):
    """The true varpi: -omega + 2 * bearing of the landmark centre in the camera + a wobble."""
    state = np.asarray(state, dtype=float)
    _, omega = true_velocity(t)
    centre, z_c, y_c = camera_frame(state[..., :3], state[..., 3], geometry)
    d = np.asarray(LANDMARK_CENTRE[:2]) - centre[..., :2]
    bearing = np.arctan2(np.sum(d * y_c, axis=-1), np.sum(d * z_c, axis=-1))
    return -omega + 2.0 * bearing + 0.05 * np.sin(2 * np.pi * np.asarray(t) / 5.0)


def _motion(t, state, geometry: Geometry):
    v, omega = true_velocity(t)
    half = omega * geometry.track / 2
    return [v * math.cos(state[2]), v * math.sin(state[2]), omega, float(true_pan_rate(t, state, geometry)),
            (v - half) / geometry.wheel_radius, (v + half) / geometry.wheel_radius]


def _initial_pan(geometry: Geometry) -> float:
    theta = 0.0
    for _ in range(20):  # the camera centre moves with theta: a fixed point
        centre, _, _ = camera_frame((0.0, 0.0, 0.0), theta, geometry)
        theta = math.atan2(LANDMARK_CENTRE[1] - centre[1], LANDMARK_CENTRE[0] - centre[0])
    return theta


@dataclass(frozen=True)
class Truth:
    """What the robot really did: dense truth, geometry, and what was written where."""

    geometry: Geometry
    habits: Habits
    points: np.ndarray                 # (n, 3) world points
    solution: object                   # scipy OdeSolution: state (6,) or (6, m) at t (s since start)
    duration: float
    epoch_ns: int                      # the stamp of t = 0
    fmt: str
    layout: dict                       # layout, pan, features, feature_dtype, pan_degrees, ...
    topics: dict                       # role -> topic name, for the topics this bag has
    stamps: dict = field(default_factory=dict)        # topic -> header stamps (ns) written, in order
    record_times: dict = field(default_factory=dict)  # topic -> record times (ns) given to writer.write
    nan_loss: tuple | None = None      # (start, end) s: NaN x, y with visible = 0
    silent_loss: tuple | None = None   # (start, end) s: no features message at all

    def seconds(self, stamp_ns):
        """Seconds since the start of an int stamp (ns), exact to the ns."""
        return (np.asarray(stamp_ns, dtype=np.int64) - self.epoch_ns) * 1e-9

    def state(self, t):
        """``(m, 6)`` (x, y, phi, theta, left wheel angle, right wheel angle) at times ``t`` (s)."""
        return np.atleast_2d(np.asarray(self.solution(np.atleast_1d(np.asarray(t, dtype=float)))).T)

    def pose(self, t):
        return self.state(t)[:, :3]

    def theta(self, t):
        return self.state(t)[:, 3]

    def inputs(self, t):
        """``(m, 3)`` true (v, omega, varpi) at times ``t``."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        v, omega = true_velocity(t)
        return np.stack((v, omega, true_pan_rate(t, self.state(t), self.geometry)), axis=-1)


def simulate(duration: float, geometry: Geometry):
    """DOP853 dense solution of the state over [0, duration + 1] s."""
    y0 = [0.0, 0.0, 0.0, _initial_pan(geometry), 0.0, 0.0]
    sol = solve_ivp(_motion, (0.0, duration + 1.0), y0, method="DOP853", rtol=1e-12, atol=1e-12,
                    dense_output=True, args=(geometry,))
    if not sol.success:
        raise RuntimeError(f"the truth's integration failed: {sol.message}")
    return sol.sol


def truth_features(truth: Truth, t):
    """True ``(s, z)`` at times ``t`` (s since start): ``(m, 2n)`` in units of f and ``(m, n)`` in m."""
    state = truth.state(t)
    return project(truth.points, state[:, :3], state[:, 3], truth.geometry)


def sensor_clock(rng, hz: float, start: float, duration: float, jitter: float) -> np.ndarray:
    """A sensor's own clock: times (s) from ``start``, periods 1/hz + N(0, jitter), before ``duration``."""
    period = 1.0 / hz
    periods = np.clip(period + rng.normal(0.0, jitter, int(duration * hz) + 20), period / 2, 1.5 * period)
    t = start + np.concatenate(([0.0], np.cumsum(periods)))
    return t[t < duration]


class _Messages:
    """Message builders for one typestore (ROS 2 Humble or ROS 1 Noetic)."""

    def __init__(self, ros1: bool):
        self.ros1 = ros1
        self.store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
        if ros1:  # Noetic's tf2_msgs/TFMessage (md5 94810edda583a504dfda3829e70d7eec)
            self.store.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms",
                                                   "tf2_msgs/msg/TFMessage"))
        self.log_type = "rosgraph_msgs/msg/Log" if ros1 else "rcl_interfaces/msg/Log"

    def new(self, msgtype, **fields):
        return self.store.types[msgtype](**fields)

    def time(self, stamp_ns):
        return self.new("builtin_interfaces/msg/Time", sec=int(stamp_ns // 10**9), nanosec=int(stamp_ns % 10**9))

    def header(self, stamp_ns, frame_id, seq):
        extra = {"seq": int(seq)} if self.ros1 else {}
        return self.new("std_msgs/msg/Header", **extra, stamp=self.time(stamp_ns), frame_id=frame_id)

    def vector(self, x=0.0, y=0.0, z=0.0):
        return self.new("geometry_msgs/msg/Vector3", x=float(x), y=float(y), z=float(z))

    def yaw(self, angle):
        return self.new("geometry_msgs/msg/Quaternion", x=0.0, y=0.0, z=math.sin(angle / 2), w=math.cos(angle / 2))

    def twist(self, v, omega):
        return self.new("geometry_msgs/msg/Twist", linear=self.vector(v), angular=self.vector(z=omega))

    def odometry(self, header, pose, v, omega):
        point = self.new("geometry_msgs/msg/Point", x=float(pose[0]), y=float(pose[1]), z=0.0)
        pose_msg = self.new("geometry_msgs/msg/PoseWithCovariance", covariance=np.zeros(36),
                            pose=self.new("geometry_msgs/msg/Pose", position=point, orientation=self.yaw(pose[2])))
        twist = self.new("geometry_msgs/msg/TwistWithCovariance", twist=self.twist(v, omega), covariance=np.zeros(36))
        return self.new("nav_msgs/msg/Odometry", header=header, child_frame_id="base_link", pose=pose_msg, twist=twist)

    def joint_state(self, header, names, positions, velocities):
        return self.new("sensor_msgs/msg/JointState", header=header, name=list(names),
                        position=np.asarray(positions, dtype=np.float64),
                        velocity=np.asarray(velocities, dtype=np.float64), effort=np.zeros(0))

    def point_cloud(self, header, names, columns, dtype):
        """One row of ``len(columns[0])`` points; every field of ``dtype`` (float32 or float64)."""
        item = np.dtype(dtype).itemsize
        kind = self.store.types["sensor_msgs/msg/PointField"]
        datatype = kind.FLOAT64 if item == 8 else kind.FLOAT32
        fields = [self.new("sensor_msgs/msg/PointField", name=name, offset=i * item, datatype=datatype, count=1)
                  for i, name in enumerate(names)]
        data = np.ascontiguousarray(np.stack(columns, axis=-1).astype(np.dtype(dtype).newbyteorder("<")))
        n = data.shape[0]
        return self.new("sensor_msgs/msg/PointCloud2", header=header, height=1, width=n, fields=fields,
                        is_bigendian=False, point_step=len(names) * item, row_step=len(names) * item * n,
                        data=np.frombuffer(data.tobytes(), dtype=np.uint8), is_dense=False)

    def camera_info(self, header, g: Geometry):
        k = np.array([g.focal, 0.0, g.cx, 0.0, g.focal, g.cy, 0.0, 0.0, 1.0])
        p = np.array([g.focal, 0.0, g.cx, 0.0, 0.0, g.focal, g.cy, 0.0, 0.0, 0.0, 1.0, 0.0])
        roi = self.new("sensor_msgs/msg/RegionOfInterest", x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
        arrays = dict(zip(("D", "K", "R", "P") if self.ros1 else ("d", "k", "r", "p"),
                          (np.zeros(5), k, np.eye(3).ravel(), p)))
        return self.new("sensor_msgs/msg/CameraInfo", header=header, height=g.height, width=g.width,
                        distortion_model="plumb_bob", **arrays, binning_x=0, binning_y=0, roi=roi)

    def image(self, header, pixels):
        return self.new("sensor_msgs/msg/Image", header=header, height=8, width=8, encoding="mono8",
                        is_bigendian=0, step=8, data=np.asarray(pixels, dtype=np.uint8))

    def tf(self, header_of, pose, theta, g: Geometry):
        def transform(parent, child, translation, angle):
            t = self.new("geometry_msgs/msg/Transform", translation=self.vector(*translation), rotation=self.yaw(angle))
            return self.new("geometry_msgs/msg/TransformStamped", header=header_of(parent), child_frame_id=child,
                            transform=t)
        return self.new("tf2_msgs/msg/TFMessage", transforms=[
            transform("odom", "base_link", (pose[0], pose[1], 0.0), pose[2]),
            transform("base_link", "pan_link", (g.Dx, 0.0, g.h_cam), theta)])

    def log(self, stamp_ns, seq, level, text):
        kind = self.store.types[self.log_type]
        common = dict(level=getattr(kind, level), name="/tracker", msg=text, file="tracker.cpp",
                      function="track", line=42)
        if self.ros1:
            return self.new(self.log_type, header=self.header(stamp_ns, "", seq), **common, topics=[TOPICS["features"]])
        return self.new(self.log_type, stamp=self.time(stamp_ns), **common)

    def serialize(self, msg):
        if self.ros1:
            return self.store.serialize_ros1(msg, msg.__msgtype__)
        return self.store.serialize_cdr(msg, msg.__msgtype__)


def _write_bag(path: Path, fmt: str, messages: _Messages, records):
    """Write ``records`` = [(record_ns, topic, msg)] in record-time order."""
    records = sorted(records, key=lambda r: r[0])
    if fmt == "ros1":
        writer = Ros1Writer(path)
    else:
        plugin = StoragePlugin.MCAP if fmt == "mcap" else StoragePlugin.SQLITE3
        writer = Ros2Writer(path, version=8, storage_plugin=plugin)
    with writer:
        connections = {}
        for record_ns, topic, msg in records:
            if topic not in connections:
                connections[topic] = writer.add_connection(topic, msg.__msgtype__, typestore=messages.store)
            writer.write(connections[topic], int(record_ns), messages.serialize(msg))


def _feature_columns(s, z, g: Geometry, form: str, rng, noise_px: float):
    """Columns (names, [a, b, visible, depth]) of one features message from true ``s``, ``z`` (NaN-aware)."""
    X, Y = s[0::2], s[1::2]
    visible = (z > 0) & (np.abs(g.cx - g.focal * Y / g.f - g.width / 2) <= g.width / 2) \
        & (np.abs(g.cy + g.focal * X / g.f - g.height / 2) <= g.height / 2)
    px_x = X * g.focal / g.f + rng.normal(0.0, noise_px, X.shape) * (noise_px > 0)
    px_y = Y * g.focal / g.f + rng.normal(0.0, noise_px, Y.shape) * (noise_px > 0)
    if form == "pixels_centered":
        names, a, b = ("x", "y"), px_x, px_y
    elif form == "pixels_raw":
        names, a, b = ("u", "v"), g.cx - px_y, g.cy + px_x
    else:
        names, a, b = ("x", "y"), px_x * g.f / g.focal, px_y * g.f / g.focal
    hide = lambda c: np.where(visible, c, np.nan)  # noqa: E731
    return names + ("visible", "depth"), [hide(a), hide(b), visible.astype(float), hide(z)]


def record(path, *, fmt="ros2", layout="odometry", pan="joint_states", features="pixels_centered",
           feature_dtype="float64", joint_velocities=True, pan_degrees=False, pan_reversed=False,
           n_points=4, duration=30.0, geometry: Geometry = Geometry(), habits: Habits = Habits(),
           seed=0, epoch_ns=1_700_000_000_000_000_000) -> Truth:
    """Simulate the cart for ``duration`` s and write its bag at ``path`` (a directory for ROS 2, a
    file for ROS 1; it must not exist). Returns the Truth. See the module docstring for every field."""
    _choose("fmt", fmt, FORMATS), _choose("layout", layout, LAYOUTS), _choose("pan", pan, PAN_PLACES)
    _choose("features", features, FEATURE_FORMS), _choose("feature_dtype", feature_dtype, ("float64", "float32"))
    rng = np.random.default_rng(seed)
    g, hb, m = geometry, habits, _Messages(fmt == "ros1")
    truth = Truth(geometry=g, habits=hb, points=landmark_points(n_points), solution=simulate(duration, g),
                  duration=duration, epoch_ns=epoch_ns, fmt=fmt, topics={},
                  layout=dict(layout=layout, pan=pan, features=features, feature_dtype=feature_dtype,
                              joint_velocities=joint_velocities, pan_degrees=pan_degrees, pan_reversed=pan_reversed),
                  nan_loss=hb.nan_loss, silent_loss=hb.silent_loss)
    records = []

    def ticks(role, hz, start=0.0, drops=True):
        """One sensor's kept messages: rows (stamp ns, seq, record ns, t s, true state (6,), true inputs (3,))."""
        t = sensor_clock(rng, hz, start, duration, hb.period_jitter)
        stamp = epoch_ns + np.round(t * 1e9).astype(np.int64)
        lag = np.round(rng.uniform(*hb.lag_range, t.size) * 1e9).astype(np.int64)
        keep = rng.random(t.size) >= (hb.drop_rate if drops else 0.0)
        if role == "features" and hb.silent_loss is not None:
            keep &= ~((t >= hb.silent_loss[0]) & (t < hb.silent_loss[1]))
        stamp, rec, seq = stamp[keep], stamp[keep] + lag[keep], np.flatnonzero(keep)
        topic = truth.topics.setdefault(role, TOPICS[role])
        truth.stamps[topic], truth.record_times[topic] = stamp, rec
        t = truth.seconds(stamp)  # the truth at the stamp exactly as written
        return topic, zip(stamp, seq, rec, t, truth.state(t), truth.inputs(t))

    def published_velocity(inputs):
        """(v, omega) as the driver publishes them: the truth plus the odometry noise."""
        return inputs[0] + rng.normal(0.0, hb.odometry_noise[0]), inputs[1] + rng.normal(0.0, hb.odometry_noise[1])

    if layout in ("odometry", "twist", "twist_stamped"):
        topic, rows = ticks("odometry" if layout == "odometry" else "cmd_vel", hb.odometry_hz)
        for stamp, seq, rec, _, state, inputs in rows:
            v, omega = published_velocity(inputs)
            header = m.header(stamp, "odom" if layout == "odometry" else "base_link", seq)
            if layout == "odometry":
                msg = m.odometry(header, state[:3], v, omega)
            elif layout == "twist":
                msg = m.twist(v, omega)
            else:
                msg = m.new("geometry_msgs/msg/TwistStamped", header=header, twist=m.twist(v, omega))
            records.append((rec, topic, msg))

    scale = (180.0 / math.pi if pan_degrees else 1.0) * (-1.0 if pan_reversed else 1.0)
    wheels, others = layout == "wheels", pan == "among_others"
    if pan == "own_topic":
        topic, rows = ticks("pan", hb.joints_hz)
        for stamp, seq, rec, _, state, inputs in rows:
            velocity = [scale * inputs[2]] if joint_velocities else []
            records.append((rec, topic, m.joint_state(m.header(stamp, "", seq), ["pan"], [scale * state[3]], velocity)))
    if wheels or pan != "own_topic":
        topic, rows = ticks("joints", hb.joints_hz)
        for stamp, seq, rec, _, state, inputs in rows:
            joints = {}  # name -> (position, velocity)
            if wheels:
                v, omega = published_velocity(inputs)
                half = omega * g.track / 2
                joints["left_wheel"] = (state[4], (v - half) / g.wheel_radius)
                joints["right_wheel"] = (state[5], (v + half) / g.wheel_radius)
            if pan != "own_topic":
                joints["pan"] = (scale * state[3], scale * inputs[2])
            if others:
                joints.update(tilt=(0.0, 0.0), gripper=(0.02, 0.0))
            order = [name for name in ("left_wheel", "tilt", "right_wheel", "pan", "gripper") if name in joints] \
                if wheels else [name for name in ("tilt", "pan", "gripper") if name in joints]
            velocity = [joints[name][1] for name in order] if joint_velocities else []
            records.append((rec, topic, m.joint_state(m.header(stamp, "", seq), order,
                                                      [joints[name][0] for name in order], velocity)))

    topic, rows = ticks("features", hb.features_hz, start=hb.features_offset)
    dtype = np.float64 if feature_dtype == "float64" else np.float32
    for stamp, seq, rec, t, state, _ in rows:
        s, z = project(truth.points, state[:3], state[3], g)
        if hb.nan_loss is not None and hb.nan_loss[0] <= t < hb.nan_loss[1]:
            s, z = np.full_like(s, np.nan), np.full_like(z, np.nan)
        with np.errstate(invalid="ignore"):
            names, columns = _feature_columns(s, z, g, features, rng, hb.feature_noise_px)
        records.append((rec, topic, m.point_cloud(m.header(stamp, "camera_link", seq), names, columns, dtype)))

    info_topic = truth.topics.setdefault("camera_info", TOPICS["camera_info"])
    info_stamps = [epoch_ns] + ([] if hb.camera_info_hz <= 0 else [epoch_ns + int(round(t * 1e9)) for t in
                                sensor_clock(rng, hb.camera_info_hz, 1.0, duration, hb.period_jitter)])
    info_records = [s + int(round(rng.uniform(*hb.lag_range) * 1e9)) for s in info_stamps]
    truth.stamps[info_topic], truth.record_times[info_topic] = np.array(info_stamps), np.array(info_records)
    for seq, (stamp, rec) in enumerate(zip(info_stamps, info_records)):
        records.append((rec, info_topic, m.camera_info(m.header(stamp, "camera_link", seq), g)))

    topic, rows = ticks("image", hb.image_hz)
    for stamp, seq, rec, *_ in rows:
        records.append((rec, topic, m.image(m.header(stamp, "camera_link", seq), rng.integers(0, 256, 64))))
    topic, rows = ticks("tf", hb.tf_hz)
    for stamp, seq, rec, _, state, _ in rows:
        records.append((rec, topic, m.tf(lambda frame: m.header(stamp, frame, seq), state[:3], state[3], g)))
    topic, rows = ticks("rosout", hb.rosout_hz, drops=False)
    for stamp, seq, rec, t, *_ in rows:
        lost = any(loss is not None and loss[0] <= t < loss[1] for loss in (hb.nan_loss, hb.silent_loss))
        records.append((rec, topic, m.log(stamp, seq, "WARN" if lost else "INFO",
                                          "target lost" if lost else f"tracking {n_points} points")))
    _write_bag(Path(path), fmt, m, records)
    return truth
