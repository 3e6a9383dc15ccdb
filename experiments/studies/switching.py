"""``visloss study switching``: does the reconstruction error grow faster while the controllers switch?

Sec. IV-B of the paper: "we can observe an increase of the estimation error
when the control input switches between the successive controllers", which
it puts down to the encoders' delay and drift. Over the steps of a loss
window, the growth of ``e_k = ||s_k - s~_k||`` (pixels) per step,
``e_(k+1) - e_k``, is averaged separately over *switching* steps (``mu_coll``
strictly between 0 and 1 at ``k`` or ``k+1``, or changing between them: the
command is a blend of eqs. (9) and (13) moving from one to the other) and
*steady* steps (everything else), with the mean size of the applied command's
increment ``||qdot_(k+1) - qdot_k||`` in each (the acceleration the delay turns
into a velocity error).

exp-like is run with the ``exact`` estimator (eq. 6: the error is then the
sensors', not the integration's) with its encoder delay and drift as given,
with each off, with both off, without the sampling jitter (the robot integrates with the
nominal period), without the velocity noise, with all of these off, and with a delay of 1, 2 and 4
whole periods. The mean linear speed ``|v|`` of each phase and the growth per metre travelled are reported too: an
error that grows with the motion (the start's feature noise carried by eq. (6), the velocity noise, the
jitter) also grows faster per step in the switching steps, where the avoidance moves the robot faster
than the final approach does.
Writes ``switching.json``, ``switching.csv`` and ``switching.png``/``.pdf``.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from experiments.sim import closed_loop, overrides, scenario as scenarios
from experiments.sim.metrics import estimation_errors, loss_windows
from experiments.studies._output import progress, write_study

#: name -> the ``--set`` overrides of exp-like that make the variant
VARIANTS = {
    "as given": [],
    "no delay": ["encoders.delay_fraction=0.0", "encoders.delay_steps=0"],
    "no drift": ["encoders.drift=[0.0, 0.0, 0.0]"],
    "no delay, no drift": ["encoders.delay_fraction=0.0", "encoders.delay_steps=0", "encoders.drift=[0.0, 0.0, 0.0]"],
    "no jitter": ["sample_period_jitter=0.0"],
    "no velocity noise": ["encoders.velocity_noise_std=[0.0, 0.0, 0.0]"],
    "ideal encoders and clock": ["encoders.delay_fraction=0.0", "encoders.delay_steps=0", "encoders.drift=[0.0, 0.0, 0.0]",
                                 "encoders.velocity_noise_std=[0.0, 0.0, 0.0]", "sample_period_jitter=0.0"],
    "delay 1 period": ["encoders.delay_fraction=0.0", "encoders.delay_steps=1"],
    "delay 2 periods": ["encoders.delay_fraction=0.0", "encoders.delay_steps=2"],
    "delay 4 periods": ["encoders.delay_fraction=0.0", "encoders.delay_steps=4"],
}
QUICK_VARIANTS = ("as given", "ideal encoders and clock", "delay 4 periods")


def switching_steps(mu_coll: np.ndarray) -> np.ndarray:
    """For each increment ``k -> k+1`` (length ``steps - 1``): True while the controllers switch."""
    mu = np.asarray(mu_coll, dtype=float)
    inside = (mu > 0.0) & (mu < 1.0)
    return inside[:-1] | inside[1:] | (mu[1:] != mu[:-1])


def growth_rates(log, pixels_per_unit: float) -> dict:
    """Mean error growth (px/step) and command increment over the switching and the steady steps of the losses.

    Only increments inside one loss window count (both ends lost): outside a loss the estimate is reset
    by the measurement and its error is not a reconstruction's.
    """
    s_err, _ = estimation_errors(log, pixels_per_unit)
    in_loss = np.zeros(log.steps - 1, dtype=bool)
    for a, L in loss_windows(log["visible"]):
        in_loss[a : a + L - 1] = True
    switching = switching_steps(log["mu_coll"])
    de = np.diff(s_err)
    dq = np.linalg.norm(np.diff(log["q_applied"], axis=0), axis=1)
    speed = np.abs(log["q_applied"][:-1, 0])  # the base's linear velocity |v|, m/s
    travel = speed * np.diff(log["t"])
    out = {}
    for phase, mask in (("switching", in_loss & switching), ("steady", in_loss & ~switching)):
        n = int(mask.sum())
        mean = (lambda a: float(a[mask].mean())) if n else (lambda a: math.nan)
        metres = float(travel[mask].sum())
        out[phase] = {"steps": n, "px_per_step": mean(de), "mean_command_increment": mean(dq), "mean_speed": mean(speed),
                      "px_per_metre": float(de[mask].sum()) / metres if metres > 0 else math.nan}
    return out


def switching_rows(base: dict, variants: list[str], seeds: list[int], show: bool) -> list[dict]:
    rows = []
    for name in progress(variants, "switching", show):
        sc = overrides.apply(base, VARIANTS[name])
        px = sc.robot.pixels_per_unit
        for seed in seeds:
            g = growth_rates(closed_loop.run(sc, "exact", seed=seed), px)
            rows.append({"variant": name, "seed": seed,
                         **{f"{p}_{k}": g[p][k] for p in ("switching", "steady") for k in g[p]}})
    return rows


def summarize(rows: list[dict]) -> list[dict]:
    """Per variant: the mean over seeds of each rate, and the ratio switching / steady."""
    out = []
    for name in dict.fromkeys(r["variant"] for r in rows):
        sub = [r for r in rows if r["variant"] == name]
        s = float(np.nanmean([r["switching_px_per_step"] for r in sub]))
        t = float(np.nanmean([r["steady_px_per_step"] for r in sub]))
        out.append({"variant": name, "seeds": len(sub), "switching_px_per_step": s, "steady_px_per_step": t,
                    "ratio": s / t if t else math.nan,
                    "switching_px_per_metre": float(np.nanmean([r["switching_px_per_metre"] for r in sub])),
                    "steady_px_per_metre": float(np.nanmean([r["steady_px_per_metre"] for r in sub])),
                    "switching_steps": float(np.mean([r["switching_steps"] for r in sub])),
                    **{f"{p}_{k}": float(np.nanmean([r[f"{p}_mean_{k}"] for r in sub]))
                       for k in ("command_increment", "speed") for p in ("switching", "steady")}})
    return out


def switching_study(out: Path, quick: bool = False, show: bool = True) -> dict:
    """Run the variants (quick: 3 variants, 1 seed; else all, 5 seeds) and write the study's files."""
    from experiments.plots.studies import switching_figure

    base = scenarios.load("exp-like").source
    variants = list(QUICK_VARIANTS if quick else VARIANTS)
    seeds = [0] if quick else [0, 1, 2, 3, 4]
    per_seed = switching_rows(base, variants, seeds, show)
    rows = summarize(per_seed)
    data = {"rows": rows, "per_seed": per_seed, "variants": {k: VARIANTS[k] for k in variants}}
    write_study(out, "switching", data, rows, switching_figure(rows))
    return data
