"""The scenario file's schema: every TOML field with its type, unit, default, range and meaning.

Types and defaults come from the dataclasses each table fills, so they cannot
drift from what :func:`experiments.sim.scenario.from_dict` accepts. The
top-level fields, ``[calibration]`` and ``[hand_occlusion]`` declare their
unit, range and meaning on their dataclass fields
(:func:`experiments.sim.parts.declared`, which the reader's checks and
defaults read too); those of the robot's, the controller's and the world's
dataclasses are written here, in :data:`DOCS`, once. ``tests/experiments/sim/test_schema.py`` checks that the
fields listed are exactly those the reader accepts, table by table, and that
each has its description. The documentation's scenario reference is
generated from :func:`fields` (``docs/gen_pages.py``).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from control.controller import ControlParams
from experiments.sim import parts, scenario as scenarios
from robot.camera import PinholeCamera
from robot.fiducial import Marker
from robot.geometry import RobotGeometry
from robot.sim.encoders import EncoderModel
from robot.sim.platform import PlatformLimits
from robot.sim.sonar import SonarRing
from robot.sim.vision import CameraSensor, ImageFailure
from robot.sim.world import CircularObstacle, Wall

REQUIRED = "required"


@dataclass(frozen=True)
class Field:
    """One field of a scenario file: ``table`` is ``""`` at the top level, ``"walls"`` for ``[[walls]]``."""

    table: str
    name: str
    type: str
    unit: str
    default: str
    range: str
    doc: str

    @property
    def path(self) -> str:
        return f"{self.table}.{self.name}" if self.table else self.name


#: table -> the dataclasses whose fields it lists, in order (``[robot]`` fills two)
DATACLASS_TABLES = {"robot": (RobotGeometry, PlatformLimits), "camera": (PinholeCamera,), "sonar": (SonarRing,),
                    "encoders": (EncoderModel,), "control": (ControlParams,), "calibration": (parts.Calibration,),
                    "hand_occlusion": (parts.HandOcclusion,), "walls": (Wall,), "circles": (CircularObstacle,),
                    "failures": (ImageFailure,)}
#: what a table's header looks like in the file
HEADERS = {t: f"[[{t}]]" for t in ("walls", "circles", "failures")}

#: (table, field) -> (unit, range, meaning) of the fields the robot's, the controller's and the world's dataclasses
#: fill; the top level, [calibration] and [hand_occlusion] declare theirs on their fields (:func:`parts.declared`).
#: Fields the dataclasses hold but the file does not are absent.
DOCS: dict[tuple[str, str], tuple[str, str, str]] = {
    ("robot", "Dx"): ("m", "!= 0", "eq. (1): distance from the wheel axis to the pan axis along x_M"),
    ("robot", "Cx"): ("m", "", "eq. (1): camera centre from the pan axis, along the camera's optical axis"),
    ("robot", "Cy"): ("m", "", "eq. (1): camera centre from the pan axis, sideways"),
    ("robot", "camera_height"): ("m", "> 0", "height of the optical centre above the floor"),
    ("robot", "radius"): ("m", "> 0", "the robot's radius (collisions, the sonar ring)"),
    ("robot", "v_max"): ("m/s", "> 0", "the platform's linear velocity limit"),
    ("robot", "w_max"): ("rad/s", "> 0", "the platform's angular velocity limit"),
    ("robot", "varpi_max"): ("rad/s", "> 0", "the pan platform's velocity limit"),
    ("robot", "a_v"): ("m/s^2", "> 0", "linear acceleration limit"),
    ("robot", "a_w"): ("rad/s^2", "> 0", "angular acceleration limit"),
    ("robot", "a_varpi"): ("rad/s^2", "> 0", "pan acceleration limit"),
    ("camera", "f"): ("", "> 0", "focal length in the units of the features s"),
    ("camera", "width"): ("px", ">= 1", "image width"),
    ("camera", "height"): ("px", ">= 1", "image height"),
    ("camera", "focal_px"): ("px", "> 0", "focal length in pixels (pixels per unit of s, times f)"),
    ("camera", "feature_noise_px"): ("px", ">= 0", "standard deviation of the Gaussian noise on each measured feature"),
    ("landmark", "points"): ("m", "non-empty list of [x, y, z]", "the landmark's points in the world (or give a grid below)"),
    ("landmark", "center"): ("m", "[x, y, z]", "centre of a rows x cols grid of points"),
    ("landmark", "width"): ("m", "", "the grid's extent along its tangent"),
    ("landmark", "height"): ("m", "", "the grid's vertical extent"),
    ("landmark", "rows"): ("", ">= 1", "rows of the grid"),
    ("landmark", "cols"): ("", ">= 1", "columns of the grid"),
    ("landmark", "normal_angle"): ("rad", "", "direction the grid faces, in the floor plane"),
    ("landmark", "marker.dictionary"): ("", "an OpenCV DICT_* name", "[landmark.marker]: the landmark is an ArUco marker of this dictionary, its black square the 2 x 2 grid (width = height: its side), its corners the points (top-left, top-right, bottom-right, bottom-left); needs OpenCV to render"),
    ("landmark", "marker.id"): ("", "[0, the dictionary's size)", "[landmark.marker]: the marker's id in its dictionary"),
    ("start", "pose"): ("m, m, rad", "[x, y, heading]", "the robot's start; every landmark point seen, inside the image, unoccluded"),
    ("start", "pan"): ("rad", "", "the pan angle at the start"),
    ("goal", "pose"): ("m, m, rad", "[x, y, heading]", "the pose whose view is s*; its view must lie inside the image"),
    ("goal", "pan"): ("rad", "", "the pan angle of s*"),
    ("sonar", "count"): ("", ">= 3", "sensors around the ring (16 on a Super Scout)"),
    ("sonar", "beam_half_angle"): ("rad", "(0, pi/2)", "half-angle of each sensor's cone (or give it in degrees, below)"),
    ("sonar", "beam_half_angle_deg"): ("deg", "(0, 90)", "the same in degrees (not both)"),
    ("sonar", "max_range"): ("m", "> 0", "echoes farther than this read as nothing"),
    ("sonar", "noise_std"): ("m", ">= 0", "standard deviation of the range noise"),
    ("sonar", "cluster"): ("m", ">= 0", "the raw reading's alpha fits the hits this close to the shortest range"),
    ("sonar", "join"): ("m", "> 0", "obstacle tracking: neighbouring hits this close (plus the cones' spread) are one obstacle"),
    ("sonar", "switch_margin"): ("m", ">= 0", "obstacle tracking: another obstacle takes over only this much nearer"),
    ("sonar", "memory_steps"): ("steps", ">= 0", "obstacle tracking: periods the tracked obstacle may give no echo"),
    ("sonar", "spread"): ("m", "> 0", "obstacle tracking: range scale of the weights of alpha's fit"),
    ("sonar", "tau_alpha"): ("s", ">= 0", "obstacle tracking: time constant of alpha's filter"),
    ("encoders", "velocity_noise_std"): ("m/s, rad/s, rad/s", ">= 0", "noise on the reported (v, omega, varpi)"),
    ("encoders", "pan_noise_std"): ("rad", ">= 0", "noise on the reported pan angle"),
    ("encoders", "delay_steps"): ("steps", ">= 0", "whole periods by which the reported velocities lag"),
    ("encoders", "delay_fraction"): ("", "[0, 1)", "further lag, as a fraction of a period"),
    ("encoders", "drift"): ("m/s, rad/s, rad/s", "", "constant bias of the reported velocities"),
    ("control", "lambda_vs"): ("1/s", "> 0", "eq. (8): the visual servoing gain"),
    ("control", "lambda_gc"): ("1/s", "> 0", "eq. (11): the pan's gain on the virtual target Y_gc"),
    ("control", "k1"): ("", "> 0", "the rotative potential's 1/d term (Sec. III-C)"),
    ("control", "k2"): ("", "> 0", "the rotative potential's d term (Sec. III-C)"),
    ("control", "kv"): ("", "> 0", "eq. (10): gain of v_coll"),
    ("control", "kw"): ("", "> 0", "eq. (10): gain of omega_coll"),
    ("control", "d_minus"): ("m", "0 <= d- < d0 < d+", "envelope xi_-: mu_coll = 1 inside (Sec. III-A)"),
    ("control", "d0"): ("m", "d- < d0 < d+", "envelope xi_0, followed during the avoidance"),
    ("control", "d_plus"): ("m", "d0 < d+", "envelope xi_+: mu_coll = 0 beyond"),
    ("control", "D_minus"): ("px", "0 <= D- < D0 < D+", "occlusion envelope: mu_occ = 1 within (Sec. III-A)"),
    ("control", "D0"): ("px", "D- < D0 < D+", "occlusion envelope D0"),
    ("control", "D_plus"): ("px", "D0 < D+", "occlusion envelope: mu_occ = 0 beyond"),
    ("control", "tau_release"): ("s", "> 0", "Remark 2: time constant of a risk parameter's release"),
    ("control", "release_cos"): ("", "[-1, 1)", "mu_coll is released when the landmark is this far to the obstacle's far side"),
    ("control", "v_max"): ("m/s", "> 0", "the controller's limit on v"),
    ("control", "w_max"): ("rad/s", "> 0", "the controller's limit on omega"),
    ("control", "varpi_max"): ("rad/s", "> 0", "the controller's limit on varpi"),
    ("control", "pan_guard"): ("", "> 0", "eq. (11): floor of |L_(Y_gc) J_varpi|"),
    ("control", "feature_gain"): ("", "(0, 1]", "weight of the measurement against eq. (5)'s prediction of the features (1: the measurement alone)"),
    ("control", "avoid_collisions"): ("", "true, false", "false: mu_coll stays 0, pure visual servoing (an ablation)"),
    ("control", "handle_occlusions"): ("", "true, false", "false: mu_occ stays 0 and a lost image leaves the last features (an ablation)"),
    ("walls", "start"): ("m", "[x, y]", "one end of a wall segment"),
    ("walls", "end"): ("m", "[x, y]", "the other end"),
    ("walls", "height"): ("m", "> 0", "a wall lower than the landmark's points hides none of them"),
    ("circles", "center"): ("m", "[x, y]", "centre of a circular obstacle"),
    ("circles", "radius"): ("m", "> 0", "its radius"),
    ("circles", "height"): ("m", "> 0", "its height (occlusion of the landmark)"),
    ("failures", "start_step"): ("step", ">= 1, < max_steps", "an image-processing failure starts (total loss)"),
    ("failures", "length_steps"): ("steps", ">= 1", "and lasts this many periods (clipped to the run's end, with a warning)"),
}

#: fields the reader does not take from a dataclass: (table, name, type, default)
_OTHERS = [
    ("camera", "feature_noise_px", "float", CameraSensor().feature_noise_px),
    ("sonar", "beam_half_angle_deg", "float", math.degrees(SonarRing().beam_half_angle)),
    # the envelopes, given by threes (all three or none)
    *[("control", k, "float", getattr(getattr(ControlParams(), env), part))
      for env, keys in (("collision", ("d_minus", "d0", "d_plus")), ("occlusion", ("D_minus", "D0", "D_plus")))
      for k, part in zip(keys, ("minus", "zero", "plus"))],
    ("landmark", "points", "list of [x, y, z]", REQUIRED + " (or the grid)"),
    *[("landmark", k, t, REQUIRED + " (or points)") for k, t in (("center", "[x, y, z]"), ("width", "float"),
                                                                  ("height", "float"), ("rows", "int"), ("cols", "int"),
                                                                  ("normal_angle", "float"))],
    ("landmark", "marker.dictionary", "string", f"{Marker().dictionary} (in [landmark.marker])"),
    ("landmark", "marker.id", "int", f"{Marker().id} (in [landmark.marker])"),
    *[(t, k, ty, REQUIRED) for t in ("start", "goal") for k, ty in (("pose", "[x, y, heading]"), ("pan", "float"))],
]
#: dataclass fields the file names otherwise (or not at all)
_HIDDEN = {("control", "collision"), ("control", "occlusion")}
_TYPES = {"float": "float", "int": "int", "bool": "bool", "str": "string", "tuple[float, float]": "[x, y]",
          "tuple[float, float, float]": "[float, float, float]"}


def _value(v) -> str:
    if v is dataclasses.MISSING:
        return REQUIRED
    if isinstance(v, bool):
        return "true" if v else "false"
    if v is None:
        return "none"
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, tuple):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    return str(v)


def _top() -> list[tuple[str, str, str, str]]:
    return [("", k, _TYPES[parts.toml_type(part, f).__name__], _value(f.default))
            for k, (part, f) in parts.top_level().items()]


def _documented(table: str, name: str) -> tuple[str, str, str]:
    """A field's unit, range and meaning: from its declaration, else from :data:`DOCS`."""
    if not table:
        d = parts.declaration(parts.top_level()[name][1])
        return d.unit, d.range, d.doc
    for cls in DATACLASS_TABLES.get(table, ()):
        f = next((f for f in dataclasses.fields(cls) if f.name == name), None)
        if f is not None and parts.declaration(f):
            d = parts.declaration(f)
            return d.unit, d.range, d.doc
    return DOCS.get((table, name), ("", "", ""))  # a field without its entry: tests/experiments/sim/test_schema.py fails


