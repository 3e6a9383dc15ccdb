"""``visloss replay LOG``: every estimator on a recorded log, run as in the closed loop, scored through losses
made by hiding stretches it saw.

Each estimator runs the whole log once, as the switching controller runs it: reset at the first frame
where every point is seen, then, each period, predicted with the logged velocities, the pan angle at the
period's start and ``dt`` from the stamps, and updated with the frame's measurement (the features, and
the depths of the configured source) wherever the log sees the landmark. So a filter carries what it
learnt (its depths, its covariance) into a loss. An input gap ends the run; it restarts at the next
full frame. A *masking window* ``(a, L)`` hides the image over steps ``a .. a+L-1`` of a stretch where
every point was seen from ``a - 1`` on, every input was logged and the tracker never fell silent: from
the estimator's state after its update at ``a - 1`` a branch predicts through the window without an
image, scored against the features the log measured there: ``||s_measured - s~||`` (pixels), its max,
RMS, final value and drift (least-squares slope against the time since the window began). The windows
are given (``[windows] explicit``) or drawn, seeded, ``per_length`` of each of ``lengths``. Where the log
itself lost the image, or the tracker published nothing, there is nothing to score against: those
stretches are reported as such (``status = "no truth (...)"``). A window where an estimator fails gets a
status naming why (``failed: ...``); the others still count.

Convention checks (:func:`convention_checks`): when holding the last image beats every reconstruction in
most windows, or the model's prediction over seen stretches is barely better than holding, the log's
conventions are likely not the configuration's; the replay says so, with the likely causes.

Writes into ``--out`` what ``visloss compare`` does: ``summary.csv``/``summary.json`` (one row per window
x estimator: :data:`ROW_KEYS`), ``windows.json`` (each window and its error curve per estimator), the
figures ``errors_replay.png`` (the longest window) and ``bars_replay.png`` (RMS by window length), and
``manifest.json`` (with the input gaps and the checks' findings).
"""

from __future__ import annotations

import csv
import math
import sys
from pathlib import Path

import numpy as np

import estimators as _estimators
from estimators.base import Measurement
from experiments import provenance
from experiments.logs import config as configs
from experiments.logs.reader import Recording, read_log
from experiments.sim.metrics import loss_windows
from robot.checks import number
from robot.geometry import RobotGeometry

ROW_KEYS = ("window", "start_step", "length_steps", "estimator", "status", "max_s_error_px", "rms_s_error_px",
            "final_s_error_px", "drift_px_per_s")


def scorable(rec: Recording) -> np.ndarray:
    """Per step: every point seen there, the period ending there logged and not silent (a window may cover it)."""
    return rec.visible.all(axis=1) & ~rec.gaps & ~rec.silent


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


def create(name: str, cfg: dict, rec: Recording):
    """The estimator ``name`` on the log's model: the configured geometry and, for a filter (declaring
    ``provides_covariance``), the noise of ``[filter]`` at the log's pixel scale."""
    geometry, f = _geometry(cfg)
    options = {"geometry": geometry, "f": f}
    if _estimators.capabilities(name).provides_covariance:
        options.update(feature_noise_px=cfg["filter"]["feature_noise_px"], pixels_per_unit=rec.pixels_per_unit)
        if "velocity_noise_std" in cfg["filter"]:
            options["velocity_noise_std"] = tuple(cfg["filter"]["velocity_noise_std"])
        if "depth_std" in cfg["filter"]:  # a measured depth's scatter (a marker's: about 1 cm)
            options["depth_std"] = cfg["filter"]["depth_std"]
    return _estimators.create(name, **options)


def _measurement(rec: Recording, k: int, depth, with_depth: bool = True) -> Measurement:
    """Row ``k``'s measurement: the features of the points seen and, ``with_depth``, their depths (the
    ``channel``'s, or the fixed guess ``depth``)."""
    s = np.where(np.repeat(rec.visible[k], 2), rec.s[k], 0.0)
    if not with_depth:
        return Measurement(s=s, visible=rec.visible[k])
    z = rec.depth[k] if depth is None else np.full(rec.n, float(depth))
    return Measurement(s=s, visible=rec.visible[k], z=np.where(rec.visible[k], z, 1.0))


