"""The four parts of a scenario, each field declared once, and the modes a scenario file chooses.

A :class:`~experiments.sim.scenario.Scenario` is composed of

- :class:`Scene`, the world the task is set in: the obstacles, the landmark,
  the start and goal poses (the goal's view is ``s*``) and the hand that may
  hide the landmark (Fig. 6);
- :class:`Robot`, the robot as it is and as it believes it is: the geometry of
  eq. (1), the platform's limits, the camera sensor, the sonar ring, the
  encoders, and the calibration errors of the model the controller and the
  estimator use (:meth:`Robot.model_geometry`);
- :class:`Controller`, what the controller is given: its gains and envelopes,
  where its depths come from while the landmark is seen (:class:`DepthMode`)
  and when it believes it is done;
- :class:`Run`, how the run is simulated and judged: its name, seed, sample
  period and jitter, length, success threshold and how the features are
  measured (:class:`MeasurementMode`).

The split is in Python only: the TOML file keeps its keys and tables. A
top-level field is declared once, by :func:`declared` on its dataclass field:
the reader takes its default and its check from there, and the scenario
reference (:mod:`experiments.sim.schema`) its unit, range and meaning.
"""

from __future__ import annotations

import dataclasses
import enum
import math
import typing
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from control.controller import ControlParams
from robot.checks import number
from robot.geometry import RobotGeometry
from robot.landmark import Landmark
from robot.sim.encoders import EncoderModel
from robot.sim.platform import PlatformLimits
from robot.sim.sonar import SonarRing
from robot.sim.vision import CameraSensor
from robot.sim.world import World

from experiments.sim.toml_values import ScenarioError, finite, plain_name

#: the key of a field's :class:`Declaration` in its dataclass field's metadata
DECLARATION = "visloss_field"


class DepthMode(enum.StrEnum):
    """Where the estimator's depths come from while the landmark is seen (the file's ``depth``)."""

    ORACLE = "oracle"  # the simulator's true depth: the paper's assumption
    FIXED = "fixed"  # the user's guess depth_guess for every point
    EKF = "ekf"  # the running estimate of a companion EKF started from depth_guess

    @property
    def needs_guess(self) -> bool:
        """The mode starts from the user's ``depth_guess``."""
        return self is not DepthMode.ORACLE

    @property
    def learns(self) -> bool:
        """The depth is learnt from the features while the robot moves."""
        return self is DepthMode.EKF


class MeasurementMode(enum.StrEnum):
    """How the features are measured (the file's ``measurement``)."""

    GEOMETRIC = "geometric"  # exact projections with optional Gaussian noise
    IMAGE = "image"  # rendered 640x480 frames through the pipeline of Fig. 5

    @property
    def renders(self) -> bool:
        """Frames are rendered and processed (:mod:`robot.sim.image_pipeline`)."""
        return self is MeasurementMode.IMAGE


#: the valid values of ``depth`` and of ``measurement``, in the order the docs and the errors list them
DEPTH_SOURCES = tuple(m.value for m in DepthMode)
MEASUREMENTS = tuple(m.value for m in MeasurementMode)


@dataclass(frozen=True)
class Declaration:
    """A field's unit, range and meaning as the reference prints them, and its check of a read value.

    ``check(key, value, fields)`` raises :class:`ScenarioError` naming ``key``; ``fields`` holds the fields
    read before this one, in declaration order. The TOML type is the field's annotation (:func:`toml_type`)."""

    unit: str
    range: str
    doc: str
    check: Callable[[str, Any, dict], Any] | None = None


def declared(default=dataclasses.MISSING, *, unit: str = "", range: str = "", doc: str,
             check: Callable[[str, Any, dict], Any] | None = None):
    """A dataclass field with its :class:`Declaration` (a top-level field of the scenario file)."""
    return field(default=default, metadata={DECLARATION: Declaration(unit, range, doc, check)})


