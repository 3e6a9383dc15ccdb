"""The figures of ``visloss replay``: the error curves of the longest masking window, and RMS by window length."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from experiments.plots.style import estimator_color, pyplot, save_figure

_FLOOR = 1e-16  # the closed form sits at round-off: keep it on the log axis


def replay_figures(rows: list[dict], curves: list[dict], out: Path) -> list[Path]:
    plt = pyplot()
    longest = max(c["length_steps"] for c in curves)
    window = min(c["window"] for c in curves if c["length_steps"] == longest)
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for c in (c for c in curves if c["window"] == window):
        ax.semilogy(c["t_s"], np.maximum(c["error_px"], _FLOOR), color=estimator_color(c["estimator"]), lw=1.3,
                    label=c["estimator"])
    finals = [c["error_px"][-1] for c in curves if c["window"] == window and c["estimator"] != "hold-last"]
    if len(finals) > 1 and min(finals) > 0 and max(finals) / min(finals) < 1.05:
        # the point of such a figure: the method barely matters, the logged velocities' errors do
        ax.text(0.02, 0.96, "the estimators' curves coincide within 5 %: the logged velocities' errors,\n"
                "not the reconstruction method, set the error", transform=ax.transAxes, fontsize=8, va="top")
    first = next(c for c in curves if c["window"] == window)
    ax.set_title(f"masking window {window}: steps {first['start_step']} to {first['start_step'] + longest - 1} "
                 "(the image hidden, scored against the log's features)", fontsize=9)
    ax.set_xlabel("time since the last measurement [s]")
    ax.set_ylabel("||s_measured - s~|| [px]")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8, ncol=2, loc="lower right")
    paths = save_figure(fig, out, "errors_replay", formats=("png",))

    scored = [r for r in rows if r["status"] == "ok"]
    names = list(dict.fromkeys(r["estimator"] for r in scored))
    lengths = sorted({r["length_steps"] for r in scored})
    fig, ax = plt.subplots(figsize=(8, 4.5))
    width = 0.8 / max(len(names), 1)
    for j, name in enumerate(names):
        med = [np.median([r["rms_s_error_px"] for r in scored if r["estimator"] == name and r["length_steps"] == L])
               for L in lengths]
        ax.bar(np.arange(len(lengths)) + (j - (len(names) - 1) / 2) * width, np.maximum(med, _FLOOR), width,
               color=estimator_color(name), label=name)
    ax.set_yscale("log")
    ax.set_xticks(np.arange(len(lengths)), [f"{L} steps" for L in lengths])
    ax.set_xlabel("masking window length")
    ax.set_ylabel("median RMS ||s_measured - s~|| [px]")
    ax.grid(True, axis="y", which="both", alpha=0.3)
    ax.legend(fontsize=8, ncol=2, bbox_to_anchor=(1.0, 1.0), loc="upper left")
    return paths + save_figure(fig, out, "bars_replay", formats=("png",))
