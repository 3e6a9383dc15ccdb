"""The numbers users read: ``metrics.json``, ``summary.csv``/``summary.json``, the compare table and manifest.

Every reported number is recomputed from what a run wrote (``log.npz``, ``log.json``) by a route written
separately from the production code, and compared with what the production code reported:

- loss windows (:func:`hand_windows`): one pass over the steps that opens a window where the image goes
  from complete (or the run's start) to incomplete and lengthens the open one while it stays incomplete,
  with Python's ``all()`` over each step's visibility row (production: a start/``None`` state machine over
  ``~visible.all(axis=1)``);
- ``||s - s~||`` and ``||z - z~||`` (:func:`hand_errors`): ``math.sqrt(math.fsum(d * d))`` over Python
  floats per step, a NaN depth (point behind the camera) counted as 0 with ``math.isnan``
  (production: ``np.linalg.norm`` and ``np.nan_to_num``);
- RMS: ``math.sqrt(math.fsum(e * e) / n)``; max and min: the builtins; the drift: the closed-form
  least-squares slope ``sum((t - t_mean)(e - e_mean)) / sum((t - t_mean)^2)`` with ``math.fsum``
  (production: ``np.polyfit``);
- the final feature error: ``||s(last) - s*|| px`` from the logged true features (production: the
  ``feature_error_px`` the run logged at its last step).

Tolerances: a sum of squares in another order and ``math.sqrt`` against ``np.linalg.norm`` differ by a
few ulp, so every error-derived number is compared at ``REL = 1e-12`` relative (observed <= 2.2e-16 on
the busy run); the drift at ``REL_SLOPE = 1e-9`` relative (``np.polyfit`` solves the least squares by SVD
of the Vandermonde matrix, not by the closed form: 1.0e-15 observed on these well-conditioned times).
Maxima, minima, counts, flags and names are compared exactly; what the files hold against what the
functions returned, exactly (floats round-trip through JSON and ``repr``).

The closed-loop run (:func:`busy`) is the paper's simulation made busy: feature noise, encoder noise, a
jittered period, five scheduled failures (one of them one step long, one visible step before the next)
and a thin pole before the landmark that hides some of its points (partial losses) in a window that
lasts to the end of the run and holds a failure (total loss) too. :func:`test_the_busy_run_is_not_trivial` fails if it
stops being so. Hand-made logs (:func:`hand_log`) cover what a run cannot: a window at step 0, a run
without a loss, one-step windows only, a collision, an abort, thresholds hit exactly, NaN depths.
Everything is seeded; ``visloss compare`` runs are a few dozen steps (``QUICK_MAX_STEPS`` patched) and its
figures are replaced by a recorder (they are checked by ``tests/experiments/studies/test_compare.py``).
"""

from __future__ import annotations

import csv
import io
import json
import math
import platform
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

import estimators
import experiments.plots.runs
from experiments.sim import metrics
from experiments import provenance
from experiments import cli
from experiments.sim import closed_loop
from experiments.studies import compare
from experiments.sim import scenario as scenarios
from experiments.sim.runlog import RunLog
from tests.helpers import ROOT

REL = 1e-12
REL_SLOPE = 1e-9
ERROR_KEYS = ("max_s_error_px", "rms_s_error_px", "final_s_error_px", "max_z_error_m", "rms_z_error_m",
              "drift_px_per_s")
WINDOW_KEYS = {"start_step", "length_steps", "max_s_error_px", "rms_s_error_px", "final_s_error_px",
               "max_z_error_m", "rms_z_error_m"}
METRIC_KEYS = {"scenario", "estimator", "seed", "success", "aborted", "final_feature_error_px", "min_clearance_m",
               "collided", "entered_d_minus", "steps", "saturated_steps", "pan_guard_steps", "omega_flips", "varpi_flips",
               "omega_total_variation", "loss_windows", "timing"}


def _reject_constant(name):
    raise ValueError(f"not strict JSON: {name}")


def strict_json(text: str):
    """``json.loads`` that refuses ``NaN``, ``Infinity`` and ``-Infinity`` (what other JSON readers refuse)."""
    return json.loads(text, parse_constant=_reject_constant)


def close(got, want, rel=REL) -> bool:
    if isinstance(want, float) and math.isnan(want):
        return isinstance(got, float) and math.isnan(got)
    if not isinstance(want, float) or isinstance(want, bool):
        return got == want
    return got == pytest.approx(want, rel=rel, abs=0.0)


def toml_source(name: str) -> dict:
    return tomllib.loads((scenarios.SCENARIO_DIR / f"{name}.toml").read_text())


# ----------------------------------------------------------------------------------------------------------
# The independent route


def hand_windows(visible) -> list[tuple[int, int]]:
    """``(start, length)`` of each run of steps with the image incomplete (module docstring)."""
    complete = [all(bool(v) for v in row) for row in np.asarray(visible).tolist()]
    windows: list[list[int]] = []
    for k, ok in enumerate(complete):
        if not ok:
            if k == 0 or complete[k - 1]:
                windows.append([k, 0])
            windows[-1][1] += 1
    return [(a, b) for a, b in windows]


def hand_errors(arrays: dict, px: float) -> tuple[list[float], list[float]]:
    """Per step ``||s - s~||`` (px) and ``||z - z~||`` (m), a NaN true depth counted as 0."""
    s_err, z_err = [], []
    for s, se in zip(arrays["s"].tolist(), arrays["s_est"].tolist()):
        s_err.append(math.sqrt(math.fsum((a - b) ** 2 for a, b in zip(s, se))) * px)
    for z, ze in zip(arrays["z"].tolist(), arrays["z_est"].tolist()):
        z_err.append(math.sqrt(math.fsum(((0.0 if math.isnan(a) else a) - b) ** 2 for a, b in zip(z, ze))))
    return s_err, z_err


def hand_rms(values) -> float:
    return math.sqrt(math.fsum(v * v for v in values) / len(values))


def hand_slope(x, y) -> float:
    """Closed-form least-squares slope of ``y`` against ``x`` (NaN when every ``x`` is the same)."""
    if max(x) == min(x):
        return math.nan
    xm, ym = math.fsum(x) / len(x), math.fsum(y) / len(y)
    return math.fsum((a - xm) * (b - ym) for a, b in zip(x, y)) / math.fsum((a - xm) ** 2 for a in x)


