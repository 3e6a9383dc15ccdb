"""`visloss sweep`'s plan and cell files (:mod:`experiments.studies.sweep_cells`): seeds and batches by hand,
the cell hash from its recipe, cell files read back with pyarrow, the checksum and each status pinned."""

from __future__ import annotations

import hashlib
import json
import shutil

import pytest

pytest.importorskip("distributed")
import pyarrow as pa  # noqa: E402
import pyarrow.parquet as pq  # noqa: E402

from experiments.studies import sweep, sweep_cells
from tests.experiments.studies.sweep_support import (
    CrashingOs, ONE, SPEC, alter_one_float, fake_rows, read_cells, spec, write_fake_sweep, write_raw,
)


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
