"""experiments.sim.ibvs: point IBVS through total image loss, against MVTB's stored IBVS run (no loss), against
the true features seen from the true poses (with loss), and the task's checks."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from experiments.sim.ibvs import IbvsTask, compare_ibvs, run_ibvs

RUN = json.loads((Path(__file__).resolve().parents[2] / "data" / "mvtb_ibvs.json").read_text())
#: The goal pose of MVTB's example: its goal image p_star is the square seen from 2.5 m.
GOAL = np.eye(4)
GOAL[2, 3] = 0.5


def task(**overrides) -> IbvsTask:
    fields = {"points": RUN["points_world"], "pose_0": RUN["pose_0"], "s_star": RUN["p_star"], "gain": RUN["lambda"],
              "dt": 1.0, "steps": 150, "loss": ((5, 40),)}
    return IbvsTask(**{**fields, **overrides})


def test_no_loss_repeats_mvtb_ibvs_run():
    # MVTB's IBVS: v = -0.1 pinv(L) e at the current depths, pose = pose @ SE3.Delta(v), 40 steps
    r = run_ibvs(task(steps=40, loss=(), motion="mvtb"), "exact")
    np.testing.assert_allclose(r.s_true, RUN["uv"], rtol=0, atol=1e-6)
    np.testing.assert_allclose(r.pose[1:], RUN["pose"], rtol=0, atol=1e-6)
    assert np.abs(r.pose[1:] - np.array(RUN["pose"])).max() < 1e-12  # in fact to round-off
    assert not r.errors.any() and r.t[-1] == 39.0


def test_goal_pose_gives_mvtb_goal_image_and_desired_depths_converge():
    t = task(s_star=None, goal_pose=GOAL, depth="desired", loss=())
    np.testing.assert_allclose(t.goal()[0], RUN["p_star"], atol=1e-15)
    np.testing.assert_allclose(t.goal()[1], 2.5, atol=1e-15)
    r = run_ibvs(t, "exact")
    assert r.success and r.final_error < 1e-6
    np.testing.assert_allclose(r.pose[-1], GOAL, atol=1e-5)  # the camera reaches the goal pose


def test_exact_reconstructs_through_loss_and_the_camera_converges():
    t = task()
    r = run_ibvs(t, "exact")
    seen = run_ibvs(task(loss=()), "exact")
    assert r.lost.sum() == 40 and r.lost[5] and not r.lost[4] and not r.lost[45]
    # s_true comes from the world points and the true poses, not from the estimator
    assert r.errors[r.lost].max() < 1e-12
    np.testing.assert_allclose(r.pose, seen.pose, rtol=0, atol=1e-12)  # the loss changes nothing
    gap = np.abs(r.s_true - np.array(RUN["p_star"])).reshape(t.steps, -1).max(axis=1)
    assert gap[45] < 0.2 * gap[5] and r.success and r.final_error < 1e-6
    assert r.steps is not None and gap[r.steps] <= t.tolerance < gap[r.steps - 1]


def test_estimators_rank_as_their_order():
    rows = {row["estimator"]: row for row in compare_ibvs(task())}
    # measured: exact 3.3e-16, rk4 1.0e-10, euler 7.1e-4, hold-last 0.75 (max ||s - s~|| over 40 lost steps)
    assert rows["exact"]["max_error"] < 1e-12
    assert rows["exact"]["max_error"] < rows["rk4"]["max_error"] < 1e-9
    assert rows["euler"]["max_error"] > 1e5 * rows["rk4"]["max_error"]
    assert rows["hold-last"]["max_error"] > 100 * rows["euler"]["max_error"]
    assert rows["hold-last"]["rms_error"] > 100 * rows["euler"]["rms_error"] > 100 * rows["rk4"]["rms_error"]
    assert all(row["success"] for row in rows.values())
    assert rows["hold-last"]["steps"] > rows["exact"]["steps"]  # the blind camera drifts and arrives late


def test_arm_reconstructs_through_loss():
    pytest.importorskip("roboticstoolbox")
    pose_0 = np.array(RUN["pose_0"])
    r = run_ibvs(task(pose_0=pose_0, steps=120, loss=((5, 20),)), "exact", platform="panda")
    assert r.errors[r.lost].max() < 1e-9 and r.success


@pytest.mark.parametrize(("overrides", "message"), [
    ({"points": np.zeros((2, 3))}, "points must be a finite"),
    ({"pose_0": np.zeros((4, 4))}, "pose_0 must be"),
    ({"gain": 0.0}, "gain must be a finite number > 0"),
    ({"dt": -1.0}, "dt must be"),
    ({"steps": 0}, "steps must be an integer >= 1"),
    ({"steps": True}, "steps must be an integer"),
    ({"loss": ((0, 3),)}, r"loss window .* start_step >= 1"),
    ({"loss": ((140, 20),)}, r"start_step \+ length <= steps"),
    ({"loss": ((5.0, 2),)}, "loss must hold"),
    ({"depth": "goal"}, "depth must be one of current, desired"),
    ({"motion": "euler"}, "motion must be one of exact, mvtb"),
    ({"goal_pose": GOAL}, "exactly one of goal_pose and s_star"),
    ({"depth": "desired"}, "depth = 'desired' needs goal_pose"),
    ({"s_star": np.zeros((3, 2))}, r"s_star must be a finite \(4, 2\)"),
])
def test_bad_task_fields_raise_naming_them(overrides, message):
    with pytest.raises(ValueError, match=message):
        task(**overrides)


def test_bad_platform_and_task_raise():
    with pytest.raises(ValueError, match="platform must be 'free-camera' or an arm"):
        run_ibvs(task(), platform="cart-pan")
    with pytest.raises(ValueError, match="task must be an IbvsTask"):
        run_ibvs({"steps": 3})