def _step(est, state, rec: Recording, k: int, name: str):
    """``state`` predicted over the period ending at row ``k``; a failure names the row and what it was given."""
    qdot, theta, dt = rec.qdot[k], float(rec.theta[k - 1]), float(rec.t[k] - rec.t[k - 1])
    try:
        return est.predict(state, qdot, theta, dt)
    except ValueError as exc:
        # the estimator's message names psi's entries, not the log's: say which row's values it was given
        v, omega, varpi = (number(float(x), 4) for x in qdot)
        raise configs.LogError(
            f"{name} fails at {_where(rec, k)}, given its columns v = {v}, omega = {omega}, varpi = {varpi}, "
            f"theta = {number(theta, 4)} (row {k - 1}'s) and dt = {number(dt, 4)} s: {str(exc).splitlines()[0]}") from exc


def replay_window(est, state, rec: Recording, a: int, L: int, name: str) -> np.ndarray:
    """``||s_measured - s~||`` in units of ``f`` over steps ``a .. a+L-1``: ``state`` (the estimator's after its
    update at ``a - 1``) predicted through the window with the image masked."""
    err = np.empty(L)
    for j, k in enumerate(range(a, a + L)):
        state = _step(est, state, rec, k, name)
        err[j] = np.linalg.norm(rec.s[k] - state.psi[: 2 * rec.n])
    return err


def run_log(rec: Recording, name: str, cfg: dict, windows: list[tuple[int, int]]) -> dict[int, np.ndarray | str]:
    """One estimator through the whole log (module docstring): for each window index, its error curve (units
    of ``f``) or why it could not be run."""
    est = create(name, cfg, rec)
    depth = cfg["depth"].get("value") if cfg["depth"]["source"] == "fixed" else None
    # a filter that learns depth starts from a fixed guess and is not handed it again (as the closed loop's
    # depth source does): a guess is no measurement; a logged depth channel is one, and every estimator gets it
    updates_depth = depth is None or not _estimators.capabilities(name).learns_depth
    starts: dict[int, list[tuple[int, int]]] = {}
    for i, (a, L) in enumerate(windows):
        starts.setdefault(a, []).append((i, L))
    full = rec.visible.all(axis=1)
    out: dict[int, np.ndarray | str] = {}
    state, why = None, "the log never saw every point before it"
    for k in range(rec.steps):
        try:
            if state is not None and k > 0:
                if rec.gaps[k]:
                    state, why = None, f"an input gap at {_where(rec, k)} ended its run, and no full frame followed"
                else:
                    state = _step(est, state, rec, k, name)
            if state is None and full[k]:
                state = est.reset(_measurement(rec, k, depth))
            elif state is not None and rec.visible[k].any():
                state = est.update(state, _measurement(rec, k, depth, updates_depth))
        except ValueError as exc:
            state, why = None, str(exc).splitlines()[0]
        for i, L in starts.get(k + 1, ()):
            if state is None:
                out[i] = f"failed: {why}"
                continue
            try:
                out[i] = replay_window(est, state, rec, k + 1, L, name)
            except ValueError as exc:
                out[i] = f"failed: {str(exc).splitlines()[0]}"
    return out


def _where(rec: Recording, k: int) -> str:
    """Row ``k`` of the log as a message names it: its index (a CSV's data row, a bag's features message) and stamp."""
    return f"row {k} of the log (t = {number(float(rec.t[k]), 6)} s)"


def _scores(err_px: np.ndarray, since: np.ndarray) -> dict:
    slope = float(np.polyfit(since, err_px, 1)[0]) if err_px.size > 1 and np.ptp(since) > 0 else math.nan
    return {"max_s_error_px": float(err_px.max()), "rms_s_error_px": float(math.sqrt(np.mean(err_px**2))),
            "final_s_error_px": float(err_px[-1]), "drift_px_per_s": slope}


def windows_of(rec: Recording, cfg: dict) -> list[tuple[int, int]]:
    w = cfg["windows"]
    return [tuple(p) for p in w["explicit"]] if w.get("explicit") else draw_windows(rec, w["lengths"], w["per_length"], w["seed"])


