"""The paper's figure layouts: Fig. 3 (simulation) and Fig. 6 (experiment) as one figure of a run.

(a) the robot's path on the map, with the obstacles' envelopes ``xi_-``, ``xi_0``, ``xi_+`` and the part
driven without the image; (b) the applied ``v``, ``omega``, ``varpi``; (c) the risk parameters ``mu_coll``
and ``mu_occ``; (d) the estimation errors ``||s - s~||`` and ``||z - z~||``, losses shaded as in every run
figure.
"""

from __future__ import annotations

import numpy as np

from experiments.plots.maps import draw_map
from experiments.plots.style import pyplot
from experiments.sim.metrics import estimation_errors, loss_windows


def shade_losses(ax, log, T: float) -> None:
    """Shade the loss windows of ``log`` (steps of ``T`` seconds) behind a time axis, as every run figure does."""
    for a, L in loss_windows(log["visible"]):
        ax.axvspan(a * T, (a + L) * T, color="0.85", zorder=0, lw=0)


def _map_panel(ax, log, scenario) -> None:
    from matplotlib.lines import Line2D

    draw_map(ax, scenario)
    pose = log["pose"]
    lost = ~log["visible"].all(axis=1)
    ax.plot(pose[:, 0], pose[:, 1], color="k", lw=1.2, zorder=3)
    masked = np.where(lost[:, None], pose[:, :2], np.nan)  # the stretches driven on the reconstruction
    ax.plot(masked[:, 0], masked[:, 1], color="tab:orange", lw=3.2, alpha=0.8, zorder=2)
    ax.plot(*pose[0, :2], "o", color="k", ms=6, zorder=4)
    ax.plot(*scenario.scene.goal_pose[:2], "*", color="k", ms=12, zorder=4)
    handles = [Line2D([], [], color="k", lw=1.2, label="path"),
               Line2D([], [], color="tab:orange", lw=3.2, alpha=0.8, label="image not (fully) available"),
               Line2D([], [], color="tab:red", ls=":", lw=0.8, label="xi_-, xi_+ (robot centre)"),
               Line2D([], [], color="tab:red", ls="--", lw=0.8, label="xi_0"),
               Line2D([], [], color="tab:green", marker="s", ls="", label="landmark"),
               Line2D([], [], color="k", marker="o", ls="", label="start"),
               Line2D([], [], color="k", marker="*", ms=10, ls="", label="goal")]
    ax.legend(handles=handles, fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.17), ncol=3)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title("(a) the robot's path", fontsize=9)


def paper_figure(log, scenario, title: str | None = None):
    """Fig. 3 / Fig. 6 layout of one run (module docstring)."""
    plt = pyplot()
    fig = plt.figure(figsize=(13, 7.5), layout="constrained")  # a twin axis: tight_layout cannot place it
    grid = fig.add_gridspec(3, 2, width_ratios=(1.1, 1.0))
    _map_panel(fig.add_subplot(grid[:, 0]), log, scenario)
    t, T = log["t"], scenario.run.sample_period
    ax_v, ax_mu, ax_e = (fig.add_subplot(grid[i, 1]) for i in range(3))
    for j, (name, color) in enumerate((("v [m/s]", "k"), ("omega [rad/s]", "tab:blue"), ("varpi [rad/s]", "tab:red"))):
        ax_v.plot(t, log["q_applied"][:, j], color=color, lw=1.1, label=name)
    ax_v.set_title("(b) applied velocities", fontsize=9)
    ax_mu.plot(t, log["mu_coll"], color="tab:purple", label="mu_coll")
    ax_mu.plot(t, log["mu_occ"], color="tab:orange", label="mu_occ")
    ax_mu.set_ylim(-0.05, 1.05)
    ax_mu.set_title("(c) risk parameters", fontsize=9)
    s_err, z_err = estimation_errors(log, scenario.robot.pixels_per_unit)
    ax_e.semilogy(t, np.maximum(s_err, 1e-17), color="tab:blue", label="||s - s~|| [px]")
    ax_z = ax_e.twinx()
    ax_z.semilogy(t, np.maximum(z_err, 1e-17), color="tab:green", ls="--", label="||z - z~|| [m] (right)")
    ax_e.set_title("(d) estimation errors", fontsize=9)
    ax_e.set_xlabel("t [s] (shaded: image not fully available)")
    for ax in (ax_v, ax_mu, ax_e):
        shade_losses(ax, log, T)
        ax.grid(True, alpha=0.3)
        ax.set_xlim(t[0], t[-1])
    ax_v.legend(fontsize=7, ncol=3, loc="upper right")
    ax_mu.legend(fontsize=7, loc="upper right")
    lines = ax_e.get_lines() + ax_z.get_lines()
    ax_e.legend(lines, [ln.get_label() for ln in lines], fontsize=7, loc="lower right")
    fig.suptitle(title or f"{scenario.run.name} with {log.estimator}", fontsize=10)
    return fig
