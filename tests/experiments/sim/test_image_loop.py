"""The closed loop on rendered images (measurement = "image") and its command line."""

from __future__ import annotations

import json

import pytest

from experiments.sim import metrics
from experiments import cli

from experiments.sim import closed_loop, scenario as scenarios


def test_paper_sim_on_images_succeeds_without_collision():
    """Acceptance: the pipeline's centroids (<= 0.05 px off) drive the whole task."""
    sc = scenarios.with_fields(scenarios.load("paper-sim"), measurement="image")
    m = metrics.run_metrics(closed_loop.run(sc, "exact"), sc)
    assert m["success"] and not m["collided"]
    # mu_coll reaches 1 only inside xi_- (Sec. III-A), so the robot dips just below d- (0.391 m for 0.40)
    assert m["min_clearance_m"] >= 0.95 * sc.control.collision.minus
    # the loss starts from measured (not exact) features: the error is the pipeline's, ~0.05 px observed
    assert all(w["max_s_error_px"] < 0.5 for w in m["loss_windows"])


def test_run_command_in_image_mode_with_frames(tmp_path):
    src = (scenarios.SCENARIO_DIR / "paper-sim.toml").read_text().replace("max_steps = 1200", "max_steps = 120")
    path = tmp_path / "short.toml"
    path.write_text(src)
    out = tmp_path / "out"
    assert cli.main(["run", str(path), "--estimator", "exact", "--measurement", "image", "--out", str(out),
                     "--no-figures", "--frames"]) == 0
    assert json.loads((out / "metrics.json").read_text())["steps"] == 120
    assert (out / "frames.png").is_file() and (out / "frames.pdf").is_file()
    assert json.loads((out / "log.json").read_text())["config"]["measurement"] == "image"


def test_bad_measurement_is_named():
    with pytest.raises(scenarios.ScenarioError, match="measurement"):
        scenarios.with_fields(scenarios.load("paper-sim"), measurement="sonar")
