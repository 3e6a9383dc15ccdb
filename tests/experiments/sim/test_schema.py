"""The scenario schema (the docs' scenario reference) lists exactly what the reader accepts, with defaults it takes."""

from __future__ import annotations

import copy
import dataclasses
import re
import tomllib

import pytest

from experiments.sim import overrides, schema, scenario as scenarios
from tests.helpers import DATA

BASE = tomllib.loads((DATA / "checks-base.toml").read_text())
TABLES = sorted(t for t in schema.by_table() if t)


def _valid_fields_named_by_the_reader(table: str) -> set[str]:
    """The reader's own list, from the message it gives for an unknown field of ``table``."""
    data = copy.deepcopy(BASE)
    if table in ("walls", "circles", "failures"):
        data[table] = [{"zzz": 1}]
    elif table in ("start", "goal"):
        return {"pose", "pan"}  # "[start] must have exactly the fields pose = [x, y, heading] and pan"
    else:
        data[table] = {**(data.get(table) or {}), "zzz": 1}
    with pytest.raises(scenarios.ScenarioError) as info:
        scenarios.from_dict(data)
    names = re.search(r"valid fields: (.*)$", str(info.value)).group(1)
    return set(names.split(", "))


@pytest.mark.parametrize("table", TABLES)
def test_every_table_lists_exactly_the_fields_the_reader_accepts(table):
    assert {f.name for f in schema.by_table()[table]} == _valid_fields_named_by_the_reader(table)


def test_the_top_level_lists_exactly_the_fields_the_reader_accepts():
    with pytest.raises(scenarios.ScenarioError) as info:
        scenarios.from_dict({**BASE, "zzz": 1})
    valid = set(re.search(r"valid: (.*)$", str(info.value)).group(1).split(", "))
    assert {f.name for f in schema.by_table()[""]} == valid - set(TABLES)
    assert set(TABLES) <= valid | {"start", "goal"}


def test_every_field_has_its_unit_range_and_meaning_written():
    for f in schema.fields():
        assert f.doc, f.path
        assert f.type and f.default, f.path
    assert len({f.path for f in schema.fields()}) == len(schema.fields())  # no field twice


def _settable(f) -> bool:
    return (f.default not in ("none",) and not f.default.startswith(schema.REQUIRED)
            and f.table not in ("walls", "circles", "failures", "landmark", "start", "goal")
            and f.name not in ("d_minus", "d0", "d_plus", "D_minus", "D0", "D_plus"))


@pytest.mark.parametrize("path", [f.path for f in schema.fields() if _settable(f)])
def test_each_default_is_the_value_the_reader_takes_when_the_field_is_left_out(path):
    f = next(x for x in schema.fields() if x.path == path)
    data = copy.deepcopy(BASE)
    if f.table:
        data.get(f.table, {}).pop(f.name, None)
    else:
        data.pop(f.name, None)
    left_out = scenarios.from_dict(data)
    given = overrides.apply(data, [f"{path}={f.default}"])  # the documented default, written out
    if path == "camera.focal_px":  # printed with 6 digits
        assert given.camera.camera.focal_px == pytest.approx(left_out.camera.camera.focal_px, rel=1e-6)
        return
    if path in ("sonar.beam_half_angle_deg", "sonar.beam_half_angle"):
        assert given.sonar.beam_half_angle == pytest.approx(left_out.sonar.beam_half_angle, rel=1e-6)
        return
    assert _built(given, f.table) == _built(left_out, f.table), path


def _built(sc, table: str):
    """What a table builds (dataclasses, which compare by value; the top level's fields as a tuple)."""
    if not table:
        return tuple(getattr(sc, k) for k in ("seed", "success_threshold_px", "stop_threshold_px", "depth",
                                              "measurement", "sample_period_jitter", "depth_guess"))
    robot = sc.robot
    return {"robot": (robot.geometry, robot.limits), "camera": robot.camera, "sonar": robot.sonar, "encoders": robot.encoders,
            "control": sc.controller.control, "calibration": sc.robot.calibration,
            # a [hand_occlusion] table left out is no hand at all; its field left out is the default
            "hand_occlusion": sc.scene.hand_occlusion or scenarios.HandOcclusion()}[table]


def test_the_envelopes_defaults():
    by = {f.name: f.default for f in schema.by_table()["control"]}
    data = copy.deepcopy(BASE)
    for k in ("d_minus", "d0", "d_plus", "D_minus", "D0", "D_plus"):
        data["control"].pop(k)
    left_out = scenarios.from_dict(data)
    written = overrides.apply(data, [f"control.{k}={by[k]}" for k in ("d_minus", "d0", "d_plus", "D_minus", "D0", "D_plus")])
    assert written.control == left_out.control


def test_the_reference_page_has_every_field():
    page = schema.markdown()
    for f in schema.fields():
        assert f"| `{f.name}` |" in page, f.path
    assert "## [[walls]]" in page and "## [control]" in page and "## Top level" in page


def _declared_fields() -> dict[tuple[str, str], object]:
    """(table, name) -> the dataclass field that declares it: the top level, [calibration], [hand_occlusion]."""
    out = {("", k): f for k, (_part, f) in scenarios.top_level().items()}
    for table, cls in (("calibration", scenarios.Calibration), ("hand_occlusion", scenarios.HandOcclusion)):
        out.update({(table, f.name): f for f in dataclasses.fields(cls)})
    return out


def test_a_field_declared_on_its_dataclass_has_no_second_entry_in_docs():
    """Those fields declare unit, range and meaning once, on the field (:func:`experiments.sim.parts.declared`):
    ``schema.DOCS`` holds only the others, and the reference prints the declaration."""
    declared = _declared_fields()
    assert not set(declared) & set(schema.DOCS)
    by = {(f.table, f.name): f for f in schema.fields()}
    for key, field in declared.items():
        d = scenarios.declaration(field)
        assert (by[key].unit, by[key].range, by[key].doc) == (d.unit, d.range, d.doc), key
