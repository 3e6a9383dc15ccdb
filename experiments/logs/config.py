"""The replay configuration: a small TOML of topics, conventions, geometry and depth source (``visloss replay --config``).

Every field has a default, so a user's own bag needs only the fields that differ (docs/logs.md has the
conventions and one example per layout)::

    [topics]
    odometry = "/odom"                     # nav_msgs/Odometry, geometry_msgs/TwistStamped or Twist: (v, omega)
    joint_states = "/joint_states"         # sensor_msgs/JointState holding the pan joint (and the wheels)
    features = "/visloss/features"         # sensor_msgs/PointCloud2: fields x, y (or u, v), visible, depth (m)
    camera_info = "/camera/camera_info"    # sensor_msgs/CameraInfo (k or K; optional if [geometry] has focal_px)
    image = "/camera/image_raw/compressed" # sensor_msgs/CompressedImage or Image: read if features.source = "image"

    [pan]
    joint = "pan"                          # the pan joint's name in the JointState messages
    # topic = "/pan/joint_states"          # its own topic (default: topics.joint_states)
    unit = "rad"                           # or "deg"
    reversed = false                       # true: the joint's angle is -theta
    rate = "angle"                         # varpi from the interpolated angles; "velocity": the joint's
                                           # velocities averaged; "stamped": the one stamped in the period

    [velocity]
    source = "odometry"                    # or "wheels" ([wheels])
    mean = "twist"                         # the twist averaged over each period; "pose": from the odometry
                                           # poses; "stamped": the message stamped in the period (export's)

    # [wheels]                             # velocity.source = "wheels": a differential drive
    # left = "left_wheel"
    # right = "right_wheel"
    # radius = 0.1                         # m
    # track = 0.4                          # m, between the wheels
    # rate = "angle"                       # or "velocity"; topic defaults to topics.joint_states

    [features]
    source = "cloud"                       # the PointCloud2 of topics.features, or "image": the corners of the
                                           # [marker] found in the frames of topics.image (features not read)
    layout = "camera_px"                   # camera_px, camera_normalized, image_px (raw u, v),
                                           # image_centered_px, image_normalized (a cloud's; images: camera_px)

    # [marker]                             # features.source = "image": an ArUco marker (docs/logs.md)
    # dictionary = "DICT_4X4_50"           # OpenCV's name of its dictionary
    # id = 0                               # its id there
    # size_m = 0.3                         # the side of its black square (m): the corners' depths

    [geometry]                             # eq. (1) and eq. (3) as the robot's model has them
    Dx = 0.1
    Cx = 0.05
    Cy = 0.02
    f = 1.0                                # the units of the features in eq. (3)
    # focal_px = 554.26                    # fx: pixels per unit of f, times f; else CameraInfo's
    # fy, cx, cy                           # else CameraInfo's (cx, cy only for image_px)

    [depth]
    source = "channel"                     # the features' "depth" channel, or "fixed" (value below, m)
    # value = 3.0

    [windows]
    lengths = [20, 50, 100]                # masking windows: seeded random ones of these lengths ...
    per_length = 4                         # ... this many of each, inside stretches where every point was seen
    seed = 0
    # explicit = [[120, 50], [400, 100]]   # or these (start_step, length_steps) instead

    [timing]
    max_gap_factor = 4.0                   # an input silent longer than this times its median period is a gap
    # max_gap_s = 0.1                      # or this many seconds, for every input
    silent_factor = 3.5                    # features further apart than this times their median: a silent tracker

    [filter]                               # the Kalman filters' noise model
    feature_noise_px = 1.0
    # velocity_noise_std = [0.01, 0.01, 0.01]   # v (m/s), omega, varpi (rad/s)
    # depth_std = 0.01                     # the given depths' scatter, m (default: the filter's 1e-5, trusted)

CSV and Parquet logs (what ``visloss export --format csv|parquet`` writes) have the columns ``t`` (s),
``x``, ``y`` (m), ``phi``, ``theta`` (rad), ``v`` (m/s), ``omega``, ``varpi`` (rad/s, measured over the
period that ends at ``t``) and, per landmark point ``i``, ``X{i}_px``, ``Y{i}_px``, ``visible{i}``,
``depth{i}``; they need no ``[topics]``.
"""

from __future__ import annotations

import copy
import math
import tomllib
from pathlib import Path

