"""Closed-loop runs (simulator + switching controller + estimator), scenarios, logs and the CLI.

The paper-sim scenario (Sec. III-E, Fig. 3) is run once per module with ``exact`` and once
with the ``hold-last`` baseline; a reduced copy (150 steps, failure at step 20 for 60 steps)
is run with every registered estimator. All runs are seeded by their scenario.
"""

from __future__ import annotations

import copy
import json
import math
import tomllib

import numpy as np
import pytest

import estimators
from experiments.sim import metrics
from experiments import cli
from experiments.sim import closed_loop, overrides
from experiments.sim import scenario as scenarios
from experiments.sim.runlog import RunLog
from experiments.sim.scenario import ScenarioError

from tests.helpers import SEED

PAPER_TOML = scenarios.SCENARIO_DIR / "paper-sim.toml"
PAPER_DATA = tomllib.loads(PAPER_TOML.read_text())

WINDOW_KEYS = {"start_step", "length_steps", "max_s_error_px", "rms_s_error_px", "final_s_error_px",
               "max_z_error_m", "rms_z_error_m"}
METRIC_KEYS = {"success", "final_feature_error_px", "min_clearance_m", "collided", "steps", "loss_windows"}


def reduced_data(**top) -> dict:
    """paper-sim with 150 steps and the image failure at step 20 for 60 steps."""
    data = copy.deepcopy(PAPER_DATA)
    data["max_steps"] = 150
    data["failures"] = [{"start_step": 20, "length_steps": 60}]
    data.update(top)
    return data


@pytest.fixture(scope="module")
def paper():
    sc = scenarios.load("paper-sim")
    log = closed_loop.run(sc, "exact")
    return sc, log, metrics.run_metrics(log, sc)


@pytest.fixture(scope="module")
def paper_hold_last():
    sc = scenarios.load("paper-sim")
    log = closed_loop.run(sc, "hold-last")
    return metrics.run_metrics(log, sc)


@pytest.fixture(scope="module")
def reduced():
    return scenarios.from_dict(reduced_data())


@pytest.fixture(scope="module")
def reduced_runs(reduced):
    return {name: closed_loop.run(reduced, name) for name in estimators.names()}


# --------------------------------------------------------------------------------------------
# paper-sim
# --------------------------------------------------------------------------------------------

def test_paper_sim_exact(paper):
    sc, log, m = paper
    assert METRIC_KEYS <= set(m)
    assert m["success"] is True
    assert m["collided"] is False
    assert m["steps"] == log.steps < sc.max_steps
    assert m["final_feature_error_px"] < sc.success_threshold_px
    # mu_coll reaches 1 only inside xi_- (Sec. III-A), which Sec. III-E's story needs: the robot
    # enters it briefly (observed 0.391 m for d- = 0.40 m) and the potential pushes it back out
    assert m["min_clearance_m"] >= 0.95 * sc.control.collision.minus
    assert m["min_clearance_m"] == pytest.approx(float(np.min(log["clearance"])), abs=0)
    windows = m["loss_windows"]
    assert windows and windows[0]["start_step"] == 50
    for w in windows:
        assert set(w) >= WINDOW_KEYS
        assert w["length_steps"] >= 1
        # exact flow, perfect model: only round-off (observed <= 3.6e-12 px); 1e-6 px as asked
        assert w["max_s_error_px"] < 1e-6
        assert w["rms_s_error_px"] <= w["max_s_error_px"] and w["final_s_error_px"] <= w["max_s_error_px"]
        assert w["max_z_error_m"] < 1e-9  # observed <= 1.7e-14 m
    # the first window is the scheduled failure (200 steps from step 50, Sec. III-E): it covers
    # at least those steps, and the image is lost in none of the first 50
    assert windows[0]["length_steps"] >= 200
    assert log["visible"][:50].all() and not log["visible"][50:250].any()
    assert log["failure"][50:250].all() and not log["failure"][:50].any()
    # the story of Sec. III-E (tests/experiments/sim/test_paper_story.py): the avoidance engages near the wall up to
    # mu_coll = 1 and the estimate drives the robot while the image is lost (mu_occ = 1)
    assert log["mu_coll"].max() == 1.0
    assert np.all(log["mu_occ"][50:250] == 1.0)


