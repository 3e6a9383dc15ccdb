"""Behaviour the mutation probe of issue #29 (item 7) found unguarded in the experiments: ``--set`` into
a table the scenario lacks, the reuse of a stored ``compare`` run across a code change, a seed of 0, and
the geometry ``visloss export`` writes for a replay.

Every reference is independent of the code under test: values worked by hand (0.1 + 0.02 m), the value a
test itself patched in (a source hash, a commit), or the same command given the same seed another way
(``--set seed=0`` against ``--seed 0`` over a scenario whose own seed is 7). Runs are 30 steps of
exp-like (feature noise, encoder noise and a jittered clock: every array depends on the seed) with
``hold-last``, in this process; ``compare``'s figures are not drawn (they do not bear on what is
tested here).
"""

from __future__ import annotations

import json
import tomllib

import numpy as np
import pytest

from experiments import cli, provenance
from experiments.logs.export import export_run
from experiments.logs import config as configs
from experiments.logs.reader import read_log
from experiments.sim import closed_loop, overrides, scenario as scenarios
from experiments.sim.runlog import RunLog
from experiments.studies import compare, sweep

PAPER = scenarios.load("paper-sim").source  # it has no [calibration] and no [hand_occlusion] table
EXP = scenarios.load("exp-like").source
SHORT = ["--set", "max_steps=30"]


@pytest.fixture
def no_figures(monkeypatch):
    """``compare`` without its figures (matplotlib's cost; no assertion here reads them)."""
    import experiments.plots.runs as runs_plots

    monkeypatch.setattr(runs_plots, "comparison_figures", lambda *a, **k: [])


# --- a. --set into a table the scenario does not have -------------------------------------------------

def test_set_into_a_known_table_the_scenario_lacks_takes_effect():
    assert "calibration" not in PAPER and "hand_occlusion" not in PAPER
    sc = overrides.apply(PAPER, ["calibration.Dx=0.01", "hand_occlusion.delay_steps=3"])
    assert sc.calibration.Dx == 0.01 and sc.calibration.Cx == 0.0
    assert sc.hand_occlusion is not None and sc.hand_occlusion.delay_steps == 3
    assert sc.model_geometry()[0].Dx == pytest.approx(0.1 + 0.01, abs=1e-15)  # paper-sim's Dx is 0.1 m
    assert "calibration" not in PAPER  # the source itself is not changed


@pytest.mark.parametrize("item, name", [
    ("nosuchtable.x=1", "nosuchtable"),            # a table no scenario has
    ("nosuchtable.inner.x=1", "nosuchtable"),      # ... nested
    ("control.nosuch.x=1", "nosuch"),              # a missing table nested in one the scenario has
    ("calibration.nosuch=1", "nosuch"),            # a known table the scenario lacks, with an unknown field
])
def test_set_into_an_unknown_table_is_refused_naming_it(item, name):
    with pytest.raises(scenarios.ScenarioError, match=rf"\b{name}\b"):
        overrides.apply(PAPER, [item])


@pytest.mark.parametrize("command", ["run", "compare"])
def test_the_cli_refuses_a_set_into_an_unknown_table_before_any_run(command, tmp_path, capsys, monkeypatch):
    def must_not_run(*a, **k):
        raise AssertionError("a run started")

    monkeypatch.setattr(closed_loop, "run", must_not_run)
    where = ["paper-sim"] if command == "run" else ["--scenario", "paper-sim"]
    code = cli.main([command, *where, "--set", "nosuchtable.x=1", "--out", str(tmp_path / "out")])
    assert code == 2 and "nosuchtable" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_a_sweep_grid_into_a_table_the_scenario_lacks():
    spec = {"name": "t", "scenario": "paper-sim", "estimators": ["hold-last"], "seeds": 1,
            "grid": {"calibration.Dx": [0.0, 0.01]}}
    cells = sweep.plan(spec)
    assert sorted(c.scenario["calibration"]["Dx"] for c in cells) == [0.0, 0.01]
    spec["grid"] = {"nosuchtable.x": [1]}
    with pytest.raises(sweep.SweepError, match=r"\bnosuchtable\b"):
        sweep.plan(spec)


