"""A recorded log as the measurement sequence a replay needs: features, visibility, velocities, pan angle, periods.

ROS 1 bags, ROS 2 bags (sqlite3 or MCAP) through ``rosbags``' ``AnyReader``, streamed message by
message, or the CSV/Parquet form (``visloss export``'s columns, already one row per period). In a bag
the features messages define the periods, and every other input is brought onto their clock by
:mod:`experiments.logs.align`: at each features stamp ``t_k`` the pan angle is interpolated, and the
velocities of the period ``(t_(k-1), t_k]`` are the means over it (of the odometry twist, or from the
odometry poses; of a differential drive's wheel angles; of the pan angle or its joint velocity, as
``[velocity]``, ``[wheels]`` and ``[pan]`` say). A period an input does not cover, or across which it
logged nothing for longer than ``timing.max_gap_s``, is a *gap* (:attr:`Recording.gaps`, named in
:attr:`Recording.notes`); a period over which the tracker published nothing (longer than
``timing.silent_factor`` times the features' median period) is *silent*: a loss without truth. An
empty features cloud is a frame where no point is seen. Missing topics and joints, stamps that go back
and a number of features that changes are one-line errors naming them and the config key that fixes
them (:class:`experiments.logs.config.LogError`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from experiments.logs import align
from experiments.logs.bag import Streams, read_bag
from experiments.logs.config import LogError
from robot.checks import number


@dataclass(frozen=True)
class Recording:
    """Per period ``k`` (``N`` of them): ``t`` (s), ``s`` ``(N, 2n)`` in units of ``f``, ``visible`` ``(N, n)``,
    ``depth`` ``(N, n)`` (m, NaN where unknown), ``qdot`` ``(N, 3)`` the velocity over the period *ending* at
    ``t_k`` (row 0 unused), ``theta`` ``(N,)`` the pan angle at ``t_k``, ``gaps`` ``(N,)`` True where an input
    does not cover the period ending at ``t_k``; ``pixels_per_unit`` turns the features into pixels;
    ``silent`` ``(N,)`` True where that period is one the tracker published nothing over (a loss without
    truth); ``notes``: each input gap, named."""

    t: np.ndarray
    s: np.ndarray
    visible: np.ndarray
    depth: np.ndarray
    qdot: np.ndarray
    theta: np.ndarray
    gaps: np.ndarray
    pixels_per_unit: float
    silent: np.ndarray | None = None
    notes: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.silent is None:
            object.__setattr__(self, "silent", np.zeros(self.t.size, dtype=bool))

    @property
    def n(self) -> int:
        return self.visible.shape[1]

    @property
    def steps(self) -> int:
        return self.t.size


def _numbers(df, columns: list[str], file_lines: bool) -> np.ndarray:
    """``df[columns]`` as floats, or a :class:`LogError` naming the first cell that is not a number: its column,
    its row (a step of the log; with its line in the file, for a CSV) and, where it can be read, its stamp.

    Empty cells read as NaN (a point not seen, a period without a velocity); ``to_numpy(float)`` alone
    says "could not convert string to float: 'abc'", naming neither column nor row.
    """
    import pandas as pd

    try:
        return df[columns].to_numpy(float)
    except (TypeError, ValueError):
        pass
    for col in columns:
        bad = np.flatnonzero(pd.to_numeric(df[col], errors="coerce").isna().to_numpy() & df[col].notna().to_numpy())
        if bad.size:
            i = int(bad[0])
            t = pd.to_numeric(df["t"], errors="coerce").iloc[i] if "t" in df.columns else math.nan
            where = f"row {i}" + (f" (line {i + 2} of the file)" if file_lines else "")
            stamp = f", t = {number(float(t))} s" if math.isfinite(t) else ""
            raise LogError(f"column {col!r}, {where}{stamp}: {df[col].iloc[i]!r} is not a number")
    return df[columns].to_numpy(float)  # no cell found to blame: pandas' own error


def _from_columns(df, px: float, file_lines: bool = False) -> Recording:
    n = sum(1 for c in df.columns if c.startswith("visible"))
    need = ["t", "theta", "v", "omega", "varpi"] + [f"{a}{i}{b}" for i in range(n) for a, b in
                                                     (("X", "_px"), ("Y", "_px"), ("visible", ""), ("depth", ""))]
    missing = [c for c in need if c not in df.columns]
    if n == 0 or missing:
        raise LogError(f"the log has no column {', '.join(missing) or 'visible0'} (columns: {', '.join(df.columns)})")
    cols = dict(zip(need, np.ascontiguousarray(_numbers(df, need, file_lines).T)))  # each column contiguous
    s = np.empty((len(df), 2 * n))
    s[:, 0::2] = np.column_stack([cols[f"X{i}_px"] for i in range(n)]) / px
    s[:, 1::2] = np.column_stack([cols[f"Y{i}_px"] for i in range(n)]) / px
    visible = np.column_stack([cols[f"visible{i}"] for i in range(n)]) > 0.5
    q = np.column_stack([cols["v"], cols["omega"], cols["varpi"]])
    rec = Recording(cols["t"], s, visible & np.isfinite(s[:, 0::2]) & np.isfinite(s[:, 1::2]),
                    np.column_stack([cols[f"depth{i}"] for i in range(n)]), q, cols["theta"],
                    ~np.isfinite(q).all(axis=1), px)
    _check_stamps("t", rec.t)
    return rec


def _check_stamps(topic: str, t: np.ndarray) -> None:
    back = np.flatnonzero(np.diff(t) <= 0)
    if back.size:
        i = int(back[0]) + 1
        raise LogError(f"{topic}: stamps do not increase at message {i} (t = {t[i]:.9f} s after {t[i - 1]:.9f} s)")


def _seconds(rows: list[tuple], origin: int) -> tuple[np.ndarray, np.ndarray]:
    """Stamps in seconds from ``origin`` (integer nanoseconds subtracted first: a float64 epoch stamp in ns
    is only good to 256 ns) and the rows' values, ``(M, d)``."""
    ns = np.array([r[0] for r in rows], dtype=np.int64)
    return (ns - origin) * 1e-9, np.array([r[1:] for r in rows], dtype=float).reshape(len(rows), -1)