def test_paper_sim_loss_windows_match_visibility(paper):
    sc, log, m = paper
    lost = ~log["visible"].all(axis=1)
    covered = np.zeros(log.steps, bool)
    for w in m["loss_windows"]:
        covered[w["start_step"] : w["start_step"] + w["length_steps"]] = True
        # recompute the window's max error by hand from the logged arrays (1e-12 rel)
        k = slice(w["start_step"], w["start_step"] + w["length_steps"])
        err = np.linalg.norm(log["s"][k] - log["s_est"][k], axis=1) * sc.robot.pixels_per_unit
        assert w["max_s_error_px"] == pytest.approx(err.max(), rel=1e-12, abs=1e-300)
    np.testing.assert_array_equal(covered, lost)


def test_exact_beats_hold_last_by_orders_of_magnitude(paper, paper_hold_last):
    # hold-last keeps the last features (observed max 7.6e2 px over the first window), exact
    # reconstructs them (observed 1.1e-12 px): at least 6 orders of magnitude apart, per window
    _, _, m = paper
    exact_w, hold_w = m["loss_windows"], paper_hold_last["loss_windows"]
    assert exact_w[0]["start_step"] == hold_w[0]["start_step"] == 50
    for e, h in zip(exact_w, hold_w):
        assert h["max_s_error_px"] > 1.0
        assert e["max_s_error_px"] * 1e6 <= h["max_s_error_px"]
    assert math.log10(hold_w[0]["max_s_error_px"] / max(exact_w[0]["max_s_error_px"], 1e-300)) >= 6


# --------------------------------------------------------------------------------------------
# every registered estimator on the reduced scenario
# --------------------------------------------------------------------------------------------

#: Bound on ||s - s~|| (px) during the loss windows of the reduced run. Observed (two versions
#: of the package's layout and gains, max over windows): exact 2.8e-12, scipy 2.7e-12,
#: casadi 1.4e-7 (CVODES at rtol 1e-12 over 60 periods), abm4 2.6e-7, rk4 7.6e-6 (both when
#: a partial occlusion near the wall follows the failure; ~1e-12 otherwise), euler 21 px
#: (6e-2 px over the failure alone). Bounds a few times above, within the brief's tiers
#: (reference tier < 1e-4 px, 4th-order schemes < 1e-1 px, Euler < 200 px).
LOSS_BOUND_PX = {
    "exact": 1e-10,  # round-off only
    "scipy": 1e-10,  # DOP853 at rtol = atol = 1e-10 on tiny steps
    "casadi": 1e-6,
    "abm4": 2e-6,
    "rk4": 5e-5,
    "euler": 100.0,
}


def _bound(name: str) -> float | None:
    if name in LOSS_BOUND_PX:
        return LOSS_BOUND_PX[name]
    caps = estimators.capabilities(name)
    if caps.baseline:
        return None
    if caps.flow is not None:  # a filter's mean is its flow's, or (UKF) its sigma points' mean: 1.2e-8 px off here
        return max(_bound(caps.flow), 1e-6)
    return 1e-4 if caps.exact else 200.0  # a plugin: the tier its capabilities claim


@pytest.mark.parametrize("name", estimators.names())
def test_reduced_run_every_estimator(name, reduced, reduced_runs):
    log = reduced_runs[name]
    m = metrics.run_metrics(log, reduced)
    assert m["steps"] == 150  # the task needs longer: the run ends at max_steps
    assert m["collided"] is False
    assert m.get("aborted") is None
    assert np.all(log["clearance"] > 0)
    s_err, z_err = metrics.estimation_errors(log, reduced.robot.pixels_per_unit)
    assert np.all(np.isfinite(s_err)) and np.all(np.isfinite(z_err))
    windows = m["loss_windows"]
    assert windows[0]["start_step"] == 20 and windows[0]["length_steps"] >= 60
    assert not log["visible"][20:80].any() and log["visible"][:20].all()
    bound = _bound(name)
    for w in windows:
        assert math.isfinite(w["max_s_error_px"]) and math.isfinite(w["max_z_error_m"])
        if bound is not None:
            assert w["max_s_error_px"] < bound, (name, w)


