"""Robot logs: ``visloss export`` and ``visloss replay``, the round trip as the test, and every error named.

The round trip: a simulated exp-like run (feature noise, encoder delay, drift and noise, a jittered
clock) exported as ROS 2 (sqlite3 and MCAP), ROS 1, CSV and Parquet; each read back gives the same
measurement sequence; replaying masking windows gives, for each estimator, the errors of an open-loop
propagation written here over the run's own arrays (``log.npz``), to 1e-6 px: the bag's stamps are
integer nanoseconds, so each period's ``dt`` may differ from the log's float by up to 1 ns (1e-9 s over
50 ms, relative 2e-8), whose effect over 400 periods of features of at most a few hundred pixels is
far below 1e-6 px; the features travel as float64 pixels (``X k`` then ``/ k``: at most an ulp), the rest
bit for bit.
"""

from __future__ import annotations

import json
import re
import math

import numpy as np
import pytest

import estimators
from experiments import cli
from experiments.logs import config as configs, messages
from experiments.logs.export import export_run
from experiments.logs.reader import read_log
from experiments.logs.replay import draw_windows, replay
from experiments.sim import closed_loop, scenario as scenarios
from experiments.sim.metrics import loss_windows
from experiments.sim.runlog import RunLog

FORMATS = {"ros2": "bag-ros2", "mcap": "bag-mcap", "ros1": "run.bag", "csv": "run.csv", "parquet": "run.parquet"}


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    sc = scenarios.load("exp-like")
    closed_loop.save_run(closed_loop.run(sc, "exact"), sc, out)
    return out


@pytest.fixture(scope="module")
def exported(run_dir, tmp_path_factory):
    base = tmp_path_factory.mktemp("exported")
    return {fmt: export_run(run_dir, base / name, fmt)[0] for fmt, name in FORMATS.items()}


def _read(path):
    return read_log(path, configs.load(None, path))


def test_every_format_reads_back_the_same_sequence(exported, run_dir):
    log = RunLog.load(run_dir / "log.npz")
    ref = _read(exported["csv"])
    assert ref.steps == log.steps and ref.n == 4
    np.testing.assert_array_equal(ref.visible, log["visible"])
    np.testing.assert_array_equal(ref.qdot[1:], log["q_measured"][:-1])  # the twist of the period ending at t_k
    np.testing.assert_array_equal(ref.t, log["t"])
    np.testing.assert_array_equal(ref.theta, log["theta_meas"])
    np.testing.assert_allclose(ref.s, log["s_meas"], rtol=1e-15, atol=0)  # measured, noise included: X k / k
    assert np.isnan(ref.s[~np.repeat(ref.visible, 2, axis=1)]).all()
    for fmt in ("ros2", "mcap", "ros1", "parquet"):
        rec = _read(exported[fmt])
        assert np.abs(rec.t - ref.t).max() <= 1e-9, fmt  # integer-nanosecond stamps
        for key in ("s", "visible", "depth", "theta", "gaps"):
            np.testing.assert_array_equal(getattr(rec, key), getattr(ref, key), err_msg=f"{fmt} {key}")
        np.testing.assert_array_equal(rec.qdot[1:], ref.qdot[1:], err_msg=fmt)
        assert rec.pixels_per_unit == ref.pixels_per_unit


def test_the_sidecar_carries_what_replay_needs(exported):
    cfg = configs.load(None, exported["ros2"])
    sc = scenarios.load("exp-like")
    g, f = sc.model_geometry()
    assert cfg["geometry"] == {"Dx": g.Dx, "Cx": g.Cx, "Cy": g.Cy, "f": f, "focal_px": sc.camera.camera.focal_px}
    assert cfg["source"]["scenario"] == "exp-like" and cfg["source"]["format"] == "ros2"
    assert cfg["topics"] == configs.DEFAULTS["topics"] and cfg["depth"] == {"source": "channel"}


def _open_loop_px(log: RunLog, a: int, L: int, name: str, px: float) -> np.ndarray:
    """The reference: the estimator propagated over the run's own arrays, written without the replay's code."""
    sc = scenarios.load("exp-like")
    est = estimators.create(name, geometry=sc.model_geometry()[0], f=sc.model_geometry()[1])
    # what the robot had: the measured features (noise included), the encoders' velocities and pan reading
    psi = np.concatenate([log["s_meas"][a - 1], log["z"][a - 1]])
    out = []
    for k in range(a, a + L):
        psi = est.propagate(psi, log["q_measured"][k - 1], float(log["theta_meas"][k - 1]),
                            float(log["t"][k] - log["t"][k - 1]))
        out.append(np.linalg.norm(log["s_meas"][k] - psi[:8]) * px)
    return np.array(out)


