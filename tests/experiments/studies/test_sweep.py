"""`visloss sweep`: a real dask.distributed LocalCluster (no mocks), resumable Parquet cells."""

from __future__ import annotations

import os
import signal
import threading
import time

import pytest

pytest.importorskip("distributed")
from dask.distributed import Client, LocalCluster  # noqa: E402

from experiments.studies import sweep

SPEC = {
    "name": "small",
    "scenario": "paper-sim",
    "estimators": ["exact", "euler"],
    "seeds": 2,
    "runs_per_task": 1,
    "max_steps": 100,
    "grid": {"camera.feature_noise_px": [0.0, 1.0], "failures.0.start_step": [20], "failures.0.length_steps": [50]},
}


def _numbers(df):
    """The table without the timing column, the only one allowed to differ between reruns."""
    return df.drop(columns=list(sweep.TIMING_COLUMNS)).to_dict("records")


@pytest.fixture(scope="module")
def client():
    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None)
    c = Client(cluster)
    yield c
    c.close()
    cluster.close()


def test_sweep_equals_serial_runs(tmp_path, client):
    stats = sweep.run_sweep(SPEC, tmp_path, client=client, progress=False)
    assert (stats.cells, stats.computed, stats.runs) == (8, 8, 8)
    parallel = sweep.table(tmp_path)
    serial = []
    for cell in sweep.plan(SPEC):
        serial += sweep.run_cell(cell.scenario, cell.estimator, cell.seeds, cell.overrides, cell.key)
    import pandas as pd

    serial = pd.DataFrame(serial).sort_values(["estimator", "cell", "seed"], kind="stable").reset_index(drop=True)
    assert _numbers(parallel) == _numbers(serial[parallel.columns])
    assert (tmp_path / "table.csv").is_file() and (tmp_path / "manifest.json").is_file()
    paths = sweep.report(tmp_path)
    assert any(p.name == "aggregate.csv" for p in paths) and any(p.suffix == ".png" for p in paths)


def test_interrupt_resume_and_a_truncated_cell(tmp_path, client):
    first = sweep.run_sweep(SPEC, tmp_path, client=client, progress=False, max_cells=3)  # "interrupted" after 3
    assert first.computed == 3
    rest = sweep.run_sweep(SPEC, tmp_path, client=client, progress=False)
    assert (rest.skipped, rest.computed) == (3, 5)  # finished cells are not recomputed
    full = sweep.table(tmp_path)
    again = sweep.run_sweep(SPEC, tmp_path, client=client, progress=False)
    assert again.computed == 0
    victim = sorted((tmp_path / "cells").glob("*.parquet"))[0]
    victim.write_bytes(victim.read_bytes()[:100])  # a partial write
    repaired = sweep.run_sweep(SPEC, tmp_path, client=client, progress=False)
    assert (repaired.skipped, repaired.computed) == (7, 1)
    assert _numbers(sweep.table(tmp_path)) == _numbers(full)


def test_a_killed_worker_loses_nothing(tmp_path):
    spec = dict(SPEC, seeds=4)  # 16 cells
    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None)
    c = Client(cluster)
    try:
        pids = c.run(os.getpid)
        result = {}
        t = threading.Thread(target=lambda: result.setdefault("stats", sweep.run_sweep(spec, tmp_path, client=c, progress=False)))
        t.start()
        deadline = time.time() + 60
        while not list((tmp_path / "cells").glob("*.parquet")) and time.time() < deadline:
            time.sleep(0.05)
        os.kill(next(iter(pids.values())), signal.SIGKILL)  # mid-sweep, tasks in flight
        t.join(timeout=120)
        assert not t.is_alive()
        stats = result["stats"]
        assert stats.computed == 16
        assert all(sweep.cell_is_complete(tmp_path, cell) for cell in sweep.plan(spec))
    finally:
        c.close()
        cluster.close()


@pytest.mark.parametrize(
    "change, field",
    [({"seeds": 0}, "seeds"), ({"colour": 1}, "colour"), ({"estimators": ["nope"]}, "nope"),
     ({"grid": {"camera.feature_noise_px": [-1.0]}}, "feature_noise_px"), ({"grid": {"failures.5.start_step": [1]}}, "failures.5"),
     ({"runs_per_task": "two"}, "runs_per_task")],
)
def test_bad_specs_name_the_field(change, field, tmp_path):
    with pytest.raises(sweep.SweepError, match=field.replace(".", r"\.")):
        sweep.run_sweep({**SPEC, **change}, tmp_path / "never", progress=False)
    assert not (tmp_path / "never").exists()  # nothing ran, nothing written


def test_a_report_of_a_folder_that_is_no_sweep_says_so(tmp_path, capsys):
    from experiments import cli

    assert cli.main(["sweep", "report", str(tmp_path / "nothing")]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"visloss: error: {tmp_path / 'nothing'} is not a sweep folder (no spec.json") and err.count("\n") == 1
