"""``visloss export RUN_DIR --out FILE``: a run's log as a ROS 2 bag (sqlite3 or MCAP), a ROS 1 bag, CSV or Parquet.

The messages and their field mapping are :mod:`experiments.logs.messages`'s; the stamps are the run's own
(jittered) clock from ``EPOCH_S``. The features are the *measured* ones (noise included, where the log
keeps them: ``s_meas``) of the points seen, the velocities the encoders' (``q_measured``: delay, drift,
noise), the pan angle the encoder's reading (``theta_meas``) where the log has it. The configuration a
replay needs (topics, geometry, depth source) goes in the sidecar ``FILE.visloss.toml``
(:mod:`experiments.logs.config`), so ``visloss replay FILE`` needs no other argument. With ``--images``
(a run whose landmark is an ArUco marker), the camera's frames too, as PNG ``CompressedImage`` messages
(:mod:`experiments.logs.images`), and the sidecar's ``[marker]`` and principal point, so that setting
``features.source = "image"`` replays the features found in them.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from experiments import provenance
from experiments.logs import config as configs, images, messages
from experiments.sim import scenario as scenarios
from experiments.sim.runlog import RunLog
from robot.fiducial import opencv

#: the stamp of a run's step 0, seconds since the Unix epoch (a fixed, documented origin)
EPOCH_S = 1_700_000_000
FORMATS = ("ros2", "mcap", "ros1", "csv", "parquet")
#: the name a log of each format must have (ROS 2 bags, sqlite3 or MCAP, are folders of any other name)
SUFFIXES = {"ros1": ".bag", "csv": ".csv", "parquet": ".parquet"}


def _columns(log: RunLog, px: float) -> dict[str, np.ndarray]:
    """The log's per-step arrays as a robot would record them (see the module docstring)."""
    n = log["z"].shape[1]
    q = np.vstack([np.zeros(3), log["q_measured"][:-1]])  # the velocity over the period ending at step k
    s = log.arrays.get("s_meas", log["s"]) * px
    visible = log["visible"].astype(bool)
    cols = {"t": log["t"], "x": log["pose"][:, 0], "y": log["pose"][:, 1], "phi": log["pose"][:, 2],
            "theta": log.arrays.get("theta_meas", log["theta"]), "v": q[:, 0], "omega": q[:, 1], "varpi": q[:, 2]}
    for i in range(n):
        cols[f"X{i}_px"] = np.where(visible[:, i], s[:, 2 * i], np.nan)
        cols[f"Y{i}_px"] = np.where(visible[:, i], s[:, 2 * i + 1], np.nan)
        cols[f"visible{i}"] = visible[:, i].astype(int)
        cols[f"depth{i}"] = np.where(visible[:, i], log["z"][:, i], np.nan)
    return cols


def _config(sc, log: RunLog, fmt: str, run_dir: Path, with_images: bool = False) -> dict:
    doc = {k: dict(v) for k, v in configs.DEFAULTS.items()}
    g, f = sc.model_geometry()  # what the robot's model believes (calibration errors included)
    cam = sc.robot.camera.camera
    # focal_px / f must stay the run's pixels per unit (the features are the camera's, in pixels), while f is
    # the believed one the estimators are given: with an f calibration error the two f differ
    doc["geometry"] = {"Dx": g.Dx, "Cx": g.Cx, "Cy": g.Cy, "f": f, "focal_px": cam.focal_px * f / cam.f}
    # each message at t_k carries the encoders' mean over the period that ends there, on the features' clock
    doc["velocity"] = {**doc["velocity"], "mean": "stamped"}
    doc["pan"] = {**doc["pan"], "rate": "stamped"}
    if sc.controller.depth is scenarios.DepthMode.FIXED:
        doc["depth"] = {"source": "fixed", "value": float(sc.controller.depth_guess)}
    if with_images:  # the frames' principal point in ROS's convention (pixel j centred on j) and the marker
        m = sc.scene.landmark.marker
        doc["geometry"].update(cx=cam.width / 2 - 0.5, cy=cam.height / 2 - 0.5)
        doc["marker"] = {"dictionary": m.dictionary, "id": m.id, "size_m": m.size}
        # the marker's depths (solvePnP from its size) scatter by about 1 % (measured: RMS 0.45 %, max 1.3 % at
        # 1-5 m): a filter that trusted them to the default 1e-5 m diverged (54 px against exact's 1.7)
        doc["filter"] = {**doc["filter"], "depth_std": 0.01}
    doc["source"] = {"run": str(run_dir), "scenario": log.scenario, "estimator": log.estimator, "seed": int(log.seed),
                     "format": fmt}
    return doc