@pytest.mark.parametrize("fmt", ["ros2", "mcap", "ros1"])
def test_replay_errors_equal_an_open_loop_propagation_over_the_same_inputs(exported, run_dir, fmt):
    log = RunLog.load(run_dir / "log.npz")
    (own_a, own_L), = loss_windows(log["visible"])  # the hand occlusion of exp-like
    cfg = configs.load(None, exported[fmt])
    cfg["windows"]["explicit"] = [[100, own_L], [own_a, own_L], [own_a - 60, 50]]  # own length where it saw; its own loss
    rec = read_log(exported[fmt], cfg)
    rows, curves = replay(rec, cfg, ["exact", "rk4"], show=False)
    px = rec.pixels_per_unit
    for c in curves:
        ref = _open_loop_px(log, c["start_step"], c["length_steps"], c["estimator"], px)
        np.testing.assert_allclose(c["error_px"], ref, rtol=0, atol=1e-6)
    by = {(r["window"], r["estimator"]): r for r in rows}
    assert by[(0, "exact")]["status"] == "ok" and by[(2, "rk4")]["status"] == "ok"
    assert by[(1, "exact")]["status"].startswith("not scorable")  # inside the log's own loss: no truth
    (no_truth,) = [r for r in rows if r["status"].startswith("no truth")]
    assert (no_truth["start_step"], no_truth["length_steps"]) == (own_a, own_L)
    ok = by[(0, "exact")]
    err = np.array(next(c for c in curves if c["window"] == 0 and c["estimator"] == "exact")["error_px"])
    assert ok["max_s_error_px"] == err.max() and ok["final_s_error_px"] == err[-1]
    assert ok["rms_s_error_px"] == pytest.approx(math.sqrt(np.mean(err**2)), rel=1e-12)


def test_drawn_windows_lie_in_seen_stretches_and_are_seeded(exported):
    rec = _read(exported["csv"])
    a_loss = loss_windows(rec.visible)[0][0]
    w = draw_windows(rec, [20, 100], 4, seed=3)
    assert len(w) == 8 and w == draw_windows(rec, [20, 100], 4, seed=3) and w != draw_windows(rec, [20, 100], 4, seed=4)
    for a, L in w:
        assert 1 <= a and a + L <= a_loss and rec.visible[a - 1 : a + L].all()
    assert draw_windows(rec, [rec.steps], 4, seed=0) == []  # no stretch that long


def test_a_gap_in_the_encoder_stream_is_skipped(exported):
    rec = _read(exported["csv"])
    gaps = rec.gaps.copy()
    gaps[150] = True
    holed = type(rec)(rec.t, rec.s, rec.visible, rec.depth, rec.qdot, rec.theta, gaps, rec.pixels_per_unit)
    for a, L in draw_windows(holed, [50], 40, seed=0):
        assert not a <= 150 < a + L
    cfg = configs.load(None, exported["csv"])
    cfg["windows"]["explicit"] = [[140, 20]]
    rows, _ = replay(holed, cfg, ["exact"], show=False)
    assert rows[0]["status"].startswith("not scorable")


# --- bags with problems, written by hand ------------------------------------------------------------------

def _bag(path, steps=5, n=2, stamps=None, joint="pan", counts=None, drop_odometry=()):
    from rosbags.rosbag2 import Writer

    ts = messages.typestore()
    stamps = stamps or [1_000_000_000 + 50_000_000 * k for k in range(steps)]
    with Writer(path, version=9) as w:
        c = {k: w.add_connection(t, m, typestore=ts) for k, t, m in (
            ("odometry", "/odom", "nav_msgs/msg/Odometry"), ("joint_states", "/joint_states", "sensor_msgs/msg/JointState"),
            ("features", "/visloss/features", "sensor_msgs/msg/PointCloud2"))}
        for k, stamp in enumerate(stamps):
            m = (counts or [n] * len(stamps))[k]
            msgs = [("joint_states", messages.joint_state(ts, stamp, joint, 0.1, 0.0)),
                    ("features", messages.features(ts, stamp, np.full(2 * m, 10.0), np.ones(m, bool), np.full(m, 2.0)))]
            if k not in drop_odometry:
                msgs.insert(0, ("odometry", messages.odometry(ts, stamp, (0, 0, 0), 0.1, 0.0)))
            for key, msg in msgs:  # recorded in order: only the header stamps may go back
                w.write(c[key], 1_000_000_000 + 50_000_000 * k, ts.serialize_cdr(msg, msg.__msgtype__))
    return path


