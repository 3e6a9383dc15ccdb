"""Studies of the reconstruction under total image loss, one command each (``visloss study NAME``).

- ``ts``: open-loop accuracy against the sampling period ``T_s`` (10 to 200 ms),
  noise-free, for every estimator; log-log with fitted slopes (Euler 1, RK4 4,
  the closed form at round-off).
- ``duration``: error against the occlusion duration (0.5 to 20 s) under the
  error sources of ``exp-like``, on its own motion, Monte Carlo.
- ``sources``: the loss-window error caused by each error source alone
  (feature noise, velocity noise, delay, drift, period jitter, calibration
  errors in ``D_x``, ``C_x``, ``C_y``, ``f``).
- ``depth``: in :mod:`experiments.studies.depth`.

Each writes ``<name>.json`` and ``<name>.csv`` (the plotted data) and a
figure (PNG and PDF) into ``--out``.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

import estimators as _estimators
from experiments.plots.studies import duration_figure, sources_figure, ts_figure
from experiments.sim import scenario as scenarios
from experiments.sim.open_loop import ErrorSources, Motion, loss_motion, reconstruct, synthetic_motion
from experiments.sim.scenario import Calibration
from experiments.studies._output import progress as _progress, write_study
from robot.sim.encoders import EncoderModel

STUDIES = ("ts", "duration", "sources", "depth")


def _names(names):
    """Every registered estimator that reconstructs, plus hold-last for scale."""
    return names or _estimators.names()


def ts_study(out: Path, names=None, quick: bool = False, progress: bool = True) -> dict:
    """Open-loop error after a 4 s loss against ``T_s``, noise-free, in paper-sim's geometry."""
    sc = scenarios.load("paper-sim")
    periods = [0.01, 0.05, 0.2] if quick else [0.01, 0.02, 0.05, 0.1, 0.2]
    horizon = 4.0
    rows, slopes = [], {}
    for name in _progress(_names(names), "study ts", progress):
        errs = []
        for T in periods:
            motion = synthetic_motion(T, horizon, sc.scene.start_pose, sc.scene.start_pan)
            s_err, _ = reconstruct(sc, name, motion, ErrorSources())
            errs.append(float(s_err[0, -1]))
            rows.append({"estimator": name, "T_s": T, "final_s_error_px": errs[-1], "max_s_error_px": float(np.nanmax(s_err))})
        usable = [(T, e) for T, e in zip(periods, errs) if e > 1e-9]  # above round-off of ~1e-12 px
        slopes[name] = float(np.polyfit(np.log([T for T, _ in usable]), np.log([e for _, e in usable]), 1)[0]) if len(usable) >= 2 else None
    data = {"horizon_s": horizon, "periods_s": periods, "slopes": slopes, "rows": rows}
    write_study(Path(out), "ts", data, rows, ts_figure(rows, slopes, horizon))
    return data


def _exp_like_motion(duration: float) -> tuple[scenarios.Scenario, Motion]:
    """exp-like's own motion from its loss (the hand occlusion) onward, padded with rest to ``duration``."""
    sc = scenarios.load("exp-like")
    return sc, loss_motion(sc, int(round(duration / sc.run.sample_period)), pad=True)


def duration_study(out: Path, names=None, quick: bool = False, progress: bool = True, draws: int | None = None) -> dict:
    """Error at the end of an occlusion of 0.5 to 20 s, under exp-like's error sources (Monte Carlo)."""
    durations = [0.5, 2.0, 10.0, 20.0] if quick else [0.5, 1.0, 2.0, 5.0, 10.0, 20.0]
    draws = draws or (4 if quick else 32)
    sc, motion = _exp_like_motion(max(durations))
    sources = ErrorSources.of(sc)
    rows = []
    for name in _progress(_names(names), "study duration", progress):
        s_err, _ = reconstruct(sc, name, motion, sources, draws=draws, seed=sc.run.seed)
        for d in durations:
            e = s_err[:, int(round(d / sc.run.sample_period)) - 1]
            rows.append({"estimator": name, "duration_s": d, "mean_s_error_px": float(np.nanmean(e)),
                         "p50_s_error_px": float(np.nanpercentile(e, 50)), "p95_s_error_px": float(np.nanpercentile(e, 95)),
                         "lost_draws": int(np.isnan(e).sum())})
    data = {"draws": draws, "durations_s": durations, "sources": dataclasses.asdict(sources), "rows": rows}
    write_study(Path(out), "duration", data, rows, duration_figure(rows, draws))
    return data


def source_variants(sc: scenarios.Scenario) -> dict[str, ErrorSources]:
    """Each error source of exp-like alone, and calibration errors of 1 cm (``D_x``, ``C_x``, ``C_y``) and 1 % (``f``)."""
    enc = sc.robot.encoders
    return {
        "none": ErrorSources(),
        "feature noise": ErrorSources(feature_noise_px=sc.robot.camera.feature_noise_px),
        "velocity noise": ErrorSources(encoders=EncoderModel(velocity_noise_std=enc.velocity_noise_std)),
        "delay": ErrorSources(encoders=EncoderModel(delay_steps=enc.delay_steps, delay_fraction=enc.delay_fraction)),
        "drift": ErrorSources(encoders=EncoderModel(drift=enc.drift)),
        "period jitter": ErrorSources(sample_period_jitter=sc.run.sample_period_jitter),
        "D_x + 1 cm": ErrorSources(calibration=Calibration(Dx=0.01)),
        "C_x + 1 cm": ErrorSources(calibration=Calibration(Cx=0.01)),
        "C_y + 1 cm": ErrorSources(calibration=Calibration(Cy=0.01)),
        "f + 1 %": ErrorSources(calibration=Calibration(f=0.01 * sc.robot.f)),
    }


def sources_study(out: Path, names=None, quick: bool = False, progress: bool = True, draws: int | None = None) -> dict:
    """RMS ``||s - s~||`` over a 10 s loss of exp-like's motion, each error source alone."""
    duration = 10.0
    draws = draws or (4 if quick else 16)
    sc, motion = _exp_like_motion(duration)
    variants = source_variants(sc)
    names = [n for n in _names(names) if not _estimators.capabilities(n).baseline] if names is None else names
    rows = []
    for name in _progress(names, "study sources", progress):
        for label, src in variants.items():
            s_err, _ = reconstruct(sc, name, motion, src, draws=draws, seed=sc.run.seed)
            rms = np.sqrt(np.nanmean(s_err**2, axis=1))
            rows.append({"estimator": name, "source": label, "rms_s_error_px": float(np.nanmean(rms)),
                         "max_s_error_px": float(np.nanmax(s_err))})
    data = {"duration_s": duration, "draws": draws, "rows": rows}
    write_study(Path(out), "sources", data, rows, sources_figure(rows, duration))
    return data