def _from_dataclasses() -> list[tuple[str, str, str, str]]:
    out = []
    for table, classes in DATACLASS_TABLES.items():
        for cls in classes:
            for f in dataclasses.fields(cls):
                if f.init and (table, f.name) not in _HIDDEN:
                    out.append((table, f.name, _TYPES.get(str(f.type), str(f.type)), _value(f.default)))
    return out


def fields() -> list[Field]:
    """Every field of a scenario file, table by table, in the order of the docs' reference."""
    rows = _top() + _from_dataclasses() + [(t, n, ty, d if isinstance(d, str) else _value(d)) for t, n, ty, d in _OTHERS]
    order = ["", *scenarios.TABLES]
    rows.sort(key=lambda r: order.index(r[0]))  # stable: within a table, the dataclass's order
    out = []
    for table, name, kind, default in rows:
        unit, valid, doc = _documented(table, name)
        out.append(Field(table, name, kind, unit, default, valid, doc))
    return out


def by_table() -> dict[str, list[Field]]:
    out: dict[str, list[Field]] = {}
    for f in fields():
        out.setdefault(f.table, []).append(f)
    return out


def markdown() -> str:
    """The scenario reference page: one table per TOML table."""
    lines = ["# Scenario reference", "",
             "Every field of a scenario file (`experiments/scenarios/*.toml`), generated from the fields' declarations",
             "(`experiments/sim/parts.py`, `experiments/sim/schema.py`). A field left out takes its default; a wrong type, an unknown name or a",
             "value out of range is refused before anything runs, naming the field. Any field can be changed from the",
             "command line by its dotted path: `visloss run paper-sim --set control.kv=0.4`.", ""]
    for table, rows in by_table().items():
        header = "Top level" if not table else HEADERS.get(table, f"[{table}]")
        lines += [f"## {header}", "", "| field | type | unit | default | range | meaning |", "|---|---|---|---|---|---|"]
        lines += [f"| `{f.name}` | {f.type} | {f.unit} | {f.default} | {f.range} | {f.doc} |" for f in rows]
        lines.append("")
    return "\n".join(lines)
