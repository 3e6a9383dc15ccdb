"""The ROS messages a visloss log is made of, and the mapping of their fields (``rosbags``, no ROS install).

One period ``k`` of a log is, at the stamp ``t_k`` of the robot's (jittered) clock:

- ``nav_msgs/msg/Odometry`` on the odometry topic: ``pose.pose`` the robot's pose ``(x, y, phi)`` (the
  orientation as a quaternion about z); ``twist.twist.linear.x = v`` and ``twist.twist.angular.z =
  omega``, the encoders' velocities *measured over the period that ends at this stamp* (as a robot
  logs them), frame ``odom``, child frame ``base_link``;
- ``sensor_msgs/msg/JointState`` on the joint topic: the pan joint (``name`` holds the joint name)
  with ``position`` the pan angle ``theta_k`` (rad) and ``velocity`` ``varpi`` (rad/s) measured over
  the period that ends at this stamp;
- ``sensor_msgs/msg/PointCloud2`` on the features topic, one point per landmark point (``width = n``,
  ``height = 1``), four float64 fields: ``x = X k`` and ``y = Y k``, the features in pixels relative to
  the principal point along the camera's X and Y axes of eq. (3) (``k = focal_px / f`` pixels per
  unit of ``f``), ``visible`` (1 or 0; a hidden point's ``x``, ``y`` are NaN) and ``depth`` (m, the
  depth source's value while seen; NaN otherwise). float32 fields are read too;
- ``sensor_msgs/msg/CameraInfo`` on the camera topic (once, at the first stamp): ``width``,
  ``height`` and ``k = [fx, 0, cx, 0, fy, cy, 0, 0, 1]`` with ``fx = fy = focal_px`` and ``(cx, cy)`` the
  image's centre in ROS's pixel convention (pixel centres at integers: ``(W/2 - 1/2, H/2 - 1/2)``);
- with ``visloss export --images``, ``sensor_msgs/msg/CompressedImage`` on the image topic: the camera's
  frame at ``t_k`` as a PNG (``format = "bgr8; png compressed bgr8"``, :mod:`experiments.logs.images`).
"""

from __future__ import annotations

import math

import numpy as np


def typestore(ros1: bool = False):
    """The message definitions a bag is written with: ROS 2 Humble's, or ROS 1 Noetic's for a ROS 1 bag (its
    md5 sums are Noetic's own, so a real ROS 1 tool reads it: ``CameraInfo.K``, ``Header.seq``)."""
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)


def _header(ts, stamp_ns: int, frame: str):
    Header, Time = ts.types["std_msgs/msg/Header"], ts.types["builtin_interfaces/msg/Time"]
    stamp = Time(sec=int(stamp_ns // 1_000_000_000), nanosec=int(stamp_ns % 1_000_000_000))
    if "seq" in Header.__dataclass_fields__:  # ROS 1: the recorder numbers the messages; 0 leaves that to it
        return Header(seq=0, stamp=stamp, frame_id=frame)
    return Header(stamp=stamp, frame_id=frame)


def odometry(ts, stamp_ns: int, pose, v: float, omega: float):
    """``nav_msgs/msg/Odometry`` of a pose ``(x, y, phi)`` and the measured ``(v, omega)``."""
    T = ts.types
    x, y, phi = (float(c) for c in pose)
    q = T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(phi / 2), w=math.cos(phi / 2))
    pose_msg = T["geometry_msgs/msg/PoseWithCovariance"](
        pose=T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=x, y=y, z=0.0), orientation=q),
        covariance=np.zeros(36))
    vec = T["geometry_msgs/msg/Vector3"]
    twist = T["geometry_msgs/msg/TwistWithCovariance"](
        twist=T["geometry_msgs/msg/Twist"](linear=vec(x=float(v), y=0.0, z=0.0), angular=vec(x=0.0, y=0.0, z=float(omega))),
        covariance=np.zeros(36))
    return T["nav_msgs/msg/Odometry"](header=_header(ts, stamp_ns, "odom"), child_frame_id="base_link", pose=pose_msg,
                                      twist=twist)


def joint_state(ts, stamp_ns: int, name: str, theta: float, varpi: float):
    return ts.types["sensor_msgs/msg/JointState"](header=_header(ts, stamp_ns, ""), name=[name],
                                                  position=np.array([float(theta)]), velocity=np.array([float(varpi)]),
                                                  effort=np.array([], dtype=float))


#: the features' PointCloud2 fields, float64: (name, byte offset)
FEATURE_FIELDS = (("x", 0), ("y", 8), ("visible", 16), ("depth", 24))
_FLOAT64, _FLOAT32 = 8, 7  # sensor_msgs/msg/PointField datatypes


