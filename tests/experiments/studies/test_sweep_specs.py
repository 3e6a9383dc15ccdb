"""`visloss sweep`'s specification checks (:mod:`experiments.studies.sweep_specs`): each wrong field refused
with its name, the nearest good value accepted, nothing written."""

from __future__ import annotations

import re

import pytest
from tests.helpers import ROOT

pytest.importorskip("distributed")

from experiments.studies import sweep
from tests.experiments.studies.sweep_support import WRONG_TYPES, spec


# --- the specification -----------------------------------------------------------------------------


@pytest.mark.parametrize("field, value", WRONG_TYPES)
def test_a_field_of_the_wrong_type_is_refused(field, value):
    with pytest.raises(sweep.SweepError, match=f"sweep field '{field}' must be"):
        sweep.plan(spec(**{field: value}))


@pytest.mark.parametrize("field, value", [("seeds", 1), ("seed_base", 1), ("seed_base", 0), ("runs_per_task", 1),
                                          ("max_steps", 1), ("estimators", ["exact"])])
def test_the_nearest_good_value_is_accepted(field, value):
    assert sweep.plan(spec(**{field: value}))


def test_every_spec_field_has_its_type():
    assert sweep.SPEC_FIELDS == {"name": str, "scenario": str, "estimators": list, "seeds": int, "seed_base": int,
                                 "runs_per_task": int, "max_steps": int, "grid": dict, "cells": list}
    full = spec(seed_base=0, grid=None, cells=[{"camera.feature_noise_px": 0.5}])
    assert set(full) == set(sweep.SPEC_FIELDS) - {"grid"} and sweep.plan(full)  # every field at once is fine


def test_an_unknown_field_is_refused():
    with pytest.raises(sweep.SweepError, match="unknown sweep field 'colour'"):
        sweep.plan(spec(colour="red"))


@pytest.mark.parametrize("field", ["name", "scenario", "estimators", "seeds"])
def test_a_required_field_is_missing(field):
    with pytest.raises(sweep.SweepError, match=f"sweep field '{field}' is missing"):
        sweep.plan(spec(**{field: None}))


def test_the_optional_fields_can_be_left_out():
    cells = sweep.plan({"name": "n", "scenario": "paper-sim", "estimators": ["exact"], "seeds": 2})
    assert [(c.overrides, c.seeds) for c in cells] == [((), (0,)), ((), (1,))]  # seed_base 0, one seed a task
    assert cells[0].scenario["max_steps"] == 1200  # the base scenario's own


@pytest.mark.parametrize("seeds", [0, -1])
def test_seeds_below_one_are_refused(seeds):
    with pytest.raises(sweep.SweepError, match="seeds must be >= 1"):
        sweep.plan(spec(seeds=seeds))


@pytest.mark.parametrize("per_task", [0, -2])
def test_runs_per_task_below_one_is_refused(per_task):
    with pytest.raises(sweep.SweepError, match="runs_per_task must be >= 1"):
        sweep.plan(spec(runs_per_task=per_task))


def test_a_negative_seed_base_is_refused_before_anything_runs():
    with pytest.raises(sweep.SweepError, match=r"^seed_base must be >= 0, got -2$"):
        sweep.plan(spec(seed_base=-2))
    assert [c.seeds for c in sweep.plan(spec(seed_base=7, seeds=1))][0] == (7,)


@pytest.mark.parametrize("grid", [{"seed": [1, 2]}, {"camera.feature_noise_px": [0.5], "seed": [3]}])
def test_a_seed_among_the_parameters_is_refused(grid):
    """run_cell runs each cell with the sweep's seeds: a grid over seed ran seed_base's runs and labelled them."""
    with pytest.raises(sweep.SweepError, match=r"^grid: seed is the sweep's own"):
        sweep.plan(spec(grid=grid))
    with pytest.raises(sweep.SweepError, match=r"^cells: seed is the sweep's own"):
        sweep.plan(spec(grid=None, cells=[{"seed": 1}]))


def test_max_steps_in_the_spec_and_among_the_parameters_is_refused():
    with pytest.raises(sweep.SweepError, match=r"^grid: max_steps is also the spec's \(max_steps = 20\)"):
        sweep.plan(spec(grid={"max_steps": [30, 40]}))
    assert {c.scenario["max_steps"] for c in sweep.plan(spec(grid={"max_steps": [30, 40]}, max_steps=None))} == {30, 40}