def _joint(st: Streams, name: str, role: str, key: str, origin: int) -> tuple[np.ndarray, np.ndarray]:
    rows = st.joints.get(name)
    if not rows:
        seen = ", ".join(sorted(st.joint_names)) or "none"
        raise LogError(f"no joint named {name!r} in the {role} joint states (names seen: {seen}); set {key}")
    return _seconds(rows, origin)


def _logged(ts: np.ndarray, values: np.ndarray, column: int) -> tuple[np.ndarray, np.ndarray]:
    """The samples of a joint's ``column`` (0: position, 1: velocity) that its messages carry: a JointState may
    leave an array empty (ROS's rule), or a message may hold a joint's velocity and another its position."""
    keep = np.isfinite(values[:, column])
    return ts[keep], values[keep, column]


def _feature_scale(cfg: dict, camera: dict | None) -> dict[str, float]:
    """``fx``, ``fy`` (pixels per unit of ``f``, times ``f``), ``cx``, ``cy``: the configuration's, else CameraInfo's."""
    geo, cam = cfg["geometry"], camera or {}
    fx = geo.get("focal_px", cam.get("fx"))
    if fx is None:
        raise LogError("no camera_info message and no geometry.focal_px: the features' pixel scale is unknown")
    out = {"fx": float(fx), "fy": float(geo.get("fy", cam.get("fy", fx)))}
    if cfg["features"]["layout"] == "image_px":
        for key in ("cx", "cy"):
            if key not in geo and key not in cam:
                raise LogError(f"features.layout = 'image_px' needs the principal point: no camera_info message and "
                               f"no geometry.{key}")
            out[key] = float(geo.get(key, cam.get(key)))
    return out