def _cfg(**tables):
    cfg = configs.load(None, __import__("pathlib").Path("/nonexistent"))
    cfg["geometry"]["focal_px"] = 500.0
    for t, v in tables.items():
        cfg[t].update(v)
    return cfg


def test_a_missing_topic_is_named(tmp_path):
    with pytest.raises(configs.LogError, match=r"^topic '/wheels' \(odometry\) is not in the log \(set topics\.odometry\); its topics: "
                                               r"/joint_states, /odom, /visloss/features$"):
        read_log(_bag(tmp_path / "b"), _cfg(topics={"odometry": "/wheels"}))


def test_stamps_that_go_back_are_named(tmp_path):
    stamps = [1_000_000_000, 1_050_000_000, 1_040_000_000, 1_100_000_000]
    with pytest.raises(configs.LogError, match=r"^/odom: stamps do not increase at 1040000000 ns \(after 1050000000 ns\)"):
        read_log(_bag(tmp_path / "b", stamps=stamps), _cfg())


def test_a_joint_not_found_is_named(tmp_path):
    with pytest.raises(configs.LogError, match=r"^no joint named 'pan' in the pan joint states \(names seen: tilt\); "
                                               r"set pan\.joint"):
        read_log(_bag(tmp_path / "b", joint="tilt"), _cfg())
    assert read_log(_bag(tmp_path / "c", joint="tilt"), _cfg(pan={"joint": "tilt"})).steps == 5


def test_a_changing_number_of_features_is_named(tmp_path):
    with pytest.raises(configs.LogError, match=r"^/visloss/features: 3 features at t = 0\.1\d* s, 2 before"):
        read_log(_bag(tmp_path / "b", counts=[2, 2, 3, 3, 3]), _cfg())


def test_a_period_without_odometry_is_a_gap(tmp_path):
    """Logged as visloss export does (each message the mean over the period ending at its stamp), a period
    without its message is a gap; averaged over the period (a lab's twist), one dropped message is bridged
    by its neighbours unless they are further apart than timing.max_gap_s, and then both periods they
    bracket are gaps, named."""
    path = _bag(tmp_path / "b", steps=6, drop_odometry=(3,))
    rec = read_log(path, _cfg(velocity={"mean": "stamped"}, pan={"rate": "stamped"}))
    assert rec.gaps.tolist() == [False, False, False, True, False, False]
    assert not read_log(path, _cfg()).gaps.any()
    rec = read_log(path, _cfg(timing={"max_gap_s": 0.06}))
    assert rec.gaps.tolist() == [False, False, False, True, True, False]
    assert rec.notes == ("odometry '/odom': no message from t = 0.100 s to 0.200 s (0.100 s > the 0.060 s limit, "
                         "timing.max_gap_s)",)
    np.testing.assert_allclose(rec.t, [0.0, 0.05, 0.1, 0.15, 0.2, 0.25], atol=1e-12)  # from the first stamp
    assert rec.s[0, 0] == 10.0 / 500.0 and rec.depth[0].tolist() == [2.0, 2.0]


@pytest.mark.parametrize("doc, words", [("[topics]\nodom = '/x'\n", "[topics] has no field 'odom'"),
                                        ("[depth]\nsource = 'fixed'\n", "depth.source = 'fixed' needs depth.value"),
                                        ("[windows]\nlengths = [0]\n", "windows.lengths must be a list of integers >= 1"),
                                        ("[geometry]\nDx = 'a'\n", "geometry.Dx must be float"),
                                        ("[nope]\n", "unknown table [nope]"),
                                        # each of these ended in a ZeroDivisionError or scored 0 windows silently
                                        ("[geometry]\nf = 0.0\n", "geometry.f must be > 0, got 0.0"),
                                        ("[geometry]\nfocal_px = -554.0\n", "geometry.focal_px must be > 0, got -554.0"),
                                        ("[geometry]\nfocal_px = nan\n", "geometry.focal_px must be finite, got nan"),
                                        ("[geometry]\nDx = 0\n", "geometry.Dx must be nonzero"),
                                        ("[depth]\nsource = 'fixed'\nvalue = inf\n", "depth.value must be finite"),
                                        ("[windows]\nseed = -1\n", "windows.seed must be >= 0, got -1")])