def test_reduced_hold_last_is_a_real_baseline(reduced_runs, reduced):
    # the baseline does not reconstruct: its error grows during the failure (observed 14 px)
    m = metrics.run_metrics(reduced_runs["hold-last"], reduced)
    assert m["loss_windows"][0]["max_s_error_px"] > 1.0


# --------------------------------------------------------------------------------------------
# scenario checks
# --------------------------------------------------------------------------------------------

def _set(data, path, value):
    node = data
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value


def _delete(data, path):
    node = data
    for key in path[:-1]:
        node = node[key]
    del node[path[-1]]


@pytest.mark.parametrize("path,value,names", [
    (("start", "pose"), [3.0, 0.45, 0.0], ["start.pose", "inside an obstacle"]),  # in the circle
    (("start", "pose"), [2.0, 0.15, 0.0], ["start.pose", "inside an obstacle"]),  # on the wall
    (("start", "pan"), math.pi, ["behind the camera", "start"]),
    (("goal", "pan"), math.pi, ["behind the camera", "goal"]),
    (("control", "d_minus"), 0.7, ["d_minus", "d0"]),
    (("control", "D_minus"), 70.0, ["D_minus", "D0"]),
    (("control", "d_plus"), 0.5, ["d_plus", "d0"]),
    (("sample_period",), 0.0, ["sample_period"]),
    (("sample_period",), -0.05, ["sample_period"]),
    (("max_steps",), 0, ["max_steps"]),
    (("foo",), 1, ["foo"]),
    (("control", "lambda_x"), 1.0, ["lambda_x"]),
    (("robot", "wheels"), 2, ["wheels"]),
    (("max_steps",), "x", ["max_steps"]),
    (("seed",), 1.5, ["seed"]),
    (("control", "kv"), "fast", ["control.kv"]),
    (("start", "pose"), [0.0, 1.0], ["start.pose"]),
    (("circles",), [{"center": [3.4, -1.0], "radius": -0.2}], ["radius"]),
    (("control", "lambda_vs"), -0.5, ["lambda_vs"]),
])
def test_bad_scenario_names_the_field(path, value, names):
    data = copy.deepcopy(PAPER_DATA)
    _set(data, path, value)
    with pytest.raises(ScenarioError) as info:
        scenarios.from_dict(data)
    assert isinstance(info.value, ValueError)
    for name in names:
        assert name in str(info.value), str(info.value)


@pytest.mark.parametrize("path,names", [
    (("max_steps",), ["max_steps", "missing"]),
    (("name",), ["name", "missing"]),
    (("sample_period",), ["sample_period", "missing"]),
    (("start",), ["start"]),
    (("landmark", "rows"), ["rows", "missing"]),
])
def test_missing_scenario_field(path, names):
    data = copy.deepcopy(PAPER_DATA)
    _delete(data, path)
    with pytest.raises(ScenarioError) as info:
        scenarios.from_dict(data)
    for name in names:
        assert name in str(info.value), str(info.value)


def test_scenario_load_errors(tmp_path):
    with pytest.raises(ScenarioError, match="no-such-scenario"):
        scenarios.load("no-such-scenario")
    bad = tmp_path / "bad.toml"
    bad.write_text("name = \n")
    with pytest.raises(ScenarioError, match="TOML"):
        scenarios.load(bad)
    assert "paper-sim" in scenarios.available()


def test_reduced_scenario_values(reduced):
    # from_dict keeps what it was given
    assert reduced.max_steps == 150 and reduced.sample_period == 0.05
    assert [(f.start_step, f.length_steps) for f in reduced.camera.failures] == [(20, 60)]
    assert reduced.control.collision.minus == 0.40 and reduced.control.collision.plus == 0.70
    assert reduced.landmark.n == 9


# --------------------------------------------------------------------------------------------
# logs, CLI, determinism
# --------------------------------------------------------------------------------------------

