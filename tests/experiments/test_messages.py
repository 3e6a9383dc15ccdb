"""Messages that name the real cause (issue #29, item 5): what the user reads when something is wrong.

Each test reads the message as the user does, through the command line where that is where it shows
(``cli.main`` with ``capsys``, or a subprocess for what Python itself prints), and checks that it names
the field, the implementation, the column and row, or the file, and that its numbers are short.
"""

from __future__ import annotations

import math
import json
import os
import re
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

import estimators
from estimators import DepthCrossingError, EstimatorResultError
from estimators import _checks as estimator_checks
from estimators.base import Estimator
from experiments import cli
from experiments.logs.export import export_run
from experiments.sim import closed_loop, scenario as scenarios, toml_values
from experiments.sim.scenario import ScenarioWarning
from robot import checks as robot_checks
from robot.landmark import Landmark
from tests.helpers import ROOT

#: a run of digits this long in a message is a number written in full (1e300 with ":.3f" is 300 digits)
LONG_NUMBER = re.compile(r"\d{20,}")


def _cli(capsys, *argv) -> tuple[int, str]:
    code = cli.main(list(argv))
    return code, capsys.readouterr().err


def _one_error_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("visloss: error: "), err
    return lines[0]


# -- 1. absurd and non-finite numbers: named, and written short -------------------------------------------

def test_one_helper_writes_every_number_short_and_the_checks_share_it():
    number = robot_checks.number
    assert number(-4.991670832341415e299, 3) == "-4.99e+299"  # f"{x:.3f}" is 300 digits
    assert (number(math.nan), number(math.inf), number(-math.inf, 3)) == ("nan", "inf", "-inf")
    assert number(10**400) == "1.00e+400" and number(-(10**30)) == "-1.00e+30"  # too large for a float
    assert number(10**15 - 1) == "999999999999999"  # counts and seeds stay whole up to 15 digits
    assert number(0.30000000000000004) == "0.30000000000000004"  # a value given: shortest exact form
    assert number(np.float64(-0.1234), 3) == "-0.123" and number(1e-5, 3) == "1e-05"  # not "0.000"
    assert number(np.float64(2.5)) == "2.5"  # not numpy 2's "np.float64(2.5)"
    # one formatting, not copies: the scenario reader, its values and the estimators' checks use this one
    assert estimator_checks.number is number and toml_values.number is number and scenarios.number is number


def test_an_absurd_scenario_width_is_refused_naming_the_field(tmp_path, capsys):
    """It was "landmark point 2 is behind the camera at start (depth -4991670832...", 300 digits on."""
    code, err = _cli(capsys, "run", "paper-sim", "--set", "landmark.width=1e300", "--out", str(tmp_path / "never"))
    line = _one_error_line(err)
    assert code == 2 and "landmark.width = 1e+300 is an absurd magnitude" in line, line
    assert "behind the camera" not in line and not LONG_NUMBER.search(line) and len(line) < 200
    assert not (tmp_path / "never").exists()
    # an int of 400 digits in a float field: float() raised OverflowError, a traceback past the CLI's boundary
    code, err = _cli(capsys, "run", "paper-sim", "--set", "landmark.height=1" + "0" * 400, "--out", str(tmp_path / "x"))
    line = _one_error_line(err)
    assert code == 2 and "landmark.height = 1.00e+400 is an absurd magnitude" in line, line
    # every float is bounded (a vector's entry named by its index); nan and inf are named as not finite
    with pytest.raises(scenarios.ScenarioError, match=r"^start\.pose\[1\] = -2e\+07 is an absurd magnitude"):
        scenarios.from_dict({**scenarios.load("paper-sim").source, "start": {"pose": [-1.0, -2e7, 0.1], "pan": 0.0}})
    code, err = _cli(capsys, "run", "paper-sim", "--set", "landmark.width=-inf", "--out", str(tmp_path / "x"))
    assert code == 2 and "landmark.width must be a finite number, got -inf" in err


def test_the_scenario_check_writes_a_huge_depth_short():
    """The check after the reader (a landmark behind the camera, outside the image) formats what it computed with
    the shared helper: a scenario built around the reader, 1e300 m away, still reads in one short line."""
    sc = scenarios.load("paper-sim")
    far = sc.replace(landmark=Landmark(sc.landmark.points - [1e300, 0.0, 0.0]))  # far behind
    with pytest.raises(scenarios.ScenarioError) as info:
        scenarios.check(far)
    assert not LONG_NUMBER.search(str(info.value)) and len(str(info.value)) < 160, str(info.value)


