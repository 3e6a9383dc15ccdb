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
moves, see :mod:`experiments.sim.depth_source`), ``depth_guess`` (m, > 0; required by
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

In Python a :class:`Scenario` is four parts (:mod:`experiments.sim.parts`):
``scene`` (the world: obstacles, landmark, start, goal, hand), ``robot`` (true
geometry, limits and sensors, and the believed model: calibration),
``controller`` (gains, depth source, stop threshold) and ``run`` (name, seed,
period and jitter, length, success threshold, measurement). The flat names of
the first pass (``scenario.camera``, ``scenario.max_steps``, ...) read the same
values through properties.
"""

from __future__ import annotations

import dataclasses
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from robot.checks import number
from robot.landmark import camera_coordinates, image_features, project

from experiments.sim import scenario_tables as tables
from experiments.sim.parts import (  # noqa: F401  (the modes and the parts: this module's public names too)
    DEPTH_SOURCES, MEASUREMENTS, Calibration, Controller, DepthMode, HandOcclusion, MeasurementMode, Robot, Run, Scene,
    declaration, read_top_level, toml_type, top_level,
)
from experiments.sim.scenario_tables import ScenarioWarning  # noqa: F401  (this module's warning)
from experiments.sim.toml_values import ScenarioError, coerce as _coerce  # noqa: F401  (this module's error)

SCENARIO_DIR = Path(__file__).parent.parent / "scenarios"
#: the tables of a scenario file, in the order of the docs' reference
TABLES = ("robot", "camera", "landmark", "start", "goal", "sonar", "encoders", "control", "walls", "circles",
          "failures", "calibration", "hand_occlusion")

#: the first pass's flat names -> the part that holds each (read-only properties of :class:`Scenario`)
FLAT_NAMES = {
    **dict.fromkeys(("name", "seed", "sample_period", "sample_period_jitter", "max_steps", "success_threshold_px",
                     "measurement"), "run"),
    **dict.fromkeys(("control", "depth", "depth_guess", "stop_threshold_px"), "controller"),
    **dict.fromkeys(("geometry", "limits", "camera", "sonar", "encoders", "calibration"), "robot"),
    **dict.fromkeys(("world", "landmark", "start_pose", "start_pan", "goal_pose", "goal_pan", "hand_occlusion"),
                    "scene"),
}


@dataclass(frozen=True)
class Scenario:
    """A closed-loop task: the world it is set in, the robot, its controller and how the run goes."""

    run: Run
    scene: Scene
    robot: Robot
    controller: Controller = field(default_factory=Controller)
    source: dict = field(default_factory=dict, compare=False)

    def model_geometry(self):
        """Geometry and focal length the controller and estimator believe (truth + calibration errors)."""
        return self.robot.model_geometry()

    @property
    def f(self) -> float:
        """The true focal length, in the units of the features."""
        return self.robot.f

    @property
    def pixels_per_unit(self) -> float:
        """Pixels per unit of the features ``s`` (:attr:`Robot.pixels_per_unit`)."""
        return self.robot.pixels_per_unit

    def replace(self, **changes) -> Scenario:
        """The same scenario with fields of its parts changed by their flat names (``max_steps=3``), not checked
        again (:func:`with_fields` changes the file's fields and checks)."""
        unknown = sorted(set(changes) - set(FLAT_NAMES))
        if unknown:
            raise TypeError(f"Scenario.replace: no field {', '.join(unknown)}; valid: {', '.join(FLAT_NAMES)}")
        by_part: dict[str, dict] = {}
        for key, value in changes.items():
            by_part.setdefault(FLAT_NAMES[key], {})[key] = value
        return dataclasses.replace(self, **{p: dataclasses.replace(getattr(self, p), **c) for p, c in by_part.items()})

    def desired_features(self) -> tuple[np.ndarray, np.ndarray]:
        """``s*`` and ``z*``: the landmark seen from the goal pose."""
        cam = camera_coordinates(self.landmark.points, self.goal_pose, self.goal_pan, self.geometry)
        return image_features(cam, self.f), cam[:, 2]


def _flat(part: str, name: str) -> property:
    return property(lambda self: getattr(getattr(self, part), name), doc=f"``{part}.{name}``")


for _name, _part in FLAT_NAMES.items():
    setattr(Scenario, _name, _flat(_part, _name))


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


def _top_fields(data: dict) -> dict:
    """The top-level fields, defaults filled, each read through its declaration (:mod:`experiments.sim.parts`)."""
    declared = top_level()
    for key in data:
        if key not in declared and key not in TABLES:
            raise ScenarioError(f"unknown scenario field {key!r}; valid: {', '.join(list(declared) + list(TABLES))}")
    top: dict = {}
    for key, (part, f) in declared.items():
        if key in data:
            value = _coerce(key, data[key], toml_type(part, f))
        elif f.default is dataclasses.MISSING:
            raise ScenarioError(f"scenario field {key!r} is missing (expected {toml_type(part, f).__name__})")
        else:
            value = f.default
        top[key] = read_top_level(key, value, top)
    return top


def _part(cls, top: dict, **more):
    """The part ``cls`` from its top-level fields (and the tables' results ``more``)."""
    return cls(**{k: v for k, v in top.items() if top_level()[k][0] is cls}, **more)


def from_dict(data: dict) -> Scenario:
    """Build and check a :class:`Scenario` from a parsed TOML document (one reader per table)."""
    if not isinstance(data, dict):
        raise ScenarioError(f"a scenario must be a TOML table, got {data!r}")
    top = _top_fields(data)
    geometry, limits = tables.robot_table(data)
    poses = tables.poses(data)
    world, sonar, encoders = tables.world_and_sensors(data)
    hand = tables.build(HandOcclusion, "hand_occlusion", data["hand_occlusion"]) if "hand_occlusion" in data else None
    camera, landmark = tables.camera_table(data, top["max_steps"]), tables.landmark_table(data)
    control = tables.control_table(data)
    calibration = tables.build(Calibration, "calibration", data.get("calibration", {}))
    robot = Robot(geometry=geometry, limits=limits, camera=camera, sonar=sonar, encoders=encoders,
                  calibration=calibration)
    scene = Scene(world=world, landmark=landmark, start_pose=poses["start"][0], start_pan=poses["start"][1],
                  goal_pose=poses["goal"][0], goal_pan=poses["goal"][1], hand_occlusion=hand)
    scenario = Scenario(run=_part(Run, top), scene=scene, robot=robot,
                        controller=_part(Controller, top, control=control), source=data)
    check(scenario)
    return scenario


def check(scenario: Scenario) -> None:
    """Reject scenarios that cannot run: robot in an obstacle, landmark behind the camera, ..."""
    scene, robot = scenario.scene, scenario.robot
    clearance = scene.world.clearance(scene.start_pose[:2], robot.limits.radius)
    if clearance <= 0:
        raise ScenarioError(f"start.pose puts the robot inside an obstacle (clearance {number(clearance, 3)} m)")
    for table, pose, pan in _views(scene):
        z = camera_coordinates(scene.landmark.points, pose, pan, robot.geometry)[:, 2]
        if not (z > 0).all():
            i = int(np.argmin(z))
            raise ScenarioError(f"landmark point {i} is behind the camera at {table} (depth {number(z[i], 3)} m)")
    model, f_model = robot.model_geometry()
    if robot.geometry.Dx == 0 or model.Dx == 0:
        raise ScenarioError("robot.Dx (and with calibration.Dx) must be nonzero: J_r is singular (det J_r = Dx)")
    if not f_model > 0:
        raise ScenarioError(f"camera.f + calibration.f must be > 0, got {number(f_model)}")
    _check_views(scene, robot)


def _views(scene: Scene) -> tuple[tuple[str, np.ndarray, float], ...]:
    """The two views a task is checked at: ``(table, pose, pan)`` of the start and of the goal."""
    return ("start", scene.start_pose, scene.start_pan), ("goal", scene.goal_pose, scene.goal_pan)


def _check_views(scene: Scene, robot: Robot) -> None:
    """At the start every point is seen (in the image, not occluded): the paper's first hypothesis, and the
    estimator's start. The goal view ``s*`` is inside the image too: the task must be one a camera can finish."""
    cam = robot.camera.camera
    for table, pose, pan in _views(scene):
        px = cam.to_pixels(project(scene.landmark.points, pose, pan, robot.geometry, cam.f)[0])
        outside = ~cam.contains(px[:, 0], px[:, 1])
        if outside.any():
            i = int(np.flatnonzero(outside)[0])
            raise ScenarioError(f"landmark point {i} is outside the image at {table} (pixel {number(px[i, 0], 1)}, "
                                f"{number(px[i, 1], 1)}; the image is {cam.width} x {cam.height})")
    obs = robot.camera.observe(scene.world, scene.landmark, scene.start_pose, scene.start_pan, robot.geometry, -1,
                               np.random.default_rng(0))  # a throwaway draw: the noise is irrelevant here
    if not np.all(obs.visible):
        i = int(np.flatnonzero(~np.asarray(obs.visible))[0])
        raise ScenarioError(f"landmark point {i} is occluded at the start: every point must be seen when the task "
                            "starts")


def with_fields(scenario: Scenario, **fields) -> Scenario:
    """The same scenario with top-level fields changed (e.g. ``measurement="image"``), checked again."""
    return from_dict({**scenario.source, **fields})


def to_config(scenario: Scenario) -> dict:
    """The scenario as it was given (for the run's manifest)."""
    return dict(scenario.source)