def toml_type(part: type, f: dataclasses.Field) -> type:
    """The TOML type of a declared field, from its annotation: ``float | None`` is a float, a mode a string."""
    hint = typing.get_type_hints(part)[f.name]
    given = [a for a in typing.get_args(hint) if a is not type(None)]
    hint = given[0] if given else hint
    return str if isinstance(hint, type) and issubclass(hint, enum.StrEnum) else hint


def declaration(f: dataclasses.Field) -> Declaration | None:
    """The declaration of a dataclass field, or ``None`` for a field the file does not name at the top level."""
    return f.metadata.get(DECLARATION)


_UNIT_WORDS = {"px": "pixels", "s": "seconds", "m": "metres"}


def above(bound: float, unit: str = "") -> Callable[[str, Any, dict], Any]:
    """The check ``value > bound`` (and finite), its error naming the unit in words."""
    words = f" {_UNIT_WORDS.get(unit, unit)}" if unit else ""

    def check(key, value, _fields):
        if not value > bound:
            raise ScenarioError(f"{key} must be > {bound:g}{words}, got {number(value)}")
        return finite(key, value)
    return check


def at_least(bound: int) -> Callable[[str, Any, dict], Any]:
    """The check ``value >= bound`` of an integer."""
    def check(key, value, _fields):
        if value < bound:
            raise ScenarioError(f"{key} must be >= {bound}, got {number(value)}")
        return value
    return check


def one_of(mode: type[enum.StrEnum]) -> Callable[[str, Any, dict], Any]:
    """The check that a string names a member of ``mode``; the member."""
    def check(key, value, _fields):
        try:
            return mode(value)
        except ValueError:
            raise ScenarioError(f"{key} must be one of {', '.join(m.value for m in mode)}, got {value!r}") from None
    return check


def _name(key, value, _fields):
    return plain_name(key, value)


def _jitter(key, value, fields):
    if not 0 <= value < fields["sample_period"] / 3:
        raise ScenarioError(f"{key} must be in [0, sample_period / 3), got {number(value)}")
    return value


def _depth_guess(key, value, fields):
    if value is not None and not (math.isfinite(value) and value > 0):
        raise ScenarioError(f"{key} must be a depth > 0 metres, got {number(value)}")
    if fields["depth"].needs_guess and value is None:
        raise ScenarioError(f"depth = {fields['depth'].value!r} needs depth_guess (the guessed depth of the landmark, "
                            "metres)")
    return value


def _stop(key, value, fields):
    return above(0, "px")(key, fields["success_threshold_px"] if value is None else value, fields)


@dataclass(frozen=True, kw_only=True)
class Run:
    """How the run is simulated and judged: the scenario file's top-level run settings."""

    name: str = declared(range="no '/', '\\', '.' or '..'", check=_name,
                         doc="the scenario's name (in results' folder names and tables)")
    seed: int = declared(0, range=">= 0", check=at_least(0),
                         doc="seed of every random draw of a run (noise, jitter)")
    sample_period: float = declared(unit="s", range="> 0", check=above(0, "s"),
                                    doc="the control period T_s (the paper's 50 ms)")
    sample_period_jitter: float = declared(
        0.0, unit="s", range="[0, sample_period / 3)", check=_jitter,
        doc="standard deviation of the actual period around the nominal one (a normal draw, clipped to "
            "[0.1, 1.9] x sample_period)")
    max_steps: int = declared(unit="steps", range=">= 1", check=at_least(1),
                              doc="the run stops after this many periods")
    success_threshold_px: float = declared(1.0, unit="px", range="> 0", check=above(0, "px"),
                                           doc="the task succeeds if the true features end this close to s*")
    measurement: MeasurementMode = declared(
        MeasurementMode.GEOMETRIC, range=", ".join(MEASUREMENTS), check=one_of(MeasurementMode),
        doc="exact projections (with noise), or rendered frames through the pipeline of Fig. 5")

    def __post_init__(self) -> None:
        object.__setattr__(self, "measurement", MeasurementMode(self.measurement))  # a mode object, also from a string


