"""A newcomer's first commands: listings that answer at once, shipped sweeps by name and in a small size,
a bench that shows its rows as it measures them, ``--no-progress`` where a bar is drawn."""

from __future__ import annotations

import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

import estimators
from estimators import registry
from experiments import cli
from experiments.studies import bench, sweep, sweep_specs
from tests.helpers import ROOT

BACKENDS = ("filterpy", "scipy.integrate", "numba", "jax", "casadi")


@pytest.mark.parametrize("name", sorted(registry._BUILTIN_PROPERTIES))
def test_declared_properties_of_each_builtin_are_its_class_properties(name):
    """The registry's table of what the built-ins declare (read without importing them) is what each class says."""
    if name not in estimators.names():
        pytest.skip(f"{name} needs an extra that is not installed")
    assert estimators.declared_properties(name) == estimators.get(name).properties() == estimators.spec(name).properties


@pytest.mark.parametrize("name", sorted(registry._BUILTIN_PROPERTIES))
def test_capabilities_are_typed_and_those_of_the_class(name):
    if name not in estimators.names():
        pytest.skip(f"{name} needs an extra that is not installed")
    caps = estimators.capabilities(name)
    cls = estimators.get(name)
    assert caps == estimators.spec(name).capabilities
    assert (caps.order, caps.exact, caps.batched, caps.differentiable, caps.provides_covariance, caps.baseline,
            caps.learns_depth) == (cls.order, cls.exact, cls.batched, cls.differentiable, cls.provides_covariance,
                                   cls.baseline, cls.learns_depth)
    assert all(isinstance(getattr(caps, f), bool) for f in ("exact", "batched", "differentiable",
                                                             "provides_covariance", "baseline", "learns_depth"))


def test_a_plugin_filter_is_a_depth_learner_by_its_capabilities_not_its_name(monkeypatch):
    """The depth study read `name in ("ekf", "ukf")`: a plugin filter that learns depth was treated as not."""
    from estimators.ekf import EKFEstimator
    from experiments.studies import depth as depth_study

    class MyFilter(EKFEstimator):
        name = "my-filter"

    monkeypatch.setitem(registry._registry, "my-filter", MyFilter)
    assert estimators.capabilities("my-filter").learns_depth
    seen = []
    monkeypatch.setattr(depth_study, "convergence_time", lambda log: seen.append(log.estimator) or 0.0)
    base = depth_study.scenarios.load("paper-sim").source
    depth_study.depth_rows({**base, "max_steps": 5}, 3.0, ["my-filter", "exact"], 554.0)
    # oracle and fixed: only the learner's convergence is measured; ekf: every estimator's
    assert seen.count("my-filter") == 3 and seen.count("exact") == 1


def test_declared_properties_follow_a_registration(monkeypatch):
    from estimators.runge_kutta import RK4Estimator

    class Mine(RK4Estimator):
        name, order = "mine", 3

    monkeypatch.setitem(registry._registry, "exact", Mine)  # a user's overwrite of a built-in name
    monkeypatch.delitem(registry._declared, "exact", raising=False)
    assert estimators.declared_properties("exact")["order"] == 3
    with pytest.raises(ValueError, match="unknown estimator 'nope'"):
        estimators.declared_properties("nope")


def test_listing_estimators_imports_no_backend():
    code = ("import sys; from experiments import cli; cli.main(['estimators']); "
            f"print([m for m in {BACKENDS!r} if m in sys.modules])")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    assert out.splitlines()[-1] == "[]", out
    assert any(line.startswith("ekf ") and "provides_covariance learns_depth" in line for line in out.splitlines())


def test_sweeps_lists_the_shipped_specs(capsys):
    assert cli.main(["sweeps"]) == 0
    out = capsys.readouterr().out
    shipped = sorted(p.stem for p in (ROOT / "experiments" / "sweeps").glob("*.toml"))
    assert shipped and all(any(line.startswith(name + " ") for line in out.splitlines()) for name in shipped)
    spec = tomllib.loads((ROOT / "experiments" / "sweeps" / "paper-sim-noise.toml").read_text())
    runs = len(spec["estimators"]) * spec["seeds"] * 6  # its grid is 2 x 3
    assert f" {runs} runs" in next(line for line in out.splitlines() if line.startswith("paper-sim-noise"))


