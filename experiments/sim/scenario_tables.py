"""The readers of a scenario file's tables: one per table, each naming a bad field as the file writes it.

:func:`experiments.sim.scenario.from_dict` composes their results into the parts of a
:class:`~experiments.sim.scenario.Scenario` (:mod:`experiments.sim.parts`); the top-level fields are read
there, from their declarations.
"""

from __future__ import annotations

import dataclasses
import math
import typing
import warnings

import numpy as np

from control.controller import ControlParams
from control.risk import Envelopes
from robot.camera import PinholeCamera
from robot.checks import number
from robot.fiducial import Marker
from robot.geometry import RobotGeometry
from robot.landmark import Landmark
from robot.sim.encoders import EncoderModel
from robot.sim.platform import PlatformLimits
from robot.sim.sonar import SonarRing
from robot.sim.vision import CameraSensor, ImageFailure
from robot.sim.world import CircularObstacle, Wall, World

from experiments.sim.toml_values import (
    ScenarioError, coerce as _coerce, finite as _finite, table as _table, vector as _vector,
)


class ScenarioWarning(UserWarning):
    """A scenario runs, but not quite as written (e.g. a failure window clipped to the run's end)."""


def build(cls, where: str, data: dict, renames: dict[str, str] | None = None, skip: tuple[str, ...] = (),
           also: tuple[str, ...] = ()):
    """Instantiate the dataclass ``cls`` from a TOML table, naming any bad field (``also``: the table's fields
    its reader took out before, listed among the valid ones)."""
    data = _table(where, data)
    renames = renames or {}
    hints = typing.get_type_hints(cls)
    fields = {f.name for f in dataclasses.fields(cls) if f.init} - set(skip)
    kwargs = {}
    for key, value in data.items():
        target = renames.get(key, key)
        if target not in fields:
            valid = sorted(set(renames) | (fields - set(renames.values())) | set(also))
            raise ScenarioError(f"[{where}] has no field {key!r}; valid fields: {', '.join(valid)}")
        kwargs[target] = _coerce(f"{where}.{key}", value, hints[target])
        for v in kwargs[target] if isinstance(kwargs[target], tuple) else (kwargs[target],):
            if isinstance(v, float) and not math.isfinite(v):
                raise ScenarioError(f"[{where}]: {key} must be a finite number, got {key} = {number(kwargs[target])}")
    try:
        return cls(**kwargs)
    except ValueError as exc:
        raise ScenarioError(f"[{where}]: {exc}") from None


def robot_table(data: dict) -> tuple[RobotGeometry, PlatformLimits]:
    """``[robot]``: the geometry of eq. (1) and the platform's limits, in one table."""
    robot = _table("robot", data.get("robot", {}))
    geometry_keys = ("Dx", "Cx", "Cy", "camera_height")
    valid = sorted(set(geometry_keys) | {f.name for f in dataclasses.fields(PlatformLimits) if f.init})
    for key in robot:
        if key not in valid:
            raise ScenarioError(f"[robot] has no field {key!r}; valid fields: {', '.join(valid)}")
    geometry = build(RobotGeometry, "robot", {k: robot.pop(k) for k in geometry_keys if k in robot})
    return geometry, build(PlatformLimits, "robot", robot)


