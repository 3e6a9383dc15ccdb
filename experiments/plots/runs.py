"""Figures of a closed-loop run, in the spirit of Fig. 3 of the paper (PNG and PDF)."""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np

from experiments.plots.maps import draw_map
from experiments.plots.paper import paper_figure, shade_losses
from experiments.plots.style import estimator_color, pyplot as _pyplot, save_figure
from experiments.sim.metrics import estimation_errors
from experiments.sim.runlog import RunLog
from experiments.sim.scenario import Scenario


def trajectory_figure(log: RunLog, scenario: Scenario, ax=None, label: str | None = None, every: int = 40,
                      legend: bool = True):
    """The robot's path with the camera's heading at intervals (arrows); ``legend=False`` leaves the legend
    to the caller (one legend for many paths drawn on one ``ax``)."""
    plt = _pyplot()
    fig = None
    if ax is None:
        fig, ax = plt.subplots(figsize=(7, 5))
        draw_map(ax, scenario)
    pose, theta = log["pose"], log["theta"]
    (line,) = ax.plot(pose[:, 0], pose[:, 1], lw=1.5, label=label or log.estimator, color=estimator_color(log.estimator))
    for k in range(0, len(pose), every):
        pan = pose[k, 2] + theta[k]
        ax.arrow(pose[k, 0], pose[k, 1], 0.3 * np.cos(pan), 0.3 * np.sin(pan), width=0.005, color=line.get_color(), alpha=0.6)
    lost = ~log["visible"].all(axis=1)
    ax.plot(pose[lost, 0], pose[lost, 1], ".", ms=2, color="tab:orange", label="image lost" if fig else None)
    if "goal" not in ax.get_legend_handles_labels()[1]:  # once per map, however many paths are drawn on it
        ax.plot(*scenario.scene.goal_pose[:2], "*", color="k", ms=10, label="goal")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    if legend:
        ax.legend(loc="best", fontsize=8)
    return fig


def image_plane_figure(log: RunLog, scenario: Scenario):
    """The features' paths in the image; orange where they were reconstructed while the image was lost."""
    fig, ax = _pyplot().subplots(figsize=(5.5, 4.5))
    cam = scenario.robot.camera.camera
    pix = cam.to_pixels(log["s"])
    s_star = cam.to_pixels(scenario.desired_features()[0])
    for i in range(pix.shape[1]):
        ax.plot(pix[:, i, 0], pix[:, i, 1], lw=0.8, color="tab:blue")
    est = cam.to_pixels(log["s_est"])
    lost = ~log["visible"].all(axis=1)
    for i in range(est.shape[1]):
        ax.plot(est[lost, i, 0], est[lost, i, 1], ".", ms=1.5, color="tab:orange")
    ax.plot(s_star[:, 0], s_star[:, 1], "k+", ms=8, label="s*")
    ax.plot(pix[0, :, 0], pix[0, :, 1], "o", mfc="none", color="tab:blue", label="start")
    ax.set_xlim(0, cam.width)
    ax.set_ylim(cam.height, 0)
    ax.set_xlabel("column [px]")
    ax.set_ylabel("row [px]")
    ax.set_title("features in the image (orange: reconstructed while lost)")
    ax.legend(fontsize=8)
    return fig


def velocities_figure(log: RunLog, scenario: Scenario):
    """Commanded and applied ``(v, omega, varpi)`` against time, losses shaded."""
    fig, axes = _pyplot().subplots(3, 1, figsize=(7, 6), sharex=True)
    for j, (name, unit) in enumerate((("v", "m/s"), ("omega", "rad/s"), ("varpi", "rad/s"))):
        axes[j].plot(log["t"], log["q_cmd"][:, j], label="commanded")
        axes[j].plot(log["t"], log["q_applied"][:, j], "--", label="applied")
        axes[j].set_ylabel(f"{name} [{unit}]")
        shade_losses(axes[j], log, scenario.run.sample_period)
    axes[0].legend(fontsize=8)
    axes[-1].set_xlabel("t [s]")
    return fig


def risk_figure(log: RunLog, scenario: Scenario):
    """The risk parameters ``mu_coll`` and ``mu_occ`` (eqs. 9 and 14) against time, losses shaded."""
    fig, ax = _pyplot().subplots(figsize=(7, 3))
    ax.plot(log["t"], log["mu_coll"], label="mu_coll")
    ax.plot(log["t"], log["mu_occ"], label="mu_occ")
    shade_losses(ax, log, scenario.run.sample_period)
    ax.set_xlabel("t [s]")
    ax.set_ylim(-0.05, 1.05)
    ax.legend(fontsize=8)
    return fig