# -- 2. a plugin's non-finite result is the plugin's, not a depth crossing ---------------------------------

class _NaNPlugin(Estimator):
    """A broken plugin: NaN for any motion (a zero velocity, the closed loop's warm-up call, is answered)."""

    name = "nan-plugin"
    order = 1

    def _propagate(self, psi, qdot, theta, dt):
        return psi.copy() if not np.any(qdot) else np.full_like(psi, np.nan)


@pytest.fixture
def nan_plugin():
    estimators.register("nan-plugin", _NaNPlugin)
    yield "nan-plugin"
    estimators.unregister("nan-plugin")


def test_a_plugins_nan_is_named_as_its_own_non_finite_result():
    """It was "depth of point 0 (sample 0) reached 0 within the period (dt = 0.05 s, z_k = 2.0)"."""
    psi, qdot = np.array([0.1, -0.2, 0.3, 0.05, 2.0, 1.5]), np.array([0.2, 0.1, 0.0])
    with pytest.raises(EstimatorResultError, match=r"^_NaNPlugin\._propagate \(estimator 'nan-plugin'\) returned a "
                                                   r"non-finite result, psi\[0\] = nan \(sample 0\)") as info:
        _NaNPlugin().propagate(psi, qdot, 0.0, 0.05)
    assert not isinstance(info.value, DepthCrossingError) and "reached 0" not in str(info.value)
    assert isinstance(info.value, RuntimeError)  # a fault of the code (a wrong shape is one too)
    # a NaN where the true depth does reach 0 in the period is still reported as the crossing it is:
    # a point 5 cm ahead, driven at for 0.1 s at 1 m/s
    with pytest.raises(DepthCrossingError, match="reached 0"):
        _NaNPlugin().propagate(np.array([0.0, 0.0, 0.05]), np.array([1.0, 0.0, 0.0]), 0.0, 0.1)


def test_a_plugins_nan_aborts_a_run_naming_it(nan_plugin, tmp_path, capsys):
    """The closed loop took it for a crossing: the run "aborted" at step 0 and ``visloss run`` said success or
    failure as of any run; now it ends in one line naming the plugin, and writes nothing."""
    code, err = _cli(capsys, "run", "paper-sim", "--estimator", nan_plugin, "--set", "max_steps=40", "--set",
                     "failures=[]", "--no-figures", "--out", str(tmp_path / "run"))
    line = _one_error_line(err.split("\r")[-1])  # after the progress bar's carriage returns
    assert code == 2 and "_NaNPlugin._propagate (estimator 'nan-plugin') returned a non-finite result" in line, line
    assert "reached 0" not in line and not (tmp_path / "run" / "metrics.json").exists()


# -- 3. a log's bad cell names its column and row ------------------------------------------------------------

def _csv_log(tmp_path: Path, omega: dict | None = None) -> Path:
    """A 12-period CSV log of a robot at rest seeing one point (explicit window: steps 3..6), with ``omega[row]``
    written as given, and its configuration beside it."""
    rows = ["t,theta,v,omega,varpi,X0_px,Y0_px,visible0,depth0"]
    for k in range(12):
        w = (omega or {}).get(k, "0.0")
        rows.append(f"{0.05 * k!r},0.0,0.0,{w},0.0,10.0,-5.0,1,3.0")
    log = tmp_path / "log.csv"
    log.write_text("\n".join(rows) + "\n")
    (tmp_path / "log.csv.visloss.toml").write_text(
        "[geometry]\nfocal_px = 554.0\n[windows]\nexplicit = [[3, 4]]\nlengths = [4]\n")
    return log


def test_a_cell_that_is_not_a_number_names_its_column_and_row(tmp_path, capsys):
    """It was "could not convert string to float: 'abc'"."""
    log = _csv_log(tmp_path, {5: "abc"})
    code, err = _cli(capsys, "replay", str(log), "--estimators", "exact", "--no-progress", "--out", str(tmp_path / "r"))
    line = _one_error_line(err)
    assert code == 2 and "column 'omega', row 5 (line 7 of the file), t = 0.25 s: 'abc' is not a number" in line, line