def _write_bag(out: Path, cols: dict, sc, n: int, fmt: str, joint: str, topics: dict, frames=None) -> None:
    ts = messages.typestore(ros1=fmt == "ros1")
    if fmt == "ros1":
        from rosbags.rosbag1 import Writer

        writer, serialize = Writer(out), ts.serialize_ros1
    else:
        from rosbags.rosbag2 import StoragePlugin, Writer

        plugin = StoragePlugin.MCAP if fmt == "mcap" else StoragePlugin.SQLITE3
        writer, serialize = Writer(out, version=9, storage_plugin=plugin), ts.serialize_cdr
    cam = sc.robot.camera.camera
    with writer:
        conns = {key: writer.add_connection(topics[key], msgtype, typestore=ts) for key, msgtype in (
            ("odometry", "nav_msgs/msg/Odometry"), ("joint_states", "sensor_msgs/msg/JointState"),
            ("features", "sensor_msgs/msg/PointCloud2"), ("camera_info", "sensor_msgs/msg/CameraInfo"))}
        if frames is not None:
            conns["image"] = writer.add_connection(topics["image"], "sensor_msgs/msg/CompressedImage", typestore=ts)

        def put(key, stamp, msg):
            writer.write(conns[key], stamp, serialize(msg, msg.__msgtype__))

        for k, t in enumerate(cols["t"]):
            stamp = EPOCH_S * 1_000_000_000 + int(round(float(t) * 1e9))
            if k == 0:
                put("camera_info", stamp, messages.camera_info(ts, stamp, cam.width, cam.height, cam.focal_px))
            put("odometry", stamp, messages.odometry(ts, stamp, (cols["x"][k], cols["y"][k], cols["phi"][k]),
                                                     cols["v"][k], cols["omega"][k]))
            put("joint_states", stamp, messages.joint_state(ts, stamp, joint, cols["theta"][k], cols["varpi"][k]))
            s = np.array([c for i in range(n) for c in (cols[f"X{i}_px"][k], cols[f"Y{i}_px"][k])])
            vis = np.array([bool(cols[f"visible{i}"][k]) for i in range(n)])
            put("features", stamp, messages.features(ts, stamp, s, vis, np.array([cols[f"depth{i}"][k] for i in range(n)])))
            if frames is not None:
                put("image", stamp, images.png_frame(ts, stamp, next(frames)))


def _check_out(out: Path, fmt: str) -> None:
    """``--out`` must not exist (export overwrites no log) and its folder must be writable, checked before any work.

    The command line's check of a results folder does not fit here: a ROS 1, CSV or Parquet log is a file,
    and a ROS 2 bag a folder that the writer makes itself. A sidecar ``OUT.visloss.toml`` left without its
    log is replaced.
    """
    bag = SUFFIXES.get(fmt) is None  # a ROS 2 bag, sqlite3 or MCAP: a folder
    if out.is_dir() and not bag:
        raise configs.LogError(f"--out {out} is a folder: a {fmt} log is a file named *{SUFFIXES[fmt]}")
    if out.exists() and bag and not out.is_dir():
        raise configs.LogError(f"--out {out} is a file, {fmt} writes a folder (a ROS 2 bag): give a new folder name")
    if out.exists():
        what = "folder" if bag else "file"
        raise configs.LogError(f"--out {out} exists already: export overwrites no log; give a new {what} name or "
                               f"remove that {what}")
    provenance.check_output_folder(out.parent, "--out's folder")


