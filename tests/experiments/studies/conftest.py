"""Fixtures of the sweep tests: a dask client in this process, the tiny sweep run once, the figures recorded."""

from __future__ import annotations

import time

import pytest

pytest.importorskip("distributed")
import dask.distributed as dd  # noqa: E402

from experiments.studies import sweep
from tests.experiments.studies.sweep_support import Figures, SPEC


@pytest.fixture(scope="package")
def done(tmp_path_factory):
    """SPEC run once (for the whole package) into a folder that the tests read and never change (copy it to change it)."""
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


@pytest.fixture
def client():
    cluster = dd.LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None)
    c = dd.Client(cluster)
    yield c
    c.close()
    cluster.close()


@pytest.fixture
def figures(monkeypatch):
    import experiments.plots.style

    rec = Figures()
    monkeypatch.setattr(experiments.plots.style, "save_figure", rec)
    return rec
