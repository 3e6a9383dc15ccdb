"""``visloss bench`` times exactly the batch it reports, and says what it ran on."""

from __future__ import annotations

import numpy as np
import pytest

from experiments.studies import bench


def test_batch_is_declared_not_timed():
    """Batched estimators are timed on exactly the requested B, per-sample ones on the stated smaller B;
    the choice is the declared ``batched`` property, so a slow machine does not change it."""
    rows = bench.run(batch=300, names=["exact", "euler", "ukf"], slow_batch=40)
    by = {r["estimator"]: r for r in rows}
    assert by["exact"]["B"] == by["euler"]["B"] == 300
    assert by["solve_ivp DOP853 1e-10"]["B"] == by["solve_ivp RK45 1e-10"]["B"] == 40  # batched = False
    assert by["ukf"]["B"] == (300 if bench.estimators.capabilities("ukf").batched else 40)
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


def test_the_closed_loop_and_throughput_sections_are_flags_of_bench(monkeypatch, capsys):
    """bench_loop's and bench_sweep's own command lines folded into ``visloss bench --loop-only`` and
    ``--throughput``: their options reach them, and one section at a time."""
    from experiments import cli
    from experiments.studies import bench_loop, bench_sweep

    seen = []
    monkeypatch.setattr(bench_loop, "run", lambda rounds: seen.append(("loop", rounds)) or {})
    monkeypatch.setattr(bench_loop, "report", lambda r: "loop report")
    monkeypatch.setattr(bench_sweep, "run", lambda runs: seen.append(("throughput", runs)) or [])
    monkeypatch.setattr(bench_sweep, "report", lambda rows: "throughput report")
    assert cli.main(["bench", "--loop-only", "--process-rounds", "2"]) == 0
    assert cli.main(["bench", "--throughput", "--runs", "6"]) == 0
    assert seen == [("loop", 2), ("throughput", 6)]
    assert capsys.readouterr().out.splitlines() == ["loop report", "throughput report"]
    with pytest.raises(SystemExit):
        cli.build_parser().parse_args(["bench", "--loop-only", "--throughput"])
    assert "not allowed with argument" in capsys.readouterr().err


def test_the_timings_come_from_one_timer():
    from experiments import provenance

    calls = []
    times = provenance.round_times(lambda: calls.append(1), repeat=3, rounds=4)
    assert len(times) == 4 and len(calls) == 12 and all(t >= 0 for t in times)
    assert provenance.median_time(lambda: None, repeat=2, rounds=3) >= 0
    with provenance.Timer() as t:
        pass
    assert 0 <= t.seconds < 1
    started = provenance.Timer()
    assert 0 <= started.elapsed <= started.elapsed < 1