def test_config_mistakes_are_named(tmp_path, doc, words):
    (tmp_path / "c.toml").write_text(doc)
    with pytest.raises(configs.LogError, match="^replay config: " + __import__("re").escape(words)):
        configs.load(tmp_path / "c.toml", tmp_path / "log.bag")


# --- the command line --------------------------------------------------------------------------------------

def test_export_then_replay_from_the_command_line(run_dir, tmp_path, capsys):
    bag = tmp_path / "robot-log"
    assert cli.main(["export", str(run_dir), "--out", str(bag), "--format", "mcap"]) == 0
    assert f"wrote {bag} (mcap) and {bag}.visloss.toml" in capsys.readouterr().out
    out = tmp_path / "replay"
    assert cli.main(["replay", str(bag), "--estimators", "exact", "euler", "hold-last", "--out", str(out), "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert "12 windows scored x 3 estimators" in printed and "1 stretches where the log lost the image" in printed
    for name in ("summary.csv", "summary.json", "windows.json", "manifest.json", "errors_replay.png", "bars_replay.png"):
        assert (out / name).is_file(), name
    rows = json.loads((out / "summary.json").read_text(), parse_constant=lambda c: pytest.fail(f"{c} in JSON"))
    med = {n: np.median([r["rms_s_error_px"] for r in rows if r["estimator"] == n and r["status"] == "ok"])
           for n in ("exact", "euler", "hold-last")}
    assert med["exact"] < med["hold-last"]  # the reconstruction beats holding the last image on the log
    assert json.loads((out / "manifest.json").read_text())["estimators"] == ["exact", "euler", "hold-last"]


def test_damaged_and_misnamed_logs_are_named(run_dir, exported, tmp_path):
    """A bag damaged past its header, an empty or header-only CSV, a Parquet file named .csv, and an export
    whose name does not match its format: each one line naming the file (they were tracebacks, or wrong)."""
    bag = tmp_path / "damaged.bag"
    data = bytearray(exported["ros1"].read_bytes())
    data[len(data) // 2 : len(data) // 2 + 400] = b"\xff" * 400
    bag.write_bytes(bytes(data))
    with pytest.raises(configs.LogError, match=rf"^{re.escape(str(bag))}: the bag cannot be read to its end"):
        read_log(bag, _cfg())
    header = tmp_path / "header.csv"
    header.write_text(exported["csv"].read_text().splitlines()[0] + "\n")
    (tmp_path / "empty.csv").write_text("")
    (tmp_path / "parquet.csv").write_bytes(exported["parquet"].read_bytes())
    cfg = _cfg(geometry={**configs.DEFAULTS["geometry"], "focal_px": 554.0})
    for path, words in ((header, "the log has 0 rows"), (tmp_path / "empty.csv", "not a readable CSV log"),
                        (tmp_path / "parquet.csv", "not a readable CSV log")):
        with pytest.raises(configs.LogError, match=rf"^{re.escape(str(path))}: {words}"):
            read_log(path, cfg)
    for fmt, name, words in (("csv", "x.bag", "a csv log is a file named \\*\\.csv"),
                             ("parquet", "x.csv", "a parquet log is a file named \\*\\.parquet"),
                             ("ros1", "x", "a ros1 log is a file named \\*\\.bag"),
                             ("ros2", "x.csv", "a ros2 log is a folder, not named \\*\\.csv")):
        with pytest.raises(configs.LogError, match=rf"^--out .*{name}: {words}"):
            export_run(run_dir, tmp_path / name, fmt)
        assert not (tmp_path / name).exists()


@pytest.mark.parametrize("argv, words", [
    (["replay", "/no/such/log.bag"], "log not found: /no/such/log.bag"),
    (["export", "/no/such/run", "--out", "x.csv"], "holds no log.npz"),
    (["replay", "/no/such/log.bag", "--estimators", "nope"], "unknown estimator 'nope'"),
])
def test_mistakes_are_one_line(capsys, argv, words):
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("visloss: error: ") and words in err and len(err.splitlines()) == 1
