"""A bag's messages, one at a time, into the inputs a replay needs, each on its own clock (integer nanoseconds).

ROS 1 bags (real Noetic definitions included: ``CameraInfo.K``), ROS 2 bags (sqlite3 or MCAP) through
``rosbags``' ``AnyReader``. Which topic plays which role (features, the base velocity, the pan, the wheels,
the camera) is the configuration's (:mod:`experiments.logs.config`); a role's topic may carry more than
one role (the pan and the wheels in one ``JointState``), and one role more than one message type (an
odometry role reads ``nav_msgs/Odometry``, ``geometry_msgs/TwistStamped`` or ``geometry_msgs/Twist``, the
last stamped with its record time, having no header). :mod:`experiments.logs.reader` aligns the result.
"""

from __future__ import annotations

import math
from pathlib import Path

from experiments.logs import images, messages
from experiments.logs.config import LogError


def _inputs(cfg: dict) -> dict[str, str]:
    """The topics a replay reads, by role: the features, the velocity source, the pan (and the camera)."""
    topics = cfg["topics"]
    source = cfg["velocity"]["source"]
    role = "image" if cfg["features"].get("source") == "image" else "features"  # images: the marker's corners
    out = {role: topics[role], "pan": cfg["pan"].get("topic", topics["joint_states"])}
    if source == "odometry":
        out["odometry"] = topics["odometry"]
    else:
        out["wheels"] = cfg["wheels"].get("topic", topics["joint_states"])
    return out


#: The config key that names each role's topic (for the message that says how to fix a missing one).
_TOPIC_KEYS = {"features": "topics.features", "image": "topics.image", "odometry": "topics.odometry", "pan": "pan.topic or topics.joint_states",
               "wheels": "wheels.topic or topics.joint_states"}
#: The message types each role accepts.
_TYPES = {"features": ("sensor_msgs/msg/PointCloud2",), "image": images.IMAGE_TYPES, "pan": ("sensor_msgs/msg/JointState",),
          "wheels": ("sensor_msgs/msg/JointState",),
          "odometry": ("nav_msgs/msg/Odometry", "geometry_msgs/msg/TwistStamped", "geometry_msgs/msg/Twist")}


def _connections(reader, cfg: dict) -> tuple[list, dict]:
    """The connections to read and, by connection id, the roles its messages play."""
    have: dict[str, list] = {}
    for c in reader.connections:
        have.setdefault(c.topic, []).append(c)
    roles: dict[int, list[str]] = {}
    for role, topic in _inputs(cfg).items():
        if topic not in have:
            raise LogError(f"topic {topic!r} ({role}) is not in the log (set {_TOPIC_KEYS[role]}); its topics: "
                           f"{', '.join(sorted(have))}")
        for c in have[topic]:
            if c.msgtype not in _TYPES[role]:
                raise LogError(f"topic {topic!r} ({role}) carries {c.msgtype}; a replay reads {' or '.join(_TYPES[role])} "
                               f"there (set {_TOPIC_KEYS[role]})")
            roles.setdefault(c.id, []).append(role)
    for c in have.get(cfg["topics"]["camera_info"], []):
        roles.setdefault(c.id, []).append("camera_info")
    conns = [c for c in reader.connections if c.id in roles]
    return conns, roles


def _quaternion_yaw(q) -> float:
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


