"""The paper's ablations (Sec. IV-A): collision avoidance and occlusion handling switched off.

Step by step on the controller (``control.avoid_collisions``, ``control.handle_occlusions``), the
outcomes in both scenarios, and ``visloss study ablation``.
"""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from control.controller import ControlParams
from control.risk import HeldRisk
from estimators.base import EstimatorState
from experiments import cli
from experiments.sim import closed_loop, overrides, scenario as scenarios
from experiments.sim.metrics import run_metrics
from tests.control.test_control_rules import DT, LOST, S_EST, Z_EST, controller, eq8_ref, sensors, state

NO_AVOID = dataclasses.replace(ControlParams(), avoid_collisions=False)
NO_OCC = dataclasses.replace(ControlParams(), handle_occlusions=False)


def test_the_switches_default_on_and_are_booleans():
    p = ControlParams()
    assert p.avoid_collisions is True and p.handle_occlusions is True
    sc = overrides.apply(scenarios.load("paper-sim").source, ["control.avoid_collisions=false"])
    assert sc.control.avoid_collisions is False and sc.control.handle_occlusions is True
    with pytest.raises(scenarios.ScenarioError, match=r"control\.handle_occlusions must be true or false, got 0"):
        overrides.apply(scenarios.load("paper-sim").source, ["control.handle_occlusions=0"])


@pytest.mark.parametrize("d", [0.1, 0.3, 0.45, 0.59])
def test_without_collision_avoidance_mu_coll_stays_zero_and_the_command_is_eq_8(d):
    ctl = controller(NO_AVOID)
    out, st = ctl.command(state(mu_coll=HeldRisk(1.0, True)), sensors(d_coll=d, alpha=0.0), DT)
    assert out.mu_coll == 0.0 and st.mu_coll == HeldRisk() and not out.q_coll.any()
    np.testing.assert_allclose(out.unsaturated, eq8_ref(sensors().s, 0.0), rtol=1e-12, atol=1e-14)  # pure visual servoing
    on, _ = controller().command(state(), sensors(d_coll=d, alpha=0.0), DT)
    assert on.q_coll.any() and (on.mu_coll > 0.0) == (d < ControlParams().collision.zero)  # on, inside xi_+ it acts


def test_without_occlusion_handling_mu_occ_stays_zero_and_the_lost_features_are_held():
    ctl = controller(NO_OCC)
    out, st = ctl.command(state(mu_occ=HeldRisk(1.0, True)), sensors(d_occ=10.0), DT)  # a landmark about to be hidden
    assert out.mu_occ == 0.0 and st.mu_occ == HeldRisk()
    out, st = ctl.command(st, sensors(visible=LOST), DT)  # total loss: mu_occ would be forced to 1
    assert out.mu_occ == 0.0
    np.testing.assert_allclose(out.q_vs, eq8_ref(S_EST, 0.0), rtol=1e-12, atol=1e-14)  # the last features drive it
    moved = ctl.predict(st, np.array([0.3, 0.2, -0.1]), 0.0, DT)
    assert moved is st  # no reconstruction: nothing moves over the period
    on = controller().command(state(), sensors(visible=LOST), DT)[0]
    assert on.mu_occ == 1.0


def test_predict_moves_the_estimate_when_occlusions_are_handled():
    class Moving:
        def reset(self, m):
            return EstimatorState(np.concatenate([m.s, m.z]))

        def update(self, s, m):
            return s

        def predict(self, s, qdot, theta, dt):
            return EstimatorState(s.psi + 1.0)

    st = state()
    moved = controller(estimator=Moving()).predict(st, np.zeros(3), 0.0, DT)
    np.testing.assert_array_equal(moved.estimate.psi, np.concatenate([S_EST, Z_EST]) + 1.0)
    assert controller(NO_OCC, estimator=Moving()).predict(st, np.zeros(3), 0.0, DT) is st


@pytest.fixture(scope="module")
def outcomes():
    out = {}
    for name, setting in (("paper-sim", "control.avoid_collisions=false"), ("exp-like", "control.handle_occlusions=false"),
                          ("paper-sim", "control.handle_occlusions=false"), ("exp-like", "control.avoid_collisions=false")):
        sc = overrides.apply(scenarios.load(name).source, [setting])
        out[(name, setting)] = run_metrics(closed_loop.run(sc, "exact"), sc)
    return out


def test_paper_sim_without_collision_avoidance_collides(outcomes):
    m = outcomes[("paper-sim", "control.avoid_collisions=false")]
    assert m["collided"] and not m["success"] and m["min_clearance_m"] <= 0.0


def test_exp_like_without_occlusion_handling_loses_the_task(outcomes):
    m = outcomes[("exp-like", "control.handle_occlusions=false")]
    assert not m["success"] and not m["collided"]  # it got past the obstacle; the hidden landmark is lost
    assert m["final_feature_error_px"] > 100 * scenarios.load("exp-like").success_threshold_px


def test_each_mechanism_is_needed_in_the_other_scenario_too(outcomes):
    assert outcomes[("exp-like", "control.avoid_collisions=false")]["collided"]
    m = outcomes[("paper-sim", "control.handle_occlusions=false")]
    assert not m["success"] and not m["collided"]


def test_the_ablation_study(tmp_path, capsys):
    assert cli.main(["study", "ablation", "--out", str(tmp_path), "--no-progress"]) == 0
    data = json.loads((tmp_path / "ablation.json").read_text())
    rows = {(r["scenario"], r["variant"]): r for r in data["rows"]}
    assert set(rows) == {(s, v) for s in ("paper-sim", "exp-like")
                         for v in ("full controller", "no collision avoidance", "no occlusion handling", "neither")}
    for s in ("paper-sim", "exp-like"):
        full = rows[(s, "full controller")]
        assert full["success"] and not full["collided"]
        assert rows[(s, "no collision avoidance")]["collided"] and rows[(s, "neither")]["collided"]
        assert not rows[(s, "no occlusion handling")]["success"]
    assert (tmp_path / "ablation.csv").read_text().splitlines()[0].startswith("scenario,variant,success,collided")
    assert (tmp_path / "ablation.png").is_file()
    assert not math.isnan(rows[("paper-sim", "full controller")]["max_s_error_px"])
    capsys.readouterr()
