"""``visloss study switching`` (Sec. IV-B's claim): the phases and rates by hand, and the study's files."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from experiments import cli
from experiments.sim.runlog import RunLog
from experiments.studies import switching


def test_switching_steps_by_hand():
    mu = [0.0, 0.0, 0.3, 1.0, 1.0, 1.0, 0.6, 0.0, 0.0]
    # increments 0->1 .. 7->8: a step switches if mu is inside (0, 1) at either end or changes
    assert switching.switching_steps(np.array(mu)).tolist() == [False, True, True, False, False, True, True, False]


def _log(err_px, mu, v, visible_rows, dt=0.05, ppu=100.0):
    """A one-point log whose ||s - s~|| is ``err_px`` (the X error alone), with ``mu_coll`` and speed ``v``."""
    n = len(err_px)
    s = np.zeros((n, 2))
    s_est = s.copy()
    s_est[:, 0] = np.asarray(err_px) / ppu
    arrays = {"t": np.arange(n) * dt, "s": s, "s_est": s_est, "z": np.ones((n, 1)), "z_est": np.ones((n, 1)),
              "visible": np.array(visible_rows, bool)[:, None], "mu_coll": np.array(mu, float),
              "q_applied": np.column_stack([v, np.zeros(n), np.zeros(n)])}
    return RunLog("hand", "exact", 0, arrays, {})


def test_growth_rates_by_hand():
    err = [0.0, 0.0, 1.0, 3.0, 6.0, 7.0, 7.5, 9.0]
    mu = [1.0, 1.0, 0.8, 0.4, 0.0, 0.0, 0.0, 0.0]
    v = [0.2, 0.2, 0.2, 0.1, 0.1, 0.05, 0.05, 0.05]
    seen = [True, False, False, False, False, False, False, True]  # one loss window, steps 1..6
    g = switching.growth_rates(_log(err, mu, v, seen), 100.0)
    # increments inside the window: 1->2, 2->3, 3->4, 4->5, 5->6; switching: 1->2, 2->3, 3->4 (mu moving)
    assert g["switching"]["steps"] == 3 and g["steady"]["steps"] == 2
    assert g["switching"]["px_per_step"] == pytest.approx((1 + 2 + 3) / 3)
    assert g["steady"]["px_per_step"] == pytest.approx((1 + 0.5) / 2)
    assert g["switching"]["mean_speed"] == pytest.approx((0.2 + 0.2 + 0.1) / 3)
    assert g["switching"]["px_per_metre"] == pytest.approx(6 / ((0.2 + 0.2 + 0.1) * 0.05))
    assert g["steady"]["px_per_metre"] == pytest.approx(1.5 / ((0.1 + 0.05) * 0.05))
    assert g["switching"]["mean_command_increment"] == pytest.approx((0.0 + 0.1 + 0.0) / 3)


def test_growth_rates_without_a_phase_are_nan():
    g = switching.growth_rates(_log([0, 1, 2, 3], [0, 0, 0, 0], [0.1] * 4, [True, False, False, True]), 100.0)
    assert g["switching"]["steps"] == 0 and math.isnan(g["switching"]["px_per_step"])
    assert g["steady"]["px_per_step"] == pytest.approx(1.0)


def test_summarize_means_over_seeds():
    rows = [{"variant": "a", "seed": k, "switching_steps": 10, "switching_px_per_step": 2.0 * (k + 1),
             "steady_px_per_step": 1.0, "switching_px_per_metre": 4.0, "steady_px_per_metre": 2.0 * k,
             "switching_mean_command_increment": 0.1, "steady_mean_command_increment": 0.2,
             "switching_mean_speed": 0.3, "steady_mean_speed": 0.4} for k in range(2)]
    (r,) = switching.summarize(rows)
    assert (r["seeds"], r["switching_px_per_step"], r["ratio"], r["steady_px_per_metre"]) == (2, 3.0, 3.0, 1.0)
    assert (r["switching_speed"], r["steady_command_increment"]) == (0.3, 0.2)


def test_the_quick_study_writes_its_files(tmp_path, capsys):
    assert cli.main(["study", "switching", "--quick", "--out", str(tmp_path), "--no-progress"]) == 0
    data = json.loads((tmp_path / "switching.json").read_text())
    assert [r["variant"] for r in data["rows"]] == list(switching.QUICK_VARIANTS)
    given = data["rows"][0]
    assert given["switching_steps"] > 50 and given["switching_px_per_step"] > given["steady_px_per_step"] > -1
    delayed = data["rows"][2]
    assert delayed["switching_px_per_step"] > given["switching_px_per_step"]  # a longer delay, a faster growth
    assert (tmp_path / "switching.png").is_file() and (tmp_path / "switching.csv").is_file()
    capsys.readouterr()