# --- b. a stored compare run is reused only with the same code ------------------------------------------

def _counting_runs(monkeypatch) -> list:
    real, calls = closed_loop.run, []

    def counted(sc, name, *a, **k):
        calls.append((sc.name, name))
        return real(sc, name, *a, **k)

    monkeypatch.setattr(closed_loop, "run", counted)
    return calls


@pytest.mark.parametrize("change", ["source_sha256", "commit", "dirty"])
def test_compare_reruns_a_stored_run_after_a_code_change(change, tmp_path, monkeypatch, no_figures):
    # a fixed code state (other edits to this tree while the test runs must not change it)
    monkeypatch.setattr(provenance, "source_sha256", lambda: "a" * 64)
    monkeypatch.setattr(provenance, "git_state", lambda: {"commit": "b" * 40, "dirty": False})
    calls = _counting_runs(monkeypatch)
    src = {**EXP, "max_steps": 30}

    def again():
        calls.clear()
        compare.run_compare([src], ["hold-last"], tmp_path, progress=False, workers=1, argv=["visloss", "compare"])
        return len(calls), provenance.read_json(tmp_path / "manifest.json")["reused_runs"]

    assert again() == (1, 0)
    assert again() == (0, 1)  # same configuration, same code: reused
    if change == "source_sha256":  # an uncommitted edit: same commit, other source
        monkeypatch.setattr(provenance, "source_sha256", lambda: "c" * 64)
    else:
        state = {"commit": "d" * 40, "dirty": False} if change == "commit" else {"commit": "b" * 40, "dirty": True}
        monkeypatch.setattr(provenance, "git_state", lambda: state)
    assert again() == (1, 0)  # the code changed: run again, not reused
    stored = provenance.read_json(tmp_path / "runs" / "exp-like" / "hold-last" / compare.FINGERPRINT)
    expected = {"source_sha256": "c" * 64, "commit": "d" * 40, "dirty": True}[change]
    assert stored["code"][change] == expected  # the new run carries the new code state
    assert again() == (0, 1)


# --- c. a seed of 0 is a seed ---------------------------------------------------------------------------

def _log(folder) -> RunLog:
    return RunLog.load(folder / "log.npz")


def _same_run(a: RunLog, b: RunLog) -> bool:
    return all(np.array_equal(a[k], b[k], equal_nan=True) for k in ("t", "s_meas", "q_measured", "pose"))


def test_run_seed_0_overrides_a_nonzero_scenario_seed(tmp_path, capsys):
    def run(out, *extra):
        code = cli.main(["run", "exp-like", "--estimator", "hold-last", "--no-figures", *SHORT, *extra,
                         "--out", str(tmp_path / out)])
        assert code == 0
        return _log(tmp_path / out), json.loads((tmp_path / out / "metrics.json").read_text())

    zero, m = run("zero", "--set", "seed=7", "--seed", "0")
    assert m["seed"] == 0 and zero.seed == 0
    own_zero, _ = run("own-zero", "--set", "seed=0")
    seven, m7 = run("seven", "--set", "seed=7")
    assert m7["seed"] == 7
    assert _same_run(zero, own_zero) and not _same_run(zero, seven)


def test_compare_seed_0_overrides_a_nonzero_scenario_seed(tmp_path, capsys, no_figures):
    def run(out, *extra):
        code = cli.main(["compare", "--scenario", "exp-like", "--estimators", "hold-last", "--workers", "1",
                         "--no-progress", *SHORT, *extra, "--out", str(tmp_path / out)])
        assert code == 0
        folder = tmp_path / out / "runs" / "exp-like" / "hold-last"
        return _log(folder), provenance.read_json(tmp_path / out / "manifest.json"), provenance.read_json(
            folder / compare.FINGERPRINT)

    zero, manifest, stamp = run("zero", "--set", "seed=7", "--seed", "0")
    assert zero.seed == 0 and stamp["seed"] == 0 and manifest["scenarios"][0]["seed"] == 0
    own_zero, _, _ = run("own-zero", "--set", "seed=0")
    seven, manifest7, _ = run("seven", "--set", "seed=7")
    assert manifest7["scenarios"][0]["seed"] == 7
    assert _same_run(zero, own_zero) and not _same_run(zero, seven)
    # the Python API too
    built = compare.build_scenarios([{**EXP, "seed": 7}], seed=0)
    assert built[0].seed == 0