def estimation_error_figure(log: RunLog, scenario: Scenario):
    """``||s - s~||`` and ``||z - z~||`` against time (log scale), losses shaded."""
    s_err, z_err = estimation_errors(log, scenario.robot.pixels_per_unit)
    fig, axes = _pyplot().subplots(2, 1, figsize=(7, 5), sharex=True)
    for ax, err, lab in ((axes[0], s_err, "||s - s~|| [px]"), (axes[1], z_err, "||z - z~|| [m]")):
        ax.semilogy(log["t"], np.maximum(err, 1e-17))
        ax.set_ylabel(lab)
        shade_losses(ax, log, scenario.run.sample_period)
    axes[-1].set_xlabel("t [s] (shaded: image not fully available)")
    return fig


#: The figures of ``visloss run``: file stem -> drawing function of ``(log, scenario)``.
RUN_FIGURES = {"trajectory": lambda log, sc: trajectory_figure(log, sc), "image_plane": image_plane_figure,
               "velocities": velocities_figure, "risk": risk_figure, "estimation_error": estimation_error_figure,
               "paper_layout": lambda log, sc: paper_figure(log, sc)}


def run_figures(log: RunLog, scenario: Scenario, out: Path) -> list[Path]:
    """Trajectory, image-plane features, velocities, risk parameters and estimation errors."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for stem, draw in RUN_FIGURES.items():
        paths += save_figure(draw(log, scenario), out, stem)
    return paths


#: dpi of the comparison's PNGs: 100 keeps 8-pt labels legible at about half the pixels (and time) of 150.
COMPARISON_DPI = 100


def comparison_figure_jobs(logs: dict, scenario_list: list[Scenario], rows: list[dict]) -> list[tuple]:
    """The figures of :func:`comparison_figures`, each as ``(stem, function, args)`` for
    :func:`draw_comparison_figure`: independent of one another, so that a process pool can draw them side
    by side (module-level functions travel to it by name)."""
    jobs = []
    for sc in scenario_list:
        runs = [(name, log) for (scn, name), log in logs.items() if scn == sc.run.name]
        if runs:
            jobs.append((f"errors_{sc.run.name}", _errors_figure, (runs, sc)))
            jobs.append((f"trajectories_{sc.run.name}", _trajectories_figure, (runs, sc)))
            if "exact" in dict(runs):
                jobs.append((f"paper_layout_{sc.run.name}", paper_figure, (dict(runs)["exact"], sc)))
    jobs.append(("bars", _bars_figure, (rows,)))
    return jobs


def draw_comparison_figure(job: tuple, out: Path, formats: tuple[str, ...] = ("png",)) -> list[Path]:
    """Draw and save one job of :func:`comparison_figure_jobs`; the paths written."""
    stem, draw, args = job
    return save_figure(draw(*args), Path(out), stem, dpi=COMPARISON_DPI, formats=formats)


def comparison_figures(logs: dict, scenario_list: list[Scenario], rows: list[dict], out: Path,
                       formats: tuple[str, ...] = ("png",), map=map) -> list[Path]:
    """Per scenario: every estimator's ``||s - s~||`` over time (log scale, losses shaded) and trajectories
    on one map; the exact estimator's run in the layout of the paper's Figs. 3 and 6; and one bar chart of RMS
    error and time per step. PNG by default; ``"pdf"`` in ``formats`` too. ``map`` draws the figures (a
    process pool's ``map`` draws them side by side)."""
    draw = functools.partial(draw_comparison_figure, out=Path(out), formats=tuple(formats))
    return [p for paths in map(draw, comparison_figure_jobs(logs, scenario_list, rows)) for p in paths]


def coinciding(curves: dict[str, np.ndarray], rtol: float, atol: float) -> list[list[str]]:
    """Names grouped by curves that agree (over their common length, within ``atol + rtol |a|`` at every
    sample): the lines one sees on a figure, each listing the estimators it stands for."""
    groups: list[list[str]] = []
    order = sorted(curves, key=lambda n: n != "exact")  # the closed form, if there, stands for its group
    for name in order:
        c = curves[name]
        for g in groups:
            ref = curves[g[0]]
            m = min(len(ref), len(c))
            a, b = np.asarray(ref[:m], dtype=float), np.asarray(c[:m], dtype=float)
            both = np.isfinite(a) & np.isfinite(b)
            if m and len(ref) == len(c) and np.array_equal(np.isfinite(a), np.isfinite(b)) and \
                    np.all(np.abs(a[both] - b[both]) <= atol + rtol * np.abs(a[both])):
                g.append(name)
                break
        else:
            groups.append([name])
    return groups


def _errors_figure(runs: list, sc: Scenario):
    """Every estimator's ``||s - s~||`` while lost; estimators whose curves coincide within 1 % share one line
    and one legend entry (the point: whether the method matters at all), aborted runs end in a cross."""
    plt = _pyplot()
    px = sc.robot.pixels_per_unit
    curves = {}
    for name, log in runs:
        s_err, _ = estimation_errors(log, px)
        curves[name] = np.where(~log["visible"].all(axis=1), np.maximum(s_err, 1e-16), np.nan)
    by = dict(runs)
    fig, ax = plt.subplots(figsize=(9.5, 4.5))
    shade_losses(ax, runs[0][1], sc.run.sample_period)
    groups = coinciding(curves, rtol=0.01, atol=1e-14)
    for g in groups:
        log = by[g[0]]
        label = ", ".join(g) if len(g) < 5 else f"{', '.join(g[:3])} and {len(g) - 3} more"
        ended = [n for n in g if by[n].aborted]
        if ended:
            label += f" (aborted at t = {by[ended[0]]['t'][-1]:.1f} s)"
            ax.plot(by[ended[0]]["t"][-1], np.nanmax(curves[ended[0]][-20:]), "x", ms=9, mew=2,
                    color=estimator_color(g[0]))
        ax.semilogy(log["t"], curves[g[0]], lw=1.3 if len(g) == 1 else 2.2, label=label, color=estimator_color(g[0]))
    if len(groups) < len(runs):
        ax.text(0.01, 0.02, f"{len(runs)} estimators, {len(groups)} distinct curves: those on one line coincide within 1 %"
                + (" (the sensors' errors, not the method, set the error)" if len(max(groups, key=len)) > len(runs) / 2 else ""),
                transform=ax.transAxes, fontsize=8)
    ax.set_xlabel("t [s] (shaded: image not fully available)")
    ax.set_ylabel("||s - s~|| [px] while lost")
    ax.set_title(f"{sc.run.name}: reconstruction error of every estimator")
    ax.grid(True, which="major", alpha=0.3)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    return fig


def _trajectories_figure(runs: list, sc: Scenario):
    """Every estimator's path on one map; paths within 1 cm of each other share one line and one legend
    entry; the stretches driven without the full image are drawn thick in the path's colour."""
    from matplotlib.lines import Line2D

    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(8.5, 5))
    draw_map(ax, sc)
    by = dict(runs)
    handles = []
    for g in coinciding({n: log["pose"][:, :2].ravel() for n, log in runs}, rtol=0.0, atol=0.01):
        log, color = by[g[0]], estimator_color(g[0])
        pose = log["pose"]
        ax.plot(pose[:, 0], pose[:, 1], lw=1.3, color=color)
        lost = np.where(~log["visible"].all(axis=1)[:, None], pose[:, :2], np.nan)
        ax.plot(lost[:, 0], lost[:, 1], lw=4.5, alpha=0.35, color=color)
        handles.append(Line2D([], [], color=color, lw=1.3, label=", ".join(g) if len(g) < 5 else
                              f"{', '.join(g[:3])} and {len(g) - 3} more"))
    ax.plot(*sc.scene.goal_pose[:2], "*", color="k", ms=11)
    handles += [Line2D([], [], color="0.5", lw=4.5, alpha=0.35, label="thick: image not fully available"),
                Line2D([], [], color="tab:red", ls=":", lw=0.8, label="xi_-, xi_+ (robot centre)"),
                Line2D([], [], color="tab:red", ls="--", lw=0.8, label="xi_0"),
                Line2D([], [], color="tab:green", marker="s", ls="", label="landmark"),
                Line2D([], [], color="k", marker="*", ms=10, ls="", label="goal")]
    ax.legend(handles=handles, fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))  # beside the map
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"{sc.run.name}: trajectories (paths within 1 cm of each other share a line)")
    return fig


