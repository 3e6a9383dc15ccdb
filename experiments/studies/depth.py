"""``visloss study depth``: depth at the start of a loss, and whether the filters' covariance is honest.

exp-like is run with every estimator under each depth option (``oracle``,
``fixed``, ``ekf``: :mod:`experiments.sim.depth_source`), the guess 50 % off the
true depth at the start; the EKF's 3-sigma band, its depth convergence from
that guess and the NEES/NIS of the filters over seeded runs
(:mod:`experiments.sim.consistency`). Writes ``depth.json``, ``depth.csv``
(one row per depth option x estimator) and ``depth.png``/``depth.pdf``.
"""

from __future__ import annotations

import math
from pathlib import Path

import estimators as _estimators
from experiments import provenance
from experiments.plots.filter_bands import depth_figure
from experiments.sim import closed_loop, scenario as scenarios
from experiments.sim.consistency import (CONSISTENCY_CASES, GUESS_FACTOR, consistency, convergence_time,
                                         exp_like_source, filter_run, start_depth)
from experiments.sim.parts import DEPTH_SOURCES, DepthMode
from experiments.sim.metrics import error_stats, estimation_errors, loss_windows, run_metrics
from experiments.studies._output import write_study

#: The columns of the loss errors in ``depth.csv`` (first loss window).
LOSS_KEYS = ("max_s_error_px", "rms_s_error_px", "final_s_error_px", "max_z_error_m", "z_error_at_loss_m")


def first_loss_errors(log, px: float) -> dict:
    """:data:`LOSS_KEYS` over the first loss window (NaN without one): errors of the depth at loss onset."""
    out = dict.fromkeys(LOSS_KEYS, math.nan)
    windows = loss_windows(log["visible"])
    if windows:
        a, L = windows[0]
        s_err, z_err = estimation_errors(log, px)
        stats = error_stats(s_err[a : a + L], z_err[a : a + L])
        out.update({k: stats[k] for k in LOSS_KEYS[:-1]}, z_error_at_loss_m=float(z_err[a]))
    return out


def study_base(quick: bool) -> dict:
    """exp-like as the study runs it; ``quick``: 400 steps, an image failure at step 250 for 100 steps."""
    base = exp_like_source()
    if quick:
        base.pop("hand_occlusion", None)
        base.update(max_steps=400, failures=[{"start_step": 250, "length_steps": 100}])
    return base


def depth_rows(base: dict, guess: float, names: list[str], px: float):
    """One closed-loop run per depth option x estimator: the table's rows and the logs."""
    rows, logs = [], {}
    for depth in DEPTH_SOURCES:
        sc = scenarios.from_dict(dict(base, depth=depth, depth_guess=guess))
        for name in names:
            log = closed_loop.run(sc, name)
            logs[(depth, name)] = log
            m = run_metrics(log, sc)
            learnt = DepthMode(depth).learns or _estimators.capabilities(name).learns_depth  # a plugin filter too
            rows.append({"depth": depth, "estimator": name, **first_loss_errors(log, px),
                         "depth_convergence_s": convergence_time(log) if learnt else math.nan,
                         "success": m["success"], "aborted": m["aborted"], "steps": m["steps"],
                         "us_per_step": float(log.timing["estimator_us_per_step"])})
    return rows, logs


def depth_study(out: Path, quick: bool = False) -> dict:
    """exp-like under each depth option with every estimator, the EKF's 3-sigma band, its depth convergence
    from a 50 % wrong guess, and its NEES/NIS over seeded runs; writes data and a figure into ``out``.

    ``quick``: 400 steps with an image failure at step 250 for 100 steps (instead of the hand
    occlusion), 4 estimators and 4 consistency runs instead of every estimator and 50.
    """
    clock = provenance.Timer()
    base = study_base(quick)
    sc0 = scenarios.from_dict(base)
    guess = GUESS_FACTOR * start_depth(sc0)
    names = ["exact", "ekf", "ukf", "rk4"] if quick else list(_estimators.names())
    px = sc0.robot.pixels_per_unit
    rows, logs = depth_rows(base, guess, names, px)
    # The EKF's own covariance: one recorded run per depth option (3-sigma bands), then the Monte Carlo.
    bands = {d: filter_run(dict(base, depth=d, depth_guess=guess), sc0.run.seed, "ekf") for d in ("oracle", "ekf")}
    seeds = range(4) if quick else range(50)
    cons = {label: consistency(dict(base, depth=d, depth_guess=guess), seeds, est, **opts)
            for label, est, d, opts in CONSISTENCY_CASES}
    data = {"guess_factor": GUESS_FACTOR, "depth_guess_m": guess, "true_start_depth_m": start_depth(sc0),
            "quick": quick, "rows": rows, "consistency": cons,
            "ekf_depth_convergence_s": convergence_time(bands["ekf"].log), "elapsed_s": clock.elapsed}
    write_study(Path(out), "depth", data, rows, depth_figure(logs, bands, cons, sc0, px, names))
    return data