def test_a_sweep_cell_runs_seed_0_whatever_the_scenario_seed():
    def cell(doc_seed, seeds):
        rows = sweep.run_cell({**EXP, "seed": doc_seed, "max_steps": 30}, "hold-last", seeds, (), "k")
        return rows[0]["seed"], provenance.dumps([{k: v for k, v in r.items() if k not in ("us_per_step", "seed")}
                                                  for r in rows])  # strict JSON: a NaN is null, equal to itself

    seed, zero = cell(7, (0,))
    assert seed == 0 and zero == cell(0, (0,))[1]
    assert zero != cell(7, (7,))[1]  # the seed does change the numbers
    cells = sweep.plan({"name": "t", "scenario": "exp-like", "estimators": ["hold-last"], "seeds": 2, "seed_base": 0})
    assert [c.seeds for c in cells] == [(0,), (1,)]  # seed_base 0, one seed per task (runs_per_task = 1)


def test_a_closed_loop_run_with_seed_0_uses_it():
    sc = overrides.apply(EXP, ["seed=7", "max_steps=30"])
    zero = closed_loop.run(sc, "hold-last", seed=0)
    assert zero.seed == 0
    assert _same_run(zero, closed_loop.run(overrides.apply(EXP, ["seed=0", "max_steps=30"]), "hold-last"))
    assert not _same_run(zero, closed_loop.run(sc, "hold-last"))


# --- d. the export sidecar carries what the robot believed ----------------------------------------------

CALIBRATION = ["calibration.Dx=0.02", "calibration.Cx=-0.01", "calibration.Cy=0.005", "calibration.f=0.03"]
#: exp-like's true Dx, Cx, Cy = 0.1, 0.05, 0.02 m and f = 1, plus the offsets above, by hand
BELIEVED = {"Dx": 0.12, "Cx": 0.04, "Cy": 0.025, "f": 1.03}


@pytest.fixture(scope="module")
def calibrated_export(tmp_path_factory):
    base = tmp_path_factory.mktemp("calibrated")
    sc = overrides.apply(EXP, ["max_steps=30", *CALIBRATION])
    closed_loop.save_run(closed_loop.run(sc, "hold-last"), sc, base / "run")
    out, side = export_run(base / "run", base / "run.csv", "csv")
    return sc, base / "run", out, side


def test_the_sidecar_carries_the_believed_geometry_not_the_true_one(calibrated_export):
    sc, _, out, side = calibrated_export
    assert side == configs.sidecar(out)
    geo = tomllib.loads(side.read_text())["geometry"]
    for key, value in BELIEVED.items():
        assert geo[key] == pytest.approx(value, abs=1e-12), key
    assert (sc.geometry.Dx, sc.geometry.Cx, sc.geometry.Cy, sc.f) == (0.1, 0.05, 0.02, 1.0)  # the truth differs
    cfg = configs.load(None, out)  # what replay reads by itself
    assert {k: cfg["geometry"][k] for k in BELIEVED} == pytest.approx(BELIEVED, abs=1e-12)


def test_a_replay_of_a_calibrated_export_reads_the_features_the_robot_had(calibrated_export):
    """With a focal-length calibration error the sidecar paired the believed f with the true focal_px, so a replay
    read the features at focal_px / f_believed pixels per unit: the estimator was fed s * f_believed / f_true."""
    sc, run_dir, out, _ = calibrated_export
    rec = read_log(out, configs.load(None, out))
    log = _log(run_dir)
    # the run's pixels per unit: exp-like's camera, 320 / tan(30 deg) pixels for f = 1
    assert rec.pixels_per_unit == pytest.approx(320.0 / np.tan(np.radians(30.0)), rel=1e-12)
    np.testing.assert_allclose(rec.s, log["s_meas"], rtol=1e-12, atol=0)
