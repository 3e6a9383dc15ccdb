"""The figures of a sweep's report (``visloss sweep report DIR``), drawn from its tidy table: per estimator,
the loss error and the success rate against the occlusion duration and against each parameter."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from experiments.studies.sweep_cells import cut_short

_STYLES = ("-", "--", ":", "-.")


def _series(df, x: str, params: list[str]):
    """The lines of one figure: per estimator and, against the occlusion duration, per level of every other
    parameter that varies (pooled, two noise levels would make one band from round-off to pixels)."""
    others = [p for p in params if x == "loss_duration_s" and df[p].nunique(dropna=False) > 1
              and not _sets_the_duration(df, p)]
    levels = sorted({tuple(r) for r in df[others].itertuples(index=False)}, key=str) if others else [()]
    for name, sub in df.groupby("estimator"):
        for j, level in enumerate(levels):
            part = sub
            for p, v in zip(others, level):
                part = part[part[p].isna()] if v != v else part[part[p] == v]
            if len(part):
                label = ", ".join([name] + [f"{p.split('.')[-1]} = {v:g}" if isinstance(v, float)
                                            else f"{p.split('.')[-1]} = {v}" for p, v in zip(others, level)])
                yield label, name, _STYLES[j % len(_STYLES)], part


def _sets_the_duration(df, p: str) -> bool:
    """True if ``p`` shapes the occlusion itself (a failure window's field, or one value per duration): a
    line per value would repeat the x axis."""
    if p.startswith("failures."):
        return True
    durations = df.assign(_d=np.round(df["loss_duration_s"].to_numpy(dtype=float), 6)).groupby(p, dropna=False)["_d"]
    return bool((durations.nunique(dropna=False) == 1).all())


def _points(sub, x: str):
    if x == "loss_duration_s":  # measured per run: bin it
        keys = np.unique(np.round(sub[x].to_numpy(), 6))
        return keys, [sub[np.isclose(sub[x], e)] for e in keys]
    g = sub.groupby(x)
    keys = np.array(list(g.groups))
    return keys, [g.get_group(k) for k in keys]


def sweep_figures(df, params: list[str], dest: Path) -> list[Path]:
    """``sweep_<x>.png``/``.pdf`` in ``dest``, one per x (the occlusion duration, each parameter): the median and
    5-95 % band of the RMS ``||s - s~||`` in the loss, and the success rate, per line of :func:`_series`."""
    from experiments.plots.style import estimator_color, pyplot, save_figure

    plt = pyplot()
    paths = []
    short = cut_short(df)
    axes_x = [("loss_duration_s", "occlusion duration [s]")] + [(p, p) for p in params]  # plan() refuses that name
    for x, label in axes_x:
        fig, (ax, ax2) = plt.subplots(1, 2, figsize=(11, 4.8))
        for text, name, style, sub in _series(df, x, params):
            keys, groups = _points(sub, x)
            stats = [grp["rms_s_error_px"] for grp in groups]
            med = [np.nanmedian(s) for s in stats]
            lo = [np.nanpercentile(s, 5) for s in stats]
            hi = [np.nanpercentile(s, 95) for s in stats]
            (line,) = ax.plot(keys, np.maximum(med, 1e-16), "o" + style, label=text, color=estimator_color(name))
            ax.fill_between(keys, np.maximum(lo, 1e-16), np.maximum(hi, 1e-16), color=line.get_color(), alpha=0.15)
            ax2.plot(keys, [grp["success"].mean() for grp in groups], "o" + style, label=text, color=line.get_color())
        if np.isfinite(df["rms_s_error_px"].to_numpy(dtype=float)).any():
            ax.set_yscale("log")
        else:  # every run without image loss: nothing to put on a log axis
            ax.text(0.5, 0.5, "no image loss in these runs", transform=ax.transAxes, ha="center", fontsize=9)
        ax.set_xlabel(label)
        ax.set_ylabel("RMS ||s - s~|| in the loss [px] (median, 5-95 %)")
        ax2.set_xlabel(label)
        ax2.set_ylabel("success rate")
        ax2.set_ylim(-0.05, 1.05)
        if short:  # success 0 because the runs were cut short is not the estimator's failure
            ax2.text(0.02, 0.5, f"{short} of {len(df)} runs stopped at max_steps\nbefore reaching the goal",
                     transform=ax2.transAxes, fontsize=8, va="center")
        for a in (ax, ax2):
            a.grid(True, alpha=0.3)
        ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=2)  # below: the data stay clear
        paths.extend(save_figure(fig, dest, "sweep_" + x.replace(".", "_")))
    return paths