def test_an_absurd_velocity_names_the_row_its_stamp_and_column(tmp_path, capsys):
    """It was the estimator's message alone ("depth of point 0 (sample 0) ..."), naming no row of the log."""
    log = _csv_log(tmp_path, {5: "1e300"})
    (tmp_path / "log.csv.visloss.toml").write_text(
        "[geometry]\nfocal_px = 554.0\n[windows]\nexplicit = [[3, 4], [8, 3]]\nlengths = [4]\n")
    code, err = _cli(capsys, "replay", str(log), "--estimators", "exact", "--no-progress", "--out", str(tmp_path / "r"))
    # one bad row fails the window it is in, named in that window's status; the replay goes on
    assert code == 0, err
    rows = json.loads((tmp_path / "r" / "summary.json").read_text())
    (bad,) = [r for r in rows if r["window"] == 0]
    line = bad["status"]
    assert line.startswith("failed: ") and "exact fails at row 5 of the log (t = 0.250000 s)" in line, line
    assert "omega = 1e+300" in line and not LONG_NUMBER.search(line)
    (good,) = [r for r in rows if r["window"] == 1]
    assert good["status"] == "ok" and good["max_s_error_px"] == 0.0  # at rest: nothing moves


# -- 4. visloss's warnings in one line ------------------------------------------------------------------------

def test_visloss_warnings_are_one_line_through_the_cli():
    """It was Python's two lines: ``.../cli.py:199: ScenarioWarning: failures[0] ...`` and the source line
    ``sc = overrides.apply(...)``. A subprocess: Python writes warnings itself, pytest records them."""
    env = {**os.environ, "PYTHONPATH": str(ROOT), "PYTHONWARNINGS": "default"}
    proc = subprocess.run([sys.executable, "-m", "experiments.cli", "run", "paper-sim", "--set", "max_steps=30",
                           "--estimator", "no-such-estimator"], cwd=ROOT, env=env, capture_output=True, text=True,
                          timeout=120)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 2, proc.stderr
    assert lines[0] == ("visloss: warning: failures[0] starts at step 50, after the run's last step (29): "
                        "it never happens"), proc.stderr
    assert lines[1].startswith("visloss: error: unknown estimator 'no-such-estimator'")


def test_one_line_warnings_leave_recording_and_other_packages_alone(capsys, monkeypatch):
    monkeypatch.setattr(warnings, "formatwarning", warnings.formatwarning)  # the test's install is undone after it
    with pytest.warns(ScenarioWarning, match="never happens"):  # a caller that records warnings still does
        assert cli.main(["run", "paper-sim", "--set", "max_steps=30", "--estimator", "no-such-estimator"]) == 2
    capsys.readouterr()
    assert warnings.formatwarning(ScenarioWarning("a\nb"), ScenarioWarning, "x.py", 3) == "visloss: warning: a\n"
    assert warnings.formatwarning(UserWarning("c"), UserWarning, "x.py", 3, "").startswith("x.py:3: UserWarning: c")


# -- 5. export's --out: a file or a folder, by format ----------------------------------------------------------

@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    sc = scenarios.from_dict({**scenarios.load("exp-like").source, "max_steps": 5})
    closed_loop.save_run(closed_loop.run(sc, "exact"), sc, out)
    return out


def test_an_existing_out_of_export_is_named_by_what_the_format_writes(run_dir, tmp_path, capsys):
    """It was "--out FILE: exists and is not a folder" for every format (the results folder check)."""
    log = tmp_path / "run.csv"
    log.write_text("kept")
    code, err = _cli(capsys, "export", str(run_dir), "--out", str(log), "--format", "ros2")
    assert code == 2 and f"--out {log} is a file, ros2 writes a folder" in _one_error_line(err)
    code, err = _cli(capsys, "export", str(run_dir), "--out", str(log), "--format", "csv")
    assert code == 2 and f"--out {log} exists already: export overwrites no log" in _one_error_line(err)
    assert log.read_text() == "kept"
    (tmp_path / "dir.csv").mkdir()
    code, err = _cli(capsys, "export", str(run_dir), "--out", str(tmp_path / "dir.csv"), "--format", "csv")
    assert code == 2 and "is a folder: a csv log is a file named *.csv" in _one_error_line(err)
    code, err = _cli(capsys, "export", str(run_dir), "--out", str(log / "x.csv"), "--format", "csv")
    assert code == 2 and f"--out's folder {log}: exists and is not a folder" in _one_error_line(err)
    # and a new name is written, the format's own way
    assert export_run(run_dir, tmp_path / "new.csv", "csv")[0].is_file()
