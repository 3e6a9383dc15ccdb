"""The figures of merit of a run: one definition each, used by ``run``, ``compare``, the studies and sweeps.

A *loss window* is a run of consecutive steps where the image is not fully
available (some point hidden: a partial or total loss). Over the steps of
one window, or of all windows pooled, :func:`error_stats` gives

- ``max_s_error_px``, ``rms_s_error_px``, ``final_s_error_px``: the largest,
  the RMS and the last value of ``||s - s~||`` (pixels);
- ``max_z_error_m``, ``rms_z_error_m``: the largest and the RMS of
  ``||z - z~||`` (metres);

:func:`window_stats` gives them per window (``metrics.json``'s
``loss_windows``), :func:`pooled_stats` over all lost steps at once with
``loss_steps`` and the drift ``drift_px_per_s``: the least-squares slope of
``||s - s~||`` against the time since the start of its window (``summary.csv``).
A run without loss has no window and NaN pooled errors.

The smoothness of the applied commands (the paper's "smoothly switches",
Sec. III-E), from the increments ``q_applied[k+1] - q_applied[k]``:
``omega_flips`` and ``varpi_flips`` count consecutive increments of opposite
sign that both exceed :data:`FLIP_THRESHOLD` (rad/s) in magnitude
(:func:`flips`); ``omega_total_variation`` is the sum of the increments'
magnitudes of ``omega`` (rad/s).
"""

from __future__ import annotations

import math

import numpy as np

#: Increments of the applied command smaller than this (rad/s) do not count as a flip.
FLIP_THRESHOLD = 0.05

#: Keys of :func:`error_stats`, in the order of the tables.
ERROR_KEYS = ("max_s_error_px", "rms_s_error_px", "final_s_error_px", "max_z_error_m", "rms_z_error_m")


def loss_windows(visible: np.ndarray) -> list[tuple[int, int]]:
    """``(start_step, length_steps)`` of each run of steps where the image is not fully available."""
    lost = ~np.all(visible, axis=1)
    windows, start = [], None
    for k, flag in enumerate(lost):
        if flag and start is None:
            start = k
        elif not flag and start is not None:
            windows.append((start, k - start))
            start = None
    if start is not None:
        windows.append((start, lost.size - start))
    return windows


def estimation_errors(log, pixels_per_unit: float) -> tuple[np.ndarray, np.ndarray]:
    """``||s - s~||`` in pixels and ``||z - z~||`` in metres, per step of a run's log."""
    s_err = np.linalg.norm(log["s"] - log["s_est"], axis=1) * pixels_per_unit
    # a point behind the camera has no true depth (NaN): its estimated depth counts in full
    z_err = np.linalg.norm(np.nan_to_num(log["z"]) - log["z_est"], axis=1)
    return s_err, z_err


def error_stats(s_err: np.ndarray, z_err: np.ndarray) -> dict[str, float]:
    """:data:`ERROR_KEYS` over the given steps (module docstring)."""
    return {"max_s_error_px": float(s_err.max()), "rms_s_error_px": float(math.sqrt(np.mean(s_err**2))),
            "final_s_error_px": float(s_err[-1]), "max_z_error_m": float(z_err.max()),
            "rms_z_error_m": float(math.sqrt(np.mean(z_err**2)))}


def window_stats(log, pixels_per_unit: float) -> list[dict]:
    """Per loss window: ``start_step``, ``length_steps`` and :func:`error_stats` over its steps."""
    s_err, z_err = estimation_errors(log, pixels_per_unit)
    return [{"start_step": int(a), "length_steps": int(L), **error_stats(s_err[a : a + L], z_err[a : a + L])}
            for a, L in loss_windows(log["visible"])]


def pooled_stats(log, pixels_per_unit: float) -> dict[str, float | int]:
    """Over every lost step at once: :func:`error_stats`, ``drift_px_per_s`` and ``loss_steps``."""
    windows = loss_windows(log["visible"])
    if not windows:
        return {**dict.fromkeys(ERROR_KEYS, math.nan), "drift_px_per_s": math.nan, "loss_steps": 0}
    s_err, z_err = estimation_errors(log, pixels_per_unit)
    idx = np.concatenate([np.arange(a, a + L) for a, L in windows])
    since = np.concatenate([log["t"][a : a + L] - log["t"][a] for a, L in windows])
    se = s_err[idx]
    slope = float(np.polyfit(since, se, 1)[0]) if np.ptp(since) > 0 else math.nan
    return {**error_stats(se, z_err[idx]), "drift_px_per_s": slope, "loss_steps": int(idx.size)}


def flips(x: np.ndarray, threshold: float = FLIP_THRESHOLD) -> int:
    """Consecutive increments of ``x`` of opposite sign, both larger than ``threshold`` in magnitude."""
    if not threshold >= 0:
        raise ValueError(f"threshold must be >= 0, got threshold = {threshold!r}")
    d = np.diff(np.asarray(x, dtype=float))
    a, b = d[:-1], d[1:]
    return int(np.sum((a * b < 0) & (np.abs(a) > threshold) & (np.abs(b) > threshold)))


def command_smoothness(q_applied: np.ndarray) -> dict[str, float | int]:
    """``omega_flips``, ``varpi_flips`` and ``omega_total_variation`` of the applied ``(v, omega, varpi)``."""
    q = np.asarray(q_applied, dtype=float)
    return {"omega_flips": flips(q[:, 1]), "varpi_flips": flips(q[:, 2]),
            "omega_total_variation": float(np.abs(np.diff(q[:, 1])).sum())}


def run_metrics(log, scenario) -> dict:
    """The keys of ``metrics.json``: identity, outcome, safety, counters, loss windows, timing.

    ``success``: nothing collided, the run was not aborted and the true features ended within the
    scenario's ``success_threshold_px`` of ``s*``. ``entered_d_minus``: the clearance fell below the
    collision envelope's ``d-``.
    """
    success_threshold_px, d_minus = scenario.run.success_threshold_px, scenario.controller.control.collision.minus
    pixels_per_unit = scenario.robot.pixels_per_unit
    clearance = log["clearance"]
    collided = bool(clearance.min() <= 0)
    final = float(log["feature_error_px"][-1])
    return {
        "scenario": log.scenario,
        "estimator": log.estimator,
        "seed": log.seed,
        "success": bool(not collided and log.aborted is None and final < success_threshold_px),
        "aborted": log.aborted,
        "final_feature_error_px": final,
        "min_clearance_m": float(clearance.min()),
        "collided": collided,
        "entered_d_minus": bool(clearance.min() < d_minus),
        "steps": log.steps,
        "saturated_steps": int(log["saturated"].any(axis=1).sum()),
        "pan_guard_steps": int(log["pan_guarded"].sum()),
        **command_smoothness(log["q_applied"]),
        "loss_windows": window_stats(log, pixels_per_unit),
        "timing": log.timing,
    }
