"""The figures of the studies (``visloss study ts|duration|sources``, ``sensitivity``, ``validate``), drawn from
their data: each estimator in its fixed colour (:func:`experiments.plots.style.estimator_color`)."""

from __future__ import annotations

import numpy as np

from experiments.plots.style import estimator_color, pyplot

#: Floor for values on a log axis (the closed form sits at or below round-off).
_FLOOR = 1e-16


def _estimators(rows: list[dict]) -> list[str]:
    """The estimators of ``rows`` in their order of first appearance."""
    return list(dict.fromkeys(r["estimator"] for r in rows))


def ts_figure(rows: list[dict], slopes: dict, horizon: float):
    """Final ``||s - s~||`` after ``horizon`` s of loss against ``T_s``, log-log, one line per estimator with its slope."""
    fig, ax = pyplot().subplots(figsize=(6, 4.5))
    for name in _estimators(rows):
        T = [r["T_s"] for r in rows if r["estimator"] == name]
        e = [max(r["final_s_error_px"], _FLOOR) for r in rows if r["estimator"] == name]
        slope = slopes.get(name)
        ax.loglog(T, e, "o-", color=estimator_color(name),
                  label=f"{name} (slope {slope:.2f})" if slope is not None else f"{name} (round-off)")
    ax.set_xlabel("sampling period T_s [s]")
    ax.set_ylabel(f"||s - s~|| after {horizon:.0f} s of loss [px]")
    ax.set_title("Open-loop accuracy vs T_s (noise-free)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    return fig


def duration_figure(rows: list[dict], draws: int):
    """Median ``||s - s~||`` at the end of the occlusion against its duration, band up to the 95th percentile."""
    fig, ax = pyplot().subplots(figsize=(6, 4.5))
    for name in _estimators(rows):
        r = [x for x in rows if x["estimator"] == name]
        d = [x["duration_s"] for x in r]
        color = estimator_color(name)
        ax.loglog(d, [x["p50_s_error_px"] for x in r], "o-", label=name, color=color)
        ax.fill_between(d, [x["p50_s_error_px"] for x in r], [x["p95_s_error_px"] for x in r], color=color, alpha=0.15)
    ax.set_xlabel("occlusion duration [s]")
    ax.set_ylabel("||s - s~|| at its end [px] (median, band to 95th pct.)")
    ax.set_title(f"Error vs occlusion duration, exp-like error sources ({draws} draws)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    return fig


def sources_figure(rows: list[dict], duration: float):
    """RMS ``||s - s~||`` over the loss caused by each error source alone: grouped bars, one per estimator."""
    fig, ax = pyplot().subplots(figsize=(9, 4.5))
    names = _estimators(rows)
    labels = list(dict.fromkeys(r["source"] for r in rows))
    width = 0.8 / max(1, len(names))
    x = np.arange(len(labels))
    for j, name in enumerate(names):
        vals = [next(r["rms_s_error_px"] for r in rows if r["estimator"] == name and r["source"] == lab) for lab in labels]
        ax.bar(x + j * width, np.maximum(vals, _FLOOR), width, label=name, color=estimator_color(name))
    ax.set_xticks(x + width * (len(names) - 1) / 2, labels, rotation=30, ha="right")
    ax.set_yscale("log")
    ax.set_ylabel(f"RMS ||s - s~|| over a {duration:.0f} s loss [px]")
    ax.set_title("Contribution of each error source, one at a time (exp-like motion)")
    ax.grid(True, axis="y", alpha=0.3)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))  # beside the bars, never over them
    return fig


def sensitivity_figure(t: np.ndarray, contributions: dict[str, np.ndarray], scenario: str):
    """First-order contribution of each error source: ranked at the loss's end (bars), and against time (lines).

    A source has the same colour in both panels (the ``Dark2`` and ``Set1`` palettes: not the estimators'
    tab10 colours, since these are sources, not estimators). The time axis starts three decades below the
    largest contribution: a source that starts at exactly 0 would otherwise pull it down to round-off."""
    from matplotlib import colormaps

    palette = [colormaps["Dark2"](i) for i in range(8)] + [colormaps["Set1"](i) for i in range(9)]
    colors = {k: palette[i % len(palette)] for i, k in enumerate(contributions)}
    final = {k: float(v[-1]) for k, v in contributions.items()}
    ranking = sorted(final, key=final.get, reverse=True)
    fig, axes = pyplot().subplots(1, 2, figsize=(11, 4.2))
    axes[0].barh(ranking[::-1], [max(final[k], _FLOOR) for k in ranking[::-1]], color=[colors[k] for k in ranking[::-1]])
    axes[0].set_xlabel(f"predicted ||s - s~|| after {t[-1]:.1f} s of loss [px]")
    axes[0].grid(True, axis="x", alpha=0.3)
    axes[0].set_title(f"{scenario}: error sources, ranked (first order)")
    for k in ranking:
        axes[1].semilogy(t, np.maximum(contributions[k], _FLOOR), label=k, color=colors[k])
    top = max(float(np.max(v)) for v in contributions.values()) if contributions else 1.0
    if top > 0:
        axes[1].set_ylim(bottom=top * 1e-3)
    axes[1].set_xlabel("time since the loss began [s]")
    axes[1].set_ylabel("contribution to ||s - s~|| [px]")
    axes[1].grid(True, which="both", alpha=0.3)
    axes[1].legend(fontsize=7)
    return fig


