"""Matplotlib without a display, and figures saved as PNG and PDF side by side (or PNG alone)."""

from __future__ import annotations

from pathlib import Path


def pyplot():
    """``matplotlib.pyplot`` on the Agg backend (imported on first use: it is slow to import)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, out: Path, stem: str, dpi: int = 120, formats: tuple[str, ...] = ("png", "pdf")) -> list[Path]:
    """Write ``stem.<ext>`` for each of ``formats`` into ``out`` and close the figure; returns the paths."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if fig.get_layout_engine() is None:  # a figure laid out by its own engine (constrained) keeps it
        fig.tight_layout()
    paths = []
    for ext in formats:
        paths.append(out / f"{stem}.{ext}")
        fig.savefig(paths[-1], dpi=dpi)
    pyplot().close(fig)
    return paths


#: One colour per estimator in every figure (matplotlib's tab10, then tab20 for plugins); a filter over another
#: flow takes the light shade of its filter's colour.
ESTIMATOR_COLORS = {
    "exact": "#1f77b4", "exact-jax": "#17becf", "exact-numba": "#aec7e8", "casadi": "#9467bd", "scipy": "#8c564b", "rk4": "#2ca02c",
    "abm4": "#bcbd22", "euler": "#ff7f0e", "ekf": "#d62728", "ekf-rk4": "#ff9896", "ukf": "#e377c2", "hold-last": "#7f7f7f",
}


def estimator_color(name: str) -> str:
    """The fixed colour of ``name``: the same in every figure and every run; a plugin gets one of tab20's
    colours that no built-in has, by a stable hash of its name."""
    if name in ESTIMATOR_COLORS:
        return ESTIMATOR_COLORS[name]
    import zlib

    from matplotlib import colormaps, colors

    free = [c for c in (colors.to_hex(colormaps["tab20"](i)) for i in range(20)) if c not in ESTIMATOR_COLORS.values()]
    return free[zlib.crc32(name.encode()) % len(free)]