def replay(rec: Recording, cfg: dict, names: list[str], show: bool = True) -> tuple[list[dict], list[dict]]:
    """The summary rows and the windows (with each estimator's error curve, pixels) of a replay."""
    px = rec.pixels_per_unit
    windows = windows_of(rec, cfg)
    ok, seen = scorable(rec), rec.visible.all(axis=1)
    valid = [1 <= a and a + L <= rec.steps and seen[a - 1] and ok[a : a + L].all() for a, L in windows]
    items = names
    if show:
        from tqdm import tqdm

        items = tqdm(names, desc="replay", unit="estimator", leave=False)
    results = {name: run_log(rec, name, cfg, [w for w, good in zip(windows, valid) if good]) for name in items}
    rows, curves = [], []
    for name in names:
        got = iter(results[name].get(j) for j in range(sum(valid)))
        for i, ((a, L), good) in enumerate(zip(windows, valid)):
            base = {"window": i, "start_step": a, "length_steps": L, "estimator": name}
            if not good:
                why = (f"steps {a} .. {a + L - 1} are not all inside the log's steps 1 .. {rec.steps - 1} "
                       "(windows.explicit)" if a + L > rec.steps else
                       "the log did not see every point, an input gap, or the tracker silent")
                rows.append({**base, "status": f"not scorable ({why})", **dict.fromkeys(ROW_KEYS[5:], None)})
                continue
            err = next(got)
            if isinstance(err, str):
                rows.append({**base, "status": err, **dict.fromkeys(ROW_KEYS[5:], None)})
                continue
            err = err * px
            since = rec.t[a : a + L] - rec.t[a - 1]
            rows.append({**base, "status": "ok", **_scores(err, since)})
            curves.append({**base, "error_px": err.tolist(), "t_s": since.tolist()})
    rows.sort(key=lambda r: (r["window"], names.index(r["estimator"])))
    for a, L in loss_windows(rec.visible):
        rows.append({"window": None, "start_step": a, "length_steps": L, "estimator": None,
                     "status": "no truth (the log lost the image)", **dict.fromkeys(ROW_KEYS[5:], None)})
    for k in np.flatnonzero(rec.silent):
        rows.append({"window": None, "start_step": int(k), "length_steps": 1, "estimator": None,
                     "status": f"no truth (the tracker published nothing for {rec.t[k] - rec.t[k - 1]:.3f} s)",
                     **dict.fromkeys(ROW_KEYS[5:], None)})
    return rows, curves


#: What a convention mistake looks like, and where to look (docs/logs.md has each convention).
LIKELY_CAUSES = ("the features' axes or units (features.layout: eq. (3)'s X points down and Y left; pixels or "
                 "normalized; geometry.focal_px), the pan angle's sign or unit (pan.reversed, pan.unit), the "
                 "velocities' units, the geometry (Dx, Cx, Cy) or the depth source ([depth])")


def held_error(rec: Recording, a: int, L: int) -> np.ndarray:
    """``||s_measured - s_(a-1)||`` over a window: what holding the last image (``hold-last``) scores there."""
    return np.linalg.norm(rec.s[a : a + L] - rec.s[a - 1], axis=1)


def convention_checks(rec: Recording, cfg: dict, rows: list[dict], horizon: int = 10) -> list[str]:
    """Findings that point at a convention mistake rather than at an estimator (module docstring):

    - holding the last image scores better than every reconstruction in most scored windows;
    - over the log's seen stretches, ``exact``'s prediction ``horizon`` periods ahead (from the measurement,
      as the windows start) is not clearly better than holding (at least half its error).

    Judged only where holding errs by 2 px or more (a robot at rest tells nothing)."""
    px = rec.pixels_per_unit
    out = []
    scored = [r for r in rows if r["status"] == "ok" and not _estimators.capabilities(r["estimator"]).baseline]
    by_window: dict[int, list[dict]] = {}
    for r in scored:
        by_window.setdefault(r["window"], []).append(r)
    held = {i: float(np.sqrt(np.mean((held_error(rec, rs[0]["start_step"], rs[0]["length_steps"]) * px) ** 2)))
            for i, rs in by_window.items()}
    judged = [i for i in by_window if held[i] >= 2.0]
    beaten = [i for i in judged if held[i] < min(r["rms_s_error_px"] for r in by_window[i])]
    if judged and len(beaten) > len(judged) / 2:
        out.append(f"holding the last image beats every reconstruction in {len(beaten)} of {len(judged)} windows "
                   f"(median RMS held {np.median([held[i] for i in judged]):.3g} px): likely causes: {LIKELY_CAUSES}")
    model, hold = _seen_predictions(rec, cfg, horizon)
    if model.size and np.median(hold) >= 2.0 and np.median(model) > 0.5 * np.median(hold):
        out.append(f"over the log's seen stretches, exact's prediction {horizon} periods ahead errs by "
                   f"{np.median(model):.3g} px (median) against {np.median(hold):.3g} px for holding the image: the "
                   f"model does not follow the log's motion; likely causes: {LIKELY_CAUSES}")
    return out


