"""`visloss sweep`'s integrity: a whole sweep resumed and repaired, retries, clusters, a worker that dies and
the command line, each able to fail. Clusters are real dask.distributed ones: in-process (threads) where no
process is needed, one worker process where a worker has to die."""

from __future__ import annotations

import json
import math
import platform
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("distributed")
import dask.distributed as dd  # noqa: E402
import pandas as pd  # noqa: E402
import pyarrow.parquet as pq  # noqa: E402

from experiments.studies import runner, sweep
from tests.experiments.studies.sweep_support import (
    CpuCountOs, NoCluster, ONE, RecordingClient, RecordingCluster, SPEC, cli, copy_of, fake_rows, flaky, numbers,
    read_cells, same, spec,
)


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


# --- the command line --------------------------------------------------------------------------------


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