def camera_table(data: dict, max_steps: int) -> CameraSensor:
    """``[camera]`` (with ``feature_noise_px``) and the ``[[failures]]`` windows, which must lie inside the run."""
    cam = _table("camera", data.get("camera", {}))
    valid = sorted({f.name for f in dataclasses.fields(PinholeCamera) if f.init} | {"feature_noise_px"})
    for key in cam:
        if key not in valid:
            raise ScenarioError(f"[camera] has no field {key!r}; valid fields: {', '.join(valid)}")
    noise = _coerce("camera.feature_noise_px", cam.pop("feature_noise_px", CameraSensor().feature_noise_px), float)
    if not noise >= 0:
        raise ScenarioError(f"camera.feature_noise_px must be >= 0 pixels, got {number(noise)}")
    _finite("camera.feature_noise_px", noise)
    windows = tuple(build(ImageFailure, f"failures[{i}]", fl) for i, fl in enumerate(array_of_tables(data, "failures")))
    for i, w in enumerate(windows):
        if w.start_step == 0:
            raise ScenarioError(f"failures[{i}].start_step must be >= 1: at step 0 the estimator has no image to "
                                "start from")
        if w.start_step >= max_steps:
            warnings.warn(f"failures[{i}] starts at step {w.start_step}, after the run's last step ({max_steps - 1}): "
                          "it never happens", ScenarioWarning, stacklevel=4)
        elif w.start_step + w.length_steps > max_steps:
            warnings.warn(f"failures[{i}] (steps {w.start_step} to {w.start_step + w.length_steps - 1}) runs past "
                          f"max_steps = {max_steps}: it is clipped to the run's end", ScenarioWarning, stacklevel=4)
    return CameraSensor(build(PinholeCamera, "camera", cam), noise, windows)


_GRID = {"center": None, "width": float, "height": float, "rows": int, "cols": int, "normal_angle": float}
_MARKER = {"dictionary": str, "id": int}


def landmark_table(data: dict) -> Landmark:
    """``[landmark]``: explicit ``points``, or a ``rows`` x ``cols`` grid (both >= 1); with ``[landmark.marker]``
    the 2 x 2 grid is an ArUco marker's corners (:func:`marker_table`)."""
    lm = _table("landmark", data.get("landmark", {}))
    marker = lm.pop("marker", None)
    if marker is not None and "points" in lm:
        raise ScenarioError("[landmark.marker] needs the grid form of [landmark] (center, width = height, rows = cols "
                            "= 2, normal_angle), not points")
    if "points" in lm:
        pts = lm.pop("points")
        if lm:
            raise ScenarioError(f"[landmark] with points takes no other field, got {', '.join(lm)}")
        if not isinstance(pts, list) or not pts:
            raise ScenarioError(f"landmark.points must be a non-empty list of [x, y, z], got {pts!r}")
        return Landmark(np.array([_vector(f"landmark.points[{i}]", p, 3) for i, p in enumerate(pts)]))
    for key in lm:
        if key not in _GRID:
            raise ScenarioError(f"[landmark] has no field {key!r}; valid fields: points, {', '.join(_GRID)}, "
                                f"{', '.join('marker.' + k for k in _MARKER)}")
    missing = [k for k in _GRID if k not in lm]
    if missing:
        raise ScenarioError(f"[landmark] is missing {', '.join(missing)}")
    values = {k: _finite(f"landmark.{k}", _coerce(f"landmark.{k}", lm[k], _GRID[k]))
              for k in ("width", "height", "rows", "cols", "normal_angle")}
    for key in ("rows", "cols"):
        if values[key] < 1:
            raise ScenarioError(f"landmark.{key} must be >= 1, got {number(values[key])}")
    center = _vector("landmark.center", lm["center"], 3)
    if marker is not None:
        return marker_table(marker, values, center)
    return Landmark.grid(center, *values.values())


def marker_table(table, grid: dict, center: np.ndarray) -> Landmark:
    """``[landmark.marker]``: ``dictionary`` and ``id`` of an ArUco marker whose black square is the grid's 2 x 2
    points (side ``width`` = ``height``), in ArUco's corner order (:meth:`robot.landmark.Landmark.of_marker`)."""
    m = _table("landmark.marker", table)
    for key in m:
        if key not in _MARKER:
            raise ScenarioError(f"[landmark.marker] has no field {key!r}; valid fields: {', '.join(_MARKER)}")
    kwargs = {k: _coerce(f"landmark.marker.{k}", v, _MARKER[k]) for k, v in m.items()}
    if (grid["rows"], grid["cols"]) != (2, 2):
        raise ScenarioError(f"[landmark.marker]: the landmark is the marker's 4 corners, so landmark.rows and "
                            f"landmark.cols must be 2, got rows = {grid['rows']}, cols = {grid['cols']}")
    if not grid["width"] > 0 or grid["width"] != grid["height"]:
        raise ScenarioError(f"[landmark.marker]: landmark.width and landmark.height are the marker's side, one number "
                            f"> 0 m, got width = {number(grid['width'])}, height = {number(grid['height'])}")
    try:
        return Landmark.of_marker(center, grid["normal_angle"], Marker(**kwargs, size=grid["width"]))
    except ValueError as exc:
        raise ScenarioError(f"[landmark.marker]: {exc}") from None