def hand_window_metrics(arrays: dict, px: float) -> list[dict]:
    s_err, z_err = hand_errors(arrays, px)
    out = []
    for start, length in hand_windows(arrays["visible"]):
        se, ze = s_err[start : start + length], z_err[start : start + length]
        out.append({"start_step": start, "length_steps": length, "max_s_error_px": max(se),
                    "rms_s_error_px": hand_rms(se), "final_s_error_px": se[-1], "max_z_error_m": max(ze),
                    "rms_z_error_m": hand_rms(ze)})
    return out


def hand_flips(x: list[float]) -> int:
    """Consecutive increments of opposite sign, both over 0.05 rad/s (metrics' definition), by a loop."""
    inc = [b - a for a, b in zip(x, x[1:])]
    return sum(1 for a, b in zip(inc, inc[1:]) if a * b < 0 and abs(a) > 0.05 and abs(b) > 0.05)


def hand_row(arrays: dict, meta: dict, sc: scenarios.Scenario) -> dict:
    """The summary row of a run from its arrays and ``log.json`` contents (keys of ``compare.ROW_KEYS``)."""
    px = sc.robot.pixels_per_unit
    s_err, z_err = hand_errors(arrays, px)
    t = arrays["t"].tolist()
    se, ze, since = [], [], []
    for start, length in hand_windows(arrays["visible"]):
        for k in range(start, start + length):
            se.append(s_err[k])
            ze.append(z_err[k])
            since.append(t[k] - t[start])
    # the row is named after the scenario it was run in (metrics.json after the log's own label)
    row = {"scenario": sc.name, "estimator": meta["estimator"], "loss_steps": len(se)}
    if se:
        row.update(max_s_error_px=max(se), rms_s_error_px=hand_rms(se), final_s_error_px=se[-1],
                   max_z_error_m=max(ze), rms_z_error_m=hand_rms(ze), drift_px_per_s=hand_slope(since, se))
    else:
        row.update(dict.fromkeys(ERROR_KEYS, math.nan))
    clearance = arrays["clearance"].tolist()
    final = float(arrays["feature_error_px"][-1])
    collided = min(clearance) <= 0
    row.update(us_per_step=meta["timing"]["estimator_us_per_step"], final_feature_error_px=final,
               min_clearance_m=min(clearance), collided=collided, steps=len(t), aborted=meta["aborted"],
               omega_flips=hand_flips([q[1] for q in arrays["q_applied"].tolist()]),
               varpi_flips=hand_flips([q[2] for q in arrays["q_applied"].tolist()]),
               omega_total_variation=sum(abs(b[1] - a[1]) for a, b in zip(arrays["q_applied"].tolist(),
                                                                        arrays["q_applied"].tolist()[1:])),
               success=(not collided) and meta["aborted"] is None and final < sc.success_threshold_px)
    return row


def assert_row(got: dict, want: dict) -> None:
    assert list(got) == list(compare.ROW_KEYS)
    for key in compare.ROW_KEYS:
        rel = REL_SLOPE if key == "drift_px_per_s" else REL
        assert close(got[key], want[key], rel), (key, got[key], want[key])
        assert type(got[key]) is type(want[key]) or got[key] is None, (key, type(got[key]), type(want[key]))


def read_run(folder: Path) -> tuple[dict, dict, dict]:
    """``log.npz`` arrays, ``log.json`` and ``metrics.json`` of a run folder, read without :class:`RunLog`."""
    with np.load(folder / "log.npz") as data:
        arrays = {k: data[k] for k in data.files}
    return arrays, strict_json((folder / "log.json").read_text()), strict_json((folder / "metrics.json").read_text())


# ----------------------------------------------------------------------------------------------------------
# The busy closed-loop run


def busy_source() -> dict:
    src = toml_source("paper-sim")
    src.update(name="busy", seed=7, max_steps=150, sample_period_jitter=0.003)
    # the layout paper-sim had before issue #14 (the pole below is placed for it)
    src["start"] = {"pose": [0.0, 1.0, 0.0], "pan": -0.15}
    src["walls"] = [{"start": [2.4, -0.3], "end": [2.2, 1.8], "height": 0.25}]
    src["circles"] = [{"center": [3.4, -1.0], "radius": 0.25, "height": 1.2}]
    src["control"].update(d_minus=0.30, d0=0.60, d_plus=0.80)
    src["camera"]["feature_noise_px"] = 0.5
    src["encoders"] = {"velocity_noise_std": [0.002, 0.003, 0.003]}
    src["failures"] = [{"start_step": s, "length_steps": n} for s, n in ((1, 3), (40, 25), (70, 1), (72, 2), (130, 5))]
    # a thin pole just before the landmark: from step 122 it hides some of the points
    src["circles"].append({"center": [5.5, 0.06], "radius": 0.02, "height": 2.0})
    return src


@pytest.fixture(scope="module")
def busy():
    sc = scenarios.from_dict(busy_source())
    return sc, closed_loop.run(sc, "euler")


@pytest.fixture
def busy_saved(busy, tmp_path):
    sc, log = busy
    folder = tmp_path / "runs" / "busy" / "euler"
    returned = closed_loop.save_run(log, sc, folder)
    return sc, log, folder, returned


def test_the_busy_run_is_not_trivial(busy):
    sc, log = busy
    visible = np.asarray(log["visible"])
    seen = visible.sum(axis=1)
    windows = hand_windows(visible)
    assert sc.camera.feature_noise_px > 0 and log.steps == sc.max_steps == 150 and log.aborted is None
    assert len(windows) >= 5
    assert ((seen > 0) & (seen < visible.shape[1])).sum() >= 10  # partial losses
    assert (seen == 0).sum() >= 10  # total losses
    assert any(length == 1 for _, length in windows)  # a one-step window
    assert any(b[0] - (a[0] + a[1]) == 1 for a, b in zip(windows, windows[1:]))  # windows one step apart
    assert windows[-1][0] + windows[-1][1] == log.steps  # a window lasting to the end
    s_err, z_err = hand_errors(log.arrays, sc.robot.pixels_per_unit)
    complete = visible.all(axis=1)
    assert min(e for e, c in zip(s_err, complete) if c) > 0  # noise: the estimate is the noisy measurement
    assert len(set(s_err)) == log.steps and max(z_err) > 0
    dt = np.diff(log["t"])
    assert dt.std() > 1e-4  # jittered period: time since a window's start is not the step count times T


