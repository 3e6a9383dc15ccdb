"""A recorded log as the measurement sequence a replay needs: features, visibility, velocities, pan angle, periods.

ROS 1 bags, ROS 2 bags (sqlite3 or MCAP) through ``rosbags``' ``AnyReader``, streamed message by
message (only the per-period arrays are kept), or the CSV/Parquet form. The features messages define
the periods: at each features stamp ``t_k``, the pan angle is the last joint state at or before it,
and the velocity over ``(t_(k-1), t_k]`` the last odometry twist (and joint velocity) stamped in that
interval. A period without an odometry message is a *gap* in the encoder stream: windows across a gap
are skipped (:attr:`Recording.gaps`). Missing topics, stamps that go back, a pan joint not found and a
number of features that changes are errors naming them (:class:`experiments.logs.config.LogError`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from experiments.logs import messages
from experiments.logs.config import LogError
from robot._checks import number


@dataclass(frozen=True)
class Recording:
    """Per period ``k`` (``N`` of them): ``t`` (s), ``s`` ``(N, 2n)`` in units of ``f``, ``visible`` ``(N, n)``,
    ``depth`` ``(N, n)`` (m, NaN where unknown), ``qdot`` ``(N, 3)`` the velocity over the period *ending* at
    ``t_k`` (row 0 unused), ``theta`` ``(N,)``, ``gaps`` ``(N,)`` True where no velocity was logged for the
    period ending at ``t_k``; ``pixels_per_unit`` turns the features into pixels."""

    t: np.ndarray
    s: np.ndarray
    visible: np.ndarray
    depth: np.ndarray
    qdot: np.ndarray
    theta: np.ndarray
    gaps: np.ndarray
    pixels_per_unit: float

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


def _connections(reader, topics: dict) -> dict:
    have = {c.topic: c for c in reader.connections}
    out = {}
    for key in ("features", "odometry", "joint_states"):
        if topics[key] not in have:
            raise LogError(f"topic {topics[key]!r} ({key}) is not in the log; its topics: {', '.join(sorted(have))}")
        out[key] = have[topics[key]]
    if topics.get("camera_info") in have:
        out["camera_info"] = have[topics["camera_info"]]
    return out


class _Streams:
    """What the bag's messages leave, one message at a time (features define the periods)."""

    def __init__(self, joint: str):
        self.joint = joint
        self.t, self.s, self.vis, self.depth, self.theta = [], [], [], [], []
        self.odo, self.pan = [], []  # (stamp s, v, omega) and (stamp s, theta, varpi)
        self.last = {}
        self.origin = None
        self.focal_px = None

    def stamp(self, topic: str, msg) -> float:
        """Seconds from the first stamp seen (integer nanoseconds first: no rounding at epoch scale)."""
        ns = messages.stamp_ns(msg)
        if topic in self.last and ns <= self.last[topic]:
            raise LogError(f"{topic}: stamps do not increase at {ns} ns (after {self.last[topic]} ns)")
        self.last[topic] = ns
        self.origin = ns if self.origin is None else self.origin
        return (ns - self.origin) * 1e-9

    def add(self, key: str, topic: str, msg) -> None:
        if key == "camera_info":
            self.focal_px = float(msg.k[0])
            return
        t = self.stamp(topic, msg)
        if key == "odometry":
            self.odo.append((t, msg.twist.twist.linear.x, msg.twist.twist.angular.z))
        elif key == "joint_states":
            if self.joint not in msg.name:
                raise LogError(f"{topic}: no joint named {self.joint!r} (names: {', '.join(msg.name)}); set [pan] joint")
            i = list(msg.name).index(self.joint)
            varpi = float(msg.velocity[i]) if len(msg.velocity) > i else np.nan
            self.pan.append((t, float(msg.position[i]), varpi))
        else:
            s, vis, depth = messages.read_features(msg)
            if self.vis and vis.size != self.vis[0].size:
                raise LogError(f"{topic}: {vis.size} features at t = {t:.9f} s, {self.vis[0].size} before: the number "
                               "of landmark points must not change")
            self.t.append(t), self.s.append(s), self.vis.append(vis), self.depth.append(depth)


def _align(st: _Streams, px: float) -> Recording:
    """Sample the encoder streams at the features' stamps (module docstring)."""
    t = np.array(st.t)
    odo, pan = np.array(st.odo).reshape(-1, 3), np.array(st.pan).reshape(-1, 3)
    if not len(pan):
        raise LogError("the joint states topic has no message before the last features message")
    q = np.full((t.size, 3), np.nan)
    theta = np.full(t.size, np.nan)
    io = np.searchsorted(odo[:, 0], t, side="right") - 1  # last odometry at or before t_k
    ip = np.searchsorted(pan[:, 0], t, side="right") - 1
    for k in range(t.size):
        if ip[k] >= 0:
            theta[k] = pan[ip[k], 1]
        if k and io[k] >= 0 and odo[io[k], 0] > t[k - 1]:  # logged inside (t_(k-1), t_k]
            q[k, :2] = odo[io[k], 1:]
            q[k, 2] = pan[ip[k], 2] if ip[k] >= 0 and pan[ip[k], 0] > t[k - 1] else np.nan
    gaps = ~np.isfinite(q).all(axis=1) | ~np.isfinite(theta)
    gaps[0] = False
    return Recording(t, np.array(st.s) / px, np.array(st.vis), np.array(st.depth), q, theta, gaps, px)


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
        return _from_columns(df, geo["focal_px"] / geo["f"], file_lines=path.suffix == ".csv")
    from rosbags.highlevel import AnyReader

    try:
        reader = AnyReader([path], default_typestore=messages.typestore())
        reader.open()
    except Exception as exc:  # rosbags' own errors: not a bag, unreadable metadata
        raise LogError(f"{path}: not a readable ROS 1 or ROS 2 bag ({exc})") from None
    try:
        conns = _connections(reader, cfg["topics"])
        by_id = {c.id: (key, c.topic) for key, c in conns.items()}
        st = _Streams(cfg["pan"]["joint"])
        items = reader.messages(connections=list(conns.values()))
        if progress:
            from tqdm import tqdm

            items = tqdm(items, desc="reading", unit="msg", leave=False, total=sum(c.msgcount for c in conns.values()))
        for conn, _, raw in items:
            key, topic = by_id[conn.id]
            st.add(key, topic, reader.deserialize(raw, conn.msgtype))
    except Exception as exc:
        if not type(exc).__module__.startswith("rosbags"):
            raise
        raise LogError(f"{path}: the bag cannot be read to its end ({exc})") from None  # damaged past its header
    finally:
        reader.close()
    if not st.t:
        raise LogError(f"topic {cfg['topics']['features']!r} has no message")
    focal = geo.get("focal_px", st.focal_px)
    if focal is None:
        raise LogError("no camera_info message and no geometry.focal_px: the features' pixel scale is unknown")
    return _align(st, focal / geo["f"])