def _seen_predictions(rec: Recording, cfg: dict, horizon: int, most: int = 40) -> tuple[np.ndarray, np.ndarray]:
    """Errors (px) of ``exact`` and of holding, ``horizon`` periods ahead from up to ``most`` evenly spread
    starts inside scorable stretches."""
    ok, seen = scorable(rec), rec.visible.all(axis=1)
    starts = [a for a in range(1, rec.steps - horizon + 1) if seen[a - 1] and ok[a : a + horizon].all()]
    starts = starts[:: max(1, len(starts) // most)][:most]
    est = create("exact", cfg, rec)
    depth = cfg["depth"].get("value") if cfg["depth"]["source"] == "fixed" else None
    model, hold = [], []
    for a in starts:
        try:
            state = est.reset(_measurement(rec, a - 1, depth))
            err = replay_window(est, state, rec, a, horizon, "exact")
        except ValueError:
            continue  # a failure is reported by the replay itself
        model.append(err[-1] * rec.pixels_per_unit)
        hold.append(held_error(rec, a, horizon)[-1] * rec.pixels_per_unit)
    return np.array(model), np.array(hold)


def write_outputs(out: Path, rows: list[dict], curves: list[dict], cfg: dict, log: Path, names: list[str],
                  findings: list[str] = (), notes: tuple[str, ...] = ()) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    paths = [provenance.write_json(out / "summary.json", rows), out / "summary.csv"]
    with open(paths[1], "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(ROW_KEYS))
        writer.writeheader()
        writer.writerows([{k: ("" if r[k] is None else r[k]) for k in ROW_KEYS} for r in rows])
    paths.append(provenance.write_json(out / "windows.json", curves))
    paths.append(provenance.write_json(out / "manifest.json", provenance.manifest(
        log=str(log), config=cfg, estimators=names, checks=list(findings), input_gaps=list(notes))))
    if curves:
        from experiments.plots.masking_windows import replay_figures

        paths += replay_figures(rows, curves, out)
    return paths


def add_arguments(p) -> None:
    """``visloss replay``'s arguments."""
    p.add_argument("log", metavar="LOG", help="a ROS 1 or ROS 2 bag (sqlite3 or MCAP), or a .csv/.parquet log")
    p.add_argument("--config", default=None, help="TOML of topics, geometry and depth source (default: LOG.visloss.toml "
                                                  "if there is one, else the defaults of `visloss export`)")
    p.add_argument("--estimators", nargs="+", help="names to replay (default: every registered estimator)")
    p.add_argument("--out", default=None, help="results folder (default results/replay-<log name>)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def main(args) -> int:
    log = Path(args.log)
    cfg = configs.load(args.config, log)
    names = args.estimators or [n for n in _estimators.names()]
    for name in names:
        _estimators.get(name)  # an unknown name fails here, listing the valid ones
    out = provenance.check_output_folder(Path(args.out or f"results/replay-{log.stem}"))
    rec = read_log(log, cfg, progress=not args.no_progress)
    rows, curves = replay(rec, cfg, names, show=not args.no_progress)
    findings = convention_checks(rec, cfg, rows)
    write_outputs(out, rows, curves, cfg, log, names, findings, rec.notes)
    scored = [r for r in rows if r["status"] == "ok"]
    failed = [r for r in rows if r["status"].startswith("failed")]
    print(f"{rec.steps} periods, {rec.n} points; {len({r['window'] for r in scored})} windows scored x {len(names)} "
          f"estimators; {sum(r['status'].startswith('no truth') for r in rows)} stretches where the log lost the image "
          f"or the tracker was silent; {len(rec.notes)} input gaps")
    for note in rec.notes[:3]:
        print(f"  gap: {note}")
    if failed:
        print(f"  {len(failed)} window runs failed (their status in summary.csv), e.g. {failed[0]['estimator']}: "
              f"{failed[0]['status']}")
    for name in names:
        mine = [r["rms_s_error_px"] for r in scored if r["estimator"] == name]
        if mine:
            print(f"  {name:<12} median RMS ||s - s~|| {np.median(mine):.4g} px over {len(mine)} windows")
    for finding in findings:
        print(f"check: {finding}")
        print(f"visloss: warning: {finding}", file=sys.stderr)
    print(f"wrote {out}/")
    return 0