def export_run(run_dir: Path, out: Path, fmt: str = "ros2", with_images: bool = False) -> list[Path]:
    """Write the run in ``run_dir`` (``log.npz`` + ``log.json``) to ``out`` and its sidecar (``with_images``: its
    camera's frames too); returns both paths."""
    run_dir, out = Path(run_dir), Path(out)
    if fmt not in FORMATS:
        raise configs.LogError(f"--format must be one of {', '.join(FORMATS)}, got {fmt!r}")
    if not (run_dir / "log.npz").is_file():
        raise configs.LogError(f"{run_dir} holds no log.npz: give a folder `visloss run` or `visloss compare` wrote")
    _check_out(out, fmt)
    want = SUFFIXES.get(fmt)
    if (out.suffix != want) if want else out.suffix in SUFFIXES.values():  # replay tells the formats by the name
        raise configs.LogError(f"--out {out}: a {fmt} log is " + (f"a file named *{want}" if want else
                               f"a folder, not named *{out.suffix}") + " (replay reads the format from the name)")
    if with_images and fmt not in ("ros2", "mcap", "ros1"):
        raise configs.LogError(f"--images writes sensor_msgs/CompressedImage messages: it needs a bag (--format ros2, "
                               f"mcap or ros1), got --format {fmt}")
    log = RunLog.load(run_dir / "log.npz")
    sc = scenarios.from_dict(provenance.read_json(run_dir / "log.json", strict=False)["config"])  # the scenario as run
    if with_images and sc.scene.landmark.marker is None:
        raise configs.LogError(f"--images: the run's scenario {sc.run.name!r} has no [landmark.marker]: the frames are "
                               "written for a marker, whose corners a replay finds in them")
    if with_images:
        opencv()  # its absence named before any file is written
    cols = _columns(log, sc.robot.pixels_per_unit)
    doc = _config(sc, log, fmt, run_dir, with_images)
    out.parent.mkdir(parents=True, exist_ok=True)
    if fmt in ("csv", "parquet"):
        import pandas as pd

        df = pd.DataFrame(cols)
        df.to_csv(out, index=False) if fmt == "csv" else df.to_parquet(out, index=False)
    else:
        _write_bag(out, cols, sc, log["z"].shape[1], fmt, doc["pan"]["joint"], doc["topics"],
                   images.frames(sc, log) if with_images else None)
    side = configs.sidecar(out)
    side.write_text("# visloss replay configuration, written by `visloss export` (docs: experiments/logs/config.py)\n"
                    + configs.dumps(doc))
    return [out, side]


def add_arguments(p) -> None:
    """``visloss export``'s arguments."""
    p.add_argument("run_dir", metavar="RUN_DIR", help="a folder with log.npz and log.json (from `visloss run` or compare's runs/)")
    # dest out_file: dispatch's check of a results folder (args.out) does not fit a log file; export checks it
    p.add_argument("--out", dest="out_file", metavar="OUT", required=True,
                   help="the bag (a folder for ROS 2), .bag, .csv or .parquet file to write (never overwritten)")
    p.add_argument("--format", choices=["ros2", "mcap", "ros1", "csv", "parquet"], default="ros2",
                   help="ros2 (sqlite3 storage), mcap (ROS 2, MCAP storage), ros1, csv or parquet (default ros2)")
    p.add_argument("--images", action="store_true", help="the camera's frames too (PNG CompressedImage; a marker's run)")


def main(args) -> int:
    paths = export_run(Path(args.run_dir), Path(args.out_file), args.format, args.images)
    print(f"wrote {paths[0]} ({args.format}{', with images' if args.images else ''}) and {paths[1]}")
    return 0