def test_a_shipped_spec_is_found_by_name_and_a_path_still_wins(tmp_path, monkeypatch):
    assert sweep.load_spec("paper-sim-noise")["name"] == "paper-sim-noise"
    monkeypatch.chdir(tmp_path)
    Path("paper-sim-noise").write_text('name = "local"\nscenario = "paper-sim"\nestimators = ["exact"]\nseeds = 1\n')
    assert sweep.load_spec("paper-sim-noise")["name"] == "local"  # a file of that name in the working folder
    with pytest.raises(sweep.SweepError, match="not found: no-such-sweep .*shipped specifications: paper-sim-noise"):
        sweep.load_spec("no-such-sweep")


def test_with_seeds_shrinks_a_spec_and_keeps_its_tasks_valid():
    spec = {"name": "x", "seeds": 8, "runs_per_task": 4}
    assert sweep.with_seeds(spec, None) is spec
    assert sweep.with_seeds(spec, 2) == {"name": "x", "seeds": 2, "runs_per_task": 2}
    assert sweep.with_seeds(spec, 6) == {"name": "x", "seeds": 6, "runs_per_task": 4}
    assert spec["seeds"] == 8


def test_sweep_name_with_seeds_runs_that_many(tmp_path, monkeypatch, capsys):
    """`visloss sweep NAME --seeds N` from the shipped folder: N seeds per cell, cells named in the spec."""
    shipped = tmp_path / "shipped"
    shipped.mkdir()
    (shipped / "tiny.toml").write_text('# a tiny sweep\nname = "tiny"\nscenario = "paper-sim"\nestimators = ["exact"]\n'
                                       'seeds = 5\nruns_per_task = 5\nmax_steps = 8\n\n[grid]\n"camera.feature_noise_px" = [0.0, 1.0]\n')
    monkeypatch.setattr(sweep_specs, "SPEC_DIR", shipped)
    out = tmp_path / "o"
    assert cli.main(["sweep", "tiny", "--seeds", "2", "--out", str(out), "--workers", "1", "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert "2 cells: 0 already on disk, 2 computed (4 runs)" in printed, printed
    import pandas as pd

    df = pd.read_csv(out / "table.csv")
    assert sorted(df["seed"].unique()) == [0, 1] and len(df) == 4
    with pytest.raises(SystemExit):
        cli.main(["sweep", "tiny", "--seeds", "0"])


def test_bench_shows_each_row_as_it_is_measured(capsys):
    """The table's lines come out one by one, exact's first (every ratio is to it), before the targets."""
    seen = []
    rows = bench.run(batch=50, names=["euler", "exact"], slow_batch=10, on_row=lambda r: seen.append(r["estimator"]))
    assert seen == [r["estimator"] for r in rows] == ["exact", "euler", "solve_ivp DOP853 1e-10", "solve_ivp RK45 1e-10"]
    args = cli.build_parser().parse_args(["bench", "--quick", "--estimators", "euler"])
    printed = []
    real = bench.run

    def watch(**kw):
        on_row = kw.pop("on_row")

        def spy(r):
            printed.append(capsys.readouterr().out)  # what was already on the screen when this row came
            on_row(r)

        return real(**{**kw, "batch": 50, "slow_batch": 10}, on_row=spy)

    bench.run = watch
    try:
        assert bench.main(args) == 0
    finally:
        bench.run = real
    assert printed[0].splitlines()[0].startswith("machine: ")  # the head before any measurement
    assert printed[1].startswith("exact ") and printed[2].startswith("euler ")
    assert "targets:" in capsys.readouterr().out


def test_run_has_no_progress(tmp_path, capsys):
    assert cli.main(["run", "paper-sim", "--no-figures", "--no-progress", "--set", "max_steps=4",
                     "--out", str(tmp_path / "r")]) == 0
    assert "step/s" not in capsys.readouterr().err