def poses(data: dict) -> dict[str, tuple[np.ndarray, float]]:
    """``[start]`` and ``[goal]``: exactly ``pose = [x, y, heading]`` and ``pan``."""
    poses = {}
    for table in ("start", "goal"):
        t = data.get(table)
        if not isinstance(t, dict) or set(t) != {"pose", "pan"}:
            raise ScenarioError(f"[{table}] must have exactly the fields pose = [x, y, heading] and pan, got {t!r}")
        pan = _finite(f"{table}.pan", _coerce(f"{table}.pan", t["pan"], float))
        poses[table] = (_vector(f"{table}.pose", t["pose"], 3), pan)
    return poses


def array_of_tables(data: dict, key: str) -> list:
    """``data[key]`` as written ``[[key]]`` (a list; its entries are checked as tables by :func:`build`)."""
    value = data.get(key, [])
    if not isinstance(value, list):
        raise ScenarioError(f"{key} must be an array of tables [[{key}]], got {key} = {value!r}")
    return value


def world_and_sensors(data: dict) -> tuple[World, SonarRing, EncoderModel]:
    """``[[walls]]``, ``[[circles]]``, ``[sonar]`` (``beam_half_angle_deg`` in degrees) and ``[encoders]``."""
    walls = tuple(build(Wall, f"walls[{i}]", w) for i, w in enumerate(array_of_tables(data, "walls")))
    circles = tuple(build(CircularObstacle, f"circles[{i}]", c) for i, c in enumerate(array_of_tables(data, "circles")))
    sonar = _table("sonar", data.get("sonar", {}))
    if "beam_half_angle_deg" in sonar:
        if "beam_half_angle" in sonar:
            raise ScenarioError("[sonar] takes beam_half_angle_deg (degrees) or beam_half_angle (radians), not both")
        degrees = _coerce("sonar.beam_half_angle_deg", sonar.pop("beam_half_angle_deg"), float)
        sonar["beam_half_angle"] = math.radians(degrees)
    ring = build(SonarRing, "sonar", sonar, also=("beam_half_angle_deg",))
    return World(walls + circles), ring, build(EncoderModel, "encoders", data.get("encoders", {}))


def control_table(data: dict) -> ControlParams:
    """``[control]``: gains and limits, the envelopes ``d-``, ``d0``, ``d+`` and ``D-``, ``D0``, ``D+`` by threes."""
    ctl = _table("control", data.get("control", {}))
    env = {}
    for name, keys in (("collision", ("d_minus", "d0", "d_plus")), ("occlusion", ("D_minus", "D0", "D_plus"))):
        given = [k for k in keys if k in ctl]
        if given:
            if len(given) != 3:
                raise ScenarioError(f"[control] needs all of {', '.join(keys)} together, got {', '.join(given)}")
            vals = [_coerce(f"control.{k}", ctl.pop(k), float) for k in keys]
            if not 0 <= vals[0] < vals[1] < vals[2]:
                raise ScenarioError(
                    f"control.{keys[0]}, control.{keys[1]}, control.{keys[2]} must satisfy "
                    f"0 <= {keys[0]} < {keys[1]} < {keys[2]}, "
                    f"got {keys[0]} = {number(vals[0])}, {keys[1]} = {number(vals[1])}, {keys[2]} = {number(vals[2])}"
                )
            env[name] = Envelopes(*vals, name=keys[0][0])
    control = build(ControlParams, "control", ctl, skip=("collision", "occlusion"),
                     also=("d_minus", "d0", "d_plus", "D_minus", "D0", "D_plus"))
    return dataclasses.replace(control, **env) if env else control
