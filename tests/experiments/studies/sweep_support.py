"""What the sweep tests share: a tiny specification, readers of cell files by another route, the fork hook
that keeps dask usable in mutmut's forked children."""

from __future__ import annotations

import json
import math
import os
import shutil
import statistics
from pathlib import Path

import pytest

pytest.importorskip("distributed")
import dask.distributed as dd  # noqa: E402
import pyarrow as pa  # noqa: E402
import pyarrow.parquet as pq  # noqa: E402

from experiments.studies import sweep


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


def copy_of(done, tmp_path) -> Path:
    dest = tmp_path / "sweep"
    shutil.copytree(done[0], dest)
    return dest


class NoCluster:
    """In place of `LocalCluster`: a sweep that must not start one fails loudly."""

    def __init__(self, *a, **kw):
        raise AssertionError("a cluster was started")


WRONG_TYPES = [("name", 1), ("scenario", ["paper-sim"]), ("estimators", "exact"), ("seeds", "2"), ("seeds", 2.0),
               ("seeds", True), ("seed_base", True), ("seed_base", 1.5), ("runs_per_task", True),
               ("runs_per_task", "two"), ("max_steps", True), ("max_steps", 20.0), ("grid", [1]), ("cells", {})]


def fake_rows(cell, **values) -> list[dict]:
    rows = []
    for s in cell.seeds:
        r = {"cell": cell.key, "scenario": "paper-sim", "estimator": cell.estimator, "seed": s}
        r.update({k: float(v) for k, v in cell.overrides})
        r.update({m: 0.0 for m in sweep.METRICS})
        r.update({"success": False, "collided": False, "aborted": None, "loss_duration_s": 0.5}, **values)
        rows.append(r)
    return rows


def write_raw(path: Path, rows: list[dict], metadata: dict | None):
    t = pa.Table.from_pylist(rows)
    t = t.replace_schema_metadata(metadata)
    path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(t, path)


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


def cli(*words, out=None, scheduler=None, workers=None, no_progress=True):
    """``visloss sweep WORDS ...`` as the command line parses it."""
    from experiments import cli as visloss_cli

    argv = ["sweep", *words]
    for flag, value in (("--out", out), ("--scheduler", scheduler), ("--workers", workers)):
        if value is not None:
            argv += [flag, str(value)]
    return visloss_cli.build_parser(argv).parse_args(argv + (["--no-progress"] if no_progress else []))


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


def alter_one_float(path: Path) -> None:
    """Rewrite a cell file with one number changed and its metadata (key, row count, checksum) kept."""
    t = pq.read_table(path)
    rows = t.to_pylist()
    rows[0]["rms_s_error_px"] = rows[0]["rms_s_error_px"] * (1 + 1e-9) + 1e-12
    pq.write_table(pa.Table.from_pylist(rows).replace_schema_metadata(t.schema.metadata), path)