def convergence_figure(orders: dict[str, list[tuple[int, float]]], period: float = 0.5):
    """Relative error against the step size ``period / substeps``, log-log, one line per scheme with sub-steps."""
    fig, ax = pyplot().subplots(figsize=(5.5, 4))
    for name, points in orders.items():
        if points:
            m, e = np.array(points).T
            ax.loglog(period / m, np.maximum(e, 1e-17), "o-", label=name, color=estimator_color(name))
    ax.set_xlabel(f"step size h [s] (period {period:g} s)")
    ax.set_ylabel("max relative error vs geometric truth")
    ax.set_title("Convergence of the numerical schemes")
    ax.grid(True, which="both", alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend()
    else:
        ax.text(0.5, 0.5, "no estimator with sub-steps validated", transform=ax.transAxes, ha="center")
    return fig


def validate_figures(orders: dict[str, list[tuple[int, float]]], period: float = 0.5) -> dict:
    """The figures of ``visloss validate`` by file stem: ``convergence`` (error against step size)."""
    return {"convergence": convergence_figure(orders, period)}


def switching_figure(rows: list[dict]):
    """``visloss study switching``: error growth in the switching and the steady steps of the loss, per step
    (left) and per metre travelled (right), for each sensor variant."""
    plt = pyplot()
    names = [r["variant"] for r in rows]
    x = np.arange(len(names))
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.6))
    for ax, unit, label in ((axes[0], "px_per_step", "[px/step]"), (axes[1], "px_per_metre", "[px per metre travelled]")):
        ax.bar(x - 0.2, [r[f"switching_{unit}"] for r in rows], 0.4, label="switching steps (mu_coll moving)")
        ax.bar(x + 0.2, [r[f"steady_{unit}"] for r in rows], 0.4, label="steady steps")
        ax.axhline(0.0, color="k", lw=0.6)
        ax.set_xticks(x, names, rotation=30, ha="right", fontsize=8)
        ax.set_ylabel(f"growth of ||s - s~|| in the loss {label}")
        ax.grid(True, axis="y", alpha=0.3)
    axes[0].set_title("exp-like, exact estimator (eq. 6): per step", fontsize=9)
    axes[1].set_title("per metre: the switching steps are the fast ones", fontsize=9)
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    return fig


#: the ablation study's variants, each in its own colour and line style
_VARIANT_STYLE = {"full controller": ("k", "-"), "no collision avoidance": ("tab:red", "--"),
                  "no occlusion handling": ("tab:blue", "-."), "neither": ("tab:purple", ":")}


def ablation_figure(runs: dict, rows: list[dict]):
    """``visloss study ablation``: the paths of each variant over the scenario's map, one panel per scenario.

    A path that collides ends in a cross, one whose task is lost in a circle; the legend gives each outcome.
    """
    from experiments.plots.maps import draw_map

    plt = pyplot()
    fig, axes = plt.subplots(1, len(runs), figsize=(6 * len(runs), 5.2), squeeze=False)
    for ax, (name, (sc, logs)) in zip(axes[0], runs.items()):
        draw_map(ax, sc, envelopes=False)
        for variant, log in logs.items():
            r = next(r for r in rows if r["scenario"] == name and r["variant"] == variant)
            color, style = _VARIANT_STYLE.get(variant, ("0.5", "-"))
            outcome = "collided" if r["collided"] else "success" if r["success"] else "task lost"
            pose = log["pose"]
            ax.plot(pose[:, 0], pose[:, 1], style, color=color, lw=1.4, label=f"{variant}: {outcome}")
            # where the run ended: a cross at a collision, a circle where the task was lost
            if r["collided"] or not r["success"]:
                ax.plot(*pose[-1, :2], "x" if r["collided"] else "o", color=color, ms=8, mew=2, mfc="none")
        ax.plot(*sc.scene.goal_pose[:2], "*", color="k", ms=10)
        ax.set_title(f"{name} (exact estimator); * goal", fontsize=9)
        ax.set_aspect("equal")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.24), ncol=2)  # below: the map stays clear
    fig.tight_layout()
    return fig
