"""paper-sim tells the story of Sec. III-E, one test per sentence, each read from the run log.

The scenario is run once (module fixture) with ``exact``. The step numbers the layout gives
(observed): the image fails at 50 for 200 steps; mu_coll reaches 1 at step 170 and is held until 562;
the cylinder hides part of the landmark from step 224 (geometrically; the image is failing then) to
315, the image is complete again at 316, the cylinder is beyond D+ in the image at 359 (mu_occ
starts to fall); the avoidance is released at 563 and the run ends after 969 steps with success.
"""

from __future__ import annotations

import numpy as np
import pytest

from experiments.sim import closed_loop, metrics
from experiments.sim import scenario as scenarios
from robot.sim.world import CircularObstacle, Wall

FAILURE = (50, 200)  # Sec. III-E: after 50 steps, during 200 steps


@pytest.fixture(scope="module")
def story():
    sc = scenarios.load("paper-sim")
    log = closed_loop.run(sc, "exact")
    rng = np.random.default_rng(0)  # what the camera would see without the failure (no noise in paper-sim)
    geometric = np.array([sc.camera.observe(sc.world, sc.landmark, log["pose"][k], log["theta"][k], sc.geometry,
                                            -1, rng).visible for k in range(log.steps)])
    return sc, log, metrics.run_metrics(log, sc), geometric


def _held_at_one(log) -> np.ndarray:
    return np.flatnonzero(log["mu_coll"] >= 1.0)


def test_task_is_performed_despite_the_occluding_obstacles(story):
    """"the vision-based navigation task is correctly performed despite the presence of occluding obstacles"."""
    sc, log, m, _ = story
    assert m["success"] is True and m["collided"] is False and m["aborted"] is None
    assert m["final_feature_error_px"] < sc.success_threshold_px
    assert sum(isinstance(o, CircularObstacle) for o in sc.world.obstacles) == 1
    assert sum(isinstance(o, Wall) for o in sc.world.obstacles) == 1


def test_at_the_beginning_no_risk_of_collision_and_pure_visual_servoing(story):
    """"At the beginning of the task, there is no risk of collision. The robot is only controlled by q_VS = q_(s)"."""
    sc, log, _, _ = story
    start = FAILURE[0]
    assert np.all(log["mu_coll"][:start] == 0.0) and np.all(log["d_coll"][:start] > sc.control.collision.plus)
    assert log["visible"][:start].all() and np.all(log["mu_occ"][:start] == 0.0)
    # "starts converging towards the target"
    assert log["feature_error_px"][start - 1] < log["feature_error_px"][0]


def test_after_50_steps_the_image_fails_for_200_steps_and_the_estimate_drives(story):
    """"After 50 steps, we simulate an image processing failure ... driven using q_(s~) during 200 steps"."""
    _, log, m, _ = story
    a, n = FAILURE
    assert log["failure"][a : a + n].all() and not log["failure"][:a].any() and not log["failure"][a + n :].any()
    assert not log["visible"][a : a + n].any()
    assert np.all(log["mu_occ"][a : a + n] == 1.0)
    assert m["loss_windows"][0]["start_step"] == a and m["loss_windows"][0]["length_steps"] >= n


def test_meanwhile_the_vehicle_enters_the_vicinity_of_the_wall(story):
    """"Meanwhile, the vehicle enters the vicinity of the wall. Then, the global controller progressively switches
    to q_coll" -- and mu_coll reaches 1, where Remark 2 holds it."""
    sc, log, _, _ = story
    a, n = FAILURE
    held = _held_at_one(log)
    assert held.size and a < held[0] < a + n  # during the failure
    assert log["d_coll"][held[0]] <= sc.control.collision.minus
    # progressively: mu_coll rises from 0 over several periods, never falls before it is held
    rise = log["mu_coll"][a : held[0] + 1]
    assert np.all(np.diff(rise) >= 0) and np.count_nonzero((rise > 0) & (rise < 1)) >= 5
    # Remark 2: once at 1, held at 1 over one unbroken stretch
    assert np.array_equal(held, np.arange(held[0], held[-1] + 1)) and held.size > 200


def test_the_robot_follows_xi_0_while_tracking_a_virtual_target(story):
    """"the robot is constrained to follow the security envelope xi_0 while tracking a virtual target until the
    image data is available anew"."""
    sc, log, _, geometric = story
    held = _held_at_one(log)
    d0 = sc.control.collision.zero
    along = log["d_coll"][held[0] + 45 : held[-1] + 1]  # once the entry into xi_- has been corrected
    assert np.max(np.abs(along - d0)) < 0.08 and abs(np.median(along) - d0) < 0.04
    # the target is virtual while following xi_0: the pan is driven by the estimate (mu_occ = 1)
    back = _complete_again(log)
    assert held[0] < back and np.all(log["mu_occ"][held[0] : back] == 1.0)


def _complete_again(log) -> int:
    """The first step from which the whole landmark is seen to the end of the run."""
    complete = log["visible"].all(axis=1)
    return int(np.flatnonzero(~complete)[-1]) + 1


def test_the_image_returns_when_the_circular_obstacle_leaves(story):
    """"This event occurs when the circular obstacle leaves the camera field of view"."""
    _, log, _, geometric = story
    a, n = FAILURE
    hidden = np.flatnonzero(~geometric.all(axis=1))
    # the cylinder starts hiding the landmark before the failure ends, and still does after it
    assert hidden.size and hidden[0] < a + n <= hidden[-1]
    back = _complete_again(log)
    assert back == hidden[-1] + 1 > a + n
    assert not log["visible"][a + n : back].all(axis=1).any() and log["visible"][a + n : back].any()  # partial
    assert log["d_occ"][back] > 0.0  # the cylinder no longer overlaps the features


def test_the_pan_switches_smoothly_from_the_estimate_to_the_image(story):
    """"allowing the pan-platform control to smoothly switches from varpi~_coll to varpi_coll"."""
    sc, log, m, _ = story
    back = _complete_again(log)
    falls = int(np.flatnonzero(log["mu_occ"][back:] < 1.0)[0]) + back
    # mu_occ leaves 1 once the cylinder is beyond D+ in the image, then decreases smoothly to 0
    assert log["d_occ"][falls] > sc.control.occlusion.plus >= log["d_occ"][back]
    decay = log["mu_occ"][falls - 1 :]
    assert np.all(np.diff(decay) <= 0) and np.max(-np.diff(decay)) < 0.1 and decay[-1] == 0.0
    assert falls < _held_at_one(log)[-1]  # still avoiding the wall meanwhile
    assert m["varpi_flips"] <= 3


def test_no_more_danger_back_to_visual_servoing_and_the_task_is_realised(story):
    """"When there is no more danger, the control switches back to q_VS = q_(s) and the robot perfectly realizes
    the desired task"."""
    sc, log, m, _ = story
    end = _held_at_one(log)[-1]
    after = log["mu_coll"][end + 1 :]
    # released outside xi_0; passing the cylinder afterwards is a brief, partial avoidance (never held at 1)
    assert log["d_coll"][end + 1] >= sc.control.collision.zero
    assert after.max() < 1.0 and after[-1] == 0.0
    assert m["final_feature_error_px"] < sc.success_threshold_px and log.steps < sc.max_steps


def test_estimation_errors_remain_close_to_zero(story):
    """"the estimation errors norms ||s - s~|| and ||z - z~|| ... both remain close to zero"."""
    _, _, m, _ = story
    assert m["loss_windows"]
    for w in m["loss_windows"]:
        assert w["max_s_error_px"] < 1e-6 and w["max_z_error_m"] < 1e-9
