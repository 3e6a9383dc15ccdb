"""Scenarios: everything a closed-loop run needs, read from a TOML file and checked before anything runs.

A scenario file has top-level keys ``name``, ``seed``, ``sample_period``,
``max_steps``, ``success_threshold_px`` (how close the true features must end
to ``s*``), ``stop_threshold_px`` (when the robot believes it is done; default
the success threshold) and ``depth`` (where the estimator's
depths come from while the landmark is seen, hence at the start of a loss:
``"oracle"``, the simulator's true depth, the paper's assumption;
``"fixed"``, the user's guess ``depth_guess`` (m) for every point;
``"ekf"``, the running estimate of a companion EKF that starts from
``depth_guess`` and learns the depth from the features while the robot
moves, see :mod:`experiments.sim.depth`), ``depth_guess`` (m, > 0; required by
``"fixed"`` and ``"ekf"``), and the tables ``[robot]``,
``[camera]``, ``[landmark]`` (with ``[landmark.marker]``, an ArUco marker whose corners are the
landmark's 4 points), ``[start]``, ``[goal]``, ``[sonar]``,
``[encoders]``, ``[control]``, ``[calibration]`` (errors of the model the
controller and estimator use: ``Dx``, ``Cx``, ``Cy``, ``f`` offsets),
``measurement`` (``"geometric"``: exact projections with optional Gaussian
noise; ``"image"``: rendered 640x480 frames through the image-processing
pipeline of Fig. 5, :mod:`robot.sim.image_pipeline`),
``[hand_occlusion]`` (``delay_steps``: the landmark is hidden from that many
steps after the control starts switching back from the avoidance,
``mu_coll`` falling below 0.5, until the run ends, as in Fig. 6) and
the arrays of tables ``[[walls]]``, ``[[circles]]``, ``[[failures]]``.
``sample_period_jitter`` is the standard deviation (s) of the actual period
around the nominal one, which is all the robot knows (:mod:`robot.sim.clock`). ``experiments/scenarios/*.toml`` are
the built-in ones; any field left out takes the default of the dataclass
it fills. A wrong or unknown field is reported with its name and the
expected type before anything runs.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import typing
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from control.controller import ControlParams
from control.risk import Envelopes
from robot.checks import number
from robot.camera import PinholeCamera
from robot.fiducial import Marker
from robot.sim.encoders import EncoderModel
from robot.geometry import RobotGeometry
from robot.landmark import Landmark, camera_coordinates, project
from robot.sim.platform import PlatformLimits
from robot.sim.sonar import SonarRing
from robot.sim.vision import CameraSensor, ImageFailure
from robot.sim.world import CircularObstacle, Wall, World

from experiments.sim.toml_values import (  # noqa: F401  (ScenarioError: this module's error)
    ScenarioError, coerce as _coerce, finite as _finite, plain_name as _plain_name, table as _table, vector as _vector,
)

SCENARIO_DIR = Path(__file__).parent.parent / "scenarios"
MEASUREMENTS = ("geometric", "image")
DEPTH_SOURCES = ("oracle", "fixed", "ekf")


class ScenarioWarning(UserWarning):
    """A scenario runs, but not quite as written (e.g. a failure window clipped to the run's end)."""


@dataclass(frozen=True)
class Calibration:
    """Offsets of the model's ``Dx``, ``Cx``, ``Cy`` (m) and ``f`` from the true values."""

    Dx: float = 0.0
    Cx: float = 0.0
    Cy: float = 0.0
    f: float = 0.0

    def apply(self, geometry: RobotGeometry, f: float) -> tuple[RobotGeometry, float]:
        """The geometry and focal length a robot with these errors believes: the truth plus the offsets."""
        g = dataclasses.replace(geometry, Dx=geometry.Dx + self.Dx, Cx=geometry.Cx + self.Cx, Cy=geometry.Cy + self.Cy)
        return g, f + self.f


@dataclass(frozen=True)
class HandOcclusion:
    """The landmark is hidden from ``delay_steps`` after the avoidance phase ends to the end of the run."""

    delay_steps: int = 0

    def __post_init__(self) -> None:
        if self.delay_steps < 0:
            raise ValueError(f"delay_steps must be >= 0, got delay_steps = {number(self.delay_steps)}")


@dataclass(frozen=True)
class Scenario:
    name: str
    seed: int
    sample_period: float
    max_steps: int
    success_threshold_px: float
    depth: str
    geometry: RobotGeometry
    limits: PlatformLimits
    camera: CameraSensor
    landmark: Landmark
    start_pose: np.ndarray
    start_pan: float
    goal_pose: np.ndarray
    goal_pan: float
    world: World
    sonar: SonarRing
    encoders: EncoderModel
    control: ControlParams
    sample_period_jitter: float = 0.0
    stop_threshold_px: float | None = None
    calibration: Calibration = field(default_factory=lambda: Calibration())
    hand_occlusion: HandOcclusion | None = None
    measurement: str = "geometric"
    depth_guess: float | None = None
    source: dict = field(default_factory=dict, compare=False)

    def model_geometry(self) -> tuple[RobotGeometry, float]:
        """Geometry and focal length the controller and estimator believe (truth + calibration errors)."""
        return self.calibration.apply(self.geometry, self.f)

    @property
    def f(self) -> float:
        return self.camera.camera.f

    def desired_features(self) -> tuple[np.ndarray, np.ndarray]:
        """``s*`` and ``z*``: the landmark seen from the goal pose."""
        cam = camera_coordinates(self.landmark.points, self.goal_pose, self.goal_pan, self.geometry)
        s = np.empty(2 * self.landmark.n)
        s[0::2], s[1::2] = self.f * cam[:, 0] / cam[:, 2], self.f * cam[:, 1] / cam[:, 2]
        return s, cam[:, 2]


def available() -> list[str]:
    """Names of the built-in scenarios."""
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.toml"))


def load(name_or_path: str | Path) -> Scenario:
    """A built-in scenario by name, or a user's TOML file by path."""
    path = Path(name_or_path)
    if not path.suffix:
        path = SCENARIO_DIR / f"{name_or_path}.toml"
        if not path.exists():
            raise ScenarioError(f"unknown scenario {str(name_or_path)!r}; built-in: {', '.join(available())}")
    if not path.exists():
        raise ScenarioError(f"scenario file not found: {path}")
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: not valid TOML: {exc}") from None
    return from_dict(data)


def _build(cls, where: str, data: dict, renames: dict[str, str] | None = None, skip: tuple[str, ...] = (),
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


_TOP = {"name": str, "seed": int, "sample_period": float, "max_steps": int, "success_threshold_px": float, "depth": str,
        "measurement": str, "sample_period_jitter": float, "stop_threshold_px": float, "depth_guess": float}
_TABLES = ("robot", "camera", "landmark", "start", "goal", "sonar", "encoders", "control", "walls", "circles", "failures",
           "calibration", "hand_occlusion")


_TOP_DEFAULTS = {"seed": 0, "success_threshold_px": 1.0, "depth": "oracle", "measurement": "geometric",
                 "sample_period_jitter": 0.0, "stop_threshold_px": None, "depth_guess": None}


def _top_fields(data: dict) -> dict:
    """The top-level fields, defaults filled, each checked by name."""
    for key in data:
        if key not in _TOP and key not in _TABLES:
            raise ScenarioError(f"unknown scenario field {key!r}; valid: {', '.join(list(_TOP) + list(_TABLES))}")
    top = {}
    for key, kind in _TOP.items():
        if key not in data:
            if key in _TOP_DEFAULTS:
                top[key] = _TOP_DEFAULTS[key]
                continue
            raise ScenarioError(f"scenario field {key!r} is missing (expected {kind.__name__})")
        top[key] = _coerce(key, data[key], kind)
    _plain_name("name", top["name"])
    if top["seed"] < 0:
        raise ScenarioError(f"seed must be >= 0, got {number(top['seed'])}")
    if top["stop_threshold_px"] is None:
        top["stop_threshold_px"] = top["success_threshold_px"]
    for key in ("success_threshold_px", "stop_threshold_px"):
        if not top[key] > 0:
            raise ScenarioError(f"{key} must be > 0 pixels, got {number(top[key])}")
    if not top["sample_period"] > 0:
        raise ScenarioError(f"sample_period must be > 0 seconds, got {number(top['sample_period'])}")
    for key in ("success_threshold_px", "stop_threshold_px", "sample_period"):
        _finite(key, top[key])
    if not 0 <= top["sample_period_jitter"] < top["sample_period"] / 3:
        raise ScenarioError(f"sample_period_jitter must be in [0, sample_period / 3), got {number(top['sample_period_jitter'])}")
    if top["max_steps"] < 1:
        raise ScenarioError(f"max_steps must be >= 1, got {number(top['max_steps'])}")
    if top["measurement"] not in MEASUREMENTS:
        raise ScenarioError(f"measurement must be one of {', '.join(MEASUREMENTS)}, got {top['measurement']!r}")
    if top["depth"] not in DEPTH_SOURCES:
        raise ScenarioError(f"depth must be one of {', '.join(DEPTH_SOURCES)}, got {top['depth']!r}")
    if top["depth_guess"] is not None and not (math.isfinite(top["depth_guess"]) and top["depth_guess"] > 0):
        raise ScenarioError(f"depth_guess must be a depth > 0 metres, got {number(top['depth_guess'])}")
    if top["depth"] in ("fixed", "ekf") and top["depth_guess"] is None:
        raise ScenarioError(f"depth = {top['depth']!r} needs depth_guess (the guessed depth of the landmark, metres)")
    return top


def _robot(data: dict) -> tuple[RobotGeometry, PlatformLimits]:
    """``[robot]``: the geometry of eq. (1) and the platform's limits, in one table."""
    robot = _table("robot", data.get("robot", {}))
    geometry_keys = ("Dx", "Cx", "Cy", "camera_height")
    valid = sorted(set(geometry_keys) | {f.name for f in dataclasses.fields(PlatformLimits) if f.init})
    for key in robot:
        if key not in valid:
            raise ScenarioError(f"[robot] has no field {key!r}; valid fields: {', '.join(valid)}")
    geometry = _build(RobotGeometry, "robot", {k: robot.pop(k) for k in geometry_keys if k in robot})
    return geometry, _build(PlatformLimits, "robot", robot)


def _camera(data: dict, max_steps: int) -> CameraSensor:
    """``[camera]`` (with ``feature_noise_px``) and the ``[[failures]]`` windows, which must lie inside the run."""
    cam = _table("camera", data.get("camera", {}))
    valid = sorted({f.name for f in dataclasses.fields(PinholeCamera) if f.init} | {"feature_noise_px"})
    for key in cam:
        if key not in valid:
            raise ScenarioError(f"[camera] has no field {key!r}; valid fields: {', '.join(valid)}")
    noise = _coerce("camera.feature_noise_px", cam.pop("feature_noise_px", 0.0), float)
    if not noise >= 0:
        raise ScenarioError(f"camera.feature_noise_px must be >= 0 pixels, got {number(noise)}")
    _finite("camera.feature_noise_px", noise)
    windows = tuple(_build(ImageFailure, f"failures[{i}]", fl) for i, fl in enumerate(_array_of_tables(data, "failures")))
    for i, w in enumerate(windows):
        if w.start_step == 0:
            raise ScenarioError(f"failures[{i}].start_step must be >= 1: at step 0 the estimator has no image to start from")
        if w.start_step >= max_steps:
            warnings.warn(f"failures[{i}] starts at step {w.start_step}, after the run's last step ({max_steps - 1}): "
                          "it never happens", ScenarioWarning, stacklevel=4)
        elif w.start_step + w.length_steps > max_steps:
            warnings.warn(f"failures[{i}] (steps {w.start_step} to {w.start_step + w.length_steps - 1}) runs past "
                          f"max_steps = {max_steps}: it is clipped to the run's end", ScenarioWarning, stacklevel=4)
    return CameraSensor(_build(PinholeCamera, "camera", cam), noise, windows)


_GRID = {"center": None, "width": float, "height": float, "rows": int, "cols": int, "normal_angle": float}
_MARKER = {"dictionary": str, "id": int}


def _landmark(data: dict) -> Landmark:
    """``[landmark]``: explicit ``points``, or a ``rows`` x ``cols`` grid (both >= 1); with ``[landmark.marker]``
    the 2 x 2 grid is an ArUco marker's corners (:func:`_marker`)."""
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
        return _marker(marker, values, center)
    return Landmark.grid(center, *values.values())


def _marker(table, grid: dict, center: np.ndarray) -> Landmark:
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


def _poses(data: dict) -> dict[str, tuple[np.ndarray, float]]:
    """``[start]`` and ``[goal]``: exactly ``pose = [x, y, heading]`` and ``pan``."""
    poses = {}
    for table in ("start", "goal"):
        t = data.get(table)
        if not isinstance(t, dict) or set(t) != {"pose", "pan"}:
            raise ScenarioError(f"[{table}] must have exactly the fields pose = [x, y, heading] and pan, got {t!r}")
        poses[table] = (_vector(f"{table}.pose", t["pose"], 3), _finite(f"{table}.pan", _coerce(f"{table}.pan", t["pan"], float)))
    return poses


def _array_of_tables(data: dict, key: str) -> list:
    """``data[key]`` as written ``[[key]]`` (a list; its entries are checked as tables by :func:`_build`)."""
    value = data.get(key, [])
    if not isinstance(value, list):
        raise ScenarioError(f"{key} must be an array of tables [[{key}]], got {key} = {value!r}")
    return value


def _world_and_sensors(data: dict) -> tuple[World, SonarRing, EncoderModel]:
    """``[[walls]]``, ``[[circles]]``, ``[sonar]`` (``beam_half_angle_deg`` in degrees) and ``[encoders]``."""
    walls = tuple(_build(Wall, f"walls[{i}]", w) for i, w in enumerate(_array_of_tables(data, "walls")))
    circles = tuple(_build(CircularObstacle, f"circles[{i}]", c) for i, c in enumerate(_array_of_tables(data, "circles")))
    sonar = _table("sonar", data.get("sonar", {}))
    if "beam_half_angle_deg" in sonar:
        if "beam_half_angle" in sonar:
            raise ScenarioError("[sonar] takes beam_half_angle_deg (degrees) or beam_half_angle (radians), not both")
        sonar["beam_half_angle"] = math.radians(_coerce("sonar.beam_half_angle_deg", sonar.pop("beam_half_angle_deg"), float))
    ring = _build(SonarRing, "sonar", sonar, also=("beam_half_angle_deg",))
    return World(walls + circles), ring, _build(EncoderModel, "encoders", data.get("encoders", {}))


def _control(data: dict) -> ControlParams:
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
                    f"control.{keys[0]}, control.{keys[1]}, control.{keys[2]} must satisfy 0 <= {keys[0]} < {keys[1]} < {keys[2]}, "
                    f"got {keys[0]} = {number(vals[0])}, {keys[1]} = {number(vals[1])}, {keys[2]} = {number(vals[2])}"
                )
            env[name] = Envelopes(*vals, name=keys[0][0])
    control = _build(ControlParams, "control", ctl, skip=("collision", "occlusion"),
                     also=("d_minus", "d0", "d_plus", "D_minus", "D0", "D_plus"))
    return dataclasses.replace(control, **env) if env else control


def from_dict(data: dict) -> Scenario:
    """Build and check a :class:`Scenario` from a parsed TOML document (one builder per table)."""
    if not isinstance(data, dict):
        raise ScenarioError(f"a scenario must be a TOML table, got {data!r}")
    top = _top_fields(data)
    geometry, limits = _robot(data)
    poses = _poses(data)
    world, sonar, encoders = _world_and_sensors(data)
    hand = _build(HandOcclusion, "hand_occlusion", data["hand_occlusion"]) if "hand_occlusion" in data else None
    scenario = Scenario(
        name=top["name"], seed=top["seed"], sample_period=top["sample_period"], max_steps=top["max_steps"],
        success_threshold_px=top["success_threshold_px"], depth=top["depth"], geometry=geometry, limits=limits,
        camera=_camera(data, top["max_steps"]), landmark=_landmark(data), start_pose=poses["start"][0],
        start_pan=poses["start"][1], goal_pose=poses["goal"][0], goal_pan=poses["goal"][1], world=world, sonar=sonar,
        encoders=encoders, control=_control(data), sample_period_jitter=top["sample_period_jitter"],
        stop_threshold_px=top["stop_threshold_px"], calibration=_build(Calibration, "calibration", data.get("calibration", {})),
        hand_occlusion=hand, measurement=top["measurement"], depth_guess=top["depth_guess"], source=data,
    )
    check(scenario)
    return scenario


def check(scenario: Scenario) -> None:
    """Reject scenarios that cannot run: robot in an obstacle, landmark behind the camera, ..."""
    clearance = scenario.world.clearance(scenario.start_pose[:2], scenario.limits.radius)
    if clearance <= 0:
        raise ScenarioError(f"start.pose puts the robot inside an obstacle (clearance {number(clearance, 3)} m)")
    for table, pose, pan in (("start", scenario.start_pose, scenario.start_pan), ("goal", scenario.goal_pose, scenario.goal_pan)):
        z = camera_coordinates(scenario.landmark.points, pose, pan, scenario.geometry)[:, 2]
        if not (z > 0).all():
            i = int(np.argmin(z))
            raise ScenarioError(f"landmark point {i} is behind the camera at {table} (depth {number(z[i], 3)} m)")
    model, f_model = scenario.model_geometry()
    if scenario.geometry.Dx == 0 or model.Dx == 0:
        raise ScenarioError("robot.Dx (and with calibration.Dx) must be nonzero: J_r is singular (det J_r = Dx)")
    if not f_model > 0:
        raise ScenarioError(f"camera.f + calibration.f must be > 0, got {number(f_model)}")
    _check_views(scenario)


def _check_views(scenario: Scenario) -> None:
    """At the start every point is seen (in the image, not occluded): the paper's first hypothesis, and the
    estimator's start. The goal view ``s*`` is inside the image too: the task must be one a camera can finish."""
    cam = scenario.camera.camera
    for table, pose, pan in (("start", scenario.start_pose, scenario.start_pan), ("goal", scenario.goal_pose, scenario.goal_pan)):
        px = cam.to_pixels(project(scenario.landmark.points, pose, pan, scenario.geometry, cam.f)[0])
        outside = ~((px[:, 0] >= 0) & (px[:, 0] <= cam.width) & (px[:, 1] >= 0) & (px[:, 1] <= cam.height))
        if outside.any():
            i = int(np.flatnonzero(outside)[0])
            raise ScenarioError(f"landmark point {i} is outside the image at {table} (pixel {number(px[i, 0], 1)}, {number(px[i, 1], 1)}; "
                                f"the image is {cam.width} x {cam.height})")
    obs = scenario.camera.observe(scenario.world, scenario.landmark, scenario.start_pose, scenario.start_pan,
                                  scenario.geometry, -1, np.random.default_rng(0))  # a throwaway draw: the noise is irrelevant here
    if not np.all(obs.visible):
        i = int(np.flatnonzero(~np.asarray(obs.visible))[0])
        raise ScenarioError(f"landmark point {i} is occluded at the start: every point must be seen when the task starts")


def with_fields(scenario: Scenario, **fields) -> Scenario:
    """The same scenario with top-level fields changed (e.g. ``measurement="image"``), checked again."""
    return from_dict({**scenario.source, **fields})


def to_config(scenario: Scenario) -> dict:
    """The scenario as it was given (for the run's manifest)."""
    return dict(scenario.source)
