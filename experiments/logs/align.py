"""Inputs recorded on their own clocks, brought onto the features' clock: the rule a replay's score rests on.

A lab's bag holds each sensor at its own rate and phase (odometry at 50 Hz, joint states at 100 Hz,
features at 25 Hz on an offset, each jittered, some messages dropped). The estimators propagate over a
period ``(t_(k-1), t_k]`` between two feature stamps with *one* velocity held, eq. (5), and the pan angle
at the period's start. So each input is resampled, not picked:

- an angle (the pan's ``theta``, a wheel's rotation, the odometry heading) is **interpolated** at the feature
  stamps, and a rate over the period is its increment divided by ``dt``;
- a velocity signal (an odometry twist, a joint velocity) is **averaged** over the period: the integral of
  its interpolant from ``t_(k-1)`` to ``t_k``, divided by ``dt``.

The interpolant is the monotone cubic of scipy's ``PchipInterpolator``: exact for inputs linear in time,
third order where they are smooth and monotone, and never outside the samples' range (a velocity that
stops is not overshot, as a spline's would be). On the independent recorder's noise-free bags it gives
``exact`` 0.00033 px median RMS, against 0.0037 px with linear interpolation (a not-a-knot spline:
0.00029 px; the floor with the true mean velocities: 0.00014 px). Taking the last sample before each
frame, as the first replay did, is first order and cost 370x in error on such a bag.
That rule is right only for a log whose message at a stamp carries the mean over the period ending there
(``visloss export``'s): :func:`stamped` keeps it for those (``velocity.mean = "stamped"``).
A period that an input does not cover (it starts before the input's first sample or ends after its last)
or over which two consecutive samples are further apart than ``max_gap_s`` is a *gap* of that input.

Pure functions on arrays; :mod:`experiments.logs.reader` applies them.
"""

from __future__ import annotations

import numpy as np


def _spoilt(ts: np.ndarray, bad: np.ndarray, lo_t: np.ndarray, hi_t: np.ndarray) -> np.ndarray:
    """Per query interval ``[lo_t, hi_t]`` and column: True where a NaN sample lies within the samples bracketing
    it, one further each side (a cubic's slopes there use them)."""
    seen_bad = np.vstack([np.zeros((1, bad.shape[1]), dtype=int), np.cumsum(bad, axis=0)])  # among samples 0..j-1
    lo = np.clip(np.searchsorted(ts, lo_t, side="right") - 2, 0, len(ts))
    hi = np.clip(np.searchsorted(ts, hi_t, side="left") + 2, 0, len(ts))
    return seen_bad[hi] - seen_bad[lo] > 0


def _curve(ts: np.ndarray, values: np.ndarray):
    """The monotone cubic (PCHIP) through each column's finite samples, or ``None`` for a column with fewer than
    two: between samples it never leaves their range, so a velocity that stops is not overshot."""
    from scipy.interpolate import PchipInterpolator

    curves = []
    for column in values.T:
        ok = np.isfinite(column)
        curves.append(PchipInterpolator(ts[ok], column[ok]) if ok.sum() >= 2 else None)
    return curves


def interpolate(ts: np.ndarray, values: np.ndarray, t: np.ndarray) -> np.ndarray:
    """``values`` ``(M,)`` or ``(M, d)`` sampled at increasing ``ts`` ``(M,)``, interpolated at ``t`` by a monotone
    cubic (PCHIP); NaN outside ``[ts[0], ts[-1]]`` (no extrapolation) and near a NaN sample."""
    values = np.asarray(values, dtype=float)
    cols = values.reshape(values.shape[0], -1)
    t = np.asarray(t, dtype=float)
    out = np.full((t.size, cols.shape[1]), np.nan)
    inside = (t >= ts[0]) & (t <= ts[-1])
    for j, curve in enumerate(_curve(ts, cols)):
        if curve is not None:
            out[inside, j] = curve(t[inside])
    out[_spoilt(ts, ~np.isfinite(cols), t, t)] = np.nan
    return out.reshape((t.size,) + values.shape[1:])


def period_means(ts: np.ndarray, values: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The mean of a velocity signal over each period ``(t[k-1], t[k]]``, ``(N, d)``: the integral of its monotone
    cubic (PCHIP) over ``dt``. Row 0 is NaN (no period ends there), and so is a period the signal does not
    cover, or whose cubic a NaN sample reaches."""
    values = np.asarray(values, dtype=float).reshape(len(ts), -1)
    t = np.asarray(t, dtype=float)
    out = np.full((t.size, values.shape[1]), np.nan)
    if len(ts) < 2 or t.size < 2:
        return out
    inside = (t >= ts[0]) & (t <= ts[-1])
    for j, curve in enumerate(_curve(ts, values)):
        if curve is not None:
            F = np.full(t.size, np.nan)
            F[inside] = curve.antiderivative()(t[inside])
            out[1:, j] = np.diff(F) / np.diff(t)
    out[1:][_spoilt(ts, ~np.isfinite(values), t[:-1], t[1:])] = np.nan
    return out


def rates(ts: np.ndarray, angles: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The mean rate of each angle over each period: its interpolated increment over ``dt``; row 0 NaN."""
    a = interpolate(ts, angles, t).reshape(np.size(t), -1)
    out = np.full_like(a, np.nan)
    out[1:] = np.diff(a, axis=0) / np.diff(t)[:, None]
    return out


def stamped(ts: np.ndarray, values: np.ndarray, t: np.ndarray) -> np.ndarray:
    """For logs whose message at a stamp carries the mean over the period that *ends* there (what
    ``visloss export`` writes, and what some drivers publish): per period ``(t[k-1], t[k]]`` the last sample
    stamped inside it, NaN where none is; row 0 NaN."""
    values = np.asarray(values, dtype=float).reshape(len(ts), -1)
    out = np.full((np.size(t), values.shape[1]), np.nan)
    i = np.searchsorted(ts, t, side="right") - 1  # the last sample at or before t_k
    ok = np.zeros(np.size(t), dtype=bool)
    ok[1:] = (i[1:] >= 0) & (ts[np.maximum(i[1:], 0)] > t[:-1])
    out[ok] = values[i[ok]]
    return out


def uncovered(ts: np.ndarray, t: np.ndarray, max_gap_s: float) -> np.ndarray:
    """Per period ``(t[k-1], t[k]]`` (row 0 False): True where the samples at ``ts`` do not reach both ends, or
    two consecutive samples bracketing any part of it are more than ``max_gap_s`` apart."""
    out = np.zeros(np.size(t), dtype=bool)
    if len(ts) < 2:
        out[1:] = True
        return out
    wide = np.concatenate([[0], np.cumsum(np.diff(ts) > max_gap_s)])  # wide[j]: gaps among samples 0..j
    lo = np.searchsorted(ts, t[:-1], side="right") - 1  # the sample at or before each period's start
    hi = np.searchsorted(ts, t[1:], side="left")  # the sample at or after its end
    inside = (lo >= 0) & (hi < len(ts))
    out[1:] = ~inside
    ok = np.flatnonzero(inside)
    out[1 + ok] = wide[hi[ok]] - wide[lo[ok]] > 0
    return out


def median_period(ts: np.ndarray) -> float:
    """The median spacing of increasing stamps (a stream's nominal period), NaN below two stamps."""
    return float(np.median(np.diff(ts))) if len(ts) > 1 else float("nan")