@pytest.mark.parametrize("where,value", [
    ("grid", {"camera.feature_noise_px": [0.0, 0.0, 1.0]}),  # a value twice
    ("grid", {"camera.feature_noise_px": [1, 1.0]}),  # one number, two spellings
    ("grid", {"encoders.drift": [[0.01, 0.0, 0.0], [0.0, 0.01, 0.0]]}),  # one norm: one row of the tables
    ("cells", [{"camera.feature_noise_px": 0.5}, {"camera.feature_noise_px": 0.5}]),
])
def test_two_cells_on_one_row_of_the_tables_are_refused(where, value):
    """Identical cells were run twice and counted twice; vectors of one norm were merged by the report."""
    change = {"grid": value} if where == "grid" else {"grid": None, "cells": value}
    with pytest.raises(sweep.SweepError, match=rf"^{where}: two cells would be one row of the tables"):
        sweep.plan(spec(**change))


def test_the_two_cells_on_one_row_are_named():
    with pytest.raises(sweep.SweepError) as info:
        sweep.plan(spec(grid=None, cells=[{"camera.feature_noise_px": 0.5, "encoders.drift": [0.0, 0.0, 0.01]},
                                          {"camera.feature_noise_px": 0.5, "encoders.drift": [0.01, 0.0, 0.0]}]))
    assert str(info.value) == (
        "cells: two cells would be one row of the tables (camera.feature_noise_px = 0.5, encoders.drift = [0.0, 0.0, "
        "0.01] and camera.feature_noise_px = 0.5, encoders.drift = [0.01, 0.0, 0.0]; vectors are entered by their "
        "norm): give each value once")
    with pytest.raises(sweep.SweepError, match=r"\(no override and no override; "):
        sweep.plan(spec(grid=None, cells=[{}, {}]))
    assert len(sweep.plan(spec(grid={"encoders.drift": [[0.01, 0.0, 0.0], [0.0, 0.02, 0.0]]}, seeds=1))) == 4


@pytest.mark.parametrize("estimators", [[], ["exact", "exact"]])
def test_no_estimator_or_one_twice_is_refused(estimators):
    with pytest.raises(sweep.SweepError, match=r"^estimators must name one estimator or more, each once"):
        sweep.plan(spec(estimators=estimators))


@pytest.mark.parametrize("name", ["", ".", "..", "../../evil", "a/b", "a\\b"])
def test_a_name_with_path_parts_is_refused(name):
    with pytest.raises(sweep.SweepError, match=r"^name must be a plain name"):
        sweep.plan(spec(name=name))
    assert sweep.plan(spec(name="X-sweep.v2 (noise)", seeds=1))  # dots, spaces and capitals are fine


def test_grid_and_cells_together_are_refused():
    with pytest.raises(sweep.SweepError, match="not both"):
        sweep.plan(spec(cells=[{"camera.feature_noise_px": 0.5}]))


def test_an_unknown_estimator_is_refused():
    with pytest.raises(sweep.SweepError, match="estimators: .*nope"):
        sweep.plan(spec(estimators=["exact", "nope"]))


@pytest.mark.parametrize("value", [1.0, [], "0.5"])
def test_a_grid_entry_must_be_a_non_empty_list(value):
    with pytest.raises(sweep.SweepError, match=r"grid\.camera\.feature_noise_px must be a non-empty list"):
        sweep.plan(spec(grid={"camera.feature_noise_px": value}))


def test_a_one_value_grid_entry_is_accepted():
    cells = sweep.plan(spec(grid={"camera.feature_noise_px": [0.25]}, seeds=1))
    assert [c.scenario["camera"]["feature_noise_px"] for c in cells] == [0.25, 0.25]


def test_a_cells_entry_must_be_a_table():
    with pytest.raises(sweep.SweepError, match=r"cells\[1\] must be a table"):
        sweep.plan(spec(grid=None, cells=[{"camera.feature_noise_px": 0.5}, 0.5]))