def _bars_figure(rows: list[dict]):
    """RMS ``||s - s~||`` while lost and estimator time per step, one bar per estimator and scenario."""
    plt = _pyplot()
    names = list(dict.fromkeys(r["estimator"] for r in rows))
    scen = list(dict.fromkeys(r["scenario"] for r in rows))
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    width = 0.8 / max(1, len(scen))
    x = np.arange(len(names))
    for j, sname in enumerate(scen):
        by = {r["estimator"]: r for r in rows if r["scenario"] == sname}
        rms = [by[n]["rms_s_error_px"] if n in by and by[n]["rms_s_error_px"] == by[n]["rms_s_error_px"] else np.nan for n in names]
        us = [by[n]["us_per_step"] if n in by else np.nan for n in names]
        axes[0].bar(x + j * width, np.maximum(rms, 1e-16), width, label=sname)
        axes[1].bar(x + j * width, us, width, label=sname)
    for ax, lab in ((axes[0], "RMS ||s - s~|| while lost [px]"), (axes[1], "estimator time per step [us]")):
        ax.set_xticks(x + width * (len(scen) - 1) / 2, names, rotation=30, ha="right")
        heights = [b.get_height() for b in ax.patches]
        if any(h > 0 and np.isfinite(h) for h in heights):  # a log axis needs one positive value
            ax.set_yscale("log")
        else:
            ax.text(0.5, 0.5, "no value (no image loss in these runs)", transform=ax.transAxes, ha="center")
        ax.set_ylabel(lab)
        ax.grid(True, axis="y", alpha=0.3)
    axes[0].legend(fontsize=8)
    return fig
