"""``visloss bench`` times exactly the batch it reports, and says what it ran on."""

from __future__ import annotations

import numpy as np

from experiments.studies import bench


def test_batch_is_declared_not_timed():
    """Batched estimators are timed on exactly the requested B, per-sample ones on the stated smaller B;
    the choice is the declared ``batched`` property, so a slow machine does not change it."""
    rows = bench.run(batch=300, names=["exact", "euler", "ukf"], slow_batch=40)
    by = {r["estimator"]: r for r in rows}
    assert by["exact"]["B"] == by["euler"]["B"] == 300
    assert by["solve_ivp DOP853 1e-10"]["B"] == by["solve_ivp RK45 1e-10"]["B"] == 40  # batched = False
    assert by["ukf"]["B"] == (300 if bench.estimators.spec("ukf").properties["batched"] else 40)
    for r in rows:
        assert np.isclose(r["point_steps_per_s"], bench.N_POINTS / (r["ns_per_sample"] * 1e-9))
        assert r["ns_per_sample_min"] <= r["ns_per_sample"]
    text = bench.report(rows, 300)
    assert text.splitlines()[0].startswith("machine: ") and "numpy " in text.splitlines()[0]
    assert "B = 300" in text


def test_machine():
    m = bench.machine()
    assert m["cores"] >= 1 and 1 <= m["usable_cores"] <= m["cores"] and m["numpy"]
    assert set(m) == {"cpu", "cores", "usable_cores", "numpy", "jax", "numba"}