@pytest.mark.parametrize("bad, good, value", [
    ("failures.1.start_step", "failures.0.start_step", 5),  # one failure: index 1 is one past the end
    ("walls.1", "walls.0", {"start": [2.4, -0.3], "end": [2.2, 1.8], "height": 0.3}),  # the last part an index
    ("failures.x.start_step", "failures.0.start_step", 5),
    ("walls.first", "walls.0", {"start": [2.4, -0.3], "end": [2.2, 1.8], "height": 0.3}),
    ("failures.-1.start_step", "failures.0.start_step", 5),
])
def test_a_grid_path_one_level_off_is_refused(bad, good, value):
    with pytest.raises(sweep.SweepError, match=f"override '{re.escape(bad)}'"):
        sweep.plan(spec(grid={bad: [value]}, seeds=1))
    cells = sweep.plan(spec(grid={good: [value]}, seeds=1))
    doc = cells[0].scenario
    for part in good.split(".")[:-1]:
        doc = doc[int(part)] if isinstance(doc, list) else doc[part]
    last = good.split(".")[-1]
    assert (doc[int(last)] if isinstance(doc, list) else doc[last]) == value


def test_a_path_through_a_number_is_refused():
    with pytest.raises(sweep.SweepError, match=r"camera\.f is not a table"):
        sweep.plan(spec(grid={"camera.f.x": [1.0]}))


def test_set_path_builds_tables_and_indexes_arrays():
    doc = {"a": [{"x": 1}, {"x": 2}], "b": [0, 0, 0]}
    sweep.set_path(doc, "new.deeper.leaf", 3)
    sweep.set_path(doc, "a.1.x", 20)
    sweep.set_path(doc, "b.2", 7)
    sweep.set_path(doc, "top", "t")
    assert doc == {"a": [{"x": 1}, {"x": 20}], "b": [0, 0, 7], "new": {"deeper": {"leaf": 3}}, "top": "t"}
    for bad in ("b.3", "a.2.x", "b.x", "a.x.y", "top.x"):
        with pytest.raises(sweep.SweepError):
            sweep.set_path(doc, bad, 1)


def test_a_bad_scenario_names_the_cell():
    with pytest.raises(sweep.SweepError, match=r"^with camera\.feature_noise_px = -1\.0, failures\.0\.start_step = 5: "
                                                r"\S.*feature_noise_px"):
        sweep.plan(spec(grid={"camera.feature_noise_px": [0.5, -1.0], "failures.0.start_step": [5]}))
    with pytest.raises(sweep.SweepError, match=r"^with the base scenario: .*max_steps"):
        sweep.plan(spec(grid=None, max_steps=0))


def test_a_bad_spec_writes_nothing(tmp_path):
    with pytest.raises(sweep.SweepError, match="seeds"):
        sweep.run_sweep(spec(seeds=0), tmp_path / "never", progress=False)
    assert not (tmp_path / "never").exists()


def test_load_spec(tmp_path):
    with pytest.raises(sweep.SweepError, match="not found"):
        sweep.load_spec(tmp_path / "missing.toml")
    (tmp_path / "bad.toml").write_text("name = \n")
    with pytest.raises(sweep.SweepError, match="not valid TOML"):
        sweep.load_spec(tmp_path / "bad.toml")
    shipped = sweep.load_spec(ROOT / "experiments" / "sweeps" / "paper-sim-noise.toml")
    assert shipped["grid"] == {"camera.feature_noise_px": [0.0, 1.0], "failures.0.length_steps": [50, 100, 200]}
    cells = sweep.plan(shipped)  # 6 parameter sets x 3 estimators x 2 batches of 4 seeds
    assert len(cells) == 36 and {c.seeds for c in cells} == {(0, 1, 2, 3), (4, 5, 6, 7)}
    assert {c.scenario["max_steps"] for c in cells} == {sweep.scenarios.load("paper-sim").max_steps}  # the scenario's


def test_the_shipped_spec_runs_reach_their_goal():
    """The shipped campaign's runs are not cut short (a ``max_steps`` of 500 once made every run a failure)."""
    shipped = sweep.load_spec(ROOT / "experiments" / "sweeps" / "paper-sim-noise.toml")
    cell = next(c for c in sweep.plan(shipped) if c.estimator == "exact" and dict(c.overrides) ==
                {"camera.feature_noise_px": 1.0, "failures.0.length_steps": 200})
    (r,) = sweep.run_cell(cell.scenario, cell.estimator, cell.seeds[:1], cell.overrides, cell.key)
    assert r["success"] and r["max_steps"] == cell.scenario["max_steps"] and sweep.cut_short(__import__("pandas").DataFrame([r])) == 0