def features(ts, stamp_ns: int, s_px: np.ndarray, visible: np.ndarray, depth: np.ndarray):
    """``sensor_msgs/msg/PointCloud2`` of ``n`` features (pixels, ``(2n,)``), their visibility and depths."""
    T = ts.types
    n = visible.size
    rows = np.zeros(n, dtype=[("x", "<f8"), ("y", "<f8"), ("visible", "<f8"), ("depth", "<f8")])
    rows["x"] = np.where(visible, s_px[0::2], np.nan)
    rows["y"] = np.where(visible, s_px[1::2], np.nan)
    rows["visible"] = visible
    rows["depth"] = np.where(visible, depth, np.nan)
    field = T["sensor_msgs/msg/PointField"]
    return T["sensor_msgs/msg/PointCloud2"](
        header=_header(ts, stamp_ns, "camera"), height=1, width=n,
        fields=[field(name=name, offset=off, datatype=_FLOAT64, count=1) for name, off in FEATURE_FIELDS],
        is_bigendian=False, point_step=32, row_step=32 * n, data=np.frombuffer(rows.tobytes(), dtype=np.uint8),
        is_dense=False)


def camera_info(ts, stamp_ns: int, width: int, height: int, focal_px: float):
    # ROS (and OpenCV) put pixel centres at integers; the simulator's pixel j covers [j, j + 1): its principal
    # point, the image's centre, is at (W/2, H/2) there and at (W/2 - 1/2, H/2 - 1/2) here
    cx, cy = width / 2 - 0.5, height / 2 - 0.5
    k = np.array([focal_px, 0.0, cx, 0.0, focal_px, cy, 0.0, 0.0, 1.0])
    T = ts.types
    cls = T["sensor_msgs/msg/CameraInfo"]
    matrices = {"d": np.zeros(5), "k": k, "r": np.eye(3).ravel(),
                "p": np.array([focal_px, 0, cx, 0, 0, focal_px, cy, 0, 0, 0, 1, 0.0])}
    upper = "K" in cls.__dataclass_fields__  # ROS 1 Noetic's D, K, R, P; ROS 2's d, k, r, p
    return cls(header=_header(ts, stamp_ns, "camera"), height=int(height), width=int(width), distortion_model="plumb_bob",
               **{(key.upper() if upper else key): value for key, value in matrices.items()}, binning_x=0, binning_y=0,
               roi=T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False))


def compressed_image(ts, stamp_ns: int, data: bytes, fmt: str):
    """``sensor_msgs/msg/CompressedImage`` of encoded bytes (``fmt`` as image_transport writes it)."""
    return ts.types["sensor_msgs/msg/CompressedImage"](header=_header(ts, stamp_ns, "camera"), format=fmt,
                                                       data=np.frombuffer(data, dtype=np.uint8))


def read_camera_info(msg) -> dict[str, float]:
    """``fx``, ``fy``, ``cx``, ``cy`` of a ``CameraInfo`` (ROS 2's ``k`` or ROS 1 Noetic's ``K``, row-major 3x3)."""
    k = np.asarray(msg.k if hasattr(msg, "k") else msg.K, dtype=float)
    return {"fx": float(k[0]), "fy": float(k[4]), "cx": float(k[2]), "cy": float(k[5])}


def stamp_ns(msg) -> int:
    """A message's header stamp in integer nanoseconds (no float rounding at epoch scale)."""
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


def read_features(msg) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(s_px (2n,), visible (n,), depth (n,))`` from a features ``PointCloud2`` (fields by name, float64 or
    float32; without a ``visible`` field a point is seen where its coordinates are finite; without ``depth``,
    NaN)."""
    fields = {f.name: f for f in msg.fields}
    n = int(msg.width) * int(msg.height)
    a, b = ("u", "v") if "x" not in fields and {"u", "v"} <= set(fields) else ("x", "y")  # raw pixels are often u, v
    if n == 0:
        return np.empty(0), np.zeros(0, dtype=bool), np.empty(0)  # an empty cloud: fields may be absent too
    if a not in fields or b not in fields:
        raise ValueError(f"a features message needs fields x and y (or u and v), got {', '.join(fields) or 'none'}")
    data = np.asarray(msg.data, dtype=np.uint8).tobytes()
    rows, cols = int(msg.height), int(msg.width)

    def column(name):
        f = fields[name]
        if f.datatype not in (_FLOAT64, _FLOAT32):
            raise ValueError(f"features field {name!r} must be float32 or float64, got PointField datatype {f.datatype}")
        kind = np.dtype(("<" if not msg.is_bigendian else ">") + ("f8" if f.datatype == _FLOAT64 else "f4"))
        # point (r, c) starts at r row_step + c point_step: a row may end in padding (an organised cloud's)
        end = (rows - 1) * msg.row_step + (cols - 1) * msg.point_step + f.offset + kind.itemsize
        if end > len(data):
            raise ValueError(f"features field {name!r} of point {n - 1} ends at byte {end}, past the message's "
                             f"{len(data)} bytes of data (height {rows}, width {cols}, point_step {msg.point_step}, "
                             f"row_step {msg.row_step})")
        return np.ndarray((rows, cols), dtype=kind, buffer=data, offset=f.offset,
                          strides=(msg.row_step, msg.point_step)).ravel().astype(float)

    s = np.empty(2 * n)
    s[0::2], s[1::2] = column(a), column(b)
    finite = np.isfinite(s[0::2]) & np.isfinite(s[1::2])
    visible = (column("visible") > 0.5) & finite if "visible" in fields else finite
    depth = column("depth") if "depth" in fields else np.full(n, np.nan)
    return s, visible, depth
