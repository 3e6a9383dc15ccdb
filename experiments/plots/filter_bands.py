"""The figure of ``visloss study depth``: errors with the EKF's 3-sigma band, depth convergence, NEES."""

from __future__ import annotations

import numpy as np

from experiments.plots.style import estimator_color, pyplot
from experiments.sim.consistency import CONVERGED, GUESS_FACTOR
from experiments.sim.metrics import loss_windows
from robot.landmark import join_psi


def _error_panel(ax, comp: int, unit: str, scale: float, label: str, logs: dict, bands: dict) -> None:
    """(a) one component's error against time, the EKF with its 3-sigma band and the closed form, per depth option."""
    for depth, style in (("oracle", "-"), ("ekf", "--")):
        r = bands[depth]
        log = r.log
        t = log["t"]
        truth = join_psi(log["s"], log["z"])[:, comp]
        est = join_psi(log["s_est"], log["z_est"])[:, comp]
        sig = np.sqrt(r.cov[:, comp, comp]) * scale
        k = min(t.size, sig.size)
        (line,) = ax.plot(t[:k], (est - truth)[:k] * scale, style, lw=1, label=f"ekf, depth={depth}",
                          color=estimator_color("ekf") if depth == "ekf" else "tab:purple")
        ax.fill_between(t[:k], -3 * sig[:k], 3 * sig[:k], color=line.get_color(), alpha=0.15)
        lg = logs.get((depth, "exact"))
        if lg is not None:
            err = join_psi(lg["s_est"], lg["z_est"])[:, comp] - join_psi(lg["s"], lg["z"])[:, comp]
            ax.plot(lg["t"], err * scale, style, lw=1, color="k", alpha=0.6, label=f"exact, depth={depth}")
    ax.set_xlabel("t [s]")
    ax.set_ylabel(f"error of {label} [{unit}]")
    ax.set_title(f"{label}: estimate - truth, EKF with its 3-sigma band")
    oracle = bands["oracle"].log
    for a, L in loss_windows(oracle["visible"]):
        ax.axvspan(oracle["t"][a], oracle["t"][min(a + L, oracle.steps) - 1], color="grey", alpha=0.1)
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)


def _convergence_panel(ax, logs: dict, bands: dict, names) -> None:
    """(b) the EKF's depth converging from the wrong guess while the landmark is seen."""
    log = bands["ekf"].log
    rel = np.max(np.abs(log["z_est"] - log["z"]) / log["z"], axis=1)
    ax.semilogy(log["t"], rel, label="ekf (depth learnt), max over points", color=estimator_color("ekf"))
    lg = logs.get(("fixed", "exact"))
    if "exact" in names and lg is not None:
        ax.semilogy(lg["t"], np.max(np.abs(lg["z_est"] - lg["z"]) / lg["z"], axis=1), "k:", label="exact, depth=fixed")
    ax.axhline(CONVERGED, color="r", lw=0.8, label="5 %")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("|z~ - z| / z")
    ax.set_title(f"Depth from a guess {GUESS_FACTOR:.1f} x the true start depth")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3, which="both")


def _nees_panel(ax, cons: dict, sample_period: float, n: int) -> None:
    """(c) the average NEES over the loss window with its 95 % interval."""
    for label, c in cons.items():
        ax.plot(np.arange(len(c["nees_per_step"])) * sample_period, c["nees_per_step"], lw=1, label=label)
    first = next(iter(cons.values()))
    lo, hi = first["nees_interval"]
    ax.axhspan(lo, hi, color="g", alpha=0.1)
    ax.axhline(3 * n, color="g", lw=0.8)
    ax.set_xlabel("time since the loss [s]")
    ax.set_ylabel(f"average NEES (dof {3 * n})")
    ax.set_title(f"NEES over {first['runs']} runs, 95 % interval shaded")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)


def depth_figure(logs: dict, bands: dict, cons: dict, sc, px: float, names):
    """Four panels: the error of ``Y_1`` and of ``z_1`` with the EKF's 3-sigma band, the depth's
    convergence, and the NEES over the loss."""
    fig, axes = pyplot().subplots(2, 2, figsize=(11, 7.5))
    n = sc.scene.landmark.n
    _error_panel(axes[0, 0], 1, "px", px, "Y_1", logs, bands)
    _error_panel(axes[0, 1], 2 * n, "m", 1.0, "z_1", logs, bands)
    _convergence_panel(axes[1, 0], logs, bands, names)
    _nees_panel(axes[1, 1], cons, sc.run.sample_period, n)
    return fig