def test_metrics_json_is_what_the_log_says(busy_saved):
    """Every key of ``metrics.json``, recomputed from ``log.npz``/``log.json`` by the route of the docstring."""
    sc, log, folder, returned = busy_saved
    arrays, meta, m = read_run(folder)
    assert set(m) == METRIC_KEYS and returned == m
    assert metrics.run_metrics(log, sc) == m
    want_windows = hand_window_metrics(arrays, sc.robot.pixels_per_unit)
    assert [(w["start_step"], w["length_steps"]) for w in m["loss_windows"]] == hand_windows(arrays["visible"])
    assert len(m["loss_windows"]) == len(want_windows) >= 5
    for got, want in zip(m["loss_windows"], want_windows):
        assert set(got) == WINDOW_KEYS
        for key in WINDOW_KEYS:
            assert close(got[key], want[key]), (got["start_step"], key, got[key], want[key])
    s_star, _ = sc.desired_features()
    last = arrays["s"][-1].tolist()
    final = math.sqrt(math.fsum((a - b) ** 2 for a, b in zip(last, s_star.tolist()))) * sc.robot.pixels_per_unit
    assert close(m["final_feature_error_px"], final)
    clearance = arrays["clearance"].tolist()
    assert m["min_clearance_m"] == min(clearance) > 0
    assert m["collided"] is False and m["entered_d_minus"] is (min(clearance) < sc.control.collision.minus)
    assert m["success"] is False  # the run is cut at 150 steps, far from s*
    assert m["aborted"] is None and meta["aborted"] is None
    assert m["steps"] == len(arrays["t"]) == 150
    assert m["saturated_steps"] == sum(any(r) for r in arrays["saturated"].tolist()) > 0
    assert m["pan_guard_steps"] == sum(bool(v) for v in arrays["pan_guarded"].tolist())
    assert m["timing"] == meta["timing"] == log.timing
    assert (m["scenario"], m["estimator"], m["seed"]) == (meta["scenario"], meta["estimator"], meta["seed"]) == ("busy", "euler", 7)


def test_log_files_hold_the_run(busy_saved):
    sc, log, folder, _ = busy_saved
    arrays, meta, _ = read_run(folder)
    assert set(arrays) == set(log.arrays)
    for key, value in log.arrays.items():
        assert arrays[key].dtype == value.dtype and np.array_equal(arrays[key], value, equal_nan=True), key
    assert meta["config"] == sc.source == busy_source()
    assert set(meta) == {"scenario", "estimator", "seed", "timing", "aborted", "config"}
    again = RunLog.load(folder / "log.npz")
    assert (again.scenario, again.estimator, again.seed, again.timing, again.aborted) == ("busy", "euler", 7, log.timing, None)
    assert again.steps == 150
    assert metrics.run_metrics(again, sc) == metrics.run_metrics(log, sc)


def test_summary_row_is_what_the_log_says(busy_saved, tmp_path):
    """``compare.row`` and the summary files it feeds, against the hand-made row from the files on disk."""
    sc, log, folder, _ = busy_saved
    arrays, meta, _ = read_run(folder)
    want = hand_row(arrays, meta, sc)
    assert want["loss_steps"] == sum(n for _, n in hand_windows(arrays["visible"])) > 30
    assert want["drift_px_per_s"] != 0 and math.isfinite(want["drift_px_per_s"])
    got = compare.row(RunLog.load(folder / "log.npz"), sc)
    assert_row(got, want)
    assert compare.row(log, sc) == got
    compare.write_summary([got], tmp_path)
    rows = strict_json((tmp_path / "summary.json").read_text())
    assert rows == [got]  # every value finite here: nothing to replace
    with open(tmp_path / "summary.csv", newline="") as fh:
        (cells,) = list(csv.DictReader(fh))
    for key in compare.ROW_KEYS:
        value = got[key]
        if isinstance(value, bool) or value is None:
            assert cells[key] == ("" if value is None else str(value)), key
        elif isinstance(value, float):
            assert float(cells[key]) == value, key  # repr: the float round-trips exactly
        else:
            assert cells[key] == str(value), key


# ----------------------------------------------------------------------------------------------------------
# Hand-made logs whose numbers are known by hand

