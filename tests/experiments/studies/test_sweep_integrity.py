"""`visloss sweep`'s integrity: spec checks, cell files, resume, retries and the report, each able to fail.

The numbers are checked against things computed here by another route: seeds and batches by hand,
the cell hash from its documented recipe, the cell files read back with pyarrow, the aggregate table
with plain loops over those files. Clusters are real dask.distributed ones: in-process (threads) where
no process is needed, one worker process where a worker has to die.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import platform
import re
import shutil
import statistics
import time
from pathlib import Path

import numpy as np
import pytest
from tests.helpers import ROOT

pytest.importorskip("distributed")
import dask.distributed as dd  # noqa: E402
import pyarrow as pa  # noqa: E402
import pandas as pd  # noqa: E402
import pyarrow.parquet as pq  # noqa: E402

from experiments import provenance
from experiments.plots.style import estimator_color
from experiments.sim import scenario as scenarios
from experiments.studies import runner, sweep, sweep_cells
def _fresh_offload_executor() -> None:
    """distributed's module-level offload executor, with a thread again, in a forked child.

    mutmut runs each mutant in a child forked from the process that ran these tests for its statistics.
    (And resets tqdm's lock, below.)
    The child inherits ``distributed.utils._offload_executor`` whose one thread did not survive the fork,
    so every task would wait for it forever (the mutant would count as a timeout, that is "killed").
    """
    from concurrent.futures import ThreadPoolExecutor

    import distributed.utils

    distributed.utils._offload_executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="Dask-Offload")
    # tqdm's write lock is a multiprocessing lock shared with the parent and every sibling: a child killed
    # while it held it (a timed-out mutant) would block every later progress bar. Each child gets its own.
    from tqdm.std import TqdmDefaultWriteLock, tqdm

    for cls, name in ((TqdmDefaultWriteLock, "mp_lock"), (tqdm, "_lock")):
        if name in vars(cls):
            delattr(cls, name)


os.register_at_fork(after_in_child=_fresh_offload_executor)

#: 2 parameter sets x 2 estimators x 2 batches (seeds 0-1, 2) = 8 cells, 12 runs of 20 steps.
SPEC = {
    "name": "tiny",
    "scenario": "paper-sim",
    "estimators": ["exact", "euler"],
    "seeds": 3,
    "runs_per_task": 2,
    "max_steps": 20,
    "grid": {"camera.feature_noise_px": [0.5, 1.0], "failures.0.start_step": [5], "failures.0.length_steps": [10]},
}
#: one cell of one run: for the tests that only need a cell or two
ONE = {"name": "one", "scenario": "paper-sim", "estimators": ["exact"], "seeds": 1, "max_steps": 20,
       "grid": {"camera.feature_noise_px": [1.0], "failures.0.start_step": [5], "failures.0.length_steps": [10]}}
GRID_PARAMS = sorted(SPEC["grid"])  # spec.json sorts its keys: the report reads them in that order


def spec(**change) -> dict:
    out = {**SPEC, **change}
    return {k: v for k, v in out.items() if v is not None}


def numbers(record: dict) -> dict:
    """A row without the timing columns (the only ones allowed to differ between reruns)."""
    return {k: v for k, v in record.items() if k not in sweep.TIMING_COLUMNS}


def read_cells(out: Path) -> list[dict]:
    """Every row of every ``cells/*.parquet`` file, read with pyarrow alone (no `sweep.table`)."""
    rows = []
    for path in (Path(out) / "cells").glob("*.parquet"):
        rows += pq.read_table(path).to_pylist()
    return rows


def same(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        return (math.isnan(a) and math.isnan(b)) or a == b
    return a == b


@pytest.fixture
def client():
    cluster = dd.LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None)
    c = dd.Client(cluster)
    yield c
    c.close()
    cluster.close()


@pytest.fixture(scope="module")
def done(tmp_path_factory):
    """SPEC run once into a folder that the tests read and never change (copy it to change it)."""
    out = tmp_path_factory.mktemp("done")
    cluster = dd.LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None)
    c = dd.Client(cluster)
    try:
        t0 = time.perf_counter()
        stats = sweep.run_sweep(SPEC, out, client=c, progress=False)
        wall = time.perf_counter() - t0
    finally:
        c.close()
        cluster.close()
    return out, stats, wall


def copy_of(done, tmp_path) -> Path:
    dest = tmp_path / "sweep"
    shutil.copytree(done[0], dest)
    return dest


class NoCluster:
    """In place of `LocalCluster`: a sweep that must not start one fails loudly."""

    def __init__(self, *a, **kw):
        raise AssertionError("a cluster was started")


# --- the specification -----------------------------------------------------------------------------

WRONG_TYPES = [("name", 1), ("scenario", ["paper-sim"]), ("estimators", "exact"), ("seeds", "2"), ("seeds", 2.0),
               ("seeds", True), ("seed_base", True), ("seed_base", 1.5), ("runs_per_task", True),
               ("runs_per_task", "two"), ("max_steps", True), ("max_steps", 20.0), ("grid", [1]), ("cells", {})]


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


# --- the plan: seeds, batches, the grid and the cell hash --------------------------------------------

def test_seeds_and_batches_by_hand():
    cells = sweep.plan(spec(seeds=5, seed_base=10, runs_per_task=2, grid=None, estimators=["exact"]))
    assert [c.seeds for c in cells] == [(10, 11), (12, 13), (14,)]
    cells = sweep.plan(spec(seeds=3, seed_base=None, runs_per_task=None, grid=None, estimators=["exact"]))
    assert [c.seeds for c in cells] == [(0,), (1,), (2,)]
    cells = sweep.plan(spec(seeds=4, runs_per_task=4, grid=None, estimators=["exact"]))
    assert [c.seeds for c in cells] == [(0, 1, 2, 3)]


def test_the_grid_is_a_cartesian_product_in_order():
    cells = sweep.plan(spec(grid={"camera.feature_noise_px": [0.5, 1.0], "failures.0.length_steps": [10, 12, 14]},
                            seeds=2, runs_per_task=1))
    expected = [((("camera.feature_noise_px", n), ("failures.0.length_steps", L)), e, (s,))
                for n in (0.5, 1.0) for L in (10, 12, 14) for e in ("exact", "euler") for s in (0, 1)]
    assert [(c.overrides, c.estimator, c.seeds) for c in cells] == expected
    for c in cells:  # each cell's scenario carries its own values (no shared, overwritten document)
        o = dict(c.overrides)
        assert c.scenario["camera"]["feature_noise_px"] == o["camera.feature_noise_px"]
        assert c.scenario["failures"][0]["length_steps"] == o["failures.0.length_steps"]
        assert c.scenario["max_steps"] == 20
    assert len({c.key for c in cells}) == len(cells)


def test_explicit_cells():
    cells = sweep.plan(spec(grid=None, seeds=1, estimators=["exact"],
                            cells=[{"camera.feature_noise_px": 0.5}, {"failures.0.length_steps": 12}]))
    assert [c.overrides for c in cells] == [(("camera.feature_noise_px", 0.5),), (("failures.0.length_steps", 12),)]
    assert cells[0].scenario["camera"]["feature_noise_px"] == 0.5 and cells[0].scenario["failures"][0]["length_steps"] == 200
    assert cells[1].scenario["camera"]["feature_noise_px"] == 0.0 and cells[1].scenario["failures"][0]["length_steps"] == 12


def test_the_cell_hash_follows_its_recipe():
    for c in sweep.plan(SPEC):
        blob = json.dumps({"scenario": c.scenario, "estimator": c.estimator, "seeds": list(c.seeds)},
                          sort_keys=True, separators=(",", ":"))
        assert c.key == hashlib.sha256(blob.encode()).hexdigest()[:24]
    c = sweep.plan(ONE)[0]
    shuffled = sweep.Cell(c.overrides, c.estimator, c.seeds, dict(reversed(list(c.scenario.items()))))
    assert shuffled.key == c.key  # the order of the scenario's fields does not matter


def test_scalar():
    assert sweep._scalar(2) == 2 and isinstance(sweep._scalar(2), int)  # a step count prints as 50, not 50.0
    assert sweep._scalar(0.5) == 0.5
    assert sweep._scalar([3, 4]) == 5.0 and sweep._scalar([3.0, 4]) == 5.0
    assert sweep._scalar(True) == "true"
    assert sweep._scalar("exact") == '"exact"'
    assert sweep._scalar(["a", 1]) == '["a", 1]'
    assert sweep._scalar({"x": 1}) == '{"x": 1}'


def test_run_cell_rows():
    cell = sweep.plan(spec(seeds=2, runs_per_task=2, estimators=["euler"],
                           grid={"camera.feature_noise_px": [1.0], "failures.0.start_step": [5],
                                 "failures.0.length_steps": [10], "start.pose": [[0.0, -1.0, 0.0]]}))[0]
    rows = sweep.run_cell(cell.scenario, cell.estimator, cell.seeds, cell.overrides, cell.key)
    assert [r["seed"] for r in rows] == [0, 1]
    for r in rows:
        assert list(r) == ["cell", "scenario", "estimator", "seed", *[k for k, _ in cell.overrides], *sweep.METRICS,
                           "loss_duration_s", "max_steps"]
        assert (r["cell"], r["scenario"], r["estimator"]) == (cell.key, "paper-sim", "euler")
        assert r["max_steps"] == 20 and isinstance(r["max_steps"], int)
        assert r["camera.feature_noise_px"] == 1.0 and r["failures.0.length_steps"] == 10.0 and r["start.pose"] == 1.0
        assert r["steps"] == 20 and r["loss_steps"] == 10 and r["loss_duration_s"] == 0.5  # 10 steps x 50 ms
        assert r["max_s_error_px"] > 1e-3  # euler drifts over 10 steps ...
    assert rows[0]["rms_s_error_px"] != rows[1]["rms_s_error_px"]  # ... differently for each seed's noise
    clean = sweep.plan(spec(seeds=1, grid={**ONE["grid"], "camera.feature_noise_px": [0.0]}))  # exact, euler
    exact, euler = (sweep.run_cell(c.scenario, c.estimator, c.seeds, c.overrides, c.key)[0] for c in clean)
    assert (exact["estimator"], euler["estimator"]) == ("exact", "euler")  # each runs the estimator it names:
    assert exact["max_s_error_px"] < 1e-9 < 1e-3 < euler["max_s_error_px"]  # without noise, exact is exact


# --- cell files --------------------------------------------------------------------------------------

def fake_rows(cell, **values) -> list[dict]:
    rows = []
    for s in cell.seeds:
        r = {"cell": cell.key, "scenario": "paper-sim", "estimator": cell.estimator, "seed": s}
        r.update({k: float(v) for k, v in cell.overrides})
        r.update({m: 0.0 for m in sweep.METRICS})
        r.update({"success": False, "collided": False, "aborted": None, "loss_duration_s": 0.5}, **values)
        rows.append(r)
    return rows


def test_a_cell_file_reads_back_with_its_hash_and_row_count(tmp_path):
    cell = sweep.plan(spec(runs_per_task=3))[0]
    rows = fake_rows(cell, rms_s_error_px=1.5)
    path = sweep.write_cell(tmp_path / "new" / "sweep", cell, rows)  # the folders are made
    assert path == tmp_path / "new" / "sweep" / "cells" / f"{cell.key}.parquet"
    path = sweep.write_cell(tmp_path, cell, rows)
    assert path == tmp_path / "cells" / f"{cell.key}.parquet"
    assert sorted(p.name for p in (tmp_path / "cells").iterdir()) == [path.name]  # no temporary file left
    t = pq.read_table(path)
    assert t.schema.metadata[b"visloss_cell"] == cell.key.encode() and t.schema.metadata[b"visloss_rows"] == b"3"
    assert b"pandas" in t.schema.metadata  # a pandas Parquet file: pandas.read_parquet gives the same frame
    assert t.column_names == list(rows[0])  # exactly the rows' columns (no index column)
    assert t.to_pylist() == rows
    assert sweep.cell_is_complete(tmp_path, cell)
    sweep.write_cell(tmp_path, cell, fake_rows(cell, rms_s_error_px=2.5))  # a second write replaces the first
    assert [r["rms_s_error_px"] for r in pq.read_table(path).to_pylist()] == [2.5] * 3


def write_raw(path: Path, rows: list[dict], metadata: dict | None):
    t = pa.Table.from_pylist(rows)
    t = t.replace_schema_metadata(metadata)
    path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(t, path)


def test_which_cell_files_count_as_complete(tmp_path):
    c2, c1 = sweep.plan(spec(seeds=3, runs_per_task=2, estimators=["exact"], grid=None))  # seeds (0, 1) and (2,)
    path = tmp_path / "cells" / f"{c2.key}.parquet"
    assert not sweep.cell_is_complete(tmp_path, c2)  # no file
    sweep.write_cell(tmp_path, c2, fake_rows(c2))
    assert sweep.cell_is_complete(tmp_path, c2)
    good = path.read_bytes()
    path.write_bytes(good[: len(good) // 2])  # a partial file
    assert not sweep.cell_is_complete(tmp_path, c2)
    sweep.write_cell(tmp_path, c2, fake_rows(c2)[:1])  # the right key, one seed short
    assert not sweep.cell_is_complete(tmp_path, c2)
    rows = fake_rows(c2)
    write_raw(path, rows, {b"visloss_cell": c1.key.encode(), b"visloss_rows": b"2"})  # another cell's key
    assert not sweep.cell_is_complete(tmp_path, c2)
    write_raw(path, rows, {b"visloss_cell": c2.key.encode(), b"visloss_rows": b"3"})  # row count disagrees
    assert not sweep.cell_is_complete(tmp_path, c2)
    write_raw(path, rows, {b"visloss_cell": c2.key.encode()})  # no row count
    assert not sweep.cell_is_complete(tmp_path, c2)
    write_raw(path, rows, None)  # no metadata at all
    assert not sweep.cell_is_complete(tmp_path, c2)
    write_raw(path, rows, {b"visloss_cell": c2.key.encode(), b"visloss_rows": b"2"})  # no checksum
    assert sweep.cell_status(tmp_path, c2) == "checksum"
    sha = sweep.data_sha256(pa.Table.from_pylist(rows)).encode()
    write_raw(path, rows, {b"visloss_cell": c2.key.encode(), b"visloss_rows": b"2", b"visloss_sha256": sha})
    assert sweep.cell_is_complete(tmp_path, c2)  # written by another tool, with the checksum
    altered = [dict(r) for r in rows]
    altered[1]["rms_s_error_px"] = 0.0 + 1e-300  # one float changed, the file still reads back
    write_raw(path, altered, {b"visloss_cell": c2.key.encode(), b"visloss_rows": b"2", b"visloss_sha256": sha})
    assert sweep.cell_status(tmp_path, c2) == "checksum" and sweep.table(tmp_path).empty
    write_raw(path, rows, {b"visloss_cell": c2.key.encode(), b"visloss_rows": b"2", b"visloss_sha256": sha})
    shutil.copy(path, tmp_path / "cells" / f"{c1.key}.parquet")  # a 2-row file under a 1-seed cell's name
    assert not sweep.cell_is_complete(tmp_path, c1)


class CrashingOs:
    """`os` for the sweep module whose rename into ``cells/*.parquet`` dies (the temporary file is written)."""

    def __init__(self):
        self.crashed = []

    def __getattr__(self, name):
        return getattr(os, name)

    def replace(self, src, dst):
        if str(dst).endswith(".parquet"):
            assert Path(src).stat().st_size > 0  # the data is on disk under the temporary name
            self.crashed.append((Path(src), Path(dst)))
            raise OSError("power cut between write and rename")
        return os.replace(src, dst)


def test_a_crash_between_write_and_rename_leaves_no_readable_cell(tmp_path, client, monkeypatch):
    crashing = CrashingOs()
    monkeypatch.setattr(sweep_cells, "os", crashing)
    with pytest.raises(OSError, match="power cut"):
        sweep.run_sweep(ONE, tmp_path, client=client, progress=False)
    monkeypatch.undo()
    (cell,) = sweep.plan(ONE)
    [(tmp, final)] = crashing.crashed
    assert final == tmp_path / "cells" / f"{cell.key}.parquet" and tmp.parent == final.parent and tmp != final
    assert tmp.exists() and not final.exists()
    assert not sweep.cell_is_complete(tmp_path, cell) and sweep.table(tmp_path).empty
    assert not (tmp_path / "table.csv").exists()
    stats = sweep.run_sweep(ONE, tmp_path, client=client, progress=False)  # resume
    assert (stats.skipped, stats.computed) == (0, 1) and sweep.cell_is_complete(tmp_path, cell)
    assert [r["seed"] for r in read_cells(tmp_path)] == [0]


# --- a whole sweep, resumed, repaired ----------------------------------------------------------------

def test_a_sweep_writes_one_checked_file_per_cell(done):
    out, stats, wall = done
    cells = sweep.plan(SPEC)
    assert (stats.cells, stats.skipped, stats.computed, stats.runs) == (8, 0, 8, 12)
    assert 0 < stats.seconds <= wall and stats.runs_per_second == stats.runs / stats.seconds
    assert sorted(p.name for p in (out / "cells").iterdir()) == sorted(f"{c.key}.parquet" for c in cells)
    for c in cells:
        t = pq.read_table(out / "cells" / f"{c.key}.parquet")
        assert [r["seed"] for r in t.to_pylist()] == list(c.seeds)
        assert {(r["cell"], r["estimator"]) for r in t.to_pylist()} == {(c.key, c.estimator)}
        assert [r["camera.feature_noise_px"] for r in t.to_pylist()] == [dict(c.overrides)["camera.feature_noise_px"]] * len(c.seeds)
    assert json.loads((out / "spec.json").read_text()) == SPEC


def test_spec_json_and_the_manifest(done, tmp_path, client):
    out = done[0]
    text = (out / "spec.json").read_text()
    assert text.startswith('{\n  "estimators": [')  # sorted keys, indented
    sweep.run_sweep(dict(reversed(list(SPEC.items()))), tmp_path, client=client, progress=False, max_cells=0)
    assert (tmp_path / "spec.json").read_text() == text  # the same file whatever the order of the fields
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["spec"] == SPEC
    assert manifest["cells"] == [{"key": c.key, "estimator": c.estimator, "seeds": list(c.seeds),
                                  "overrides": [list(o) for o in c.overrides]} for c in sweep.plan(SPEC)]
    assert manifest["versions"]["python"] == platform.python_version()
    assert set(manifest["git"]) == {"commit", "dirty"}
    assert (out / "manifest.json").read_text().startswith('{\n  "command": [')  # provenance.manifest's order
    assert list(manifest) == ["command", "spec", "cells", "versions", "git"]
    assert (tmp_path / "manifest.json").is_file() and not (tmp_path / "cells").exists()  # nothing to run: no cell


def test_table_is_every_row_in_a_stable_order(done):
    out = done[0]
    rows = read_cells(out)
    expected = sorted(rows, key=lambda r: (r["estimator"], r["cell"], r["seed"]))
    df = sweep.table(out)
    assert list(df.index) == list(range(len(rows))) and list(df.columns) == list(rows[0])
    got = df.to_dict("records")
    assert len(got) == len(expected) and all(same(got[i][k], expected[i][k]) for i in range(len(got)) for k in expected[i])
    import pandas as pd

    csv = pd.read_csv(out / "table.csv")  # written once every cell was complete
    assert list(csv.columns) == list(df.columns) and len(csv) == len(df)
    assert csv["cell"].tolist() == df["cell"].tolist() and csv["seed"].tolist() == df["seed"].tolist()
    assert np.allclose(csv["rms_s_error_px"], df["rms_s_error_px"], rtol=1e-12, atol=0)


def test_table_skips_what_it_cannot_read(tmp_path):
    assert sweep.table(tmp_path).empty  # no cells folder
    (tmp_path / "cells").mkdir()
    assert sweep.table(tmp_path).empty
    c = sweep.plan(spec(seeds=1))[0]
    sweep.write_cell(tmp_path, c, fake_rows(c))
    (tmp_path / "cells" / "0-garbage.parquet").write_bytes(b"PAR1 not really")  # first in order: skipped, not the end
    (tmp_path / "cells" / f"{c.key}.tmp-1").write_bytes(b"half")
    df = sweep.table(tmp_path)
    assert df["cell"].tolist() == [c.key] and df["seed"].tolist() == [0]


def test_reruns_differ_only_in_timing():
    c = sweep.plan(ONE)[0]
    a, b = (sweep.run_cell(c.scenario, c.estimator, c.seeds, c.overrides, c.key)[0] for _ in range(2))
    assert {k for k in a if not same(a[k], b[k])} == set(sweep.TIMING_COLUMNS) == {"us_per_step"}


def test_resume_skips_finished_cells_and_writes_the_table_when_all_are_done(tmp_path, client, monkeypatch):
    first = sweep.run_sweep(SPEC, tmp_path, client=client, progress=False, max_cells=3)
    assert (first.cells, first.skipped, first.computed, first.runs) == (8, 0, 3, 5)  # batches of 2, 1, 2 seeds
    assert len(list((tmp_path / "cells").glob("*.parquet"))) == 3 and not (tmp_path / "table.csv").exists()
    before = {p.name: p.stat().st_mtime_ns for p in (tmp_path / "cells").glob("*.parquet")}
    rest = sweep.run_sweep(SPEC, tmp_path, client=client, progress=False)
    assert (rest.skipped, rest.computed, rest.runs) == (3, 5, 7)
    assert {p: m for p, m in before.items()} == {p.name: p.stat().st_mtime_ns for p in (tmp_path / "cells").glob("*.parquet")
                                                 if p.name in before}  # not rewritten
    with open(tmp_path / "table.csv") as fh:  # the table of the runs, once every cell is there; no index column
        header = fh.readline().strip().split(",")
    assert header == pq.read_schema(next((tmp_path / "cells").glob("*.parquet"))).names
    monkeypatch.setattr(dd, "LocalCluster", NoCluster)
    again = sweep.run_sweep(SPEC, tmp_path, progress=False)  # everything on disk: no cluster is started
    assert (again.skipped, again.computed, again.runs) == (8, 0, 0)


def test_one_missing_cell_is_not_all_complete(done, tmp_path, client, monkeypatch):
    out = copy_of(done, tmp_path)
    victim = sweep.plan(SPEC)[5]
    (out / "cells" / f"{victim.key}.parquet").unlink()
    (out / "table.csv").unlink()
    stats = sweep.run_sweep(SPEC, out, client=client, progress=False, max_cells=0)
    assert (stats.skipped, stats.computed) == (7, 0)
    assert not (out / "table.csv").exists()  # 7 of 8 cells: no table yet
    monkeypatch.setattr(dd, "LocalCluster", NoCluster)
    with pytest.raises(AssertionError, match="a cluster was started"):  # the missing cell needs a cluster
        sweep.run_sweep(SPEC, out, progress=False)
    monkeypatch.undo()
    stats = sweep.run_sweep(SPEC, out, client=client, progress=False)
    assert (stats.skipped, stats.computed, stats.runs) == (7, 1, len(victim.seeds))
    assert (out / "table.csv").is_file()


def test_a_cell_under_another_cells_name_is_recomputed(done, tmp_path, client):
    out = copy_of(done, tmp_path)
    cells = sweep.plan(SPEC)
    a, b = cells[0], cells[4]  # the same seeds (0, 1) and estimator, another noise level
    assert a.seeds == b.seeds and a.estimator == b.estimator and a.key != b.key
    shutil.copy(out / "cells" / f"{a.key}.parquet", out / "cells" / f"{b.key}.parquet")
    stats = sweep.run_sweep(SPEC, out, client=client, progress=False)
    assert (stats.skipped, stats.computed) == (7, 1)
    rows = pq.read_table(out / "cells" / f"{b.key}.parquet").to_pylist()
    assert {r["cell"] for r in rows} == {b.key} and {r["camera.feature_noise_px"] for r in rows} == {1.0}


def test_a_cell_with_a_seed_missing_is_recomputed(done, tmp_path, client):
    out = copy_of(done, tmp_path)
    c = sweep.plan(SPEC)[0]
    rows = pq.read_table(out / "cells" / f"{c.key}.parquet").to_pylist()
    sweep.write_cell(out, c, rows[:1])  # its own key and a row count that matches the file: one seed short
    stats = sweep.run_sweep(SPEC, out, client=client, progress=False)
    assert (stats.skipped, stats.computed, stats.runs) == (7, 1, 2)
    assert [r["seed"] for r in pq.read_table(out / "cells" / f"{c.key}.parquet").to_pylist()] == [0, 1]


def test_seed_base_shifts_the_seeds_the_runs_use(done, tmp_path, client):
    shifted = spec(seed_base=1, seeds=3, runs_per_task=2, estimators=["euler"])
    stats = sweep.run_sweep(shifted, tmp_path, client=client, progress=False)
    assert stats.runs == 6
    rows = read_cells(tmp_path)
    by_noise = {}
    for r in rows:
        by_noise.setdefault(r["camera.feature_noise_px"], []).append(r["seed"])
    assert {k: sorted(v) for k, v in by_noise.items()} == {0.5: [1, 2, 3], 1.0: [1, 2, 3]}
    # seeds 1 and 2 ran in other batches in `done` (seeds 0-1, 2): same seed, same numbers; another seed differs
    base = {(r["camera.feature_noise_px"], r["seed"]): r for r in read_cells(done[0]) if r["estimator"] == "euler"}
    for r in rows:
        key = (r["camera.feature_noise_px"], r["seed"])
        if key in base:
            assert numbers(r) | {"cell": None} == numbers(base[key]) | {"cell": None}
    assert rows and all(r["rms_s_error_px"] != base[(r["camera.feature_noise_px"], 0)]["rms_s_error_px"] for r in rows)


def flaky(fails: int, log: Path):
    """`run_cell` that raises on its first ``fails`` attempts (counted in ``log``: the task is serialized)."""
    real = sweep.run_cell

    def run_cell(scenario_doc, estimator, seeds, overrides, key):
        with open(log, "a") as fh:
            fh.write(f"{key} {dd.get_worker().get_current_task()}\n")
        attempt = open(log).read().split().count(key)  # one line an attempt: "cell key, task key"
        if attempt <= fails:
            raise RuntimeError(f"flaky worker, attempt {attempt}")
        return real(scenario_doc, estimator, seeds, overrides, key)

    return run_cell


def test_a_task_that_fails_is_retried_three_times(tmp_path, client, monkeypatch):
    monkeypatch.setattr(sweep, "run_cell", flaky(3, tmp_path / "log-a"))
    stats = sweep.run_sweep(ONE, tmp_path / "a", client=client, progress=False)
    (cell,) = sweep.plan(ONE)
    assert stats.computed == 1 and sweep.cell_is_complete(tmp_path / "a", cell)
    assert (tmp_path / "log-a").read_text().split("\n") == [f"{cell.key} cell-{cell.key}"] * 4 + [""]  # the task is
    # named by its cell: "Compute Failed  Key: cell-<hash>" in a worker's log says which cell failed
    monkeypatch.setattr(sweep, "run_cell", flaky(4, tmp_path / "log-b"))
    with pytest.raises(RuntimeError, match="attempt 4"):  # a deterministic error is not retried forever
        sweep.run_sweep(ONE, tmp_path / "b", client=client, progress=False)
    assert (tmp_path / "log-b").read_text().split("\n") == [f"{cell.key} cell-{cell.key}"] * 4 + [""]
    assert not list((tmp_path / "b" / "cells").glob("*.parquet"))


class RecordingCluster(dd.LocalCluster):
    """`LocalCluster` as the sweep asks for it (arguments recorded), run in-process to stay fast."""

    made: list = []
    instances: list = []

    def __init__(self, **kw):
        RecordingCluster.made.append(kw)
        RecordingCluster.instances.append(self)
        self.was_closed = False
        super().__init__(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None)

    def close(self, *a, **kw):
        self.was_closed = True
        return super().close(*a, **kw)


class RecordingClient(dd.Client):
    made: list = []

    def __init__(self, *a, **kw):
        RecordingClient.made.append(self)
        self.args, self.was_closed = a, False
        super().__init__(*a, **kw)

    def close(self, *a, **kw):
        self.was_closed = True
        return super().close(*a, **kw)


class CpuCountOs:
    def __init__(self, n):
        self.n = n

    def __getattr__(self, name):
        return getattr(os, name)

    def cpu_count(self):
        return self.n


@pytest.mark.parametrize("workers, cpus, n", [(3, 5, 3), (None, 5, 5), (None, None, 1)])
def test_its_own_cluster_one_thread_a_worker_closed_after(tmp_path, monkeypatch, workers, cpus, n):
    RecordingCluster.made, RecordingCluster.instances, RecordingClient.made = [], [], []
    monkeypatch.setattr(dd, "LocalCluster", RecordingCluster)
    monkeypatch.setattr(dd, "Client", RecordingClient)
    monkeypatch.setattr(runner, "os", CpuCountOs(cpus))
    stats = sweep.run_sweep(ONE, tmp_path, workers=workers, progress=False)
    assert stats.computed == 1
    assert RecordingCluster.made == [{"n_workers": n, "threads_per_worker": 1, "processes": True, "dashboard_address": None}]
    (c,) = RecordingClient.made
    (cluster,) = RecordingCluster.instances
    assert c.args == (cluster,)  # the client of that cluster
    assert c.was_closed and c.status == "closed" and cluster.was_closed


def test_a_scheduler_address(tmp_path, client, monkeypatch):
    RecordingClient.made = []
    monkeypatch.setattr(dd, "LocalCluster", NoCluster)
    monkeypatch.setattr(dd, "Client", RecordingClient)
    stats = sweep.run_sweep(ONE, tmp_path, scheduler=client.scheduler.address, progress=False)
    assert stats.computed == 1 and sweep.cell_is_complete(tmp_path, sweep.plan(ONE)[0])
    (c,) = RecordingClient.made
    assert c.args == (client.scheduler.address,) and c.was_closed  # the sweep's own client is closed


def test_a_given_client_is_used_and_left_open(tmp_path, client, monkeypatch):
    monkeypatch.setattr(dd, "LocalCluster", NoCluster)
    monkeypatch.setattr(dd, "Client", NoCluster)
    sweep.run_sweep(ONE, tmp_path, client=client, progress=False)
    assert client.status == "running"


def test_the_progress_bar(tmp_path, client, capsys):
    sweep.run_sweep(spec(seeds=2, runs_per_task=1, estimators=["exact"], grid=ONE["grid"]), tmp_path, client=client)
    err = capsys.readouterr().err
    assert re.search(r"sweep: 100%.*\b2/2 \[.*cell/s\]", err.replace("\r", "\n").splitlines()[-1])
    sweep.run_sweep(ONE, tmp_path / "quiet", client=client, progress=False)
    assert capsys.readouterr().err == ""


def test_runs_per_second():
    assert sweep.SweepStats(2, 0, 2, 6, 2.0).runs_per_second == 3.0
    assert math.isnan(sweep.SweepStats(0, 0, 0, 0, 0.0).runs_per_second)


# --- the report, recomputed from the cell files ------------------------------------------------------

def percentile(values, q):
    """numpy's default ('linear') percentile, by hand."""
    v = sorted(values)
    pos = q / 100 * (len(v) - 1)
    lo = math.floor(pos)
    hi = min(lo + 1, len(v) - 1)
    return v[lo] + (pos - lo) * (v[hi] - v[lo])


def expected_aggregate(out: Path, params: list[str]) -> dict:
    groups = {}
    for r in read_cells(out):
        key = (r["estimator"], *(r.get(p) for p in params))
        key = tuple("nan" if k is None or (isinstance(k, float) and math.isnan(k)) else k for k in key)
        groups.setdefault(key, []).append(r)
    agg = {}
    for key, rs in groups.items():
        rms = [r["rms_s_error_px"] for r in rs if not math.isnan(r["rms_s_error_px"])]
        agg[key] = {"runs": len(rs), "success_rate": sum(bool(r["success"]) for r in rs) / len(rs),
                    "median_rms_s_error_px": statistics.median(rms),
                    "p5_rms_s_error_px": percentile(rms, 5), "p95_rms_s_error_px": percentile(rms, 95),
                    "median_max_s_error_px": statistics.median(r["max_s_error_px"] for r in rs),
                    "median_loss_duration_s": statistics.median(r["loss_duration_s"] for r in rs)}
    return agg


def read_aggregate(out: Path, params: list[str]) -> dict:
    import csv

    got = {}
    with open(out / "aggregate.csv") as fh:
        reader = csv.DictReader(fh)
        assert reader.fieldnames == ["estimator", *params, "runs", "success_rate", "median_rms_s_error_px",
                                     "p5_rms_s_error_px", "p95_rms_s_error_px", "median_max_s_error_px",
                                     "median_loss_duration_s"]
        for row in reader:
            key = (row["estimator"], *(float(row[p]) if row[p] else "nan" for p in params))
            got[key] = {k: float(v) for k, v in row.items() if k not in ("estimator", *params)}
    return got


def assert_same_aggregate(got: dict, expected: dict):
    assert set(got) == set(expected)
    for key in expected:
        for k, v in expected[key].items():
            assert got[key][k] == pytest.approx(v, rel=1e-12, abs=0), (key, k)


class Figures:
    """In place of `save_figure`: keeps what each figure shows, writes nothing."""

    def __init__(self):
        self.figs = {}

    def __call__(self, fig, out, stem):
        ax, ax2 = fig.axes
        self.figs[stem] = {
            "side_by_side": ax2.get_position().x0 > ax.get_position().x1 and ax2.get_position().y0 == ax.get_position().y0,
            "size": tuple(fig.get_size_inches()),
            "lines": {ln.get_label(): (list(ln.get_xdata()), list(ln.get_ydata()), ln.get_color(), ln.get_marker(),
                                       ln.get_linestyle()) for ln in ax.get_lines()},
            "bands": [(c.get_paths()[0].vertices.copy(), tuple(c.get_facecolor()[0]), c.get_alpha()) for c in ax.collections],
            "success": {ln.get_label(): (list(ln.get_xdata()), list(ln.get_ydata())) for ln in ax2.get_lines()},
            "success_style": {(ln.get_marker(), ln.get_linestyle()) for ln in ax2.get_lines()},
            "yscale": (ax.get_yscale(), ax2.get_yscale()),
            "labels": (ax.get_xlabel(), ax.get_ylabel(), ax2.get_xlabel(), ax2.get_ylabel()),
            "ylim2": ax2.get_ylim(),
            "texts": [t.get_text() for t in ax2.texts],
            "legend": ([t.get_text() for t in ax.get_legend().get_texts()], ax.get_legend().get_texts()[0].get_fontsize()),
            "grid": [(a.xaxis.get_gridlines()[0].get_visible(), a.yaxis.get_gridlines()[0].get_visible(),
                      a.xaxis.get_gridlines()[0].get_alpha()) for a in (ax, ax2)],
        }
        import matplotlib.pyplot as plt

        plt.close(fig)
        return [Path(out) / f"{stem}.png", Path(out) / f"{stem}.pdf"]


@pytest.fixture
def figures(monkeypatch):
    import experiments.plots.style

    rec = Figures()
    monkeypatch.setattr(experiments.plots.style, "save_figure", rec)
    return rec


def test_the_report_recomputed_from_the_cells(done, tmp_path, figures):
    out = copy_of(done, tmp_path)
    paths = sweep.report(out)
    assert paths[:2] == [out / "aggregate.csv", out / "table.csv"]
    stems = ["sweep_loss_duration_s", "sweep_camera_feature_noise_px", "sweep_failures_0_length_steps",
             "sweep_failures_0_start_step"]
    assert paths[2:] == [out / f"{s}.{e}" for s in stems for e in ("png", "pdf")] and list(figures.figs) == stems
    expected = expected_aggregate(out, GRID_PARAMS)
    assert len(expected) == 4 and {v["runs"] for v in expected.values()} == {3}  # two cells (2 + 1 seeds) a group
    assert_same_aggregate(read_aggregate(out, GRID_PARAMS), expected)
    import pandas as pd

    order = sorted((r["estimator"], r["cell"], r["seed"]) for r in read_cells(out))
    assert list(pd.read_csv(out / "table.csv")[["estimator", "cell", "seed"]].itertuples(index=False, name=None)) == order
    fig = figures.figs["sweep_camera_feature_noise_px"]
    for est in ("euler", "exact"):
        x, y, *_ = fig["lines"][est]
        assert x == [0.5, 1.0]
        assert y == pytest.approx([max(expected[(est, n, 10.0, 5.0)]["median_rms_s_error_px"], 1e-16) for n in x], rel=1e-12)


def write_fake_sweep(out: Path, the_spec: dict, values) -> None:
    """Cells of ``the_spec`` with rows whose numbers are ``values(cell, seed) -> dict``."""
    (out / "cells").mkdir(parents=True, exist_ok=True)
    (out / "spec.json").write_text(json.dumps(the_spec))
    for cell in sweep.plan(the_spec):
        rows = fake_rows(cell)
        for r in rows:
            r.update(values(cell, r["seed"]))
        sweep.write_cell(out, cell, rows)


FAKE = {"name": "fake", "scenario": "paper-sim", "estimators": ["exact", "euler"], "seeds": 5, "runs_per_task": 5,
        "grid": {"camera.feature_noise_px": [0.5, 1.0]}}


def fake_values(cell, seed):
    noise = dict(cell.overrides)["camera.feature_noise_px"]
    exact = cell.estimator == "exact"
    return {"rms_s_error_px": 0.0 if exact else noise * [1.0, 2.0, 4.0, 8.0, float("nan")][seed],
            "max_s_error_px": 0.0 if exact else noise * (10 + seed),
            "success": exact or seed < 2,
            # durations that differ by float noise share a bin; 0.25 s and 0.5 s do not
            "loss_duration_s": [0.25, 0.25 + 4e-7, 0.5, 0.5, 0.5][seed]}


def test_the_figures_show_the_cells(tmp_path, figures):
    write_fake_sweep(tmp_path, FAKE, fake_values)
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # nothing to warn about (matplotlib warns of contradictory arguments)
        sweep.report(tmp_path)
    assert list(figures.figs) == ["sweep_loss_duration_s", "sweep_camera_feature_noise_px"]
    # against the occlusion duration, one line per estimator and noise level (pooled, they made one band
    # from round-off to pixels); against the noise, one per estimator
    by_level = [f"{e}, feature_noise_px = {n}" for e in ("euler", "exact") for n in ("0.5", "1")]
    for stem, fig in figures.figs.items():
        loss_axis = stem == "sweep_loss_duration_s"
        assert fig["size"] == (11.0, 4.8) and fig["yscale"] == ("log", "linear") and fig["ylim2"] == (-0.05, 1.05)
        assert fig["side_by_side"] and fig["success_style"] == ({("o", "-"), ("o", "--")} if loss_axis else {("o", "-")})
        xlabel = "occlusion duration [s]" if loss_axis else "camera.feature_noise_px"
        assert fig["labels"] == (xlabel, "RMS ||s - s~|| in the loss [px] (median, 5-95 %)", xlabel, "success rate")
        assert fig["legend"] == ((by_level if loss_axis else ["euler", "exact"]), 8.0)
        assert fig["grid"] == [(True, True, 0.3), (True, True, 0.3)]
        for label, (x, y, color, marker, style) in fig["lines"].items():
            assert (marker, style) == ("o", "--" if label.endswith("= 1") else "-")
            assert color == estimator_color(label.split(",")[0])  # each estimator its colour in every figure
        assert len(fig["bands"]) == (4 if loss_axis else 2)
        for (verts, face, alpha), (x, y, color, *_) in zip(fig["bands"], fig["lines"].values()):
            import matplotlib.colors as mc

            assert face[:3] == pytest.approx(mc.to_rgb(color)) and alpha == 0.15
    noise = figures.figs["sweep_camera_feature_noise_px"]
    assert noise["lines"]["exact"][:2] == ([0.5, 1.0], [1e-16, 1e-16])  # zero error, floored for the log axis
    x, y = noise["lines"]["euler"][:2]
    assert x == [0.5, 1.0] and y == pytest.approx([0.5 * 3.0, 1.0 * 3.0])  # median of 1, 2, 4, 8 (NaN left out)
    assert noise["success"] == {"euler": ([0.5, 1.0], [0.4, 0.4]), "exact": ([0.5, 1.0], [1.0, 1.0])}
    verts = figures.figs["sweep_camera_feature_noise_px"]["bands"][0][0]  # euler: 5 % and 95 % of 1, 2, 4, 8
    lo, hi = [percentile([1, 2, 4, 8], 5) * n for n in (0.5, 1.0)], [percentile([1, 2, 4, 8], 95) * n for n in (0.5, 1.0)]
    assert set(map(tuple, np.round(verts, 12))) == {(x, round(v, 12)) for x, v in
                                                     [(0.5, lo[0]), (1.0, lo[1]), (0.5, hi[0]), (1.0, hi[1])]}
    verts = figures.figs["sweep_camera_feature_noise_px"]["bands"][1][0]  # exact: all zero, floored like the line
    assert set(map(tuple, verts)) == {(0.5, 1e-16), (1.0, 1e-16)}
    loss = figures.figs["sweep_loss_duration_s"]
    for noise, label in ((0.5, by_level[0]), (1.0, by_level[1])):
        x, y = loss["lines"][label][:2]
        assert x == [0.25, 0.5]  # two bins, not three
        assert y == pytest.approx([noise * statistics.median([1.0, 2.0]), noise * statistics.median([4.0, 8.0])])
        assert loss["success"][label] == ([0.25, 0.5], [1.0, 0.0])


def test_the_report_of_explicit_cells_keeps_the_missing_values(tmp_path, figures):
    the_spec = {"name": "cells", "scenario": "paper-sim", "estimators": ["exact"], "seeds": 2,
                "cells": [{"failures.0.length_steps": 12}, {"camera.feature_noise_px": 1.0}]}
    write_fake_sweep(tmp_path, the_spec, lambda c, s: {"rms_s_error_px": 1.0 + s + len(c.overrides[0][0]),
                                                        "max_s_error_px": float(s)})
    sweep.report(tmp_path)
    params = ["camera.feature_noise_px", "failures.0.length_steps"]  # sorted, from every cell
    expected = expected_aggregate(tmp_path, params)
    assert set(expected) == {("exact", 1.0, "nan"), ("exact", "nan", 12.0)}
    assert_same_aggregate(read_aggregate(tmp_path, params), expected)
    assert list(figures.figs) == ["sweep_loss_duration_s", "sweep_camera_feature_noise_px", "sweep_failures_0_length_steps"]


def test_the_report_of_a_sweep_without_parameters(tmp_path, figures):
    the_spec = {"name": "plain", "scenario": "paper-sim", "estimators": ["exact", "euler"], "seeds": 3}
    write_fake_sweep(tmp_path, the_spec, lambda c, s: {"rms_s_error_px": float(s), "success": s == 0})
    assert not (tmp_path / "table.csv").exists()
    sweep.report(tmp_path)
    import csv

    with open(tmp_path / "table.csv") as fh:  # the report writes the table too: the runs, no index column
        table = list(csv.DictReader(fh))
    rows = read_cells(tmp_path)
    assert list(table[0]) == list(rows[0])
    assert [(r["estimator"], r["cell"], int(r["seed"])) for r in table] == sorted(
        (r["estimator"], r["cell"], r["seed"]) for r in rows)
    assert_same_aggregate(read_aggregate(tmp_path, []), expected_aggregate(tmp_path, []))
    assert list(figures.figs) == ["sweep_loss_duration_s"]


def alter_one_float(path: Path) -> None:
    """Rewrite a cell file with one number changed and its metadata (key, row count, checksum) kept."""
    t = pq.read_table(path)
    rows = t.to_pylist()
    rows[0]["rms_s_error_px"] = rows[0]["rms_s_error_px"] * (1 + 1e-9) + 1e-12
    pq.write_table(pa.Table.from_pylist(rows).replace_schema_metadata(t.schema.metadata), path)


def test_an_altered_but_readable_cell_is_found_and_recomputed(done, tmp_path, client, capsys):
    out = copy_of(done, tmp_path)
    victim = sweep.plan(SPEC)[2]
    original = read_cells(done[0])
    alter_one_float(out / "cells" / f"{victim.key}.parquet")
    assert pq.read_table(out / "cells" / f"{victim.key}.parquet").num_rows == len(victim.seeds)  # still reads back
    assert sweep.cell_status(out, victim) == "checksum"
    with pytest.raises(sweep.SweepError, match=rf"^1 of 8 cells in .* fail their check: {victim.key} \(its data do "
                                               r"not match its checksum\); rerun the sweep .* --allow-partial"):
        sweep.report(out)
    stats = sweep.run_sweep(SPEC, out, client=client, progress=False)
    assert (stats.skipped, stats.computed) == (7, 1) and stats.repaired == ((victim.key, "checksum"),)
    assert sweep.cell_is_complete(out, victim)
    assert [numbers(r) for r in read_cells(out)] == [numbers(r) for r in original]  # recomputed: the same numbers


def test_a_partial_report_never_replaces_the_complete_one(done, tmp_path, figures):
    out = copy_of(done, tmp_path)
    sweep.report(out)
    complete = {name: (out / name).read_bytes() for name in ("table.csv", "aggregate.csv")}
    cells = sweep.plan(SPEC)
    (out / "cells" / f"{cells[0].key}.parquet").unlink()
    alter_one_float(out / "cells" / f"{cells[3].key}.parquet")
    with pytest.raises(sweep.SweepError, match=rf"^2 of 8 cells .*: {cells[0].key} \(no file\); {cells[3].key} "):
        sweep.report(out)
    paths = sweep.report(out, allow_partial=True)
    assert paths[:2] == [out / "partial" / "aggregate.csv", out / "partial" / "table.csv"]
    assert all(p.parent == out / "partial" for p in paths)
    assert {name: (out / name).read_bytes() for name in complete} == complete  # untouched
    import pandas as pd

    partial = pd.read_csv(out / "partial" / "table.csv")
    assert set(partial["cell"]) == {c.key for c in cells[1:] if c is not cells[3]}
    assert len(partial) == sum(len(c.seeds) for c in cells) - len(cells[0].seeds) - len(cells[3].seeds)


def test_the_command_line_report_refuses_a_partial_sweep(done, tmp_path, capsys):
    from experiments import cli as visloss_cli

    out = copy_of(done, tmp_path)
    victim = sweep.plan(SPEC)[1]
    (out / "cells" / f"{victim.key}.parquet").unlink()
    assert visloss_cli.main(["sweep", "report", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("visloss: error: 1 of 8 cells") and victim.key in err and len(err.splitlines()) == 1
    assert visloss_cli.main(["sweep", "report", str(out), "--allow-partial"]) == 0
    printed = capsys.readouterr().out
    assert f"a partial report (some cells missing or failing their check): written to {out}/partial/" in printed
    assert (out / "partial" / "table.csv").is_file()


def test_runs_cut_short_are_counted_and_said():
    import pandas as pd

    df = pd.DataFrame({"success": [True, False, False, False], "steps": [90, 100, 99, 100], "max_steps": [100] * 4})
    assert sweep.cut_short(df) == 2  # a failure before max_steps is the run's own
    assert sweep.cut_short(df.drop(columns="max_steps")) == 0


def test_the_report_says_when_runs_were_cut_short(tmp_path, figures, capsys):
    the_spec = {"name": "short", "scenario": "paper-sim", "estimators": ["exact"], "seeds": 2, "max_steps": 30}
    write_fake_sweep(tmp_path, the_spec, lambda c, s: {"steps": 30, "max_steps": 30, "success": False})
    assert sweep.main(cli("report", str(tmp_path))) == 0
    assert "note: 2 runs stopped at max_steps before reaching the goal (success = False)" in capsys.readouterr().out
    assert figures.figs["sweep_loss_duration_s"]["texts"] == ["2 of 2 runs stopped at max_steps\nbefore reaching the goal"]


def test_a_report_needs_cells(tmp_path):
    (tmp_path / "spec.json").write_text(json.dumps(SPEC))
    with pytest.raises(sweep.SweepError, match="no finished cells"):
        sweep.report(tmp_path)


# --- the command line --------------------------------------------------------------------------------

def cli(*words, out=None, scheduler=None, workers=None, no_progress=True):
    """``visloss sweep WORDS ...`` as the command line parses it."""
    from experiments import cli as visloss_cli

    argv = ["sweep", *words]
    for flag, value in (("--out", out), ("--scheduler", scheduler), ("--workers", workers)):
        if value is not None:
            argv += [flag, str(value)]
    return visloss_cli.build_parser(argv).parse_args(argv + (["--no-progress"] if no_progress else []))


def test_the_command_line(tmp_path, client, capsys, monkeypatch, figures):
    (tmp_path / "one.toml").write_text('name = "one"\nscenario = "paper-sim"\nestimators = ["exact"]\nseeds = 1\n'
                                       'max_steps = 20\n[grid]\n"failures.0.start_step" = [5]\n')
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(dd, "LocalCluster", NoCluster)  # --scheduler: that scheduler, no cluster of its own
    assert sweep.main(cli("one.toml", scheduler=client.scheduler.address)) == 0
    out = capsys.readouterr()
    assert re.fullmatch(r"1 cells: 0 already on disk, 1 computed \(1 runs\) in \d+\.\d s = \d+\.\d\d runs/s\n"
                        r"wrote results/sweep-one/ \(cells/, table\.csv, spec\.json, manifest\.json\); "
                        r"`visloss sweep report results/sweep-one` draws it\n", out.out)
    assert out.err == ""  # --no-progress
    assert sweep.main(cli("one.toml", out="elsewhere", scheduler=client.scheduler.address)) == 0
    assert capsys.readouterr().out.startswith("1 cells: 0 already on disk, 1 computed")
    assert len(list(Path("elsewhere/cells").glob("*.parquet"))) == 1
    assert sweep.main(cli("report", "elsewhere")) == 0
    printed = capsys.readouterr().out.splitlines()
    assert printed[:2] == ["elsewhere/aggregate.csv", "elsewhere/table.csv"] and len(printed) == 7
    assert printed[-1] == "note: 1 runs stopped at max_steps before reaching the goal (success = False)"  # 20 steps
    for words in (("report",), ("report", "a", "b"), ("a.toml", "b.toml")):
        with pytest.raises(sweep.SweepError, match=r"usage: visloss sweep SPEC\.toml\|NAME"):  # before anything runs
            sweep.main(cli(*words))
    RecordingCluster.made, RecordingCluster.instances = [], []
    monkeypatch.setattr(dd, "LocalCluster", RecordingCluster)
    assert sweep.main(cli("one.toml", out="own", workers=3)) == 0  # --workers: the size of its own cluster
    assert [kw["n_workers"] for kw in RecordingCluster.made] == [3]


def test_the_command_line_draws_a_progress_bar_unless_told_not_to(tmp_path, client, capsys, monkeypatch):
    (tmp_path / "one.toml").write_text('name = "one"\nscenario = "paper-sim"\nestimators = ["exact"]\nseeds = 1\n'
                                       'max_steps = 20\n')
    sweep.main(cli(str(tmp_path / "one.toml"), out=str(tmp_path / "o"), scheduler=client.scheduler.address,
                   no_progress=False))
    assert "sweep: 100%" in capsys.readouterr().err


# --- a worker process that dies mid-task ---------------------------------------------------------------

def test_a_worker_killed_mid_task_is_replaced_and_the_sweep_completes(tmp_path):
    """One worker process; the task kills it on its first attempt; the nanny restarts it, the task reruns."""
    marker = tmp_path / "attempts"
    real = sweep.run_cell

    def dies_once(scenario_doc, estimator, seeds, overrides, key):  # a local function: pickled by value
        import os as _os

        with open(marker, "a") as fh:
            fh.write(f"{_os.getpid()}\n")
        if len(open(marker).read().split()) == 1:
            _os._exit(1)  # the worker process dies mid-task, nothing cleaned up
        return real(scenario_doc, estimator, seeds, overrides, key)

    cluster = dd.LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None)
    c = dd.Client(cluster)
    try:
        sweep_run_cell, sweep.run_cell = sweep.run_cell, dies_once
        try:
            stats = sweep.run_sweep(ONE, tmp_path / "out", client=c, progress=False)
        finally:
            sweep.run_cell = sweep_run_cell
    finally:
        c.close()
        cluster.close()
    pids = marker.read_text().split()
    assert len(pids) == 2 and pids[0] != pids[1]  # the task ran again, in a new worker process
    assert (stats.computed, stats.runs) == (1, 1)
    (cell,) = sweep.plan(ONE)
    assert sweep.cell_is_complete(tmp_path / "out", cell) and [r["seed"] for r in read_cells(tmp_path / "out")] == [0]


# --- the checksum and the statuses, pinned ---------------------------------------------------------------

def test_the_checksum_is_sha256_of_the_rows_as_canonical_json():
    rows = [{"b": 1.5, "a": "x", "c": None, "d": True, "e": float("nan")}, {"b": -0.0, "a": "y", "c": 2, "d": False,
                                                                           "e": 1e-300}]
    t = pa.Table.from_pylist(rows)
    # written out by hand: sorted keys, no spaces, NaN as JSON's NaN token, floats by repr
    text = ('[{"a":"x","b":1.5,"c":null,"d":true,"e":NaN},'
            '{"a":"y","b":-0.0,"c":2,"d":false,"e":1e-300}]')
    assert sweep.data_sha256(t) == hashlib.sha256(text.encode()).hexdigest()
    shuffled = pa.Table.from_pylist([{k: r[k] for k in ("e", "d", "c", "b", "a")} for r in rows])
    assert sweep.data_sha256(shuffled) == sweep.data_sha256(t)  # the column order does not matter
    assert sweep.data_sha256(pa.Table.from_pylist(rows[::-1])) != sweep.data_sha256(t)  # the row order does


def test_each_status_by_name(tmp_path):
    (c,) = sweep.plan(spec(seeds=2, runs_per_task=2, estimators=["exact"], grid=None))
    path = tmp_path / "cells" / f"{c.key}.parquet"
    assert sweep.cell_status(tmp_path, c) == "missing"
    path.parent.mkdir(parents=True)
    path.write_bytes(b"not parquet")
    assert sweep.cell_status(tmp_path, c) == "unreadable"
    rows = fake_rows(c)
    sha = sweep.data_sha256(pa.Table.from_pylist(rows)).encode()
    write_raw(path, rows, {b"visloss_cell": b"another", b"visloss_rows": b"2", b"visloss_sha256": sha})
    assert sweep.cell_status(tmp_path, c) == "foreign"
    write_raw(path, rows, {b"visloss_cell": c.key.encode(), b"visloss_sha256": sha})  # no row count
    assert sweep.cell_status(tmp_path, c) == "rows"
    write_raw(path, rows[:1], {b"visloss_cell": c.key.encode(), b"visloss_rows": b"1",
                               b"visloss_sha256": sweep.data_sha256(pa.Table.from_pylist(rows[:1])).encode()})
    assert sweep.cell_status(tmp_path, c) == "rows"  # its own count, one seed short
    write_raw(path, rows, {b"visloss_cell": c.key.encode(), b"visloss_rows": b"2", b"visloss_sha256": sha})
    assert sweep.cell_status(tmp_path, c) == "ok"
    assert set(sweep.PROBLEMS) == {"missing", "unreadable", "foreign", "rows", "checksum"}
    t = pq.read_table(sweep.write_cell(tmp_path, c, rows))
    assert t.schema.metadata[b"visloss_sha256"] == sweep.data_sha256(t).encode()  # written with the file's own data
    assert t.schema.metadata[b"visloss_rows"] == b"2" and t.schema.metadata[b"visloss_cell"] == c.key.encode()


def test_table_without_cells_reads_each_file_by_its_own_metadata(tmp_path):
    a, b = sweep.plan(spec(seeds=1, estimators=["exact"]))[:2]
    sweep.write_cell(tmp_path, a, fake_rows(a))
    sweep.write_cell(tmp_path, b, fake_rows(b))
    assert sorted(sweep.table(tmp_path)["cell"]) == sorted([a.key, b.key])
    alter_one_float(tmp_path / "cells" / f"{b.key}.parquet")
    assert sweep.table(tmp_path)["cell"].tolist() == [a.key]  # the altered file is left out
    assert sweep.table(tmp_path, [b]).empty and sweep.table(tmp_path, [a])["cell"].tolist() == [a.key]
    t = pq.read_table(tmp_path / "cells" / f"{a.key}.parquet")
    write_raw(tmp_path / "cells" / f"{a.key}.parquet", t.to_pylist(), None)  # no metadata at all
    assert sweep.table(tmp_path).empty


def test_the_refusal_names_four_cells_then_says_there_are_more(tmp_path):
    the_spec = {"name": "five", "scenario": "paper-sim", "estimators": ["exact"], "seeds": 6, "runs_per_task": 1}
    write_fake_sweep(tmp_path, the_spec, lambda c, s: {})
    cells = sweep.plan(the_spec)
    for c in cells[:5]:
        (tmp_path / "cells" / f"{c.key}.parquet").unlink()
    with pytest.raises(sweep.SweepError) as info:
        sweep.report(tmp_path)
    msg = str(info.value)
    assert msg.startswith("5 of 6 cells in ") and msg.count("(no file)") == 4 and "(no file); ...; rerun" in msg
    assert all(c.key in msg for c in cells[:4]) and cells[4].key not in msg


def test_the_report_reads_the_scenario_as_run(tmp_path, client):
    """The spec names a scenario file; editing (or moving) it after the sweep made the report plan other cells
    and answer "no finished cells". The sweep keeps the scenario as run (scenario.json) and reports from it."""
    src = tmp_path / "mine.toml"
    src.write_text((scenarios.SCENARIO_DIR / "paper-sim.toml").read_text())
    mine = {**ONE, "scenario": str(src)}
    out = tmp_path / "out"
    sweep.run_sweep(mine, out, client=client, progress=False)
    first = pd.read_csv(sweep.report(out)[1])
    src.write_text(src.read_text().replace("seed = 0", "seed = 5"))  # another scenario now
    assert sweep.plan(mine)[0].key != sweep.plan(mine, provenance.read_json(out / "scenario.json"))[0].key
    again = pd.read_csv(sweep.report(out)[1])
    pd.testing.assert_frame_equal(first, again)
    src.unlink()  # moved away
    pd.testing.assert_frame_equal(first, pd.read_csv(sweep.report(out)[1]))


def test_another_spec_in_the_same_folder_leaves_no_stale_report(done, tmp_path, client):
    """SPEC's report (its figures, tables and a partial/ folder) in the folder, then ONE into it: only ONE's
    files remain, and SPEC's cells stay on disk (keyed by content, so a rerun of SPEC finds them)."""
    out = copy_of(done, tmp_path)
    sweep.report(out)
    (out / "partial").mkdir()
    assert (out / "sweep_camera_feature_noise_px.png").is_file() and (out / "aggregate.csv").is_file()
    cells_before = sorted(p.name for p in (out / "cells").iterdir())
    sweep.run_sweep(ONE, out, client=client, progress=False, max_cells=0)  # nothing run yet: no table of ONE's
    assert not list(out.glob("sweep_*")) and not (out / "aggregate.csv").exists() and not (out / "partial").exists()
    assert not (out / "table.csv").exists()
    sweep.run_sweep(ONE, out, client=client, progress=False)
    assert set(cells_before) <= {p.name for p in (out / "cells").iterdir()}
    assert len(pd.read_csv(out / "table.csv")) == 1  # ONE's one run
    stats = sweep.run_sweep(SPEC, out, client=client, progress=False)
    assert stats.computed == 0 and stats.skipped == stats.cells