DEFAULTS = {
    "topics": {"odometry": "/odom", "joint_states": "/joint_states", "features": "/visloss/features",
               "camera_info": "/camera/camera_info", "image": "/camera/image_raw/compressed"},
    "pan": {"joint": "pan", "unit": "rad", "reversed": False, "rate": "angle"},
    "velocity": {"source": "odometry", "mean": "twist"},
    "features": {"source": "cloud", "layout": "camera_px"},
    "geometry": {"Dx": 0.1, "Cx": 0.05, "Cy": 0.02, "f": 1.0},
    "depth": {"source": "channel"},
    "windows": {"lengths": [20, 50, 100], "per_length": 4, "seed": 0},
    "timing": {"max_gap_factor": 4.0, "silent_factor": 3.5},
    "filter": {"feature_noise_px": 1.0},
}
#: How the features' two numbers per point map to eq. (3)'s ``(X, Y)`` (camera X down, Y left; docs/logs.md).
FEATURE_LAYOUTS = ("camera_px", "camera_normalized", "image_px", "image_centered_px", "image_normalized")
_FIELDS = {"topics": {"odometry": str, "joint_states": str, "features": str, "camera_info": str, "image": str},
           "pan": {"joint": str, "topic": str, "unit": str, "reversed": bool, "rate": str},
           "velocity": {"source": str, "mean": str},
           "wheels": {"left": str, "right": str, "radius": float, "track": float, "topic": str, "rate": str},
           "features": {"source": str, "layout": str},
           "marker": {"dictionary": str, "id": int, "size_m": float},
           "geometry": {"Dx": float, "Cx": float, "Cy": float, "f": float, "focal_px": float, "fy": float,
                        "cx": float, "cy": float},
           "depth": {"source": str, "value": float},
           "windows": {"lengths": list, "per_length": int, "seed": int, "explicit": list},
           "timing": {"max_gap_factor": float, "max_gap_s": float, "silent_factor": float},
           "filter": {"feature_noise_px": float, "velocity_noise_std": list, "depth_std": float},
           "source": {"run": str, "scenario": str, "estimator": str, "seed": int, "format": str}}
#: A field that must be one of a few words: its choices.
_CHOICES = {("pan", "unit"): ("rad", "deg"), ("pan", "rate"): ("angle", "velocity", "stamped"),
            ("velocity", "source"): ("odometry", "wheels"), ("velocity", "mean"): ("twist", "pose", "stamped"),
            ("wheels", "rate"): ("angle", "velocity"), ("features", "layout"): FEATURE_LAYOUTS,
            ("features", "source"): ("cloud", "image"),
            ("depth", "source"): ("channel", "fixed")}


class LogError(ValueError):
    """A log or its configuration cannot be used as it is; the message names the topic, field or message."""


def sidecar(path: Path) -> Path:
    """Where ``visloss export`` puts a log's configuration: ``FILE.visloss.toml`` beside it."""
    path = Path(path)
    return path.with_name(path.name + ".visloss.toml")