#: t with uneven periods; two points; windows (0, 2) at the start, (3, 1) one step after it, (5, 3) mixing
#: partial and total loss, (10, 2) lasting to the end. Steps 2, 4, 8, 9 (image complete) carry huge
#: errors, so any window off by a step shows.
T = [0.00, 0.05, 0.10, 0.16, 0.20, 0.25, 0.31, 0.36, 0.40, 0.45, 0.50, 0.56]
VISIBLE = ["..", ".x", "xx", "x.", "xx", "..", "x.", "..", "xx", "xx", ".x", ".."]
S_ERR = [1.0, 2.0, 100.0, 4.0, 200.0, 3.0, 5.0, 7.0, 300.0, 400.0, 8.0, 6.0]
Z_ERR = [0.1, 0.2, 9.0, 0.4, 9.0, 0.7, 0.5, 0.3, 9.0, 9.0, 0.6, 0.8]
HAND_WINDOWS = [
    {"start_step": 0, "length_steps": 2, "max_s_error_px": 2.0, "rms_s_error_px": math.sqrt(2.5),
     "final_s_error_px": 2.0, "max_z_error_m": 0.2, "rms_z_error_m": math.sqrt(0.025)},
    {"start_step": 3, "length_steps": 1, "max_s_error_px": 4.0, "rms_s_error_px": 4.0,
     "final_s_error_px": 4.0, "max_z_error_m": 0.4, "rms_z_error_m": 0.4},
    {"start_step": 5, "length_steps": 3, "max_s_error_px": 7.0, "rms_s_error_px": math.sqrt(83 / 3),
     "final_s_error_px": 7.0, "max_z_error_m": 0.7, "rms_z_error_m": math.sqrt(0.83 / 3)},
    {"start_step": 10, "length_steps": 2, "max_s_error_px": 8.0, "rms_s_error_px": math.sqrt(50.0),
     "final_s_error_px": 6.0, "max_z_error_m": 0.8, "rms_z_error_m": math.sqrt(0.5)},
]
#: Applied omega and varpi: increments +.1 -.1 +.1 (two omega flips), +.03 -.03 (under 0.05: none), and
#: varpi +.06 -.06 (one flip); omega's total variation is 0.46 rad/s.
Q_OMEGA = [0.0, 0.1, 0.0, 0.1, 0.1, 0.1, 0.13, 0.1, 0.1, 0.0, 0.0, 0.0]
Q_VARPI = [0.0, 0.06, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
TIMING = {"simulator_us_per_step": 11.0, "controller_us_per_step": 22.0, "estimator_us_per_step": 33.0}


@pytest.fixture(scope="module")
def paper():
    return scenarios.from_dict(toml_source("paper-sim"))


def hand_log(paper, t=T, visible=VISIBLE, s_err=S_ERR, z_err=Z_ERR, clearance_min=0.5, final_px=0.5,
             aborted=None, nan_depth_at=None) -> RunLog:
    """Two points; ``||s - s~||`` = ``s_err`` px (all on the first coordinate), ``||z - z~||`` = ``z_err``."""
    n = len(t)
    px = paper.robot.pixels_per_unit
    s = np.tile([0.1, -0.2, 0.3, 0.05], (n, 1))
    s_est = s.copy()
    s_est[:, 0] -= np.asarray(s_err) / px
    z = np.full((n, 2), 2.0)
    z_est = z.copy()
    z_est[:, 0] += np.asarray(z_err)
    if nan_depth_at is not None:  # the second point behind the camera: its depth error is |0 - z~|
        k = nan_depth_at
        z[k] = [2.0, np.nan]
        z_est[k] = [2.0, z_err[k]]
    clearance = np.linspace(1.0, 2.0, n)
    clearance[n // 2] = clearance_min
    feature = np.linspace(50.0, 10.0, n)
    feature[-1] = final_px
    saturated = np.zeros((n, 3), dtype=bool)
    saturated[1, 0] = saturated[2] = saturated[n - 1, 2] = True  # 3 steps saturated, 5 flags
    pan = np.zeros(n, dtype=bool)
    pan[[0, 3]] = True
    arrays = {"t": np.asarray(t, dtype=float), "s": s, "s_est": s_est, "z": z, "z_est": z_est,
              "visible": np.array([[c == "x" for c in v] for v in visible]), "clearance": clearance,
              "feature_error_px": feature, "saturated": saturated, "pan_guarded": pan,
              "q_applied": np.column_stack([np.full(n, 0.2), Q_OMEGA[:n], Q_VARPI[:n]])}
    return RunLog("hand", "made", 5, arrays, dict(TIMING), aborted)


def test_hand_made_windows_and_errors(paper):
    log = hand_log(paper, nan_depth_at=6)
    assert hand_windows(log["visible"]) == [(0, 2), (3, 1), (5, 3), (10, 2)]
    assert metrics.loss_windows(log["visible"]) == [(0, 2), (3, 1), (5, 3), (10, 2)]
    s_err, z_err = metrics.estimation_errors(log, paper.robot.pixels_per_unit)
    assert s_err == pytest.approx(S_ERR, rel=REL) and z_err == pytest.approx(Z_ERR, rel=REL)
    m = metrics.run_metrics(log, paper)
    assert [w["start_step"] for w in m["loss_windows"]] == [0, 3, 5, 10]
    for got, want in zip(m["loss_windows"], HAND_WINDOWS, strict=True):
        assert set(got) == WINDOW_KEYS
        for key in WINDOW_KEYS:
            assert close(got[key], want[key]), (want["start_step"], key)
            assert type(got[key]) is type(want[key]), key


def test_hand_made_row(paper):
    log = hand_log(paper)
    row = compare.row(log, paper)
    # pooled lost steps 0, 1, 3, 5, 6, 7, 10, 11: errors 1 2 4 3 5 7 8 6, depths .1 .2 .4 .7 .5 .3 .6 .8;
    # times since their window's start 0 .05 0 0 .06 .11 0 .06: slope 0.27 / 0.012 = 22.5 px/s
    want = {"scenario": "paper-sim", "estimator": "made", "max_s_error_px": 8.0, "rms_s_error_px": math.sqrt(25.5),
            "final_s_error_px": 6.0, "max_z_error_m": 0.8, "rms_z_error_m": math.sqrt(0.255),
            "drift_px_per_s": 22.5, "us_per_step": 33.0, "success": True, "final_feature_error_px": 0.5,
            "min_clearance_m": 0.5, "collided": False, "omega_flips": 2, "varpi_flips": 1,
            "omega_total_variation": 0.46, "steps": 12, "loss_steps": 8, "aborted": None}
    assert_row(row, want)
    assert hand_slope([0, 0.05, 0, 0, 0.06, 0.11, 0, 0.06], [1, 2, 4, 3, 5, 7, 8, 6]) == pytest.approx(22.5, rel=1e-12)
    arrays = dict(log.arrays)
    assert_row(row, hand_row(arrays, {"scenario": "hand", "estimator": "made", "timing": TIMING, "aborted": None}, paper))


def test_a_run_without_a_loss(paper):
    log = hand_log(paper, visible=["xx"] * len(T))
    m = metrics.run_metrics(log, paper)
    assert m["loss_windows"] == []
    row = compare.row(log, paper)
    for key in ERROR_KEYS:
        assert isinstance(row[key], float) and math.isnan(row[key]), key
    assert row["loss_steps"] == 0 and row["steps"] == 12 and row["us_per_step"] == 33.0 and row["success"] is True
    assert list(row) == list(compare.ROW_KEYS)


def test_one_step_windows_have_no_drift(paper):
    log = hand_log(paper, visible=["xx", ".x", "xx", "xx", "..", "xx", "x.", "xx", "xx", "xx", "xx", "xx"])
    row = compare.row(log, paper)
    assert math.isnan(row["drift_px_per_s"])  # a slope against one time (0) only is undefined
    assert row["loss_steps"] == 3 and row["max_s_error_px"] == pytest.approx(200.0, rel=REL)
    assert row["final_s_error_px"] == pytest.approx(5.0, rel=REL) and row["rms_s_error_px"] == pytest.approx(
        math.sqrt((4 + 40000 + 25) / 3), rel=REL)


def test_one_window_of_two_steps(paper):
    log = hand_log(paper, visible=["xx"] * 6 + ["x.", ".."] + ["xx"] * 4)
    row = compare.row(log, paper)
    assert row["drift_px_per_s"] == pytest.approx((7.0 - 5.0) / (0.36 - 0.31), rel=REL_SLOPE)
    assert (row["max_s_error_px"], row["final_s_error_px"], row["loss_steps"]) == pytest.approx((7.0, 7.0, 2), rel=REL)
    assert row["max_z_error_m"] == pytest.approx(0.5, rel=REL)


@pytest.mark.parametrize(
    "clearance_min, final_px, aborted, success, collided, entered",
    [
        (0.5, 0.5, None, True, False, False),
        (0.5, 1.0, None, False, False, False),  # final error at the threshold: not below it
        (0.5, 0.9999, None, True, False, False),
        (0.4, 0.5, None, True, False, False),  # at d- exactly: not inside it
        (0.3999, 0.5, None, True, False, True),
        (0.0, 0.5, None, False, True, True),  # clearance 0 is a contact
        (-0.01, 0.5, None, False, True, True),
        (0.5, 0.5, "step 3: a landmark point is behind the camera", False, False, False),
    ],
)
def test_success_collision_and_abort(paper, clearance_min, final_px, aborted, success, collided, entered):
    log = hand_log(paper, clearance_min=clearance_min, final_px=final_px, aborted=aborted)
    assert paper.success_threshold_px == 1.0 and paper.control.collision.minus == 0.4
    m = metrics.run_metrics(log, paper)
    assert (m["omega_flips"], m["varpi_flips"]) == (2, 1)
    assert m["omega_total_variation"] == pytest.approx(0.46, rel=1e-12)
    assert (m["success"], m["collided"], m["entered_d_minus"], m["aborted"]) == (success, collided, entered, aborted)
    assert m["min_clearance_m"] == clearance_min and m["final_feature_error_px"] == final_px
    assert (m["saturated_steps"], m["pan_guard_steps"], m["steps"]) == (3, 2, 12)
    assert (m["scenario"], m["estimator"], m["seed"], m["timing"]) == ("hand", "made", 5, TIMING)
    row = compare.row(log, paper)
    assert (row["success"], row["collided"], row["aborted"], row["min_clearance_m"]) == (success, collided, aborted, clearance_min)
    assert row["final_feature_error_px"] == final_px


def test_run_log_round_trip(paper, tmp_path):
    log = hand_log(paper, aborted="step 9: stopped", nan_depth_at=4)
    assert log.steps == 12 and log["t"] is log.arrays["t"]
    path = tmp_path / "deep" / "er" / "log.npz"  # parents created
    config = {"name": "hand", "gain": np.float64(0.5), "vec": np.arange(3), "flag": np.bool_(True)}
    assert log.save(path, config) == path
    meta = strict_json(path.with_suffix(".json").read_text())
    assert meta == {"scenario": "hand", "estimator": "made", "seed": 5, "timing": TIMING,
                    "aborted": "step 9: stopped", "config": {"name": "hand", "gain": 0.5, "vec": [0, 1, 2], "flag": True}}
    back = RunLog.load(path)
    assert (back.scenario, back.estimator, back.seed, back.timing, back.aborted) == ("hand", "made", 5, TIMING, "step 9: stopped")
    assert set(back.arrays) == set(log.arrays)
    for key in log.arrays:
        assert back[key].dtype == log[key].dtype and np.array_equal(back[key], log[key], equal_nan=True), key
    # without a configuration, and an older log.json without "aborted"
    log.save(tmp_path / "bare.npz")
    bare = json.loads((tmp_path / "bare.json").read_text())
    assert bare["config"] == {}
    del bare["aborted"]
    (tmp_path / "bare.json").write_text(json.dumps(bare))
    assert RunLog.load(tmp_path / "bare.npz").aborted is None


def test_save_run_writes_the_three_files(paper, tmp_path):
    log = hand_log(paper)
    out = tmp_path / "a" / "b"
    m = closed_loop.save_run(log, paper, out)
    assert sorted(p.name for p in out.iterdir()) == ["log.json", "log.npz", "metrics.json"]
    assert strict_json((out / "metrics.json").read_text()) == m == metrics.run_metrics(log, paper)
    assert strict_json((out / "log.json").read_text())["config"] == toml_source("paper-sim")
    assert closed_loop.save_run(log, paper, out) == m  # an existing folder is fine


# ----------------------------------------------------------------------------------------------------------
# Summary files and table


def test_summary_files_are_strict_and_exact(paper, tmp_path):
    lossless = compare.row(hand_log(paper, visible=["xx"] * len(T)), paper)
    busy_row = compare.row(hand_log(paper, aborted="step 2: gone"), paper)
    odd = dict(busy_row, max_s_error_px=math.inf, min_clearance_m=-math.inf, us_per_step=0.1 + 0.2)
    compare.write_summary([busy_row, lossless, odd], tmp_path)
    rows = strict_json((tmp_path / "summary.json").read_text())  # no NaN / Infinity tokens
    assert [list(r) for r in rows] == [list(compare.ROW_KEYS)] * 3
    assert rows[0] == busy_row
    assert all(rows[1][k] is None for k in ERROR_KEYS) and rows[1]["loss_steps"] == 0 and rows[1]["aborted"] is None
    assert rows[2]["max_s_error_px"] is None and rows[2]["min_clearance_m"] is None and rows[2]["us_per_step"] == 0.1 + 0.2
    assert rows[2]["rms_s_error_px"] == busy_row["rms_s_error_px"]
    text = (tmp_path / "summary.csv").read_bytes().decode()  # csv writes \r\n line ends
    lines = text.split("\r\n")
    assert lines[0] == ",".join(compare.ROW_KEYS) and lines[-1] == "" and len(lines) == 5
    cells = list(csv.DictReader(io.StringIO(text)))
    assert cells[0]["aborted"] == "step 2: gone" and cells[1]["aborted"] == ""
    assert cells[0]["success"] == "False" and cells[1]["success"] == "True" and cells[0]["steps"] == "12"
    assert cells[1]["max_s_error_px"] == "nan" and cells[2]["max_s_error_px"] == "inf" and cells[2]["min_clearance_m"] == "-inf"
    assert cells[2]["us_per_step"] == "0.30000000000000004"  # repr: every digit
    assert cells[0]["drift_px_per_s"] == repr(busy_row["drift_px_per_s"])
    assert cells[0]["scenario"] == "paper-sim" and cells[0]["loss_steps"] == "8"


@pytest.mark.parametrize("value, expected", [(math.inf, None), (-math.inf, None), (math.nan, None), (1.5, 1.5),
                                             (0.0, 0.0), (3, 3), (True, True), ("x", "x"), (None, None),
                                             (np.float64("inf"), None), (np.float64(2.5), 2.5), (np.int64(4), 4),
                                             (np.bool_(True), True)])
def test_json_value(value, expected):
    got = provenance.json_safe(value)
    assert got == expected and type(got) is type(expected)
    assert provenance.json_safe({"a": [value, (value,)]}) == {"a": [expected, [expected]]}


TABLE_ROW = {"scenario": "paper-sim", "estimator": "hold-last", "max_s_error_px": 1.23456, "rms_s_error_px": 0.000123456,
             "final_s_error_px": 98765.4, "max_z_error_m": 0.0123, "rms_z_error_m": 0.5, "drift_px_per_s": -2.5,
             "us_per_step": 45.6, "success": False, "final_feature_error_px": 297.96, "min_clearance_m": 1.5364,
             "collided": False, "steps": 600, "loss_steps": 200, "aborted": None}


def test_format_table():
    other = dict(TABLE_ROW, scenario="exp-like", estimator="exact", max_s_error_px=math.nan, success=True, us_per_step=7.49)
    expected = "\n".join([
        "scenario   estimator    max s px   rms s px final s px   max z m drift px/s  us/step success  final px clear m "
        "steps  ended",
        "-" * 123,
        "paper-sim  hold-last        1.23   0.000123   9.88e+04     0.012       -2.5       46   False       298   1.536 "
        "  600  cut at 600 steps",
        "exp-like   exact             nan   0.000123   9.88e+04     0.012       -2.5        7    True       298   1.536 "
        "  600  success",
    ])
    assert compare.format_table([TABLE_ROW, other], {"paper-sim": 600, "exp-like": 600}) == expected
    assert compare.format_table([]) == "\n".join(expected.split("\n")[:2])
    # without the caps a run that stopped short of its goal cannot be told from one cut at max_steps
    assert compare.format_table([TABLE_ROW]).endswith("  600  stopped off the goal")


def test_ended_names_why_each_run_stopped():
    """Each way a run ends has its own words, in the order the loop decides them (an abort or an error first,
    then a collision, then success), and a run that reached its cap is called cut, not failed."""
    base = dict(TABLE_ROW, success=False, collided=False, aborted=None, steps=600)
    assert compare.ended(base, 600) == "cut at 600 steps"
    assert compare.ended(dict(base, steps=599), 600) == "stopped off the goal"
    assert compare.ended(dict(base, steps=601), 600) == "cut at 601 steps"
    assert compare.ended(dict(base, success=True), 600) == "success"
    assert compare.ended(dict(base, collided=True, success=True), 600) == "collided"
    assert compare.ended(dict(base, aborted="step 3: a landmark point is behind the camera", collided=True), 600) == \
        "aborted (step 3: a landmark point is behind the camera)"
    assert compare.ended(dict(base, aborted="error: overflow"), 600) == "error: overflow"
    rows = [base, dict(base, success=True), dict(base, scenario="exp-like")]
    note = compare.cut_note(rows, {"paper-sim": 600, "exp-like": 900}, quick=True)
    assert note.startswith("note: 1 of 3 runs were cut at max_steps") and f"{compare.QUICK_MAX_STEPS} steps" in note
    assert "the scenarios' max_steps" in compare.cut_note(rows, {"paper-sim": 600}, quick=False)
    assert compare.cut_note(rows[1:], {"paper-sim": 600, "exp-like": 900}, quick=True) is None


# ----------------------------------------------------------------------------------------------------------
# visloss compare end to end (a few dozen steps; figures recorded, not drawn)


@pytest.fixture
def no_figures(monkeypatch):
    calls = []
    monkeypatch.setattr(experiments.plots.runs, "comparison_figures", lambda *a, **k: calls.append(a))
    return calls


def small_source(name="small", max_steps=1200) -> dict:
    src = toml_source("paper-sim")
    src.update(name=name, seed=11)
    if max_steps is None:
        del src["max_steps"]
    else:
        src["max_steps"] = max_steps
    src["camera"]["feature_noise_px"] = 0.5
    src["failures"] = [{"start_step": 5, "length_steps": 6}, {"start_step": 14, "length_steps": 4}]
    return src


def test_cli_compare_quick(tmp_path, monkeypatch, no_figures, capsys):
    """``--quick`` caps the steps; every summary row is what its run's files say; the manifest replays it."""
    monkeypatch.setattr(compare, "QUICK_MAX_STEPS", 25)
    monkeypatch.setattr(sys, "argv", ["/bin/visloss", "compare", "--quick"])
    path = tmp_path / "small.toml"
    path.write_text((scenarios.SCENARIO_DIR / "paper-sim.toml").read_text().replace('name = "paper-sim"', 'name = "small"')
                    .replace("start_step = 50\nlength_steps = 200", "start_step = 5\nlength_steps = 6")
                    .replace("feature_noise_px = 0.0", "feature_noise_px = 0.5")
                    # turning at the start, so that the features move while the image is lost
                    .replace("pose = [-1.0, -0.9, 0.1]\npan = 0.0", "pose = [-1.0, -0.9, 0.1]\npan = -0.3"))
    out = tmp_path / "out"
    argv = ["compare", "--quick", "--scenario", str(path), "--estimators", "exact", "hold-last", "--seed", "3",
            "--out", str(out), "--no-progress"]
    assert cli.main(argv) == 0
    rows = strict_json((out / "summary.json").read_text())
    sc = scenarios.from_dict({**tomllib.loads(path.read_text()), "seed": 3, "max_steps": 25})
    assert [(r["scenario"], r["estimator"]) for r in rows] == [("small", "exact"), ("small", "hold-last")]
    for r in rows:
        arrays, meta, m = read_run(out / "runs" / "small" / r["estimator"])
        assert r["steps"] == m["steps"] == 25 and meta["seed"] == 3 and meta["config"]["max_steps"] == 25
        assert r["loss_steps"] == 6
        want = hand_row(arrays, meta, sc)
        for key in compare.ROW_KEYS:
            rel = REL_SLOPE if key == "drift_px_per_s" else REL
            assert close(r[key], want[key], rel), (r["estimator"], key)
    assert rows[1]["max_s_error_px"] > rows[0]["max_s_error_px"]  # holding the last image is worse
    with open(out / "summary.csv", newline="") as fh:
        assert [c["estimator"] for c in csv.DictReader(fh)] == ["exact", "hold-last"]
    printed = capsys.readouterr().out
    note = "note: 2 of 2 runs were cut at max_steps before reaching the goal (--quick caps every run at 25 steps): " \
        "their success is False and their final errors are those of unfinished runs"
    assert printed == compare.format_table(rows, {"small": 25}) + \
        f"\n{note}\n\nwrote {out}/ (summary.csv, summary.json, manifest.json, runs/, figures)\n"
    assert printed.splitlines()[2].endswith("   25  cut at 25 steps")
    manifest = strict_json((out / "manifest.json").read_text())
    assert manifest["command"] == ["visloss", "compare", "--quick"] and manifest["quick"] is True
    assert manifest["scenarios"] == [{**tomllib.loads(path.read_text()), "seed": 3, "max_steps": 25}]
    assert manifest["estimators"] == {n: json.loads(json.dumps(estimators.get(n).properties())) for n in ("exact", "hold-last")}
    assert manifest["versions"] == provenance.versions()
    # (dirtiness can change while the test runs: other edits to the checkout)
    assert set(manifest["git"]) == {"commit", "dirty"} and manifest["git"]["commit"] == provenance.git_state()["commit"]
    (logs, built, fig_rows, fig_out), = no_figures
    assert fig_rows == rows and Path(fig_out) == out and [b.name for b in built] == ["small"]
    assert sorted(logs) == [("small", "exact"), ("small", "hold-last")]
    assert all(log.steps == 25 for log in logs.values())
    # the manifest replays the same numbers (timings excepted), with or without --quick on the replay
    monkeypatch.setattr(compare, "QUICK_MAX_STEPS", 10)
    assert cli.main(["compare", "--replay", str(out / "manifest.json"), "--quick", "--out", str(tmp_path / "re"),
                     "--no-progress"]) == 0
    again = strict_json((tmp_path / "re" / "summary.json").read_text())
    assert [{k: v for k, v in r.items() if k != "us_per_step"} for r in again] == \
        [{k: v for k, v in r.items() if k != "us_per_step"} for r in rows]


def test_quick_caps_and_fills_max_steps(tmp_path, monkeypatch, no_figures):
    monkeypatch.setattr(compare, "QUICK_MAX_STEPS", 22)
    sources = [small_source("capped", 1200), small_source("short", 19), small_source("unset", None)]
    out = tmp_path / "not" / "yet"  # parents created
    rows = compare.run_compare(sources, ["exact"], out, quick=True, progress=False, argv=["x"])
    assert [(r["scenario"], r["steps"]) for r in rows] == [("capped", 22), ("short", 19), ("unset", 22)]
    manifest = strict_json((out / "manifest.json").read_text())
    assert [s["max_steps"] for s in manifest["scenarios"]] == [22, 19, 22] and manifest["quick"] is True
    assert [s["seed"] for s in manifest["scenarios"]] == [11, 11, 11] and manifest["command"] == ["x"]
    assert sources[0]["max_steps"] == 1200 and "max_steps" not in sources[2]  # the caller's dicts are left alone
    # not quick (the default): nothing is capped; an existing folder is written into
    rows = compare.run_compare([small_source("long", 30)], ["exact"], out, progress=False)
    assert rows[0]["steps"] == 30
    assert strict_json((out / "manifest.json").read_text())["quick"] is False


def test_overrides_command_and_progress(tmp_path, monkeypatch, no_figures, capsys):
    monkeypatch.setattr(sys, "argv", ["prog", "compare", "--anything"])
    src = dict(small_source("img", 12), measurement="image")
    rows = compare.run_compare([src], ["exact"], tmp_path / "o", seed=4, measurement="geometric")  # progress bar by default
    err = capsys.readouterr().err
    assert any(part.startswith("compare: 100%") and "1/1" in part for part in err.split("\r")), err
    assert "run/s" in err or "s/run" in err
    manifest = strict_json((tmp_path / "o" / "manifest.json").read_text())
    assert manifest["command"] == ["prog", "compare", "--anything"]
    assert manifest["scenarios"][0]["seed"] == 4 and manifest["scenarios"][0]["measurement"] == "geometric"
    meta = strict_json((tmp_path / "o" / "runs" / "img" / "exact" / "log.json").read_text())
    assert meta["seed"] == 4 and meta["config"]["measurement"] == "geometric" and rows[0]["steps"] == 12
    # no override: the scenario's own seed and measurement
    compare.run_compare([small_source("plain", 12)], ["exact"], tmp_path / "p", progress=False)
    assert capsys.readouterr().err == ""
    meta = strict_json((tmp_path / "p" / "runs" / "plain" / "exact" / "log.json").read_text())
    assert meta["seed"] == 11 and "measurement" not in meta["config"]


def test_unknown_estimator_fails_before_running(tmp_path, no_figures):
    with pytest.raises(ValueError, match="no-such-estimator"):
        compare.run_compare([small_source()], ["exact", "no-such-estimator"], tmp_path / "u", progress=False)
    assert not (tmp_path / "u" / "runs").exists() and not no_figures


def test_main_wires_its_arguments(tmp_path, monkeypatch, capsys):
    calls = []

    def fake(sources, names, out, **kw):
        calls.append((sources, names, out, kw))
        return [TABLE_ROW]

    monkeypatch.setattr(compare, "run_compare", fake)
    monkeypatch.setattr(sys, "argv", ["/usr/bin/visloss", "compare", "--from-argv"])
    out = tmp_path / "m"
    assert cli.main(["compare", "--out", str(out)]) == 0
    sources, names, got_out, kw = calls[-1]
    assert sources == [toml_source("paper-sim"), toml_source("exp-like")]
    assert names == estimators.names() and "hold-last" in names
    assert Path(got_out) == out
    assert kw == {"quick": False, "seed": None, "progress": True, "argv": ["visloss", "compare", "--from-argv"],
                  "measurement": None, "workers": None, "figure_formats": ("png",)}
    assert capsys.readouterr().out == compare.format_table([TABLE_ROW]) + \
        f"\n\nwrote {out}/ (summary.csv, summary.json, manifest.json, runs/, figures)\n"

    mine = tmp_path / "mine.toml"
    mine.write_text((scenarios.SCENARIO_DIR / "exp-like.toml").read_text().replace('name = "exp-like"', 'name = "mine"'))
    assert cli.main(["compare", "--scenario", str(mine), "--scenario", "paper-sim", "--estimators", "rk4", "euler",
                     "--quick", "--seed", "9", "--measurement", "image", "--no-progress", "--out", str(out)]) == 0
    sources, names, _, kw = calls[-1]
    assert [s["name"] for s in sources] == ["mine", "paper-sim"] and sources[1] == toml_source("paper-sim")
    assert names == ["rk4", "euler"]
    assert kw == {"quick": True, "seed": 9, "progress": False, "argv": ["visloss", "compare", "--from-argv"],
                  "measurement": "image", "workers": None, "figure_formats": ("png",)}

    manifest = {"scenarios": [{"name": "a", "seed": 1}], "estimators": {"exact": {}, "euler": {}}, "quick": True}
    (tmp_path / "manifest.json").write_text(json.dumps(manifest))
    assert cli.main(["compare", "--replay", str(tmp_path / "manifest.json"), "--quick", "--measurement", "image",
                     "--seed", "2", "--out", str(out)]) == 0
    sources, names, _, kw = calls[-1]
    assert sources == [{"name": "a", "seed": 1}] and names == ["exact", "euler"]
    assert kw["quick"] is False and kw["measurement"] is None and kw["seed"] == 2 and kw["progress"] is True


# ----------------------------------------------------------------------------------------------------------
# Manifest helpers


def test_default_estimators(monkeypatch):
    got = compare.default_estimators()
    assert got == estimators.names() and got.count("hold-last") == 1
    monkeypatch.setattr(compare._estimators, "names", lambda: ["b", "a"])
    assert compare.default_estimators() == ["b", "a", "hold-last"]


def test_versions(monkeypatch):
    v = provenance.versions()
    assert list(v) == ["python", "platform", *provenance.PACKAGES]
    assert v["python"] == "%d.%d.%d" % sys.version_info[:3] and v["platform"] == platform.platform()
    assert v["numpy"] == np.__version__
    assert v["visloss"] == tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"]
    monkeypatch.setattr(provenance, "PACKAGES", ("numpy", "visloss-no-such-distribution"))
    assert provenance.versions() == {"python": v["python"], "platform": v["platform"], "numpy": np.__version__,
                                  "visloss-no-such-distribution": None}


def _git(cwd: Path, *args: str) -> None:
    subprocess.run(["git", "-c", "user.name=test", "-c", "user.email=test@example.org", "-c", "commit.gpgsign=false",
                    "-c", "core.hooksPath=/dev/null", *args], cwd=cwd, check=True, capture_output=True)


@pytest.mark.skipif(shutil.which("git") is None, reason="needs the git executable")
def test_git_state(tmp_path, monkeypatch):
    """In a scratch repository (``provenance.__file__`` pointed into it): commit read from ``.git``, dirtiness."""
    for var in ("GIT_DIR", "GIT_WORK_TREE", "GIT_INDEX_FILE", "GIT_OBJECT_DIRECTORY", "GIT_COMMON_DIR"):
        monkeypatch.delenv(var, raising=False)  # e.g. set by a git hook running the tests
    monkeypatch.setenv("GIT_CEILING_DIRECTORIES", str(tmp_path))  # never find a repository above tmp_path
    repo = tmp_path / "repo"
    (repo / "experiments").mkdir(parents=True)
    monkeypatch.setattr(provenance, "__file__", str(repo / "experiments" / "provenance.py"))
    assert provenance.git_state() == {"commit": None, "dirty": None}  # not a git checkout
    _git(repo, "init", "-q")
    (repo / "tracked.txt").write_text("one\n")
    _git(repo, "add", "tracked.txt")
    _git(repo, "commit", "-q", "-m", "first")
    head = (repo / ".git" / "HEAD").read_text().strip()
    commit = (repo / ".git" / head.removeprefix("ref: ")).read_text().strip() if head.startswith("ref: ") else head
    assert len(commit) == 40
    assert provenance.git_state() == {"commit": commit, "dirty": False}
    (repo / "untracked.txt").write_text("not counted\n")
    assert provenance.git_state() == {"commit": commit, "dirty": False}
    (repo / "tracked.txt").write_text("two\n")
    assert provenance.git_state() == {"commit": commit, "dirty": True}


# -- the smoothness counters by hand, at their edges ---------------------------------------------------------

@pytest.mark.parametrize("x, expected", [
    ([0.0, 0.1, 0.0], 1),                      # +.1 then -.1: one flip
    ([0.0, 0.1, 0.2], 0),                      # same sign: none
    ([0.0, 0.1, 0.1, 0.0], 0),                 # a zero increment between them breaks the pair
    ([0.0, 0.05, 0.0], 0),                     # exactly the threshold is not above it
    ([0.0, 0.0500001, 0.0], 1),                # just above it counts
    ([0.0, 0.2, 0.16, 0.3], 0),                # the middle increment (-0.04) is under the threshold
    ([0.0, 0.2, 0.0, 0.2, 0.0, 0.2], 4),      # every consecutive pair, the first and the last included
    ([1.0], 0), ([1.0, 2.0], 0), ([], 0),      # too short to flip
])
def test_flips_by_hand(x, expected):
    assert metrics.flips(np.array(x, dtype=float)) == expected == hand_flips(x)


def test_flips_threshold_is_a_parameter_checked_by_name():
    x = np.array([0.0, 0.02, 0.0])
    assert metrics.flips(x, threshold=0.01) == 1 and metrics.flips(x, threshold=0.02) == 0 and metrics.flips(x, 0.0) == 1
    with pytest.raises(ValueError, match=r"^threshold must be >= 0, got threshold = -0\.1"):
        metrics.flips(x, threshold=-0.1)


def test_command_smoothness_reads_each_column():
    q = np.zeros((6, 3))
    q[:, 0] = [0.0, 1.0, 0.0, 1.0, 0.0, 1.0]  # v flips, and is not counted
    q[:, 1] = [0.0, 0.1, 0.0, 0.0, 0.0, 0.0]  # one omega flip, total variation 0.2
    q[:, 2] = [0.0, 0.2, 0.0, 0.2, 0.0, 0.0]  # three varpi flips
    m = metrics.command_smoothness(q)
    assert m == {"omega_flips": 1, "varpi_flips": 3, "omega_total_variation": pytest.approx(0.2, abs=1e-15)}
    assert isinstance(m["omega_flips"], int) and isinstance(m["omega_total_variation"], float)