def feature_coordinates(a: np.ndarray, b: np.ndarray, layout: str, scale: dict, f: float) -> tuple[np.ndarray, np.ndarray]:
    """eq. (3)'s ``(X, Y)`` (units of ``f``; the camera's X down, Y left) from a features message's two numbers
    per point ``(a, b)`` in ``layout`` (:data:`experiments.logs.config.FEATURE_LAYOUTS`, docs/logs.md):

    - ``camera_px``: ``a = X fy / f`` and ``b = Y fx / f``, pixels from the principal point along X, Y;
    - ``camera_normalized``: ``a = X / f``, ``b = Y / f``;
    - ``image_px``: raw pixels ``(u, v)``, ``u`` to the right and ``v`` down from the top-left corner:
      ``X = f (v - cy) / fy``, ``Y = -f (u - cx) / fx``;
    - ``image_centered_px``: ``(u - cx, v - cy)``; ``image_normalized``: ``((u - cx) / fx, (v - cy) / fy)``.
    """
    fx, fy = scale["fx"], scale["fy"]
    if layout == "camera_px":
        return a * f / fy, b * f / fx
    if layout == "camera_normalized":
        return a * f, b * f
    if layout == "image_px":
        return (b - scale["cy"]) * f / fy, -(a - scale["cx"]) * f / fx
    if layout == "image_centered_px":
        return b * f / fy, -a * f / fx
    return b * f, -a * f  # image_normalized


def _max_gap(cfg: dict, ts: np.ndarray) -> float:
    timing = cfg["timing"]
    return float(timing["max_gap_s"]) if "max_gap_s" in timing else timing["max_gap_factor"] * align.median_period(ts)


def _gap_notes(name: str, ts: np.ndarray, limit: float, t0: float, t1: float) -> list[str]:
    """One line per stretch of the features' span over which an input logged nothing for longer than ``limit``,
    or that it does not reach (it starts after the first frame or ends before the last)."""
    notes = []
    if ts[0] > t0:
        notes.append(f"{name}: no message before t = {ts[0]:.3f} s, after the first frame's t = {t0:.3f} s")
    for j in np.flatnonzero(np.diff(ts) > limit):
        if ts[j + 1] > t0 and ts[j] < t1:
            notes.append(f"{name}: no message from t = {ts[j]:.3f} s to {ts[j + 1]:.3f} s ({ts[j + 1] - ts[j]:.3f} s > "
                         f"the {limit:.3f} s limit, timing.max_gap_s)")
    if ts[-1] < t1:
        notes.append(f"{name}: no message after t = {ts[-1]:.3f} s, before the last frame's t = {t1:.3f} s")
    return notes


def _align(st: Streams, cfg: dict) -> Recording:
    """The inputs on the features' clock (:mod:`experiments.logs.align`: angles interpolated, velocities averaged)."""
    frames = st.features
    n = next((fr[3].size for fr in frames if fr[3] is not None), None)
    if n is None:
        raise LogError(f"topic {cfg['topics']['features']!r} has only empty clouds: no landmark point is ever seen")
    origin = min([frames[0][0]] + [r[0][0] for r in (st.velocity, *st.joints.values()) if r])
    t = (np.array([fr[0] for fr in frames], dtype=np.int64) - origin) * 1e-9
    scale = _feature_scale(cfg, st.camera)
    f = float(cfg["geometry"]["f"])
    raw = np.full((t.size, 2 * n), np.nan)
    visible = np.zeros((t.size, n), dtype=bool)
    depth = np.full((t.size, n), np.nan)
    for k, (_, s, vis, d) in enumerate(frames):
        if s is not None:
            raw[k], visible[k], depth[k] = s, vis, d
    s = np.empty_like(raw)
    s[:, 0::2], s[:, 1::2] = feature_coordinates(raw[:, 0::2], raw[:, 1::2], cfg["features"]["layout"], scale, f)
    visible &= np.isfinite(s[:, 0::2]) & np.isfinite(s[:, 1::2])
    theta, varpi, pan_gaps, pan_notes = _pan(st, cfg, t, origin)
    vw, base_gaps, base_notes = _base_velocity(st, cfg, t, origin)
    q = np.column_stack([vw, varpi])
    gaps = pan_gaps | base_gaps | ~np.isfinite(q).all(axis=1) | ~np.isfinite(theta)
    gaps[0] = False
    return Recording(t, s, visible, depth, q, theta, gaps, scale["fx"] / f, silent=silent_periods(t, cfg),
                     notes=tuple(pan_notes + base_notes))