def _check(doc: dict) -> dict:
    for table, fields in doc.items():
        if table not in _FIELDS:
            raise LogError(f"replay config: unknown table [{table}]; valid: {', '.join(_FIELDS)}")
        if not isinstance(fields, dict):
            raise LogError(f"replay config: [{table}] must be a table, got {fields!r}")
        for key, value in fields.items():
            kind = _FIELDS[table].get(key)
            if kind is None:
                raise LogError(f"replay config: [{table}] has no field {key!r}; valid: {', '.join(_FIELDS[table])}")
            ok = isinstance(value, (int, float)) if kind is float else isinstance(value, kind)
            if (isinstance(value, bool) and kind is not bool) or not ok:
                raise LogError(f"replay config: {table}.{key} must be {kind.__name__}, got {value!r}")
            if (table, key) in _CHOICES and value not in _CHOICES[table, key]:
                raise LogError(f"replay config: {table}.{key} must be one of {', '.join(map(repr, _CHOICES[table, key]))}, "
                               f"got {value!r}")
    for table, fields in doc.items():
        for key, value in fields.items():
            if isinstance(value, float) and not math.isfinite(value):
                raise LogError(f"replay config: {table}.{key} must be finite, got {value!r}")
    geo = doc["geometry"]
    for table, key in (("geometry", "f"), ("geometry", "focal_px"), ("geometry", "fy"), ("wheels", "radius"),
                       ("wheels", "track"), ("timing", "max_gap_factor"), ("timing", "max_gap_s"),
                       ("timing", "silent_factor"), ("filter", "feature_noise_px"), ("filter", "depth_std")):
        if key in doc.get(table, {}) and not doc[table][key] > 0:
            raise LogError(f"replay config: {table}.{key} must be > 0, got {doc[table][key]!r}")
    if doc["velocity"]["source"] == "wheels":
        wheels = doc.get("wheels", {})
        missing = [k for k in ("left", "right", "radius", "track") if k not in wheels]
        if missing:
            raise LogError(f"replay config: velocity.source = 'wheels' needs wheels.{', wheels.'.join(missing)} (the "
                           "wheel joints' names, the wheel radius and the track between the wheels, m)")
    noise = doc["filter"].get("velocity_noise_std")
    if noise is not None and (len(noise) != 3 or not all(isinstance(x, (int, float)) and not isinstance(x, bool)
                                                         and x >= 0 for x in noise)):
        raise LogError(f"replay config: filter.velocity_noise_std must be 3 numbers >= 0 (v, omega, varpi), got {noise!r}")
    if doc["features"].get("source") == "image":
        _check_marker(doc)
    if geo["Dx"] == 0:
        raise LogError("replay config: geometry.Dx must be nonzero: J_r is singular (det J_r = Dx)")
    if doc["depth"]["source"] == "fixed" and not doc["depth"].get("value", 0) > 0:
        raise LogError("replay config: depth.source = 'fixed' needs depth.value, a depth > 0 metres")
    w = doc["windows"]
    if not w["lengths"] or not all(isinstance(n, int) and not isinstance(n, bool) and n >= 1 for n in w["lengths"]):
        raise LogError(f"replay config: windows.lengths must be a list of integers >= 1, got {w['lengths']!r}")
    if w["per_length"] < 1:
        raise LogError(f"replay config: windows.per_length must be >= 1, got {w['per_length']!r}")
    if w["seed"] < 0:
        raise LogError(f"replay config: windows.seed must be >= 0, got {w['seed']!r}")
    for i, pair in enumerate(w.get("explicit", [])):
        if (not isinstance(pair, list) or len(pair) != 2 or not all(isinstance(v, int) and not isinstance(v, bool) for v in pair)
                or pair[0] < 1 or pair[1] < 1):
            raise LogError(f"replay config: windows.explicit[{i}] must be [start_step >= 1, length_steps >= 1], got {pair!r}")
    return doc


def _check_marker(doc: dict) -> None:
    """``features.source = "image"``: a ``[marker]`` with its size, and features in the layout the detector writes."""
    from robot.fiducial import Marker

    m = doc.get("marker", {})
    if "size_m" not in m:
        raise LogError("replay config: features.source = 'image' needs marker.size_m, the side of the marker's black "
                       "square (m), and marker.dictionary and marker.id if not DICT_4X4_50 and 0")
    try:
        Marker(m.get("dictionary", "DICT_4X4_50"), m.get("id", 0), m["size_m"])
    except ValueError as exc:
        raise LogError(f"replay config: marker.{str(exc).replace('size must', 'size_m must')}") from None
    if doc["features"]["layout"] != "camera_px":
        raise LogError(f"replay config: features.layout is a PointCloud2's; with features.source = 'image' the "
                       f"features are camera_px, got features.layout = {doc['features']['layout']!r}")


def load(path: Path | None, log: Path) -> dict:
    """The configuration: ``path``, else the log's sidecar if there is one, over the defaults."""
    doc = copy.deepcopy(DEFAULTS)
    path = Path(path) if path else (sidecar(log) if sidecar(log).is_file() else None)
    if path is not None:
        try:
            given = tomllib.loads(path.read_text())
        except FileNotFoundError:
            raise LogError(f"replay config not found: {path}") from None
        except tomllib.TOMLDecodeError as exc:
            raise LogError(f"{path}: not valid TOML: {exc}") from None
        for table, fields in given.items():
            if isinstance(fields, dict):
                doc.setdefault(table, {}).update(fields)
            else:
                doc[table] = fields
    return _check(doc)


def dumps(doc: dict) -> str:
    """A configuration as TOML (the tables above: strings, numbers, lists of them)."""
    def value(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
        if isinstance(v, list):
            return "[" + ", ".join(value(x) for x in v) + "]"
        return repr(v)

    lines = []
    for table, fields in doc.items():
        lines.append(f"[{table}]")
        lines += [f"{k} = {value(v)}" for k, v in fields.items()]
        lines.append("")
    return "\n".join(lines)
