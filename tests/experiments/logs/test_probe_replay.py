"""Behaviour the mutation probe of issue #29 (item 7) found unguarded in ``visloss replay``: a window
reset from a frame not fully seen, a period missing one velocity of three, and the median of an even
number of values.

The logs are written here by hand, eight periods of 50 ms with two points, so every answer is worked
out on paper: point 0 moves 1 px a period along X (``X0 = 10 + k``), point 1 stays at ``(-20, 5)`` px,
the robot stands still. ``hold-last`` keeps the features of the frame before a window, so its error at
the ``j``-th step of a window (``j = 1 .. L``) is exactly ``j`` px: ``[1, 2]`` for ``L = 2`` (max 2,
final 2, RMS sqrt(5/2), drift 1 px / 50 ms = 20 px/s) and ``[1, 2, 3]`` for ``L = 3`` (RMS sqrt(14/3)).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from experiments import cli, provenance
from experiments.logs import config as configs
from experiments.logs.reader import read_log
from experiments.logs.replay import draw_windows, replay

N, DT, FOCAL_PX = 8, 0.05, 100.0  # f = 1: 100 px per unit
COLUMNS = ["t", "theta", "v", "omega", "varpi", "X0_px", "Y0_px", "visible0", "depth0",
           "X1_px", "Y1_px", "visible1", "depth1"]


def _rows() -> list[dict]:
    return [{"t": k * DT, "theta": 0.0, "v": 0.0, "omega": 0.0, "varpi": 0.0,
             "X0_px": 10.0 + k, "Y0_px": 0.0, "visible0": 1, "depth0": 2.0,
             "X1_px": -20.0, "Y1_px": 5.0, "visible1": 1, "depth1": 2.0} for k in range(N)]


def _write(tmp_path, rows, *, explicit=None, lengths=(2,)) -> tuple:
    log = tmp_path / "hand.csv"
    lines = [",".join(COLUMNS)] + [",".join("" if r[c] is None else repr(r[c]) for c in COLUMNS) for r in rows]
    log.write_text("\n".join(lines) + "\n")
    toml = tmp_path / "hand.toml"
    windows = f"lengths = {list(lengths)}\nper_length = 10\nseed = 0\n"
    if explicit:
        windows += f"explicit = {[list(w) for w in explicit]}\n"
    toml.write_text(f"[geometry]\nfocal_px = {FOCAL_PX}\n\n[windows]\n{windows}")
    cfg = configs.load(toml, log)
    return read_log(log, cfg), cfg, log, toml


def _statuses(rows) -> dict:
    return {(r["start_step"], r["length_steps"]): r["status"] for r in rows if r["window"] is not None}


# --- e. a window is reset from a frame where every point was seen ----------------------------------------

@pytest.mark.parametrize("hide", ["flag", "no pixels"])
def test_a_window_reset_from_a_frame_not_fully_seen_is_not_scored(hide, tmp_path):
    rows = _rows()
    # frame 3: point 1 not seen, by its flag or by empty pixel fields with the flag still 1
    rows[3].update(X1_px=None, Y1_px=None, depth1=None, visible1=0 if hide == "flag" else 1)
    rec, cfg, *_ = _write(tmp_path, rows, explicit=[(1, 2), (3, 2), (4, 2), (5, 2)])
    np.testing.assert_array_equal(rec.visible.all(axis=1), [True, True, True, False, True, True, True, True])
    got = _statuses(replay(rec, cfg, ["hold-last"], show=False)[0])
    assert got[(1, 2)] == "ok" and got[(5, 2)] == "ok"
    assert got[(3, 2)] != "ok"  # starts on the frame not fully seen
    assert got[(4, 2)] != "ok"  # every step seen, but reset from frame 3: not scored
    # drawn windows of 2 steps: a - 1 fully seen and a, a + 1 seen, by hand a in {1, 5, 6}
    assert draw_windows(rec, [2], 10, seed=0) == [(1, 2), (5, 2), (6, 2)]
    cfg["windows"].pop("explicit")
    scored = {(r["start_step"], r["length_steps"]) for r in replay(rec, cfg, ["hold-last"], show=False)[0]
              if r["status"] == "ok"}
    assert scored == {(1, 2), (5, 2), (6, 2)}


def test_a_scored_window_has_the_hand_worked_errors(tmp_path):
    rec, cfg, *_ = _write(tmp_path, _rows(), explicit=[(1, 2), (4, 3)])
    rows, curves = replay(rec, cfg, ["hold-last"], show=False)
    by = {r["start_step"]: r for r in rows if r["window"] is not None}
    assert by[1]["status"] == by[4]["status"] == "ok"
    assert by[1]["max_s_error_px"] == pytest.approx(2.0, abs=1e-9)
    assert by[1]["final_s_error_px"] == pytest.approx(2.0, abs=1e-9)
    assert by[1]["rms_s_error_px"] == pytest.approx(math.sqrt(5 / 2), abs=1e-9)
    assert by[1]["drift_px_per_s"] == pytest.approx(1.0 / DT, rel=1e-9)
    assert by[4]["rms_s_error_px"] == pytest.approx(math.sqrt(14 / 3), abs=1e-9)
    np.testing.assert_allclose(next(c["error_px"] for c in curves if c["start_step"] == 4), [1, 2, 3], atol=1e-9)


# --- f. a period missing any one velocity is a gap ------------------------------------------------------

@pytest.mark.parametrize("missing", [("v",), ("omega",), ("varpi",), ("v", "omega", "varpi")])
def test_a_csv_row_missing_one_velocity_is_a_gap(missing, tmp_path):
    rows = _rows()
    rows[4].update(dict.fromkeys(missing))
    rec, cfg, *_ = _write(tmp_path, rows, explicit=[(1, 2), (3, 2), (4, 2)])
    np.testing.assert_array_equal(rec.gaps, [False, False, False, False, True, False, False, False])
    got = _statuses(replay(rec, cfg, ["hold-last"], show=False)[0])
    assert got[(1, 2)] == "ok" and got[(3, 2)] != "ok" and got[(4, 2)] != "ok"  # the last two use period 4
    drawn = draw_windows(rec, [2], 10, seed=0)
    assert (1, 2) in drawn and (2, 2) in drawn and (6, 2) in drawn
    assert all(not a <= 4 < a + L for a, L in drawn)


def _bag(path, *, pan_velocity_at: int | None):
    """A ROS 2 bag of the hand log; the joint state of period ``pan_velocity_at`` carries no velocity."""
    from rosbags.rosbag2 import Writer

    from experiments.logs import messages

    ts = messages.typestore()
    with Writer(path, version=9) as writer:
        conns = {key: writer.add_connection(topic, kind, typestore=ts) for key, topic, kind in (
            ("odometry", "/odom", "nav_msgs/msg/Odometry"),
            ("joint_states", "/joint_states", "sensor_msgs/msg/JointState"),
            ("features", "/visloss/features", "sensor_msgs/msg/PointCloud2"))}
        for k, r in enumerate(_rows()):
            stamp = 1_700_000_000 * 10**9 + k * 50_000_000
            joint = messages.joint_state(ts, stamp, "pan", r["theta"], r["varpi"])
            if k == pan_velocity_at:
                joint.velocity = np.array([], dtype=float)
            s_px = np.array([r["X0_px"], r["Y0_px"], r["X1_px"], r["Y1_px"]])
            msgs = (("odometry", messages.odometry(ts, stamp, (0.0, 0.0, 0.0), r["v"], r["omega"])),
                    ("joint_states", joint),
                    ("features", messages.features(ts, stamp, s_px, np.array([True, True]), np.array([2.0, 2.0]))))
            for key, msg in msgs:
                writer.write(conns[key], stamp, ts.serialize_cdr(msg, msg.__msgtype__))


def test_a_bag_period_without_the_pan_velocity_is_a_gap(tmp_path):
    _bag(tmp_path / "bag", pan_velocity_at=4)
    cfg = configs.load(None, tmp_path / "bag")
    cfg["geometry"]["focal_px"] = FOCAL_PX
    # logged as visloss export does: each message carries the mean over the period that ends at its stamp
    cfg["velocity"]["mean"] = cfg["pan"]["rate"] = "stamped"
    rec = read_log(tmp_path / "bag", cfg)
    np.testing.assert_array_equal(rec.gaps, [False, False, False, False, True, False, False, False])


# --- g. the median of an even count is the mean of the two middle values --------------------------------

def test_the_replay_summary_prints_the_median_of_two_windows(tmp_path, capsys, monkeypatch):
    import experiments.plots.masking_windows as replay_plots

    monkeypatch.setattr(replay_plots, "replay_figures", lambda *a, **k: [])
    _, _, log, toml = _write(tmp_path, _rows(), explicit=[(1, 2), (4, 3)])
    code = cli.main(["replay", str(log), "--config", str(toml), "--estimators", "hold-last", "--out",
                     str(tmp_path / "out"), "--no-progress"])
    assert code == 0
    line = next(x for x in capsys.readouterr().out.splitlines() if "median" in x)
    # the two windows' RMS: sqrt(5/2) = 1.5811 and sqrt(14/3) = 2.1602; their median is their mean
    expected = 0.5 * (math.sqrt(5 / 2) + math.sqrt(14 / 3))
    assert f"{expected:.4g} px over 2 windows" in line, line


@pytest.mark.parametrize("durations, expected", [
    ([4.0, 1.0, 3.0, 2.0], 2.5),        # even: the mean of the middle two (2 and 3)
    ([5.0, 1.0, 4.0, 2.0, 3.0], 3.0),   # odd: the middle one
    ([7.0, 1.0], 4.0),
])
def test_median_time_of_an_even_number_of_rounds(durations, expected, monkeypatch):
    """A fake clock: round ``i`` of one call takes ``durations[i]`` seconds."""
    ticks = iter(np.cumsum([0.0] + [d for d in durations for d in (d, 0.0)]).tolist())
    monkeypatch.setattr(provenance.time, "perf_counter", lambda: next(ticks))
    assert provenance.median_time(lambda: None, repeat=1, rounds=len(durations)) == expected
