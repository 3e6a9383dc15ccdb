"""`visloss compare` and the studies, in a reduced size (the full size is the same code with more steps).

Marked slow: CI runs them as they are here (--quick sizes); VISLOSS_FULL=1 is not needed for them.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from experiments import cli

from experiments.studies import compare, reconstruction as studies

ROW_KEYS = {"scenario", "estimator", "max_s_error_px", "rms_s_error_px", "final_s_error_px", "max_z_error_m",
            "rms_z_error_m", "drift_px_per_s", "us_per_step", "success", "final_feature_error_px",
            "min_clearance_m", "collided"}


@pytest.fixture(scope="module")
def paper_compare(tmp_path_factory):
    out = tmp_path_factory.mktemp("compare")
    assert cli.main(["compare", "--quick", "--scenario", "paper-sim", "--out", str(out), "--no-progress"]) == 0
    return out, json.loads((out / "summary.json").read_text())


def test_compare_writes_everything(paper_compare):
    out, rows = paper_compare
    for name in ("summary.csv", "summary.json", "manifest.json", "errors_paper-sim.png", "trajectories_paper-sim.png",
                 "bars.png"):
        assert (out / name).is_file(), name
    assert not list(out.glob("*.pdf"))  # PDF only on request (--pdf)
    assert {r["estimator"] for r in rows} >= {"exact", "euler", "rk4", "casadi", "hold-last"}
    for r in rows:
        assert ROW_KEYS <= set(r), set(r) ^ ROW_KEYS
        assert (out / "runs" / r["scenario"] / r["estimator"] / "log.npz").is_file()
    manifest = json.loads((out / "manifest.json").read_text())
    assert {"command", "scenarios", "estimators", "versions", "git"} <= set(manifest)
    assert manifest["versions"]["numpy"] and "commit" in manifest["git"] and "dirty" in manifest["git"]
    assert manifest["scenarios"][0]["seed"] == 0


def test_paper_sim_ranking_is_what_the_math_predicts(paper_compare):
    """Noise-free: the closed form and CasADi at (near) round-off, RK4 far below Euler, hold-last worst."""
    _, rows = paper_compare
    err = {r["estimator"]: r["max_s_error_px"] for r in rows}
    # exact: ~1e-12 px observed (round-off over 200 steps); casadi: its 1e-12 tolerance over 200 steps, ~1e-7 px
    assert err["exact"] < 1e-9
    assert err["casadi"] < 1e-5
    # one RK4 step is O(T^5) per period: observed ~1e-7 px against ~0.5 px for Euler
    assert err["rk4"] < 1e-3 * err["euler"]
    assert err["hold-last"] == max(err.values())
    assert err["hold-last"] > 1e3 * err["euler"]
    for r in rows:  # --quick stops at 600 steps, before the task ends: only safety is asserted here
        assert not r["collided"] and r["min_clearance_m"] > 0.30


def test_rerun_and_replay_are_bit_identical(tmp_path):
    """Same seed, same numbers (timings excepted); the manifest replays the same run."""
    args = ["compare", "--quick", "--scenario", "exp-like", "--estimators", "exact", "euler", "--no-progress"]
    a, b, c = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    assert cli.main([*args, "--out", str(a)]) == 0
    assert cli.main([*args, "--out", str(b)]) == 0
    assert cli.main(["compare", "--replay", str(a / "manifest.json"), "--out", str(c), "--no-progress"]) == 0

    def numbers(folder):
        return [{k: v for k, v in r.items() if k != "us_per_step"} for r in json.loads((folder / "summary.json").read_text())]

    assert numbers(a) == numbers(b) == numbers(c)


def _numbers(folder):
    """summary.json rows without the timing column, and every log.npz array, by run."""
    rows = [{k: v for k, v in r.items() if k != "us_per_step"} for r in json.loads((folder / "summary.json").read_text())]
    arrays = {}
    for path in sorted((folder / "runs").glob("*/*/log.npz")):
        with np.load(path) as data:
            arrays[path.parent.relative_to(folder).as_posix()] = {k: data[k] for k in data.files}
    return rows, arrays


def test_parallel_compare_is_bit_identical_to_serial(tmp_path):
    """Runs spread over 2 processes give the same rows (timings excepted) and the same log arrays, bit for bit."""
    src = (compare.scenarios.SCENARIO_DIR / "paper-sim.toml").read_text()
    path = tmp_path / "short.toml"
    path.write_text(src.replace('name = "paper-sim"', 'name = "short"').replace("max_steps = 1200", "max_steps = 120")
                    .replace("start_step = 50\nlength_steps = 200", "start_step = 20\nlength_steps = 60")
                    .replace("feature_noise_px = 0.0", "feature_noise_px = 0.5"))
    sources = [compare.scenarios.load(str(path)).source, compare.scenarios.load("exp-like").source]
    names = ["exact", "euler", "rk4", "ekf", "hold-last"]
    serial = compare.run_compare(sources, names, tmp_path / "serial", quick=True, progress=False, workers=1)
    parallel = compare.run_compare(sources, names, tmp_path / "parallel", quick=True, progress=False, workers=2)
    assert [(r["scenario"], r["estimator"]) for r in parallel] == [(r["scenario"], r["estimator"]) for r in serial]
    a_rows, a_arrays = _numbers(tmp_path / "serial")
    b_rows, b_arrays = _numbers(tmp_path / "parallel")
    assert a_rows == b_rows and len(a_arrays) == len(names) * 2
    assert a_arrays.keys() == b_arrays.keys()
    for run, arrays in a_arrays.items():
        assert arrays.keys() == b_arrays[run].keys(), run
        for key, value in arrays.items():
            np.testing.assert_array_equal(b_arrays[run][key], value, err_msg=f"{run} {key}")  # bit for bit (NaNs alike)
    # the pool draws the same figures, byte for byte, but the bars of the timings
    figures = sorted(p.name for p in (tmp_path / "serial").glob("*.png"))
    assert figures == sorted(p.name for p in (tmp_path / "parallel").glob("*.png")) and len(figures) == 7
    for name in figures:
        if name != "bars.png":
            assert (tmp_path / "serial" / name).read_bytes() == (tmp_path / "parallel" / name).read_bytes(), name
    # a rerun reuses every stored run, in either mode
    again = compare.run_compare(sources, names, tmp_path / "parallel", quick=True, progress=False, workers=2)
    assert json.loads((tmp_path / "parallel" / "manifest.json").read_text())["reused_runs"] == len(again)


def test_pool_size():
    assert compare.pool_size(1, 20) == 1 and compare.pool_size(4, 3) == 3 and compare.pool_size(2, 0) == 1
    assert compare.pool_size(None, 3) == 1  # fewer than two new runs per process: in this process


def test_pdf_on_request(tmp_path):
    out = tmp_path / "out"
    compare.run_compare([compare.scenarios.load("exp-like").source], ["exact"], out, quick=True, progress=False,
                        figure_formats=("png", "pdf"))
    for stem in ("errors_exp-like", "trajectories_exp-like", "bars"):
        assert (out / f"{stem}.png").is_file() and (out / f"{stem}.pdf").is_file(), stem


def test_a_users_scenario_file_and_a_bad_one(tmp_path):
    src = (compare.scenarios.SCENARIO_DIR / "paper-sim.toml").read_text()
    good = tmp_path / "mine.toml"
    good.write_text(src.replace('name = "paper-sim"', 'name = "mine"').replace("max_steps = 1200", "max_steps = 80"))
    out = tmp_path / "out"
    assert cli.main(["compare", "--scenario", str(good), "--estimators", "exact", "--out", str(out), "--no-progress"]) == 0
    assert json.loads((out / "summary.json").read_text())[0]["scenario"] == "mine"
    bad = tmp_path / "bad.toml"
    bad.write_text(src.replace("max_steps = 1200", 'max_steps = "many"'))
    with pytest.raises(compare.scenarios.ScenarioError, match="max_steps"):
        compare.main(cli.build_parser().parse_args(["compare", "--scenario", str(bad), "--out", str(tmp_path / "never")]))
    assert cli.main(["compare", "--scenario", str(bad), "--out", str(tmp_path / "never"), "--no-progress"]) == 2
    assert not (tmp_path / "never").exists()  # reported before anything ran
    # two files with one name would write one run folder and one figure: refused, naming it, before running
    other = tmp_path / "other.toml"
    other.write_text(src.replace('name = "paper-sim"', 'name = "mine"').replace("seed = 0", "seed = 1"))
    with pytest.raises(compare.scenarios.ScenarioError, match=r"^two scenarios are named 'mine'"):
        compare.main(cli.build_parser().parse_args(["compare", "--scenario", str(good), "--scenario", str(other),
                                                    "--out", str(tmp_path / "never")]))
    assert not (tmp_path / "never").exists()


def test_ts_study_slopes(tmp_path):
    """Open loop, noise-free: Euler's global error is O(T), RK4's O(T^4), the closed form at round-off."""
    data = studies.ts_study(tmp_path, names=["exact", "euler", "rk4"], quick=True, progress=False)
    assert data["slopes"]["euler"] == pytest.approx(1.0, abs=0.15)
    assert data["slopes"]["rk4"] == pytest.approx(4.0, abs=0.5)
    assert data["slopes"]["exact"] is None  # every error below 1e-9 px
    assert max(r["final_s_error_px"] for r in data["rows"] if r["estimator"] == "exact") < 1e-9
    for ext in ("json", "csv", "png", "pdf"):
        assert (tmp_path / f"ts.{ext}").is_file()


def test_duration_and_sources_studies(tmp_path):
    d = studies.duration_study(tmp_path, names=["exact", "hold-last"], quick=True, progress=False, draws=3)
    by = {(r["estimator"], r["duration_s"]): r["mean_s_error_px"] for r in d["rows"]}
    # under exp-like noise the closed form beats holding the last image by far after 10 s
    assert by[("exact", 10.0)] < 0.1 * by[("hold-last", 10.0)]
    assert all(math.isfinite(v) for v in by.values())
    s = studies.sources_study(tmp_path, names=["exact"], quick=True, progress=False, draws=2)
    rms = {r["source"]: r["rms_s_error_px"] for r in s["rows"]}
    assert rms["none"] < 1e-9  # no source, no error: the closed form is exact
    assert all(rms[k] > 1e-3 for k in rms if k != "none")  # every source shows
    for stem in ("duration", "sources"):
        assert (tmp_path / f"{stem}.png").is_file() and (tmp_path / f"{stem}.csv").is_file()