def _pan(st: Streams, cfg: dict, t: np.ndarray, origin: int):
    """``theta`` at the feature stamps, ``varpi`` over each period, the periods it does not cover, its gaps named."""
    pan_cfg = cfg["pan"]
    pan_t, pan = _joint(st, pan_cfg["joint"], "pan", "pan.joint (and pan.topic)", origin)
    _check_stamps(f"pan joint {pan_cfg['joint']!r}", pan_t)
    sign = (-1.0 if pan_cfg["reversed"] else 1.0) * (math.pi / 180.0 if pan_cfg["unit"] == "deg" else 1.0)
    (pan_t, angle), (rate_t, rate) = _logged(pan_t, pan, 0), _logged(pan_t, pan, 1)
    if not pan_t.size:
        raise LogError(f"the pan joint {pan_cfg['joint']!r} has no positions in its JointState messages: a replay needs "
                       "its angle; set pan.joint (and pan.topic) to the joint whose angle is logged")
    # a continuous joint's driver may wrap its angle (to +-pi, or +-180 degrees): unwrapped, so that a period
    # across the wrap does not read a whole turn
    angle = np.unwrap(angle, period=360.0 if pan_cfg["unit"] == "deg" else 2 * math.pi)
    theta = sign * align.interpolate(pan_t, angle, t)
    if pan_cfg["rate"] == "angle":
        varpi = sign * align.rates(pan_t, angle, t)[:, 0]
    elif pan_cfg["rate"] == "stamped":
        varpi = sign * align.stamped(rate_t, rate, t)[:, 0]
    else:
        if not rate_t.size:
            raise LogError(f"the pan joint {pan_cfg['joint']!r} has no velocities; set pan.rate = \"angle\" (its rate "
                           "from the interpolated angles)")
        varpi = sign * align.period_means(rate_t, rate, t)[:, 0]
    name, gaps, notes = f"pan joint {pan_cfg['joint']!r}", np.zeros(t.size, dtype=bool), []
    for ts, what in ((pan_t, ""), (rate_t, " velocity")) if pan_cfg["rate"] != "angle" else ((pan_t, ""),):
        limit = _max_gap(cfg, ts)
        gaps |= align.uncovered(ts, t, limit)
        notes += _gap_notes(name + what, ts, limit, t[0], t[-1])
    return theta, varpi, gaps, notes


def _base_velocity(st: Streams, cfg: dict, t: np.ndarray, origin: int):
    """``(v, omega)`` over each period from the configured source, the periods it does not cover, its gaps named."""
    if cfg["velocity"]["source"] == "odometry":
        topic = cfg["topics"]["odometry"]
        if len(st.velocity) < 2:
            raise LogError(f"topic {topic!r} has {len(st.velocity)} messages: a replay needs its velocities")
        vt, vel = _seconds(st.velocity, origin)
        mean = cfg["velocity"]["mean"]
        if mean == "pose" and not np.isfinite(vel[:, 4]).all():
            raise LogError(f"velocity.mean = 'pose' needs nav_msgs/Odometry poses; {topic!r} carries {st.velocity_type} "
                           "(set velocity.mean = \"twist\")")
        vw = (pose_means(vt, vel[:, 2:5], t) if mean == "pose" else
              align.stamped(vt, vel[:, :2], t) if mean == "stamped" else align.period_means(vt, vel[:, :2], t))
        limit = _max_gap(cfg, vt)
        return vw, align.uncovered(vt, t, limit), _gap_notes(f"odometry {topic!r}", vt, limit, t[0], t[-1])
    w = cfg["wheels"]
    column = 0 if w.get("rate", "angle") == "angle" else 1
    sides = [_logged(*_joint(st, w[side], "wheel", f"wheels.{side}", origin), column) for side in ("left", "right")]
    if column == 0:
        if not all(ts.size for ts, _ in sides):
            raise LogError("the wheel joints have no positions; set wheels.rate = \"velocity\" (their rates from the "
                           "joint velocities)")
        wl, wr = (align.rates(ts, np.unwrap(values), t)[:, 0] for ts, values in sides)  # wheel angles wrap
    else:
        if not all(ts.size for ts, _ in sides):
            raise LogError("the wheel joints have no velocities; set wheels.rate = \"angle\" (their rates from the "
                           "interpolated angles)")
        wl, wr = (align.period_means(ts, values, t)[:, 0] for ts, values in sides)
    vw = np.column_stack([w["radius"] * (wl + wr) / 2, w["radius"] * (wr - wl) / w["track"]])
    gaps, notes = np.zeros(t.size, dtype=bool), []
    for side, (ts, _) in zip(("left", "right"), sides):
        limit = _max_gap(cfg, ts)
        gaps |= align.uncovered(ts, t, limit)
        notes += _gap_notes(f"wheel joint {w[side]!r}", ts, limit, t[0], t[-1])
    return vw, gaps, notes


