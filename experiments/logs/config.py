"""The replay configuration: a small TOML of topic names, geometry and depth source (``visloss replay --config``).

Every field has the default ``visloss export`` writes, so a user's own bag needs only the fields that differ::

    [topics]
    odometry = "/odom"                     # nav_msgs/msg/Odometry: twist = (v, omega) over the period ending there
    joint_states = "/joint_states"         # sensor_msgs/msg/JointState: the pan joint's position and velocity
    features = "/visloss/features"         # sensor_msgs/msg/PointCloud2: fields x, y (pixels), visible, depth (m)
    camera_info = "/camera/camera_info"    # sensor_msgs/msg/CameraInfo (optional if [geometry] has focal_px)

    [pan]
    joint = "pan"                          # the pan joint's name in the JointState messages

    [geometry]                             # eq. (1) and eq. (3) as the robot's model has them
    Dx = 0.1
    Cx = 0.05
    Cy = 0.02
    f = 1.0                                # the units of the features in eq. (3)
    # focal_px = 554.26                    # pixels per unit of f, times f; else CameraInfo's k[0]

    [depth]
    source = "channel"                     # the features' "depth" channel, or "fixed" (value below, m)
    # value = 3.0

    [windows]
    lengths = [20, 50, 100]                # masking windows: seeded random ones of these lengths ...
    per_length = 4                         # ... this many of each, inside stretches where every point was seen
    seed = 0
    # explicit = [[120, 50], [400, 100]]   # or these (start_step, length_steps) instead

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
               "camera_info": "/camera/camera_info"},
    "pan": {"joint": "pan"},
    "geometry": {"Dx": 0.1, "Cx": 0.05, "Cy": 0.02, "f": 1.0},
    "depth": {"source": "channel"},
    "windows": {"lengths": [20, 50, 100], "per_length": 4, "seed": 0},
}
_FIELDS = {"topics": {"odometry": str, "joint_states": str, "features": str, "camera_info": str},
           "pan": {"joint": str}, "geometry": {"Dx": float, "Cx": float, "Cy": float, "f": float, "focal_px": float},
           "depth": {"source": str, "value": float},
           "windows": {"lengths": list, "per_length": int, "seed": int, "explicit": list},
           "source": {"run": str, "scenario": str, "estimator": str, "seed": int, "format": str}}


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
            if isinstance(value, bool) or not ok:
                raise LogError(f"replay config: {table}.{key} must be {kind.__name__}, got {value!r}")
    for table, fields in doc.items():
        for key, value in fields.items():
            if isinstance(value, float) and not math.isfinite(value):
                raise LogError(f"replay config: {table}.{key} must be finite, got {value!r}")
    geo = doc["geometry"]
    for key in ("f", "focal_px"):
        if key in geo and not geo[key] > 0:
            raise LogError(f"replay config: geometry.{key} must be > 0, got {geo[key]!r}")
    if geo["Dx"] == 0:
        raise LogError("replay config: geometry.Dx must be nonzero: J_r is singular (det J_r = Dx)")
    if doc["depth"]["source"] not in ("channel", "fixed"):
        raise LogError(f"replay config: depth.source must be 'channel' or 'fixed', got {doc['depth']['source']!r}")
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