class Streams:
    """What the bag's messages leave, one message at a time: each input on its own clock, in nanoseconds."""

    def __init__(self, cfg: dict):
        self.pan_joint = cfg["pan"]["joint"]
        self.wheel_joints = (cfg["wheels"]["left"], cfg["wheels"]["right"]) if "wheels" in cfg else ()
        self.features: list[tuple] = []  # (ns, x, y, visible, depth) with x, y, ... None for an empty cloud
        self.velocity: list[tuple] = []  # (ns, v, omega, x, y, phi): pose NaN for a twist
        self.joints: dict[str, list[tuple]] = {}  # name -> (ns, position, velocity)
        self.joint_names: set[str] = set()
        self.camera: dict[str, float] | None = None
        self.last: dict[str, int] = {}
        self.velocity_type = None
        self.marker = images.marker_of(cfg) if cfg["features"].get("source") == "image" else None
        self.frames: list[tuple] = []  # (ns, corners (4, 2) or None) of each image, made features by read_bag

    def stamp(self, topic: str, msg, record_ns: int) -> int:
        """The message's header stamp (integer ns), or its record time where it has no header (a ``Twist``)."""
        return messages.stamp_ns(msg) if hasattr(msg, "header") else int(record_ns)

    def _increasing(self, what: str, ns: int) -> None:
        if what in self.last and ns <= self.last[what]:
            raise LogError(f"{what}: stamps do not increase at {ns} ns (after {self.last[what]} ns)")
        self.last[what] = ns

    def add(self, role: str, topic: str, msg, record_ns: int) -> None:
        if role == "camera_info":
            if self.camera is None:
                self.camera = messages.read_camera_info(msg)
            return
        ns = self.stamp(topic, msg, record_ns)
        if role == "odometry":
            self._increasing(topic, ns)
            self.velocity_type = msg.__msgtype__
            if hasattr(msg, "pose"):  # nav_msgs/Odometry
                p, tw = msg.pose.pose, msg.twist.twist
                self.velocity.append((ns, tw.linear.x, tw.angular.z, p.position.x, p.position.y,
                                      _quaternion_yaw(p.orientation)))
            else:
                tw = msg.twist if hasattr(msg, "twist") else msg
                self.velocity.append((ns, tw.linear.x, tw.angular.z, math.nan, math.nan, math.nan))
        elif role == "image":
            self._increasing(topic, ns)
            self.frames.append((ns, images.detect(msg, topic, self.marker)))
        elif role in ("pan", "wheels"):
            names = list(msg.name)
            self.joint_names.update(names)
            wanted = (self.pan_joint,) if role == "pan" else self.wheel_joints
            for name in wanted:
                if name in names:
                    i = names.index(name)
                    if name in self.last and ns == self.last[name] and self.joints[name][-1][0] == ns:
                        continue  # the same joint state read for a second role (pan and wheels on one topic)
                    self._increasing(name, ns)
                    velocity = float(msg.velocity[i]) if len(msg.velocity) > i else math.nan
                    position = float(msg.position[i]) if len(msg.position) > i else math.nan  # empty: not logged
                    self.joints.setdefault(name, []).append((ns, position, velocity))
        else:
            self._increasing(topic, ns)
            try:
                s, vis, depth = messages.read_features(msg)
            except ValueError as exc:  # the message's own layout: name the topic it came on
                raise LogError(f"{topic}: {exc} (set topics.features to the tracker's PointCloud2)") from None
            known = next((f[3].size for f in self.features if f[3] is not None), None)
            if vis.size == 0:  # an empty cloud: the tracker lost the landmark
                self.features.append((ns, None, None, None))
                return
            if known is not None and vis.size != known:
                t = (ns - self.features[0][0]) * 1e-9
                raise LogError(f"{topic}: {vis.size} features at t = {t:.9f} s, {known} before: the number of landmark "
                               "points must not change")
            self.features.append((ns, s, vis, depth))


def read_bag(path: Path, cfg: dict, progress: bool = False) -> Streams:
    """Every message of the configured topics of the bag at ``path``, into :class:`Streams`."""
    from rosbags.highlevel import AnyReader

    try:
        reader = AnyReader([path], default_typestore=messages.typestore())
        reader.open()
    except Exception as exc:  # rosbags' own errors: not a bag, unreadable metadata
        raise LogError(f"{path}: not a readable ROS 1 or ROS 2 bag ({exc})") from None
    try:
        conns, roles = _connections(reader, cfg)
        st = Streams(cfg)
        items = reader.messages(connections=conns)
        if progress:
            from tqdm import tqdm

            items = tqdm(items, desc="reading", unit="msg", leave=False, total=sum(c.msgcount for c in conns))
        for conn, record_ns, raw in items:
            msg = reader.deserialize(raw, conn.msgtype)
            for role in roles[conn.id]:
                st.add(role, conn.topic, msg, record_ns)
    except Exception as exc:
        if not type(exc).__module__.startswith("rosbags"):
            raise
        raise LogError(f"{path}: the bag cannot be read to its end ({exc})") from None  # damaged past its header
    finally:
        reader.close()
    if st.marker is not None and st.frames:  # the intrinsics are CameraInfo's, wherever it came in the bag
        st.features = images.features(st.frames, cfg, st.camera)
    return st