@dataclass(frozen=True)
class Controller:
    """What the controller is given: gains and envelopes (``[control]``), its depths and its stop rule."""

    control: ControlParams = field(default_factory=ControlParams)
    depth: DepthMode = declared(DepthMode.ORACLE, range=", ".join(DEPTH_SOURCES), check=one_of(DepthMode),
                                doc="where the estimator's depths come from while the landmark is seen")
    depth_guess: float | None = declared(None, unit="m", range="> 0", check=_depth_guess,
                                         doc="the guessed landmark depth, required by depth = fixed and ekf")
    stop_threshold_px: float | None = declared(
        None, unit="px", range="> 0", check=_stop,
        doc="the robot stops when it believes its features this close to s* (default: the success threshold)")

    def __post_init__(self) -> None:
        object.__setattr__(self, "depth", DepthMode(self.depth))  # a mode object, also from a string


@dataclass(frozen=True)
class Calibration:
    """Offsets of the model's ``Dx``, ``Cx``, ``Cy`` (m) and ``f`` from the true values."""

    Dx: float = declared(0.0, unit="m", doc="error of the model's Dx (believed = true + this)")
    Cx: float = declared(0.0, unit="m", doc="error of the model's Cx")
    Cy: float = declared(0.0, unit="m", doc="error of the model's Cy")
    f: float = declared(0.0, range="f + this > 0", doc="error of the model's focal length")

    def apply(self, geometry: RobotGeometry, f: float) -> tuple[RobotGeometry, float]:
        """The geometry and focal length a robot with these errors believes: the truth plus the offsets."""
        g = dataclasses.replace(geometry, Dx=geometry.Dx + self.Dx, Cx=geometry.Cx + self.Cx, Cy=geometry.Cy + self.Cy)
        return g, f + self.f


@dataclass(frozen=True)
class HandOcclusion:
    """The landmark is hidden from ``delay_steps`` after the avoidance phase ends to the end of the run."""

    delay_steps: int = declared(0, unit="steps", range=">= 0",
                                doc="the landmark is hidden from this many steps after the switch back from the "
                                    "avoidance (mu_coll < 0.5) to the end (Fig. 6)")

    def __post_init__(self) -> None:
        if self.delay_steps < 0:
            raise ValueError(f"delay_steps must be >= 0, got delay_steps = {number(self.delay_steps)}")


@dataclass(frozen=True)
class Robot:
    """The robot as it is (``[robot]``, ``[camera]``, ``[sonar]``, ``[encoders]``) and as it believes it is
    (``[calibration]``)."""

    geometry: RobotGeometry
    limits: PlatformLimits
    camera: CameraSensor
    sonar: SonarRing
    encoders: EncoderModel
    calibration: Calibration = field(default_factory=Calibration)

    @property
    def f(self) -> float:
        """The true focal length, in the units of the features."""
        return self.camera.camera.f

    @property
    def pixels_per_unit(self) -> float:
        """Pixels per unit of the features ``s``: the scale of every error reported in pixels."""
        return self.camera.camera.pixels_per_unit

    def model_geometry(self) -> tuple[RobotGeometry, float]:
        """Geometry and focal length the controller and estimator believe (truth + calibration errors)."""
        return self.calibration.apply(self.geometry, self.f)


@dataclass(frozen=True)
class Scene:
    """The world the task is set in: obstacles, landmark, start, goal and the hand of Fig. 6."""

    world: World
    landmark: Landmark
    start_pose: np.ndarray
    start_pan: float
    goal_pose: np.ndarray
    goal_pan: float
    hand_occlusion: HandOcclusion | None = None


def top_level() -> dict[str, tuple[type, dataclasses.Field]]:
    """The scenario file's top-level fields, in declaration order: name -> (the part, its dataclass field)."""
    return {f.name: (part, f) for part in (Run, Controller) for f in dataclasses.fields(part) if declaration(f)}


def read_top_level(key: str, value, fields: dict):
    """A top-level field's value (already coerced to its TOML type) through its declared check."""
    check = declaration(top_level()[key][1]).check
    return check(key, value, fields) if check else value