def test_runlog_round_trip(tmp_path, reduced, reduced_runs):
    log = reduced_runs["exact"]
    path = log.save(tmp_path / "sub" / "log.npz", scenarios.to_config(reduced))
    assert path.exists() and path.with_suffix(".json").exists()
    back = RunLog.load(path)
    assert (back.scenario, back.estimator, back.seed) == (log.scenario, log.estimator, log.seed)
    assert set(back.arrays) == set(log.arrays)
    for key, arr in log.arrays.items():
        assert back[key].dtype == arr.dtype, key
        np.testing.assert_array_equal(back[key], arr, err_msg=key)
    meta = json.loads(path.with_suffix(".json").read_text())
    assert meta["scenario"] == "paper-sim" and meta["estimator"] == "exact" and meta["seed"] == 0
    assert meta["config"]["max_steps"] == 150
    assert meta["config"]["failures"] == [{"start_step": 20, "length_steps": 60}]


def test_cli_run_paper_sim(tmp_path, paper, capsys):
    rc = cli.main(["run", "paper-sim", "--estimator", "exact", "--out", str(tmp_path), "--no-figures"])
    assert rc == 0
    for name in ("log.npz", "log.json", "metrics.json"):
        assert (tmp_path / name).exists(), name
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert METRIC_KEYS <= set(m)
    assert m["success"] is True and m["collided"] is False
    for w in m["loss_windows"]:
        assert WINDOW_KEYS <= set(w)
    meta = json.loads((tmp_path / "log.json").read_text())
    assert (meta["scenario"], meta["estimator"], meta["seed"]) == ("paper-sim", "exact", 0)
    # same scenario, same seed: the same run as the in-process one (bit for bit)
    _, log, pm = paper
    assert m["steps"] == pm["steps"]
    assert m["final_feature_error_px"] == pm["final_feature_error_px"]
    np.testing.assert_array_equal(RunLog.load(tmp_path / "log.npz")["pose"], log["pose"])
    assert not list(tmp_path.glob("*.png"))
    assert "paper-sim" in capsys.readouterr().out


