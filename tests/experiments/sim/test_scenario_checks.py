"""Every check of :mod:`experiments.sim.scenario`: an input it must refuse, and the nearest one it must accept.

Each case starts from a built-in scenario's TOML (``tomllib``) and changes one field. Refusals
assert ``ScenarioError`` and a message that starts with, or names, the field. Accepted inputs
are checked for the value they end in. Expected numbers (camera centre, features, model
geometry) are worked out by hand, never by calling the code under test. No randomness.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import re
import tomllib

import numpy as np
import pytest

from control.controller import ControlParams
from control.risk import Envelopes
from experiments.sim import scenario as scenarios
from experiments.sim.scenario import (
    Calibration, Controller, DepthMode, HandOcclusion, MeasurementMode, Robot, Run, Scenario, ScenarioError, Scene,
)
from robot.camera import PinholeCamera
from robot.sim.encoders import EncoderModel
from robot.geometry import RobotGeometry
from robot.sim.platform import PlatformLimits
from robot.sim.sonar import SonarRing
from robot.sim.vision import ImageFailure
from robot.sim.world import CircularObstacle, Wall
from tests.helpers import DATA

PAPER_TOML = scenarios.SCENARIO_DIR / "paper-sim.toml"
EXP_TOML = scenarios.SCENARIO_DIR / "exp-like.toml"
PAPER = tomllib.loads(PAPER_TOML.read_text())
# The checks are tested on a scenario of their own: paper-sim's layout before issue #14 changed it (the
# geometry of these tests, points in and out of the image, clearances, is worked out by hand around it).
BASE = tomllib.loads((DATA / "checks-base.toml").read_text())
EXP = tomllib.loads(EXP_TOML.read_text())

_MISSING = object()


def _data(base=BASE, **changes):
    """A deep copy of ``base`` with dotted paths changed (``_MISSING`` deletes); ``__`` stands for ``.``."""
    data = copy.deepcopy(base)
    for dotted, value in changes.items():
        _put(data, dotted.replace("__", "."), value)
    return data


def _put(data, dotted: str, value):
    keys = [int(k) if k.isdigit() else k for k in dotted.split(".")]
    node = data
    for key in keys[:-1]:
        node = node[key]
    if value is _MISSING:
        del node[keys[-1]]
    else:
        node[keys[-1]] = value


def with_(base=BASE, **changes) -> dict:
    return _data(base, **changes)


def build(base=BASE, **changes) -> Scenario:
    return scenarios.from_dict(_data(base, **changes))


def refused(pattern: str, base=BASE, **changes) -> str:
    """``from_dict`` of the changed data raises ``ScenarioError`` whose message matches ``pattern`` (re.search)."""
    data = _data(base, **changes)
    with pytest.raises(ScenarioError, match=pattern) as info:
        scenarios.from_dict(data)
    return str(info.value)


def minimal(**extra) -> dict:
    """Only what has no default: name, sample_period, max_steps, landmark, start, goal."""
    data = {k: copy.deepcopy(BASE[k]) for k in ("name", "sample_period", "max_steps", "landmark", "start", "goal")}
    data.update(extra)
    return data


def assert_same(a, b, where="scenario"):
    """Field-by-field equality of two scenarios (dataclasses holding arrays), ``source`` included."""
    if dataclasses.is_dataclass(a) and not isinstance(a, type):
        assert type(a) is type(b), where
        for f in dataclasses.fields(a):
            assert_same(getattr(a, f.name), getattr(b, f.name), f"{where}.{f.name}")
    elif isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        np.testing.assert_array_equal(a, b, err_msg=where)
    elif isinstance(a, (tuple, list)):
        assert type(a) is type(b) and len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b)):
            assert_same(x, y, f"{where}[{i}]")
    else:
        assert type(a) is type(b) and a == b, f"{where}: {a!r} != {b!r}"


# --------------------------------------------------------------------------------------------
# the built-ins load and keep their numbers
# --------------------------------------------------------------------------------------------

def test_available_lists_the_builtins():
    assert scenarios.available() == ["exp-like", "paper-sim"]


def test_load_by_name_and_by_path_agree(tmp_path):
    by_name = scenarios.load("paper-sim")
    assert_same(by_name, scenarios.load(PAPER_TOML))
    assert_same(by_name, scenarios.load(str(PAPER_TOML)))
    assert_same(by_name, scenarios.from_dict(copy.deepcopy(PAPER)))
    copy_path = tmp_path / "mine.toml"
    copy_path.write_text(EXP_TOML.read_text())
    assert_same(scenarios.load(copy_path), scenarios.load("exp-like"))
    assert by_name.name == "paper-sim" and scenarios.load(copy_path).name == "exp-like"


def test_load_refuses_unknown_name_missing_file_and_bad_toml(tmp_path):
    msg = str(pytest.raises(ScenarioError, scenarios.load, "paper-simm").value)
    assert msg.startswith("unknown scenario 'paper-simm'") and msg.endswith("built-in: exp-like, paper-sim")
    missing = tmp_path / "nope.toml"
    with pytest.raises(ScenarioError, match=r"^scenario file not found: .*nope\.toml$"):
        scenarios.load(missing)
    with pytest.raises(ScenarioError, match="^scenario file not found"):
        scenarios.load(str(missing))
    bad = tmp_path / "bad.toml"
    bad.write_text("name = \n")
    with pytest.raises(ScenarioError, match=r"bad\.toml: not valid TOML"):
        scenarios.load(bad)


def test_paper_sim_values():
    sc = scenarios.load("paper-sim")
    assert (sc.run.name, sc.run.seed, sc.run.sample_period, sc.run.max_steps) == ("paper-sim", 0, 0.05, 1200)
    assert (sc.run.success_threshold_px, sc.controller.stop_threshold_px) == (1.0, 1.0)
    assert (sc.controller.depth, sc.run.measurement) == ("oracle", "geometric")
    assert sc.run.sample_period_jitter == 0.0 and sc.controller.depth_guess is None and sc.scene.hand_occlusion is None
    assert sc.robot.geometry == RobotGeometry(Dx=0.1, Cx=0.05, Cy=0.02, camera_height=0.5)
    assert sc.robot.limits == PlatformLimits(radius=0.2)
    assert sc.robot.camera.camera == PinholeCamera(f=1.0, width=640, height=480)
    assert sc.robot.camera.feature_noise_px == 0.0 and sc.robot.camera.failures == (ImageFailure(50, 200),)
    assert sc.scene.landmark.n == 9
    np.testing.assert_array_equal(sc.scene.start_pose, [-1.0, -0.9, 0.1])
    np.testing.assert_array_equal(sc.scene.goal_pose, [4.8, 0.0, 0.0])
    assert (sc.scene.start_pan, sc.scene.goal_pan) == (0.0, 0.0)
    assert sc.scene.world.obstacles == (Wall((1.8, -1.0), (2.2, 1.3), 0.25), CircularObstacle((3.0, 0.45), 0.25, 1.2))
    assert sc.robot.sonar == SonarRing() and sc.robot.encoders == EncoderModel()
    assert sc.controller.control == ControlParams(lambda_vs=0.5, lambda_gc=2.0, k1=0.1, k2=1.0, kv=0.5, kw=0.8, v_max=0.3,
                                                  feature_gain=0.25, collision=Envelopes(0.40, 0.50, 0.70, "d"),
                                                  occlusion=Envelopes(20.0, 60.0, 100.0, "D"))
    assert sc.controller.control.collision.name == "d" and sc.controller.control.occlusion.name == "D"
    assert sc.robot.calibration == Calibration()
    assert sc.source == PAPER


def test_exp_like_values():
    sc = scenarios.load("exp-like")
    assert (sc.run.sample_period_jitter, sc.run.success_threshold_px) == (0.003, 20.0)
    assert sc.controller.stop_threshold_px == 3.0
    assert sc.robot.camera.feature_noise_px == 1.0 and sc.robot.camera.failures == ()
    assert sc.robot.encoders == EncoderModel(velocity_noise_std=(0.002, 0.003, 0.003), delay_steps=0,
                                             delay_fraction=0.4, drift=(0.0002, 0.0002, 0.0))
    assert sc.scene.hand_occlusion == HandOcclusion(0)
    assert sc.scene.world.obstacles == (CircularObstacle((2.0, 0.35), 0.3, 0.3),)
    assert sc.controller.control.collision == Envelopes(0.40, 0.56, 0.70, "d")
    assert sc.controller.control.occlusion == ControlParams().occlusion  # not given: the default
    assert sc.controller.control.w_max == 0.6 and sc.scene.landmark.n == 4


# --------------------------------------------------------------------------------------------
# defaults: every field left out takes the dataclass's default
# --------------------------------------------------------------------------------------------

def test_minimal_scenario_takes_every_default():
    sc = scenarios.from_dict(minimal())
    assert (sc.run.seed, sc.run.success_threshold_px, sc.controller.stop_threshold_px) == (0, 1.0, 1.0)
    assert type(sc.run.success_threshold_px) is float
    assert (sc.controller.depth, sc.controller.depth_guess) == ("oracle", None)
    assert (sc.run.measurement, sc.run.sample_period_jitter) == ("geometric", 0.0)
    assert sc.robot.geometry == RobotGeometry() and sc.robot.limits == PlatformLimits()
    camera = sc.robot.camera
    assert camera.camera == PinholeCamera() and camera.feature_noise_px == 0.0 and camera.failures == ()
    assert type(sc.robot.camera.feature_noise_px) is float
    assert sc.scene.world.obstacles == ()
    assert sc.robot.sonar == SonarRing() and sc.robot.encoders == EncoderModel()
    assert sc.controller.control == ControlParams()
    assert sc.robot.calibration == Calibration() and sc.scene.hand_occlusion is None
    assert sc.source == minimal()


def test_dataclass_defaults_of_the_module():
    assert Calibration() == Calibration(Dx=0.0, Cx=0.0, Cy=0.0, f=0.0)
    assert HandOcclusion().delay_steps == 0
    sc = scenarios.from_dict(minimal())
    bare = Scenario(**{f.name: getattr(sc, f.name) for f in dataclasses.fields(Scenario)
                       if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING})
    assert bare.controller == Controller() and bare.source == {}
    assert bare.controller.depth is DepthMode.ORACLE and bare.controller.depth_guess is None
    assert bare.controller.stop_threshold_px is None  # the reader fills it with the success threshold
    run = Run(name="r", sample_period=0.05, max_steps=10)
    assert (run.seed, run.sample_period_jitter, run.success_threshold_px) == (0, 0.0, 1.0)
    assert run.measurement is MeasurementMode.GEOMETRIC
    assert Robot(sc.robot.geometry, sc.robot.limits, sc.robot.camera, sc.robot.sonar, sc.robot.encoders).calibration \
        == Calibration()
    assert bare.scene.hand_occlusion is None


# --------------------------------------------------------------------------------------------
# the parts, the modes, the flat names
# --------------------------------------------------------------------------------------------

def test_the_parts_hold_what_the_file_gives():
    sc = scenarios.load("exp-like")
    assert isinstance(sc.run, Run) and isinstance(sc.scene, Scene) and isinstance(sc.robot, Robot)
    assert isinstance(sc.controller, Controller)
    assert (sc.run.name, sc.run.max_steps, sc.run.sample_period) == ("exp-like", 1500, 0.05)
    assert sc.robot.pixels_per_unit == sc.robot.camera.camera.pixels_per_unit
    assert sc.robot.model_geometry() == sc.model_geometry()
    assert sc.scene.landmark.n == 4 and sc.scene.hand_occlusion == HandOcclusion(0)


@pytest.mark.parametrize("name", list(scenarios.FLAT_NAMES) + ["f", "pixels_per_unit"])
def test_each_flat_name_reads_its_part(name):
    sc = scenarios.load("paper-sim")
    if name in scenarios.FLAT_NAMES:  # a field: the very object its part holds
        assert getattr(sc, name) is getattr(getattr(sc, scenarios.FLAT_NAMES[name]), name)
    else:  # computed by the robot
        assert getattr(sc, name) == getattr(sc.robot, name)


def test_replace_changes_a_part_by_the_flat_name_and_refuses_an_unknown_one():
    sc = scenarios.load("paper-sim")
    short = sc.replace(max_steps=3, goal_pan=0.1)
    assert short.run.max_steps == 3 and short.scene.goal_pan == 0.1
    assert short.robot is sc.robot and short.controller is sc.controller and sc.run.max_steps == 1200
    with pytest.raises(TypeError, match=r"^Scenario.replace: no field max_step; valid: name, seed"):
        sc.replace(max_step=3)


@pytest.mark.parametrize(("depth", "needs_guess", "learns"), [("oracle", False, False), ("fixed", True, False),
                                                              ("ekf", True, True)])
def test_the_depth_mode_is_an_object_chosen_when_the_file_is_read(depth, needs_guess, learns):
    sc = scenarios.with_fields(scenarios.load("exp-like"), depth=depth, depth_guess=1.5)
    mode = sc.controller.depth
    assert mode is DepthMode(depth) and mode == depth  # a str enum: the old comparisons still hold
    assert (mode.needs_guess, mode.learns) == (needs_guess, learns)
    assert scenarios.DEPTH_SOURCES == ("oracle", "fixed", "ekf")


def test_the_measurement_mode_is_an_object():
    sc = scenarios.with_fields(scenarios.load("paper-sim"), measurement="image")
    assert sc.run.measurement is MeasurementMode.IMAGE and sc.run.measurement.renders
    assert not scenarios.load("paper-sim").run.measurement.renders
    assert Run(name="r", sample_period=0.05, max_steps=1, measurement="image").measurement is MeasurementMode.IMAGE
    assert Controller(depth="fixed").depth is DepthMode.FIXED
    with pytest.raises(ValueError):
        Controller(depth="true")


def test_each_top_level_field_is_declared_once_and_read_from_its_declaration():
    declared = scenarios.top_level()
    assert list(declared) == ["name", "seed", "sample_period", "sample_period_jitter", "max_steps",
                              "success_threshold_px", "measurement", "depth", "depth_guess", "stop_threshold_px"]
    for key, (part, f) in declared.items():
        d = scenarios.declaration(f)
        assert d.doc and f.name == key and part in (Run, Controller), key
        if f.default is not dataclasses.MISSING and key != "stop_threshold_px":
            assert getattr(scenarios.from_dict({k: v for k, v in minimal().items() if k != key}), key) == f.default


def test_stop_threshold_defaults_to_the_success_threshold():
    assert build(success_threshold_px=7.5).stop_threshold_px == 7.5
    sc = build(success_threshold_px=7.5, stop_threshold_px=2.0)
    assert (sc.run.success_threshold_px, sc.controller.stop_threshold_px) == (7.5, 2.0)


@pytest.mark.parametrize("key", ["name", "sample_period", "max_steps"])
def test_required_top_field_missing(key):
    kind = {"name": "str", "sample_period": "float", "max_steps": "int"}[key]
    refused(rf"^scenario field '{key}' is missing \(expected {kind}\)$", **{key: _MISSING})


def test_integers_where_numbers_are_expected_become_floats():
    sc = build(sample_period=1, success_threshold_px=2, **{"camera.feature_noise_px": 0, "control.kv": 1,
                                                          "start.pan": 0, "goal.pose": [5, 0, 0]})
    assert type(sc.run.sample_period) is float and sc.run.sample_period == 1.0
    assert type(sc.run.success_threshold_px) is float and type(sc.robot.camera.feature_noise_px) is float
    assert type(sc.controller.control.kv) is float and type(sc.scene.start_pan) is float and sc.scene.start_pan == 0.0
    assert sc.scene.goal_pose.dtype == float and list(sc.scene.goal_pose) == [5.0, 0.0, 0.0]
    assert type(sc.run.max_steps) is int and type(sc.run.seed) is int


# --------------------------------------------------------------------------------------------
# unknown keys, in every table
# --------------------------------------------------------------------------------------------

def test_unknown_top_level_field():
    msg = refused(r"^unknown scenario field 'foo'; valid: ", foo=1)
    assert msg.endswith("valid: name, seed, sample_period, sample_period_jitter, max_steps, success_threshold_px, "
                        "measurement, depth, depth_guess, stop_threshold_px, robot, camera, landmark, start, goal, "
                        "sonar, encoders, control, walls, circles, failures, calibration, hand_occlusion")


@pytest.mark.parametrize("table,where", [
    ("robot", "robot"), ("camera", "camera"), ("sonar", "sonar"), ("encoders", "encoders"), ("control", "control"),
    ("calibration", "calibration"), ("hand_occlusion", "hand_occlusion"), ("walls.0", "walls[0]"),
    ("circles.0", "circles[0]"), ("failures.0", "failures[0]"),
])
def test_unknown_key_in_a_table(table, where):
    data = with_(EXP if table in ("encoders", "hand_occlusion") else BASE)
    for name in ("calibration", "sonar", "encoders", "hand_occlusion"):
        data.setdefault(name, {})
    _put(data, table + ".wheels", 2)
    with pytest.raises(ScenarioError, match=rf"^\[{re.escape(where)}\] has no field 'wheels'; valid fields: "):
        scenarios.from_dict(data)


def test_unknown_key_lists_the_valid_fields():
    # [robot] fills two dataclasses (geometry and limits): its message lists the fields of both
    assert refused("wheels", **{"robot.wheels": 2}).endswith(
        "valid fields: Cx, Cy, Dx, a_v, a_varpi, a_w, camera_height, radius, v_max, varpi_max, w_max")
    assert refused("lens", **{"camera.lens": 2}).endswith("valid fields: f, feature_noise_px, focal_px, height, width")
    assert refused("wheels", **{"calibration": {"wheels": 2}}).endswith("valid fields: Cx, Cy, Dx, f")
    assert refused("wheels", **{"failures.0.wheels": 2}).endswith("valid fields: length_steps, start_step")


def test_control_envelopes_only_by_their_six_keys():
    # the Envelopes fields are not settable directly, only through d_minus, d0, ... (skip)
    msg = refused(r"^\[control\] has no field 'collision'", **{"control.collision": [0.3, 0.6, 0.8]})
    valid = msg.split("valid fields:")[1].replace(",", " ").split()
    assert "collision" not in valid and "occlusion" not in valid  # the dataclass's Envelopes fields are not TOML fields
    refused(r"^\[control\] has no field 'occlusion'", **{"control.occlusion": 1.0})


@pytest.mark.parametrize("table", ["start", "goal"])
def test_start_goal_need_exactly_pose_and_pan(table):
    refused(rf"^\[{table}\] must have exactly the fields pose", **{f"{table}.speed": 1.0})
    refused(rf"^\[{table}\] must have exactly the fields pose", **{f"{table}.pan": _MISSING})
    refused(rf"^\[{table}\] must have exactly the fields pose", **{f"{table}.pose": _MISSING})
    refused(rf"^\[{table}\] must have exactly the fields pose", **{table: _MISSING})
    refused(rf"^\[{table}\] must have exactly the fields pose", **{table: [0.0, 1.0, 0.0]})
    build(**{table: {"pan": BASE[table]["pan"], "pose": BASE[table]["pose"]}})  # order does not matter


def test_landmark_fields():
    refused(r"^\[landmark\] has no field 'colour'; valid fields: points, center, width, height, rows, cols, "
            r"normal_angle, marker.dictionary, marker.id$", **{"landmark.colour": "red"})
    refused(r"^\[landmark\] is missing rows$", **{"landmark.rows": _MISSING})
    refused(r"^\[landmark\] is missing center, width, height, rows, cols, normal_angle$", landmark={})
    refused(r"^\[landmark\] is missing", landmark=_MISSING)
    refused(r"^\[landmark\] with points takes no other field, got width$",
            landmark={"points": [[6.0, 0.0, 0.5]], "width": 0.4})


def test_landmark_points_form():
    pts = [[6.0, 0.0, 0.5], [6.0, 0.2, 0.7], [6, -0.3, 0.3]]
    sc = build(landmark={"points": pts})
    assert sc.scene.landmark.points.dtype == float
    np.testing.assert_array_equal(sc.scene.landmark.points, np.array(pts, dtype=float))
    refused(r"^landmark\.points\[1\] must be a list of 3 numbers", landmark={"points": [pts[0], [6.0, 0.2]]})
    refused(r"^landmark\.points\[2\] must be a list of 3 numbers", landmark={"points": [pts[0], pts[1], [6.0, True, 0.5]]})


def test_landmark_grid_by_hand():
    # a 2 x 3 grid 0.4 wide, 0.2 high, facing -x (normal_angle = pi) around (6, 0, 0.5): its tangent is (0, -1)
    lm = {"center": [6, 0, 0.5], "width": 0.4, "height": 0.2, "rows": 2, "cols": 3, "normal_angle": math.pi}
    pts = build(landmark=lm).landmark.points
    expected = [[6.0, -u, 0.5 + h] for h in (-0.1, 0.1) for u in (-0.2, 0.0, 0.2)]
    np.testing.assert_allclose(pts, expected, atol=1e-15)
    refused(r"^landmark\.rows must be an integer", landmark={**lm, "rows": 2.0})
    refused(r"^landmark\.width must be a number", landmark={**lm, "width": "wide"})
    refused(r"^landmark\.center must be a list of 3 numbers", landmark={**lm, "center": [6, 0]})


# --------------------------------------------------------------------------------------------
# types: booleans and strings where numbers are expected, at every level
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("path,pattern", [
    ("max_steps", r"^max_steps must be an integer, got True$"),
    ("seed", r"^seed must be an integer, got True$"),
    ("sample_period", r"^sample_period must be a number, got True$"),
    ("success_threshold_px", r"^success_threshold_px must be a number"),
    ("depth_guess", r"^depth_guess must be a number"),
    ("robot.Dx", r"^robot\.Dx must be a number"),
    ("robot.radius", r"^robot\.radius must be a number"),
    ("camera.f", r"^camera\.f must be a number"),
    ("camera.width", r"^camera\.width must be an integer"),
    ("camera.feature_noise_px", r"^camera\.feature_noise_px must be a number"),
    ("start.pan", r"^start\.pan must be a number"),
    ("goal.pan", r"^goal\.pan must be a number"),
    ("landmark.rows", r"^landmark\.rows must be an integer"),
    ("landmark.width", r"^landmark\.width must be a number"),
    ("control.kv", r"^control\.kv must be a number"),
    ("control.d0", r"^control\.d0 must be a number"),
    ("control.D_plus", r"^control\.D_plus must be a number"),
    ("circles.0.radius", r"^circles\[0\]\.radius must be a number"),
    ("walls.0.height", r"^walls\[0\]\.height must be a number"),
    ("failures.0.start_step", r"^failures\[0\]\.start_step must be an integer"),
    ("sonar.count", r"^sonar\.count must be an integer"),
    ("sonar.beam_half_angle_deg", r"^sonar\.beam_half_angle_deg must be a number"),
    ("encoders.delay_steps", r"^encoders\.delay_steps must be an integer"),
    ("calibration.f", r"^calibration\.f must be a number"),
    ("hand_occlusion.delay_steps", r"^hand_occlusion\.delay_steps must be an integer"),
])
def test_bool_is_not_a_number(path, pattern):
    data = with_(EXP)
    data.update(failures=[{"start_step": 50, "length_steps": 200}], walls=copy.deepcopy(BASE["walls"]),
                calibration={}, sonar={}, depth_guess=5.0)
    data["control"].update(D_minus=20.0, D0=60.0, D_plus=100.0)
    scenarios.from_dict(copy.deepcopy(data))  # the base is fine
    _put(data, path, True)
    with pytest.raises(ScenarioError, match=pattern):
        scenarios.from_dict(data)


@pytest.mark.parametrize("path,value,pattern", [
    ("name", 3, r"^name must be a string, got 3$"),
    ("depth", 1.0, r"^depth must be a string"),
    ("measurement", True, r"^measurement must be a string"),
    ("max_steps", 10.0, r"^max_steps must be an integer, got 10\.0$"),
    ("max_steps", "10", r"^max_steps must be an integer"),
    ("sample_period", "0.05", r"^sample_period must be a number"),
    ("start.pose", [True, 1.0, 0.0], r"^start\.pose must be a list of 3 numbers"),
    ("start.pose", [0.0, "1", 0.0], r"^start\.pose must be a list of 3 numbers"),
    ("start.pose", [0.0, 1.0, 0.0, 0.0], r"^start\.pose must be a list of 3 numbers"),
    ("goal.pose", "4.8, 0, 0", r"^goal\.pose must be a list of 3 numbers"),
    ("circles.0.center", [3.4, -1.0, 0.0], r"^circles\[0\]\.center must be a list of 2 numbers"),
    ("circles.0.center", [3.4, True], r"^circles\[0\]\.center\[1\] must be a number"),
    ("walls.0.start", "2.4, -0.3", r"^walls\[0\]\.start must be a list of 2 numbers"),
    ("walls.0.end", ["2.2", 1.8], r"^walls\[0\]\.end\[0\] must be a number"),
    ("robot", 1.0, r"^\[robot\] must be a table, got 1\.0$"),
    ("camera", [1.0], r"^\[camera\] must be a table"),
    ("control", "fast", r"^\[control\] must be a table"),
    ("landmark", "grid", r"^\[landmark\] must be a table"),
    ("sonar", [16], r"^\[sonar\] must be a table"),
    ("encoders", 0, r"^\[encoders\] must be a table"),
    ("hand_occlusion", 0, r"^\[hand_occlusion\] must be a table"),
    ("calibration", 0.0, r"^\[calibration\] must be a table"),
    ("failures.0", 50, r"^\[failures\[0\]\] must be a table"),
])
def test_wrong_type_names_the_field(path, value, pattern):
    refused(pattern, **{path: value})


def test_tuples_in_nested_tables():
    base = copy.deepcopy(EXP)
    for value, pattern in (([0.1, 0.2], r"^encoders\.velocity_noise_std must be a list of 3 numbers"),
                           ([0.1, 0.2, 0.3, 0.4], r"^encoders\.velocity_noise_std must be a list of 3 numbers"),
                           (0.1, r"^encoders\.velocity_noise_std must be a list of 3 numbers"),
                           ([0.1, True, 0.3], r"^encoders\.velocity_noise_std\[1\] must be a number"),
                           ([0.1, 0.2, "x"], r"^encoders\.velocity_noise_std\[2\] must be a number")):
        refused(pattern, base, **{"encoders.velocity_noise_std": value})
    sc = build(base, **{"encoders.velocity_noise_std": [0, 1, 0.5]})
    assert sc.robot.encoders.velocity_noise_std == (0.0, 1.0, 0.5)
    assert all(type(v) is float for v in sc.robot.encoders.velocity_noise_std)


def test_value_errors_of_the_dataclasses_become_scenario_errors():
    for path, value, pattern in (("robot.radius", -0.2, r"^\[robot\]: radius must be"),
                                 ("robot.Cx", math.inf, r"^\[robot\]: Cx must be a finite number"),
                                 ("camera.f", 0.0, r"^\[camera\]: f must be"),
                                 ("camera.width", 0, r"^\[camera\]: width must be"),
                                 ("sonar", {"count": 2}, r"^\[sonar\]: count must be"),
                                 ("control.release_cos", 1.0, r"^\[control\]: release_cos must be"),
                                 ("circles.0.radius", 0.0, r"^\[circles\[0\]\]: radius must be"),
                                 ("walls.0.end", [2.4, -0.3], r"^\[walls\[0\]\]: wall start and end must differ"),
                                 ("failures.0.length_steps", 0, r"^\[failures\[0\]\]: an image failure needs")):
        refused(pattern, **{path: value})


def test_robot_table_splits_into_geometry_and_limits():
    sc = build(robot={"Dx": 0.2, "Cx": -0.03, "Cy": 0.04, "camera_height": 0.6, "radius": 0.25, "v_max": 0.4})
    assert sc.robot.geometry == RobotGeometry(Dx=0.2, Cx=-0.03, Cy=0.04, camera_height=0.6)
    assert sc.robot.limits == PlatformLimits(radius=0.25, v_max=0.4)
    sc = build(robot={"radius": 0.25})
    assert sc.robot.geometry == RobotGeometry() and sc.robot.limits == PlatformLimits(radius=0.25)


def test_failures_walls_circles_in_order():
    sc = build(failures=[{"start_step": 10, "length_steps": 5}, {"start_step": 1, "length_steps": 1}],
               circles=[{"center": [3.4, -1.0], "radius": 0.25}, {"center": [1, -3], "radius": 1, "height": 2}])
    assert sc.robot.camera.failures == (ImageFailure(10, 5), ImageFailure(1, 1))
    assert sc.scene.world.obstacles == (Wall((2.4, -0.3), (2.2, 1.8), 0.25), CircularObstacle((3.4, -1.0), 0.25),
                                  CircularObstacle((1.0, -3.0), 1.0, 2.0))
    refused(r"^\[failures\[1\]\]: an image failure", failures=[{"start_step": 1, "length_steps": 1},
                                                               {"start_step": -1, "length_steps": 1}])
    # a failure from step 0 leaves the estimator no image to start from
    refused(r"^failures\[0\]\.start_step must be >= 1", failures=[{"start_step": 0, "length_steps": 3}])
    refused(r"^circles\[1\]\.radius must be a number", circles=[{"center": [1, -3], "radius": 1},
                                                               {"center": [1, -3], "radius": "big"}])


def test_sonar_half_angle_in_degrees():
    sc = build(sonar={"beam_half_angle_deg": 20, "count": 8})
    assert sc.robot.sonar == SonarRing(count=8, beam_half_angle=math.radians(20.0))
    assert sc.robot.sonar.beam_half_angle == pytest.approx(math.pi / 9, rel=1e-15)
    assert build(sonar={"beam_half_angle": 0.3}).sonar.beam_half_angle == 0.3
    refused(r"^\[sonar\]: beam_half_angle must be in", sonar={"beam_half_angle_deg": 90})
    refused(r"^\[sonar\] takes beam_half_angle_deg \(degrees\) or beam_half_angle \(radians\), not both",
            sonar={"beam_half_angle_deg": 20, "beam_half_angle": 0.3})


# --------------------------------------------------------------------------------------------
# top-level ranges: boundary pairs
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("key", ["success_threshold_px", "stop_threshold_px"])
def test_thresholds_positive(key):
    for bad in (0.0, -1.0, math.nan):
        refused(rf"^{key} must be > 0 pixels", **{key: bad})
    assert getattr(build(**{key: 1e-9}), key) == 1e-9


def test_stop_threshold_defaults_before_its_check():
    # no stop threshold given: it takes the success threshold, which is then checked once for each name
    refused(r"^success_threshold_px must be > 0 pixels, got 0\.0$", success_threshold_px=0.0)
    refused(r"^stop_threshold_px must be > 0 pixels, got 0\.0$", success_threshold_px=1.0, stop_threshold_px=0.0)


def test_sample_period_positive():
    for bad in (0.0, -0.05, -1e-12, math.nan):
        refused(r"^sample_period must be > 0 seconds", sample_period=bad)
    assert build(sample_period=1e-6).sample_period == 1e-6


def test_sample_period_jitter_bound():
    sp = 0.05
    bound = sp / 3
    assert build(EXP, sample_period_jitter=0.0).sample_period_jitter == 0.0
    assert build(EXP, sample_period_jitter=math.nextafter(bound, 0.0)).sample_period_jitter < bound
    assert build(EXP, sample_period=0.06, sample_period_jitter=0.0199).sample_period_jitter == 0.0199
    for bad in (bound, 0.02, 0.0125 + 0.0042, -1e-9, -0.003, math.nan):
        refused(r"^sample_period_jitter must be in \[0, sample_period / 3\)", EXP, sample_period_jitter=bad)
    # the bound follows the period: 0.02 is fine for 0.075 s (bound 0.025), not for 0.05 s (bound 0.0167)
    assert build(EXP, sample_period=0.075, sample_period_jitter=0.02).sample_period_jitter == 0.02
    refused(r"^sample_period_jitter", EXP, sample_period=0.075, sample_period_jitter=0.025)
    refused(r"^sample_period_jitter", EXP, sample_period=0.075, sample_period_jitter=0.0251)


def test_max_steps_at_least_one():
    refused(r"^max_steps must be >= 1, got 0$", max_steps=0)
    refused(r"^max_steps must be >= 1, got -5$", max_steps=-5)
    with pytest.warns(scenarios.ScenarioWarning, match="never happens"):
        assert build(max_steps=1).max_steps == 1


def test_measurement_and_depth_sources():
    assert build(measurement="image").measurement == "image"
    assert build(measurement="geometric").measurement == "geometric"
    refused(r"^measurement must be one of geometric, image, got 'images'$", measurement="images")
    for depth in ("oracle", "fixed", "ekf"):
        assert build(depth=depth, depth_guess=4.0).depth == depth
    refused(r"^depth must be one of oracle, fixed, ekf, got 'true'$", depth="true")


def test_depth_guess_range():
    assert build(depth_guess=1e-9).depth_guess == 1e-9
    assert build(depth="oracle", depth_guess=3).depth_guess == 3.0
    for bad in (0.0, -1.0, math.nan, math.inf, -math.inf):
        refused(r"^depth_guess must be a depth > 0 metres", depth="fixed", depth_guess=bad)
        refused(r"^depth_guess must be a depth > 0 metres", depth_guess=bad)


@pytest.mark.parametrize("depth", ["fixed", "ekf"])
def test_fixed_and_ekf_need_a_guess(depth):
    refused(rf"^depth = '{depth}' needs depth_guess", depth=depth)
    sc = build(depth=depth, depth_guess=5.5)
    assert (sc.controller.depth, sc.controller.depth_guess) == (depth, 5.5)
    assert build(depth="oracle").depth_guess is None  # oracle needs none


def test_feature_noise_nonnegative():
    assert build(**{"camera.feature_noise_px": 0.0}).camera.feature_noise_px == 0.0
    assert build(**{"camera.feature_noise_px": 2}).camera.feature_noise_px == 2.0
    for bad in (-1e-9, -1.0, math.nan):
        refused(r"^camera\.feature_noise_px must be >= 0 pixels", **{"camera.feature_noise_px": bad})
    refused(r"^camera\.feature_noise_px must be a number", **{"camera.feature_noise_px": "1"})


# --------------------------------------------------------------------------------------------
# control envelopes
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("keys,name", [(("d_minus", "d0", "d_plus"), "d"), (("D_minus", "D0", "D_plus"), "D")])
def test_envelopes(keys, name):
    lo, mid, hi = keys
    table = "collision" if name == "d" else "occlusion"
    sc = build(**{f"control.{lo}": 0, f"control.{mid}": 1e-9, f"control.{hi}": 2e-9})
    env = getattr(sc.controller.control, table)
    assert (env.minus, env.zero, env.plus, env.name) == (0.0, 1e-9, 2e-9, name)
    for vals in ((-1e-9, 0.5, 0.8), (0.5, 0.5, 0.8), (0.3, 0.8, 0.8), (0.3, 0.9, 0.8), (0.9, 0.5, 0.8),
                 (math.nan, 0.5, 0.8)):
        refused(rf"^control\.{lo}, control\.{mid}, control\.{hi} must satisfy 0 <= {lo} < {mid} < {hi}, "
                rf"got {lo} = [^,]+, {mid} = [^,]+, {hi} = [^,\s]+$", **{f"control.{k}": v for k, v in zip(keys, vals)})
    for given in ((lo,), (lo, mid), (mid, hi), (hi,)):
        data = with_(**{"control": {k: v for k, v in BASE["control"].items() if k not in keys}})
        data["control"].update({k: 0.5 for k in given})
        with pytest.raises(ScenarioError, match=rf"^\[control\] needs all of {lo}, {mid}, {hi} together, "
                                                rf"got {', '.join(given)}$"):
            scenarios.from_dict(data)


def test_envelopes_left_out_take_the_defaults():
    ctl = {k: v for k, v in BASE["control"].items() if k not in ("d_minus", "d0", "d_plus")}
    sc = build(control=ctl)
    assert sc.controller.control.collision == ControlParams().collision
    assert sc.controller.control.occlusion == Envelopes(20.0, 60.0, 100.0, "D")
    assert sc.controller.control.kw == 0.8


# --------------------------------------------------------------------------------------------
# calibration, hand occlusion
# --------------------------------------------------------------------------------------------

def test_model_geometry_is_truth_plus_calibration():
    sc = build(robot={"Dx": 0.25, "Cx": 0.5, "Cy": -0.125, "camera_height": 0.75}, **{"camera.f": 2.0},
               calibration={"Dx": 0.125, "Cx": -0.25, "Cy": 0.5, "f": 0.5}, **{"goal.pose": [4.0, 0.0, 0.0]})
    g, f = sc.model_geometry()
    assert g == RobotGeometry(Dx=0.375, Cx=0.25, Cy=0.375, camera_height=0.75)
    assert f == 2.5 and sc.f == 2.0
    assert sc.robot.geometry == RobotGeometry(Dx=0.25, Cx=0.5, Cy=-0.125, camera_height=0.75)  # the truth stays
    assert sc.robot.calibration == Calibration(Dx=0.125, Cx=-0.25, Cy=0.5, f=0.5)
    g, f = build().model_geometry()
    assert g == RobotGeometry(Dx=0.1, Cx=0.05, Cy=0.02) and f == 1.0


def test_calibration_partial():
    sc = build(calibration={"f": -0.25})
    assert sc.robot.calibration == Calibration(f=-0.25)
    assert sc.model_geometry() == (RobotGeometry(Dx=0.1, Cx=0.05, Cy=0.02), 0.75)


def test_dx_must_be_nonzero_in_truth_and_model():
    msg = r"^robot\.Dx \(and with calibration\.Dx\) must be nonzero"
    refused(msg, **{"robot.Dx": 0.0})
    refused(msg, **{"robot.Dx": 0.0}, calibration={"Dx": 0.1})  # the truth singular, the model not
    refused(msg, **{"robot.Dx": 0.1}, calibration={"Dx": -0.1})  # the model singular, the truth not
    refused(msg, **{"robot.Dx": 0.25}, calibration={"Dx": -0.25})
    assert build(**{"robot.Dx": -0.1}).geometry.Dx == -0.1
    assert build(**{"robot.Dx": 0.1}, calibration={"Dx": -0.05}).model_geometry()[0].Dx == pytest.approx(0.05)
    assert build(**{"robot.Dx": 0.1}, calibration={"Dx": -0.2}).model_geometry()[0].Dx == pytest.approx(-0.1)
    assert build(**{"robot.Dx": 1e-6}).geometry.Dx == 1e-6


def test_model_focal_length_positive():
    for cal_f in (-1.0, -2.0, -1.5):
        refused(r"^camera\.f \+ calibration\.f must be > 0", calibration={"f": cal_f})
    refused(r"^camera\.f \+ calibration\.f must be > 0, got 0\.0$", **{"camera.f": 0.5}, calibration={"f": -0.5})
    assert build(calibration={"f": -0.999}).model_geometry()[1] == pytest.approx(0.001)
    assert build(calibration={"f": 3.0}).model_geometry()[1] == 4.0


def test_hand_occlusion():
    assert build(EXP).hand_occlusion == HandOcclusion(0)
    assert build(EXP, hand_occlusion={"delay_steps": 7}).hand_occlusion == HandOcclusion(7)
    assert build(EXP, hand_occlusion={}).hand_occlusion == HandOcclusion(0)
    assert build(EXP, hand_occlusion=_MISSING).hand_occlusion is None
    refused(r"^\[hand_occlusion\]: delay_steps must be >= 0, got delay_steps = -1$", EXP,
            hand_occlusion={"delay_steps": -1})
    with pytest.raises(ValueError, match="delay_steps must be >= 0"):
        HandOcclusion(-1)


# --------------------------------------------------------------------------------------------
# check(): start clear of obstacles, landmark in front at start and goal
# --------------------------------------------------------------------------------------------

def _near_start(distance, robot_radius=0.25):
    """paper-sim with one circle of radius 0.25 whose centre is ``distance`` above the start (0, 1)."""
    return with_(circles=[{"center": [0.0, 1.0 + distance], "radius": 0.25}], walls=[],
                 **{"robot.radius": robot_radius})


def test_start_clearance_boundary():
    # clearance = distance - 0.25 (circle) - 0.25 (robot): exactly 0 at distance 0.5 (binary-exact numbers)
    with pytest.raises(ScenarioError, match=r"^start\.pose puts the robot inside an obstacle \(clearance 0\.000 m\)$"):
        scenarios.from_dict(_near_start(0.5))
    with pytest.raises(ScenarioError, match=r"^start\.pose puts the robot inside an obstacle \(clearance -0\.010 m\)$"):
        scenarios.from_dict(_near_start(0.49))  # 1 cm into the circle
    with pytest.raises(ScenarioError, match=r"^start\.pose puts the robot inside an obstacle"):
        scenarios.from_dict(_near_start(0.0))  # centred on the circle
    for distance in (0.5 + 1e-9, 0.501):
        sc = scenarios.from_dict(_near_start(distance))
        assert sc.scene.world.clearance(sc.scene.start_pose[:2], sc.robot.limits.radius) > 0
    # the same start, a robot 1 mm too big
    with pytest.raises(ScenarioError, match=r"^start\.pose puts"):
        scenarios.from_dict(_near_start(0.501, robot_radius=0.252))


def test_start_against_a_wall():
    # a wall along y = 1.3 above the start (0, 1): clearance 0.3 - 0.2
    walls = [{"start": [-1.0, 1.3], "end": [1.0, 1.3]}]
    assert build(walls=walls).world.clearance([0.0, 1.0], 0.2) == pytest.approx(0.1)
    refused(r"^start\.pose puts the robot inside an obstacle \(clearance -0\.010 m\)$",
            walls=[{"start": [-1.0, 1.19], "end": [1.0, 1.19]}])
    # the goal is not checked for obstacles, only the start
    build(circles=[{"center": [4.8, 0.0], "radius": 0.1, "height": 0.1}])  # low: it hides nothing


def _points_scenario(points, **changes):
    return with_(landmark={"points": points}, **changes)


# goal (4.8, 0, 0), pan 0: camera centre at x = 4.8 + Dx + Cx; with Dx = Cx = 0.125 and goal x = 4.75 it is 5.0
EXACT = {"robot.Dx": 0.125, "robot.Cx": 0.125, "goal.pose": [4.75, 0.0, 0.0]}


def test_landmark_in_front_at_goal_boundary():
    ok = [[6.0, 0.0, 0.5], [6.0, 0.2, 0.6]]
    # a point exactly in the camera plane at the goal (depth 0): refused, and named
    with pytest.raises(ScenarioError, match=r"^landmark point 2 is behind the camera at goal \(depth 0\.000 m\)$"):
        scenarios.from_dict(_points_scenario(ok + [[5.0, 0.3, 0.5]], **EXACT))
    with pytest.raises(ScenarioError, match=r"^landmark point 0 is behind the camera at goal \(depth -0\.500 m\)$"):
        scenarios.from_dict(_points_scenario([[4.5, 0.0, 0.5]] + ok, **EXACT))
    # just in front: not behind, but seen far outside the image (the next check)
    with pytest.raises(ScenarioError, match=r"^landmark point 2 is outside the image at goal \(pixel "):
        scenarios.from_dict(_points_scenario(ok + [[5.0 + 1e-9, 0.3, 0.5]], **EXACT))
    sc = scenarios.from_dict(_points_scenario(ok + [[5.5, 0.1, 0.5]], **EXACT))
    assert sc.scene.landmark.n == 3
    # several behind: the deepest one is named
    with pytest.raises(ScenarioError, match=r"^landmark point 1 is behind the camera at goal \(depth -0\.750 m\)$"):
        scenarios.from_dict(_points_scenario([[4.75, 0.0, 0.5], [4.25, 0.0, 0.5], [6.0, 0, 0.5]], **EXACT))


def test_landmark_in_front_at_start():
    # start (0, 1, 0) with pan 0: camera centre at x = 0 + 0.125 + 0.125 = 0.25, so depth = x - 0.25
    ok = [[6.0, 0.0, 0.5], [6.0, 0.2, 0.6]]
    changes = {**EXACT, "start.pan": 0.0}
    with pytest.raises(ScenarioError, match=r"^landmark point 1 is behind the camera at start \(depth 0\.000 m\)$"):
        scenarios.from_dict(_points_scenario([ok[0], [0.25, 1.0, 0.5], ok[1]], **changes))
    with pytest.raises(ScenarioError, match=r"^landmark point 2 is behind the camera at start \(depth -1\.250 m\)$"):
        scenarios.from_dict(_points_scenario(ok + [[-1.0, 1.0, 0.5]], **changes))
    # start checked before the goal: a point behind both is reported at the start
    with pytest.raises(ScenarioError, match=r"at start"):
        scenarios.from_dict(_points_scenario(ok + [[-2.0, 0.0, 0.5]], **changes))
    # the whole landmark behind the camera
    refused(r"^landmark point 0 is behind the camera at start", **{"start.pan": math.pi})
    assert scenarios.from_dict(_points_scenario(ok + [[5.5, 0.1, 0.5]], **changes)).landmark.n == 3  # in front at both


def test_check_on_a_built_scenario():
    sc = build()
    scenarios.check(sc)  # fine
    with pytest.raises(ScenarioError, match=r"^robot\.Dx"):
        scenarios.check(sc.replace(geometry=RobotGeometry(Dx=0.0)))
    with pytest.raises(ScenarioError, match=r"^camera\.f \+ calibration\.f"):
        scenarios.check(sc.replace(calibration=Calibration(f=-1.0)))
    with pytest.raises(ScenarioError, match=r"^start\.pose puts"):
        scenarios.check(sc.replace(start_pose=np.array([3.4, -1.0, 0.0])))
    with pytest.raises(ScenarioError, match=r"at goal"):
        scenarios.check(sc.replace(goal_pan=math.pi))


# --------------------------------------------------------------------------------------------
# desired features, with_fields, to_config
# --------------------------------------------------------------------------------------------

def test_desired_features_by_hand():
    # goal (4.75, 0, 0), pan 0, Dx = Cx = 0.125, Cy = 0.25, camera height 0.5, f = 2:
    # camera centre (5, 0.25, 0.5); a point (x, y, h) has depth x - 5, s = f (-(h - 0.5), y - 0.25) / depth
    points = [[6.0, 0.25, 0.5], [7.0, 0.75, 1.0], [5.5, 0.125, 0.375]]
    sc = scenarios.from_dict(_points_scenario(points, **EXACT, **{"robot.Cy": 0.25, "camera.f": 2.0}))
    s, z = sc.desired_features()
    np.testing.assert_allclose(z, [1.0, 2.0, 0.5], rtol=1e-15)
    np.testing.assert_allclose(s, [0.0, 0.0, -0.5, 0.5, 0.5, -0.5], rtol=1e-14, atol=1e-15)
    assert s.shape == (6,) and z.shape == (3,)


def test_desired_features_ignore_calibration():
    # s* is what the true camera sees at the goal: the model's errors do not enter it
    a = build().desired_features()
    b = build(calibration={"Dx": 0.05, "Cx": 0.02, "Cy": -0.01, "f": 0.2}).desired_features()
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])


def test_with_fields_changes_and_rechecks():
    sc = build()
    with pytest.warns(scenarios.ScenarioWarning, match=r"failures\[0\] starts at step 50"):
        image = scenarios.with_fields(sc, measurement="image", max_steps=10)
    assert (image.measurement, image.max_steps, image.name) == ("image", 10, "paper-sim")
    assert image.source == {**BASE, "measurement": "image", "max_steps": 10}
    assert sc.run.measurement == "geometric" and sc.source == BASE  # the original is untouched
    with pytest.raises(ScenarioError, match=r"^max_steps must be >= 1"):
        scenarios.with_fields(sc, max_steps=0)
    with pytest.raises(ScenarioError, match=r"^depth = 'ekf' needs depth_guess"):
        scenarios.with_fields(sc, depth="ekf")


@pytest.mark.parametrize("base", [PAPER, EXP])
def test_to_config_round_trip(base):
    sc = scenarios.from_dict(copy.deepcopy(base))
    config = scenarios.to_config(sc)
    assert config == base
    assert_same(scenarios.from_dict(config), sc)
    config["max_steps"] = 3
    assert sc.source["max_steps"] == base["max_steps"]  # a copy


def test_to_config_round_trip_with_every_table():
    data = with_(EXP, depth="ekf", depth_guess=5.0, measurement="image", calibration={"Dx": 0.01, "f": -0.02},
                 sonar={"beam_half_angle_deg": 15.0, "noise_std": 0.01}, walls=copy.deepcopy(BASE["walls"]),
                 failures=[{"start_step": 3, "length_steps": 4}], hand_occlusion={"delay_steps": 2})
    sc = scenarios.from_dict(copy.deepcopy(data))
    assert scenarios.to_config(sc) == data
    assert_same(scenarios.from_dict(scenarios.to_config(sc)), sc)
    assert_same(scenarios.load(EXP_TOML), scenarios.from_dict(scenarios.to_config(scenarios.load("exp-like"))))


def test_from_dict_does_not_modify_its_input():
    data = copy.deepcopy(EXP)
    data["sonar"] = {"beam_half_angle_deg": 15.0}
    before = copy.deepcopy(data)
    scenarios.from_dict(data)
    assert data == before


# --------------------------------------------------------------------------------------------
# semantics checked before running (a start the estimator cannot start from, windows outside the run)
# --------------------------------------------------------------------------------------------

def test_landmark_grid_needs_a_row_and_a_column():
    lm = {"center": [6, 0, 0.5], "width": 0.4, "height": 0.2, "rows": 2, "cols": 3, "normal_angle": math.pi}
    refused(r"^landmark\.rows must be >= 1, got 0$", landmark={**lm, "rows": 0})
    refused(r"^landmark\.cols must be >= 1, got -2$", landmark={**lm, "cols": -2})
    assert build(landmark={**lm, "rows": 1, "cols": 1}).landmark.n == 1


def test_every_point_seen_at_the_start():
    # the pan turned 0.6 rad away: the landmark is in front but out of the image at the start
    refused(r"^landmark point \d is outside the image at start", **{"start.pan": 0.6})
    # a tall cylinder between the start and the landmark hides some of its points
    refused(r"^landmark point \d is occluded at the start", circles=[{"center": [3.0, 0.5], "radius": 0.3}])


def test_failure_windows_past_the_run_are_said_clipped():
    with pytest.warns(scenarios.ScenarioWarning, match=r"failures\[0\] \(steps 50 to 249\) runs past max_steps = 100"):
        build(max_steps=100)
    refused(r"^failures must be an array of tables", failures={"start_step": 3})


@pytest.mark.parametrize("key", ["walls", "circles", "failures"])
@pytest.mark.parametrize("value", [5, {}, "wall", {"start": [0, 0]}])
def test_an_array_of_tables_written_otherwise_is_named(key, value):
    # `walls = 5` once failed with a bare TypeError, `circles = {}` ran with no circle
    refused(rf"^{key} must be an array of tables \[\[{key}\]\], got {key} = ", **{key: value})
    assert len(getattr(build(**{key: []}), "world").obstacles) == {"walls": 1, "circles": 1, "failures": 2}[key]


def test_the_goal_view_must_be_inside_the_image():
    # goal (4.75, 0, 0) with EXACT: camera centre (5, 0.02, 0.5); a point 1 m ahead and 1 m aside is at
    # col 320 - 320 * 0.98 / 1 = 6.4 (inside), 1.1 m aside at -25.6 (outside)
    inside = [[6.0, 0.0, 0.5], [6.0, 1.0, 0.5]]
    assert scenarios.from_dict(_points_scenario(inside, **EXACT, **{"camera.focal_px": 320.0})).landmark.n == 2
    with pytest.raises(ScenarioError, match=r"^landmark point 1 is outside the image at goal \(pixel -25\.6, 240\.0; "):
        scenarios.from_dict(_points_scenario([[6.0, 0.0, 0.5], [6.0, 1.1, 0.5]], **EXACT, **{"camera.focal_px": 320.0}))


# --------------------------------------------------------------------------------------------
# boundaries left open by mutation testing (tests/mutation.py scenario)
# --------------------------------------------------------------------------------------------

def test_failure_window_at_and_around_the_runs_end():
    # paper-sim's window: start_step 50, length_steps 200, i.e. steps 50 to 249
    with pytest.warns(scenarios.ScenarioWarning) as record:
        build(max_steps=50)  # starts exactly at max_steps: never happens (not "clipped")
    assert [str(w.message) for w in record] == [
        "failures[0] starts at step 50, after the run's last step (49): it never happens"]
    with pytest.warns(scenarios.ScenarioWarning) as record:
        build(max_steps=249)
    assert [str(w.message) for w in record] == [
        "failures[0] (steps 50 to 249) runs past max_steps = 249: it is clipped to the run's end"]
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert build(max_steps=250).max_steps == 250  # ends on the last step: no warning


def test_landmark_points_empty_list():
    refused(r"^landmark\.points must be a non-empty list of \[x, y, z\], got \[\]$", landmark={"points": []})


# start (0, 1, 0), pan 0, Dx = Cx = 0.125, Cy = 0: camera centre (0.25, 1, 0.5); with focal_px = 320 a point
# (6.25, y, h) (depth 6) is at pixel col = 320 - 320 (y - 1) / 6, row = 240 - 320 (h - 0.5) / 6 (binary-exact)
# the goal is the start: its view, checked after the start's, is the same
EDGE = {**EXACT, "robot.Cy": 0.0, "start.pan": 0.0, "camera.focal_px": 320.0, "walls": [], "circles": [],
        "goal.pose": [0.0, 1.0, 0.0], "goal.pan": 0.0}
CENTRE = [6.25, 1.0, 0.5]


def test_points_exactly_on_the_image_border_are_seen():
    border = [[6.25, 7.0, 0.5], [6.25, -5.0, 0.5], [6.25, 1.0, 5.0], [6.25, 1.0, -4.0]]  # col 0, 640; row 0, 480
    for point in border:
        assert scenarios.from_dict(_points_scenario([CENTRE, point], **EDGE)).landmark.n == 2


@pytest.mark.parametrize("f", [1.0, 2.0])
def test_point_left_of_the_image_is_named(f):
    # y = 8.5: col = 320 - 320 * 7.5 / 6 = -80, row 240, whatever f (the pixel does not depend on it)
    data = _points_scenario([CENTRE, [6.25, 2.5, 0.5], [6.25, 8.5, 0.5]], **EDGE, **{"camera.f": f})
    with pytest.raises(ScenarioError, match=r"^landmark point 2 is outside the image at start \(pixel -80\.0, 240\.0; "
                                            r"the image is 640 x 480\)$"):
        scenarios.from_dict(data)


def test_one_occluded_point_is_named():
    # a circle on the line from the camera (0.25, 1) to point 1 (6.25, 4), clear of the lines to points 0 and 2
    data = _points_scenario([CENTRE, [6.25, 4.0, 0.5], [6.25, -2.0, 0.5]], **EDGE)
    data["circles"] = [{"center": [3.25, 2.5], "radius": 0.2}]
    with pytest.raises(ScenarioError, match=r"^landmark point 1 is occluded at the start: every point must be seen"):
        scenarios.from_dict(data)


# --------------------------------------------------------------------------------------------
# non-finite numbers, seeds and names (found by fuzzing scenario files)
# --------------------------------------------------------------------------------------------

NON_FINITE = [
    ("camera.feature_noise_px", math.inf, r"^camera\.feature_noise_px must be a finite number, got inf$"),
    ("sample_period", math.inf, r"^sample_period must be a finite number, got inf$"),
    ("success_threshold_px", math.inf, r"^success_threshold_px must be a finite number, got inf$"),
    ("stop_threshold_px", math.inf, r"^stop_threshold_px must be a finite number, got inf$"),
    ("encoders", {"velocity_noise_std": [math.nan, 0.0, 0.0]}, r"^\[encoders\]: velocity_noise_std must be a finite number"),
    ("encoders", {"drift": [0.0, -math.inf, 0.0]}, r"^\[encoders\]: drift must be a finite number"),
    ("encoders", {"pan_noise_std": math.nan}, r"^\[encoders\]: pan_noise_std must be a finite number, got pan_noise_std = nan$"),
    ("sonar", {"noise_std": math.nan}, r"^\[sonar\]: noise_std must be a finite number"),
    ("sonar", {"cluster": math.nan}, r"^\[sonar\]: cluster must be a finite number"),
    ("calibration", {"Dx": math.nan}, r"^\[calibration\]: Dx must be a finite number"),
    ("start.pan", math.nan, r"^start\.pan must be a finite number, got nan$"),
    ("goal.pose", [4.8, math.nan, 0.0], r"^goal\.pose\[1\] must be a finite number, got nan$"),
    ("landmark.center", [6.0, 0.0, math.inf], r"^landmark\.center\[2\] must be a finite number, got inf$"),
    ("landmark.width", math.nan, r"^landmark\.width must be a finite number, got nan$"),
    ("landmark.normal_angle", -math.inf, r"^landmark\.normal_angle must be a finite number, got -inf$"),
    ("circles.0.center", [3.4, math.nan], r"^\[circles\[0\]\]: center must be a finite number"),
]


@pytest.mark.parametrize("path,value,pattern", NON_FINITE, ids=[c[0] for c in NON_FINITE])
def test_non_finite_numbers_are_refused_naming_the_field(path, value, pattern):
    """TOML's nan and inf: each refused before the run, naming the field (they used to run as noise-free, or
    fail mid-run naming psi or qdot)."""
    refused(pattern, **{path: value})


def test_seed_and_name_are_checked():
    refused(r"^seed must be >= 0, got -1$", seed=-1)
    assert build(seed=2**40).seed == 2**40
    for bad in ("", ".", "..", "../../escaped", "runs/a", "a\\b", "tab\there"):
        refused(r"^name must be a plain name \(it names results' folders", name=bad)
    for good in ("paper sim (v2)", "exp-like_3", "..trailing.dots..", "X-ray"):
        assert build(name=good).name == good


def test_noise_and_cluster_checks_of_the_python_api():
    """The dataclasses refuse NaN too (`x < 0` let it through, and NaN noise then ran as no noise)."""
    for kwargs, name in (({"pan_noise_std": math.nan}, "pan_noise_std"), ({"velocity_noise_std": (0.0, math.nan, 0.0)},
                         "velocity_noise_std"), ({"drift": (math.inf, 0.0, 0.0)}, "drift")):
        with pytest.raises(ValueError, match=rf"^{name} must be"):
            EncoderModel(**kwargs)
    for kwargs, name in (({"noise_std": math.nan}, "noise_std"), ({"cluster": math.nan}, "cluster"),
                         ({"cluster": -0.01}, "cluster"), ({"noise_std": math.inf}, "noise_std")):
        with pytest.raises(ValueError, match=rf"^{name} must be a finite number >= 0"):
            SonarRing(**kwargs)
    assert SonarRing(cluster=0.0).cluster == 0.0 and EncoderModel(drift=(-0.01, 0.0, 0.0)).drift[0] == -0.01


def test_the_magnitude_bound_is_inclusive_signed_and_names_the_field():
    """1e6 in its unit passes, one more is refused naming the field (ints and floats, either sign, and an int
    too long for a float); nan and inf are left to the finiteness check, which names them as such."""
    import math

    from experiments.sim.toml_values import MAX_MAGNITUDE, coerce, sensible, vector

    assert MAX_MAGNITUDE == 1e6
    for value in (1e6, -1e6, 1_000_000, 3):
        out = sensible("x", value)
        assert out == value and type(out) is float
    for value, shown in ((1_000_001, "1000001"), (-1_000_001, "-1000001"), (-1e300, "-1e\\+300"),
                         (1.5e6, "1.5e\\+06")):
        with pytest.raises(ScenarioError, match=rf"^x = {shown} is an absurd magnitude: no number of a scenario exceeds 1e\+06"):
            sensible("x", value)
    assert math.isinf(sensible("x", math.inf)) and math.isinf(sensible("x", -math.inf)) and math.isnan(sensible("x", math.nan))
    with pytest.raises(ScenarioError, match=r"^camera\.feature_noise_px = 1\.00e\+400 is an absurd magnitude"):
        coerce("camera.feature_noise_px", 10**400, float)
    assert coerce("camera.feature_noise_px", 2, float) == 2.0
    with pytest.raises(ScenarioError, match=r"^start\.pose\[1\] = 2e\+07 is an absurd magnitude"):
        vector("start.pose", [0.0, 2e7, 0.0], 3)
    with pytest.raises(ScenarioError, match=r"^start\.pose\[2\] must be a finite number, got inf"):
        vector("start.pose", [0.0, 0.0, math.inf], 3)
    np.testing.assert_array_equal(vector("start.pose", [1, -1e6, 0.5], 3), [1.0, -1e6, 0.5])



def _with_marker(**changes) -> dict:
    """exp-like (its landmark a 2 x 2 grid, 0.3 m a side) with an ArUco marker for landmark, and ``changes``."""
    from experiments.sim import overrides

    data = copy.deepcopy(scenarios.load("exp-like").source)
    data["landmark"]["marker"] = {"dictionary": "DICT_4X4_50", "id": 0}
    for key, value in changes.items():
        overrides.set_path(data, key, value)
    return data


@pytest.mark.parametrize("changes, pattern", [
    ({"landmark.marker.colour": 1}, r"^\[landmark\.marker\] has no field 'colour'; valid fields: dictionary, id$"),
    ({"landmark.marker.dictionary": "DICT_9X9"},
     r"^\[landmark\.marker\]: dictionary must be one of OpenCV's DICT_4X4_50, .*got dictionary = 'DICT_9X9'"),
    ({"landmark.marker.id": 50}, r"^\[landmark\.marker\]: id must be an integer in \[0, 50\)"),
    ({"landmark.marker.id": "zero"}, r"^landmark\.marker\.id must be an integer, got"),
    ({"landmark.rows": 3}, r"landmark\.rows and landmark\.cols must be 2, got rows = 3, cols = 2"),
    ({"landmark.cols": 1}, r"landmark\.rows and landmark\.cols must be 2, got rows = 2, cols = 1"),
    ({"landmark.height": 0.2}, r"landmark\.width and landmark\.height are the marker's side.*width = 0.3, height = 0.2"),
])
def test_a_marker_landmark_is_checked_by_field(changes, pattern):
    """The [landmark.marker] checks (tests/experiments/logs/test_images.py has them too, with OpenCV; these need none)."""
    with pytest.raises(ScenarioError, match=pattern):
        scenarios.from_dict(_with_marker(**changes))


def test_a_marker_landmark_is_its_four_corners():
    sc = scenarios.from_dict(_with_marker(**{"landmark.marker.id": 7}))
    assert sc.scene.landmark.marker.id == 7 and sc.scene.landmark.marker.dictionary == "DICT_4X4_50"
    assert sc.scene.landmark.marker.size == 0.3 and sc.scene.landmark.n == 4
    pts = sc.scene.landmark.points
    # a square of side 0.3 m on the vertical plane through the centre (its normal along -x): x constant
    np.testing.assert_allclose(pts[:, 0], 5.0, atol=1e-12)
    sides = np.linalg.norm(np.diff(np.vstack([pts, pts[:1]]), axis=0), axis=1)
    np.testing.assert_allclose(sides, 0.3, rtol=1e-12)
    np.testing.assert_allclose(pts.mean(axis=0), [5.0, 0.6, 0.55], atol=1e-12)
    assert pts[0, 2] > pts[3, 2] and pts[1, 2] > pts[2, 2]  # top-left, top-right above bottom-right, bottom-left
    data = _with_marker()
    data["landmark"] = {"points": [[5.0, 0.6, 0.5]], "marker": {"id": 0}}
    with pytest.raises(ScenarioError, match=r"needs the grid form of \[landmark\]"):
        scenarios.from_dict(data)
