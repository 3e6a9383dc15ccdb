"""Matplotlib without a display, and figures saved as PNG and PDF side by side."""

from __future__ import annotations

from pathlib import Path


def pyplot():
    """``matplotlib.pyplot`` on the Agg backend (imported on first use: it is slow to import)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, out: Path, stem: str, dpi: int = 120) -> list[Path]:
    """Write ``stem.png`` and ``stem.pdf`` into ``out`` and close the figure; returns the paths."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    paths = []
    for ext in ("png", "pdf"):
        paths.append(out / f"{stem}.{ext}")
        fig.savefig(paths[-1], dpi=dpi)
    pyplot().close(fig)
    return paths
