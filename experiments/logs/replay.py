"""``visloss replay LOG``: every estimator on a recorded log, through losses made by hiding stretches it saw.

A *masking window* ``(a, L)`` hides the image over steps ``a .. a+L-1`` of a stretch where every point
was seen from ``a - 1`` on and no encoder period is missing: the estimator is reset from the last
measurement before it (step ``a - 1``: the features, and the depths of the configured source), then
predicts each period with the logged velocities, pan angle and ``dt`` from the stamps, and is scored
against the features the log measured there: ``||s_measured - s~||`` (pixels) over the window, its
max, RMS, final value and drift (least-squares slope against the time since the window began). The
windows are given (``[windows] explicit``) or drawn, seeded, ``per_length`` of each of ``lengths``.
Where the log itself lost the image there is nothing to score against: those stretches are reported
as such (``status = "no truth"``).

Writes into ``--out`` what ``visloss compare`` does: ``summary.csv``/``summary.json`` (one row per window
x estimator: :data:`ROW_KEYS`), ``windows.json`` (each window and its error curve per estimator), the
figures ``errors_replay.png`` (the longest window) and ``bars_replay.png`` (RMS by window length), and
``manifest.json``.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

import estimators as _estimators
from estimators.base import Measurement
from experiments import provenance
from experiments.logs import config as configs
from experiments.logs.reader import Recording, read_log
from experiments.sim.metrics import loss_windows
from robot._checks import number
from robot.geometry import RobotGeometry

ROW_KEYS = ("window", "start_step", "length_steps", "estimator", "status", "max_s_error_px", "rms_s_error_px",
            "final_s_error_px", "drift_px_per_s")


def scorable(rec: Recording) -> np.ndarray:
    """Per step: every point seen there and the period ending there logged (a window may cover it)."""
    return rec.visible.all(axis=1) & ~rec.gaps


def draw_windows(rec: Recording, lengths: list[int], per_length: int, seed: int) -> list[tuple[int, int]]:
    """``per_length`` seeded windows of each length, each inside a scorable stretch seen from ``a - 1``."""
    ok = scorable(rec)
    seen = rec.visible.all(axis=1)
    rng = np.random.default_rng(seed)
    out = []
    for L in lengths:
        # a is valid if step a-1 is seen and steps a .. a+L-1 are scorable
        run = np.convolve(ok.astype(int), np.ones(L, dtype=int), "valid") == L  # run[a] for steps a .. a+L-1
        starts = [a for a in range(1, run.size) if run[a] and seen[a - 1]]
        if starts:
            picks = rng.choice(starts, size=min(per_length, len(starts)), replace=False)
            out += [(int(a), L) for a in sorted(picks)]
    return out


def _geometry(cfg: dict) -> tuple[RobotGeometry, float]:
    g = cfg["geometry"]
    return RobotGeometry(Dx=g["Dx"], Cx=g["Cx"], Cy=g["Cy"]), float(g["f"])


def replay_window(rec: Recording, a: int, L: int, name: str, geometry, f: float, depth) -> np.ndarray:
    """``||s_measured - s~||`` in units of ``f`` over steps ``a .. a+L-1`` of one estimator (module docstring)."""
    est = _estimators.create(name, geometry=geometry, f=f)
    z0 = rec.depth[a - 1] if depth is None else np.full(rec.n, depth)
    try:
        state = est.reset(Measurement(s=rec.s[a - 1], visible=rec.visible[a - 1], z=z0))
    except ValueError as exc:
        raise configs.LogError(f"{name} cannot start from {_where(rec, a - 1)} (its X, Y and depth columns): "
                               f"{str(exc).splitlines()[0]}") from exc
    err = np.empty(L)
    for j, k in enumerate(range(a, a + L)):
        qdot, theta, dt = rec.qdot[k], float(rec.theta[k - 1]), float(rec.t[k] - rec.t[k - 1])
        try:
            state = est.predict(state, qdot, theta, dt)
        except ValueError as exc:
            # the estimator's message names psi's entries, not the log's: say which row's values it was given
            v, omega, varpi = (number(float(x), 4) for x in qdot)
            raise configs.LogError(
                f"{name} fails at {_where(rec, k)}, given its columns v = {v}, omega = {omega}, varpi = {varpi}, "
                f"theta = {number(theta, 4)} (row {k - 1}'s) and dt = {number(dt, 4)} s: {str(exc).splitlines()[0]}") from exc
        err[j] = np.linalg.norm(rec.s[k] - state.psi[: 2 * rec.n])
    return err


def _where(rec: Recording, k: int) -> str:
    """Row ``k`` of the log as a message names it: its index (a CSV's data row, a bag's features message) and stamp."""
    return f"row {k} of the log (t = {number(float(rec.t[k]), 6)} s)"


def _scores(err_px: np.ndarray, since: np.ndarray) -> dict:
    slope = float(np.polyfit(since, err_px, 1)[0]) if err_px.size > 1 and np.ptp(since) > 0 else math.nan
    return {"max_s_error_px": float(err_px.max()), "rms_s_error_px": float(math.sqrt(np.mean(err_px**2))),
            "final_s_error_px": float(err_px[-1]), "drift_px_per_s": slope}


def replay(rec: Recording, cfg: dict, names: list[str], show: bool = True) -> tuple[list[dict], list[dict]]:
    """The summary rows and the windows (with each estimator's error curve, pixels) of a replay."""
    geometry, f = _geometry(cfg)
    px = rec.pixels_per_unit
    depth = cfg["depth"].get("value") if cfg["depth"]["source"] == "fixed" else None
    w = cfg["windows"]
    windows = [tuple(p) for p in w["explicit"]] if w.get("explicit") else draw_windows(rec, w["lengths"], w["per_length"], w["seed"])
    ok, seen = scorable(rec), rec.visible.all(axis=1)
    rows, curves = [], []
    items = [(i, a, L, n) for i, (a, L) in enumerate(windows) for n in names]
    if show:
        from tqdm import tqdm

        items = tqdm(items, desc="replay", unit="run", leave=False)
    for i, a, L, name in items:
        base = {"window": i, "start_step": a, "length_steps": L, "estimator": name}
        if a < 1 or a + L > rec.steps or not seen[a - 1] or not ok[a : a + L].all():
            rows.append({**base, "status": "not scorable (the log did not see every point, or an encoder gap)",
                         **dict.fromkeys(ROW_KEYS[5:], None)})
            continue
        err = replay_window(rec, a, L, name, geometry, f, depth) * px
        rows.append({**base, "status": "ok", **_scores(err, rec.t[a : a + L] - rec.t[a - 1])})
        curves.append({**base, "error_px": err.tolist(), "t_s": (rec.t[a : a + L] - rec.t[a - 1]).tolist()})
    for a, L in loss_windows(rec.visible):
        rows.append({"window": None, "start_step": a, "length_steps": L, "estimator": None,
                     "status": "no truth (the log lost the image)", **dict.fromkeys(ROW_KEYS[5:], None)})
    return rows, curves


def write_outputs(out: Path, rows: list[dict], curves: list[dict], cfg: dict, log: Path, names: list[str]) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    paths = [provenance.write_json(out / "summary.json", rows), out / "summary.csv"]
    with open(paths[1], "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(ROW_KEYS))
        writer.writeheader()
        writer.writerows([{k: ("" if r[k] is None else r[k]) for k in ROW_KEYS} for r in rows])
    paths.append(provenance.write_json(out / "windows.json", curves))
    paths.append(provenance.write_json(out / "manifest.json", provenance.manifest(
        log=str(log), config=cfg, estimators=names)))
    if curves:
        from experiments.plots.replay import replay_figures

        paths += replay_figures(rows, curves, out)
    return paths


def main(args) -> int:
    log = Path(args.log)
    cfg = configs.load(args.config, log)
    names = args.estimators or [n for n in _estimators.names()]
    for name in names:
        _estimators.get(name)  # an unknown name fails here, listing the valid ones
    out = provenance.check_output_folder(Path(args.out or f"results/replay-{log.stem}"))
    rec = read_log(log, cfg, progress=not args.no_progress)
    rows, curves = replay(rec, cfg, names, show=not args.no_progress)
    write_outputs(out, rows, curves, cfg, log, names)
    scored = [r for r in rows if r["status"] == "ok"]
    print(f"{rec.steps} periods, {rec.n} points; {len({r['window'] for r in scored})} windows scored x {len(names)} "
          f"estimators; {sum(r['status'].startswith('no truth') for r in rows)} stretches where the log lost the image")
    for name in names:
        mine = [r["rms_s_error_px"] for r in scored if r["estimator"] == name]
        if mine:
            print(f"  {name:<12} median RMS ||s - s~|| {np.median(mine):.4g} px over {len(mine)} windows")
    print(f"wrote {out}/")
    return 0