def test_cli_run_with_figures(tmp_path):
    text = PAPER_TOML.read_text().replace("max_steps = 1200", "max_steps = 80")
    assert "max_steps = 80" in text
    path = tmp_path / "short.toml"
    path.write_text(text)
    out = tmp_path / "out"
    assert cli.main(["run", str(path), "--estimator", "rk4", "--out", str(out)]) == 0
    for stem in ("trajectory", "image_plane", "velocities", "risk", "estimation_error"):
        for ext in ("png", "pdf"):
            f = out / f"{stem}.{ext}"
            assert f.exists() and f.stat().st_size > 1000, f
    assert (out / "trajectory.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (out / "trajectory.pdf").read_bytes()[:5] == b"%PDF-"
    m = json.loads((out / "metrics.json").read_text())
    assert m["estimator"] == "rk4" and m["steps"] == 80


def test_same_seed_same_numbers():
    # feature noise on (0.5 px): two runs with the scenario's seed are bit-identical; another
    # seed changes the noisy features
    data = reduced_data()
    data["max_steps"] = 60
    data["camera"]["feature_noise_px"] = 0.5
    sc = scenarios.from_dict(data)
    a, b = closed_loop.run(sc, "exact"), closed_loop.run(sc, "exact")
    assert set(a.arrays) == set(b.arrays)
    for key in a.arrays:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    c = closed_loop.run(sc, "exact", seed=1)
    assert c.seed == 1
    assert not np.array_equal(a["s_est"][:20], c["s_est"][:20])


def test_a_run_ends_on_the_step_its_estimate_has_settled(paper):
    """The stop rule, recomputed from the log: the run's last SETTLE_STEPS steps are the first such run of
    steps whose *used* estimate (``s_est``, before the period's prediction) is within ``stop_threshold_px``
    of ``s*`` in the range of ``L(s*)``; one step more or fewer is a bug in the loop."""
    from robot.interaction import interaction_matrix

    sc, log, m = paper
    s_star, z_star = sc.desired_features()
    model, f_model = sc.model_geometry()
    L = interaction_matrix(s_star, z_star, f_model)
    projector = L @ np.linalg.pinv(L)  # independent of the controller's own pseudo-inverse
    px = sc.robot.pixels_per_unit
    believed = np.array([np.linalg.norm(projector @ (s - s_star)) * px for s in log["s_est"]])
    threshold = sc.stop_threshold_px or sc.success_threshold_px
    inside = believed < threshold
    k = closed_loop.SETTLE_STEPS
    assert m["steps"] < sc.max_steps and inside[-k:].all()
    first = next(i for i in range(k - 1, log.steps) if inside[i - k + 1 : i + 1].all())
    assert first == log.steps - 1


def test_estimator_is_warmed_before_the_timed_loop():
    """One untimed propagate of the desired state, as the loop calls it, before the first step: a first
    call's compilation (exact-jax: ~1 s) must not count as the estimator's time per step."""
    calls = []

    class Recording(type(estimators.create("exact"))):
        def propagate(self, psi, qdot, theta, dt):
            calls.append((np.array(psi), np.array(qdot), theta, dt))
            return super().propagate(psi, qdot, theta, dt)

    sc = scenarios.load("paper-sim")
    log = closed_loop.run(sc.replace(max_steps=3), Recording())
    s_star, z_star = sc.desired_features()
    psi, qdot, theta, dt = calls[0]
    np.testing.assert_array_equal(psi, np.concatenate([s_star, z_star]))
    assert not qdot.any() and type(theta) is float and type(dt) is float and dt == sc.sample_period
    assert len(calls) == 1 + log.arrays["t"].size  # the warm-up, then one prediction a step
    # the warm-up changes no number: the same run as with a fresh exact
    reference = closed_loop.run(sc.replace(max_steps=3), "exact")
    for key, value in reference.arrays.items():
        np.testing.assert_array_equal(log.arrays[key], value, err_msg=key)


def test_actual_period_is_a_clipped_normal_draw():
    """robot.sim.clock: nominal plus the generator's normal draw, as drawn, unless it leaves [0.1, 1.9] x
    nominal; at the largest jitter a scenario accepts (just under T / 3) 0.1-0.2 % of the unclipped
    draws are negative periods, and none of the clipped ones."""
    from robot.sim.clock import actual_period

    T, jitter = 0.05, 0.05 / 3 - 1e-6
    raw = T + np.random.default_rng(SEED).normal(0.0, jitter, 100_000)
    got = actual_period(T, jitter, np.random.default_rng(SEED), 100_000)
    assert 0.0005 < (raw <= 0).mean() < 0.003
    inside = (raw >= 0.1 * T) & (raw <= 1.9 * T)
    assert np.array_equal(got[inside], raw[inside])
    assert np.array_equal(got[raw < 0.1 * T], np.full((raw < 0.1 * T).sum(), 0.1 * T))
    assert np.array_equal(got[raw > 1.9 * T], np.full((raw > 1.9 * T).sum(), 1.9 * T))
    rng_a, rng_b = np.random.default_rng(SEED), np.random.default_rng(SEED)
    one = [actual_period(T, jitter, rng_a) for _ in range(2000)]
    assert all(type(x) is float for x in one)
    assert np.array_equal(one, actual_period(T, jitter, rng_b, 2000))
    assert actual_period(T, 0.0, rng_a) == T and actual_period(T, 0.0, rng_a, 5) == T  # draws nothing


def test_time_never_runs_backwards_at_the_largest_jitter():
    """paper-sim at a jitter of 0.0166 s on 50 ms, seed 0: an unclipped draw made one period -1.6 ms
    long (the platform moved backwards in time); every period is now >= 5 ms."""
    sc = overrides.apply(scenarios.load("paper-sim").source, ["seed=0", "sample_period_jitter=0.0166", "max_steps=300"])
    t = np.asarray(closed_loop.run(sc, "exact").arrays["t"])
    assert t.size == 300 and np.diff(t).min() >= 0.1 * 0.05