def pose_means(ts: np.ndarray, pose: np.ndarray, t: np.ndarray) -> np.ndarray:
    """``(v, omega)`` over each period from odometry poses ``(x, y, phi)`` interpolated at its ends: ``omega``
    the heading's increment over ``dt``, ``v`` the chord over ``dt`` lengthened to the arc of constant
    curvature through both ends (``(dphi/2) / sin(dphi/2)``); row 0 NaN."""
    phi = np.unwrap(pose[:, 2])
    xy = align.interpolate(ts, pose[:, :2], t)
    heading = align.interpolate(ts, phi, t)
    out = np.full((t.size, 2), np.nan)
    dt = np.diff(t)
    dphi = np.diff(heading)
    chord = np.hypot(*np.diff(xy, axis=0).T)
    half = 0.5 * dphi
    arc = chord * np.where(np.abs(half) > 1e-8, half / np.sin(np.where(half == 0, 1.0, half)), 1.0 + half**2 / 6)
    forward = np.sign(np.einsum("ij,ij->i", np.diff(xy, axis=0),
                                np.column_stack([np.cos(heading[:-1] + half), np.sin(heading[:-1] + half)])))
    out[1:, 0] = forward * arc / dt
    out[1:, 1] = dphi / dt
    return out


def silent_periods(t: np.ndarray, cfg: dict) -> np.ndarray:
    """Per period (row 0 False): True where the features' stamps are further apart than ``timing.silent_factor``
    times their median period: the tracker published nothing, a loss that has no measurement to score against."""
    out = np.zeros(t.size, dtype=bool)
    if t.size > 2:
        out[1:] = np.diff(t) > cfg["timing"]["silent_factor"] * align.median_period(t)
    return out


def read_log(path: Path, cfg: dict, progress: bool = False) -> Recording:
    """The measurement sequence of the log at ``path`` (a bag file or folder, ``.csv`` or ``.parquet``)."""
    path = Path(path)
    if not path.exists():
        raise LogError(f"log not found: {path}")
    geo = cfg["geometry"]
    if path.suffix in (".csv", ".parquet"):
        import pandas as pd

        if "focal_px" not in geo:
            raise LogError("a CSV/Parquet log needs geometry.focal_px in its configuration (no CameraInfo)")
        try:
            df = pd.read_csv(path) if path.suffix == ".csv" else pd.read_parquet(path)
        except (ValueError, OSError) as exc:  # empty, not text, not Parquet (pandas' and pyarrow's errors)
            raise LogError(f"{path}: not a readable {path.suffix[1:].upper()} log ({str(exc).splitlines()[0][:160]})") from None
        if len(df) < 2:
            raise LogError(f"{path}: the log has {len(df)} rows; a replay needs two periods or more")
        rec = _from_columns(df, geo["focal_px"] / geo["f"], file_lines=path.suffix == ".csv")
        return dataclasses.replace(rec, silent=silent_periods(rec.t, cfg))
    st = read_bag(path, cfg, progress)
    if not st.features:
        image = cfg["features"].get("source") == "image"
        key = "image" if image else "features"
        raise LogError(f"topic {cfg['topics'].get(key)!r} has no {'image' if image else 'features'} message "
                       f"(set topics.{key})")
    return _align(st, cfg)
