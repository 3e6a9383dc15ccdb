"""What a user meets when something goes wrong: one-line errors, strict JSON, compare that resumes.

Every bad input ends in ``visloss: error: ...`` naming the field or option, exit code 2 and no traceback;
every JSON file the commands write parses with a strict parser; a rerun of ``compare`` reuses what is
stored and computes the rest, also after an interruption.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from experiments import cli
from experiments.sim import closed_loop
from experiments.sim import scenario as scenarios
from experiments.studies import compare
from tests.helpers import ROOT



def _strict(path: Path):
    def refuse(name):
        raise AssertionError(f"{path}: {name} is not JSON")

    return json.loads(path.read_text(), parse_constant=refuse)


def small_toml(tmp_path: Path, name: str = "small", steps: int = 40, extra: str = "", **replace) -> Path:
    """paper-sim shortened to ``steps`` with an image failure at step 10 for 12 steps (lines replaced first)."""
    src = (scenarios.SCENARIO_DIR / "paper-sim.toml").read_text()
    src = src.replace('name = "paper-sim"', f'name = "{name}"').replace("max_steps = 1200", f"max_steps = {steps}")
    for old, new in replace.items():
        src = src.replace(old, new)
    src = src.split("[[failures]]")[0] + "\n[[failures]]\nstart_step = 10\nlength_steps = 12\n" + extra
    path = tmp_path / f"{name}.toml"
    path.write_text(src)
    return path


def _cli(capsys, *argv) -> tuple[int, str, str]:
    code = cli.main(list(argv))
    out = capsys.readouterr()
    return code, out.out, out.err


# -- one-line errors ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("argv, words", [
    (["run", "no-such-scenario"], "unknown scenario 'no-such-scenario'"),
    (["run", "paper-sim", "--estimator", "nope"], "unknown estimator 'nope'"),
    (["compare", "--estimators", "exact", "nope", "--scenario", "paper-sim"], "unknown estimator 'nope'"),
    (["run", "/no/such/file.toml"], "no-such"),
    (["sweep", "/no/such/spec.toml"], "spec.toml"),
    (["sweep", "report"], "usage"),
])
def test_mistakes_end_in_one_line(capsys, argv, words):
    code, out, err = _cli(capsys, *argv)
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("visloss: error: ") and "Traceback" not in err
    assert words.split("/")[-1].split("-")[0] in lines[0], lines[0]


def test_a_bad_scenario_field_is_named(tmp_path, capsys):
    bad = small_toml(tmp_path, **{"sample_period = 0.05": "sample_period = -0.05"})
    code, _, err = _cli(capsys, "run", str(bad), "--out", str(tmp_path / "never"))
    assert code == 2 and "sample_period" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "never").exists()


def test_an_unusable_out_is_refused_before_any_work(tmp_path, capsys, monkeypatch):
    (tmp_path / "file").write_text("x")
    ran = []
    monkeypatch.setattr(closed_loop, "run", lambda *a, **k: ran.append(a))
    for argv in (["run", "paper-sim", "--out", str(tmp_path / "file")],
                 ["compare", "--scenario", "paper-sim", "--out", str(tmp_path / "file" / "sub")],
                 ["study", "ts", "--quick", "--out", str(tmp_path / "file")]):
        code, _, err = _cli(capsys, *argv)
        assert code == 2 and "--out" in err and "not a folder" in err
    assert not ran


@pytest.mark.parametrize("argv", [["run", "paper-sim", "--seed", "-1"], ["validate", "--cases", "0"],
                                  ["compare", "--seed", "x"]])
def test_bad_numbers_are_named_by_argparse(capsys, argv):
    with pytest.raises(SystemExit) as info:
        cli.main(argv)
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert "argument --" in err and "must be an integer" in err or "invalid" in err


def test_debug_shows_the_traceback(capsys, monkeypatch):
    with pytest.raises(ValueError, match="unknown scenario"):
        cli.main(["--debug", "run", "no-such-scenario"])
    monkeypatch.setenv("VISLOSS_DEBUG", "1")
    with pytest.raises(ValueError, match="unknown scenario"):
        cli.main(["run", "no-such-scenario"])


def test_ctrl_c_is_one_line_and_130(capsys, monkeypatch):
    def interrupt(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(closed_loop, "run", interrupt)
    code, _, err = _cli(capsys, "run", "paper-sim", "--out", "/tmp/visloss-never-written", "--no-figures")
    assert code == 130 and err.strip() == "visloss: interrupted"


def test_the_installed_command_prints_no_traceback(tmp_path):
    """The real entry point, in a subprocess: what a user's terminal shows."""
    proc = subprocess.run([sys.executable, "-m", "experiments.cli", "run", "no-such-scenario"], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert proc.stderr.strip().splitlines() == ["visloss: error: unknown scenario 'no-such-scenario'; built-in: "
                                                "exp-like, paper-sim"]


# -- compare: strict JSON, resume, stale runs, errors, no loss -------------------------------------------------


def _compare(capsys, tmp_path, out, *names, scenario=None):
    path = scenario or small_toml(tmp_path)
    return _cli(capsys, "compare", "--scenario", str(path), "--estimators", *names, "--out", str(out), "--no-progress")


def test_compare_reruns_reuse_stored_runs_and_give_the_same_summary(tmp_path, capsys):
    out = tmp_path / "c"
    code, text, _ = _compare(capsys, tmp_path, out, "exact", "euler")
    assert code == 0 and "reused" not in text
    first = (out / "summary.csv").read_text()
    stamp = (out / "runs" / "small" / "exact" / compare.FINGERPRINT).read_text()
    code, text, _ = _compare(capsys, tmp_path, out, "exact", "euler")
    assert code == 0 and "reused 2 of 2 runs" in text
    assert (out / "summary.csv").read_text() == first
    manifest = _strict(out / "manifest.json")
    assert manifest["reused_runs"] == 2 and manifest["set_aside"] == []
    # another seed is another configuration: nothing reused, and the stored fingerprint is replaced
    code, text, _ = _cli(capsys, "compare", "--scenario", str(tmp_path / "small.toml"), "--estimators", "exact",
                         "--out", str(out), "--no-progress", "--seed", "5")
    assert code == 0 and "reused" not in text
    assert (out / "runs" / "small" / "exact" / compare.FINGERPRINT).read_text() != stamp
    # euler is not part of this comparison: set aside, not left beside the new runs
    assert not (out / "runs" / "small" / "euler").exists()
    assert (out / "stale" / "small" / "euler" / "log.npz").is_file()
    assert "set aside" in text


def test_a_run_that_fails_gets_its_row_and_the_others_are_written(tmp_path, capsys, monkeypatch):
    real = closed_loop.run

    def flaky(sc, name, *a, **k):
        if name == "euler":
            raise ValueError("the landmark is out of view at the start")
        return real(sc, name, *a, **k)

    monkeypatch.setattr(closed_loop, "run", flaky)
    out = tmp_path / "c"
    code, _, _ = _compare(capsys, tmp_path, out, "exact", "euler")
    assert code == 0
    rows = {r["estimator"]: r for r in _strict(out / "summary.json")}
    assert rows["euler"]["aborted"] == "error: the landmark is out of view at the start"
    assert rows["euler"]["max_s_error_px"] is None and rows["euler"]["success"] is False
    assert rows["exact"]["aborted"] is None and rows["exact"]["max_s_error_px"] is not None


def test_interrupted_compare_writes_what_is_done_and_a_rerun_completes(tmp_path, capsys, monkeypatch):
    real = closed_loop.run
    calls = []

    def interrupt_second(sc, name, *a, **k):
        calls.append(name)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(sc, name, *a, **k)

    monkeypatch.setattr(closed_loop, "run", interrupt_second)
    out = tmp_path / "c"
    code, _, err = _compare(capsys, tmp_path, out, "exact", "euler")
    assert code == 130 and err.strip() == "visloss: interrupted"
    assert [r["estimator"] for r in _strict(out / "summary.json")] == ["exact"]
    assert _strict(out / "manifest.json")["interrupted_after_runs"] == 1
    monkeypatch.setattr(closed_loop, "run", real)
    code, text, _ = _compare(capsys, tmp_path, out, "exact", "euler")
    assert code == 0 and "reused 1 of 2 runs" in text
    assert [r["estimator"] for r in _strict(out / "summary.json")] == ["exact", "euler"]


def test_a_scenario_without_image_loss_works_end_to_end(tmp_path, capsys):
    path = small_toml(tmp_path, name="noloss", steps=25)
    path.write_text(path.read_text().split("[[failures]]")[0])
    out = tmp_path / "c"
    code, _, _ = _compare(capsys, tmp_path, out, "exact", scenario=path)
    assert code == 0
    (row,) = _strict(out / "summary.json")
    assert row["loss_steps"] == 0 and row["max_s_error_px"] is None and row["drift_px_per_s"] is None
    for name in ("bars.png", "errors_noloss.png", "trajectories_noloss.png"):
        assert (out / name).is_file()


def test_every_json_a_run_and_a_compare_write_is_strict(tmp_path, capsys):
    """No obstacle: an infinite clearance and an infinite d_coll; no loss: NaN errors. All must be null."""
    path = small_toml(tmp_path, name="open", steps=20)
    text = path.read_text().split("[[walls]]")[0].split("[[circles]]")[0].split("[[failures]]")[0]
    path.write_text(text)
    out = tmp_path / "r"
    assert _cli(capsys, "run", str(path), "--out", str(out), "--no-figures")[0] == 0
    assert _compare(capsys, tmp_path, tmp_path / "c", "exact", scenario=path)[0] == 0
    files = sorted(out.rglob("*.json")) + sorted((tmp_path / "c").rglob("*.json"))
    assert len(files) >= 6
    for f in files:
        _strict(f)
    assert _strict(out / "metrics.json")["min_clearance_m"] is None


def test_casadi_native_output_is_captured(capfd):
    """CVODES prints its own warnings from C, past sys.stderr: none reach the terminal, the error says it all."""
    import numpy as np

    import estimators
    from estimators import DepthCrossingError

    est = estimators.create("casadi")
    with pytest.raises(DepthCrossingError, match="crosses the camera plane"):
        est.propagate(np.array([0.3, 0.2, 0.05]), np.array([0.5, 0.5, 0.5]), 0.0, 0.2)
    out, err = capfd.readouterr()
    assert out == "" and err == ""
    # a good call still works and prints nothing
    assert np.isfinite(est.propagate(np.array([0.0, 0.5, 0.2]), np.array([1.0, 1.0, 0.0]), 0.0, 0.2)).all()
    assert capfd.readouterr() == ("", "")



def _parameter_objects():
    """(class, arguments with one boolean, the field named, the same arguments with a number)."""
    from control.controller import ControlParams
    from robot.camera import PinholeCamera
    from robot.geometry import RobotGeometry
    from robot.sim.encoders import EncoderModel
    from robot.sim.platform import PlatformLimits
    from robot.sim.vision import ImageFailure
    from robot.sim.world import CircularObstacle, Wall

    return [(RobotGeometry, {"Dx": True}, "Dx", {"Dx": 1.0}), (PinholeCamera, {"f": True}, "f", {"f": 1.0}),
            (EncoderModel, {"delay_steps": True}, "delay_steps", {"delay_steps": 1}),
            (EncoderModel, {"drift": (0.0, True, 0.0)}, "drift", {"drift": (0.0, 1.0, 0.0)}),
            (PlatformLimits, {"radius": True}, "radius", {"radius": 1.0}),
            (ImageFailure, {"start_step": True, "length_steps": 3}, "start_step", {"start_step": 1, "length_steps": 3}),
            (Wall, {"start": (0.0, 0.0), "end": (1.0, True)}, "end", {"start": (0.0, 0.0), "end": (1.0, 1.0)}),
            (CircularObstacle, {"center": (0.0, 0.0), "radius": True}, "radius", {"center": (0.0, 0.0), "radius": 1.0}),
            (ControlParams, {"kv": True}, "kv", {"kv": 1.0})]


@pytest.mark.parametrize("index", range(9))
def test_booleans_are_not_numbers_in_any_parameter_object(index):
    cls, bad, field, good = _parameter_objects()[index]
    with pytest.raises(ValueError, match=rf"^{field} must (be a number, not a boolean|hold numbers, not booleans), got {field} = "):
        cls(**bad)
    cls(**good)  # the same value as a number is accepted


def test_every_json_the_studies_and_a_sweep_write_is_strict(tmp_path, capsys):
    """Studies (reduced sizes) and a one-cell sweep with its report: every JSON file parses strictly."""
    import dask.distributed as dd

    from experiments.studies import sweep

    for folder, argv in (("depth", ["study", "depth", "--quick"]),
                         ("ts", ["study", "ts", "--quick", "--estimators", "exact", "euler", "--no-progress"]),
                         ("validate", ["validate", "--quick", "--estimators", "exact", "euler", "--no-progress"])):
        assert _cli(capsys, *argv, "--out", str(tmp_path / folder))[0] == 0
    one = {"name": "one", "scenario": "paper-sim", "estimators": ["exact"], "seeds": 1, "max_steps": 20}
    cluster = dd.LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None)
    client = dd.Client(cluster)
    try:
        sweep.run_sweep(one, tmp_path / "sweep", client=client, progress=False)
    finally:
        client.close()
        cluster.close()
    sweep.report(tmp_path / "sweep")
    for folder in ("depth", "ts", "validate", "sweep"):
        files = sorted((tmp_path / folder).rglob("*.json"))
        assert files, folder
        for f in files:
            _strict(f)
