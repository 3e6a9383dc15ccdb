"""What every study writes, and its progress bar (helpers the studies share)."""

from __future__ import annotations

import csv
from pathlib import Path

from experiments import provenance
from experiments.plots.style import save_figure


def write_study(out: Path, stem: str, data: dict, rows: list[dict], fig) -> list[Path]:
    """``stem.json`` (everything, strict JSON), ``stem.csv`` (the rows) and the figure as PNG and PDF."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = [provenance.write_json(out / f"{stem}.json", data), out / f"{stem}.csv"]
    with open(paths[1], "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    return paths + save_figure(fig, out, stem)


def progress(items, desc: str, enabled: bool = True):
    """``items`` with a tqdm bar when ``enabled``."""
    if not enabled:
        return items
    from tqdm import tqdm

    return tqdm(items, desc=desc, leave=False)
