"""A sweep's cells on disk: one Parquet file each, written atomically and verified by a checksum.

A *cell* is one parameter set x one estimator x one batch of seeds, stored as
``cells/<key>.parquet``; ``key`` is a stable digest of the cell's full
specification (the scenario as run, the estimator, the seeds). The file's
schema metadata carries the key (``visloss_cell``), the row count
(``visloss_rows``) and a SHA-256 of the data (``visloss_sha256``, over the rows
as canonical JSON), so a file altered on disk but still readable is caught.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

#: what :func:`cell_status` says of a cell file, besides ``"ok"``
PROBLEMS = {"missing": "no file", "unreadable": "not a readable Parquet file", "foreign": "another cell's file",
            "rows": "the wrong number of runs", "checksum": "its data do not match its checksum"}


@dataclass(frozen=True)
class Cell:
    """One parameter set x one estimator x one batch of seeds."""

    overrides: tuple[tuple[str, Any], ...]
    estimator: str
    seeds: tuple[int, ...]
    scenario: dict  # the scenario as run (overrides applied)

    @property
    def key(self) -> str:
        blob = json.dumps({"scenario": self.scenario, "estimator": self.estimator, "seeds": list(self.seeds)},
                          sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(blob.encode()).hexdigest()[:24]


def cell_path(out: Path, cell: Cell) -> Path:
    return Path(out) / "cells" / f"{cell.key}.parquet"


def data_sha256(table) -> str:
    """SHA-256 of a table's rows as canonical JSON (sorted keys, floats by ``repr``: exact for float64)."""
    blob = json.dumps(table.to_pylist(), sort_keys=True, separators=(",", ":"), default=repr)
    return hashlib.sha256(blob.encode()).hexdigest()


def write_cell(out: Path, cell: Cell, rows: list[dict]) -> Path:
    """Atomically write one cell: a temporary file in the same folder, then ``os.replace``."""
    import pandas as pd
    import pyarrow as pa
    import pyarrow.parquet as pq

    path = cell_path(out, cell)
    path.parent.mkdir(parents=True, exist_ok=True)
    table = pa.Table.from_pandas(pd.DataFrame(rows), preserve_index=False)
    table = table.replace_schema_metadata({**(table.schema.metadata or {}), b"visloss_cell": cell.key.encode(),
                                           b"visloss_rows": str(len(rows)).encode(),
                                           b"visloss_sha256": data_sha256(table).encode()})
    tmp = path.with_suffix(f".tmp-{os.getpid()}")
    pq.write_table(table, tmp)
    os.replace(tmp, path)
    return path


def _read_checked(path: Path, key: str, rows: int):
    """``(status, table)`` of one cell file; the table only when the status is ``"ok"``."""
    import pyarrow.parquet as pq

    if not path.exists():
        return "missing", None
    try:
        table = pq.read_table(path)
    except Exception:
        return "unreadable", None
    meta = table.schema.metadata or {}
    if meta.get(b"visloss_cell") != key.encode():
        return "foreign", None
    if not table.num_rows == rows == int(meta.get(b"visloss_rows", b"-1")):
        return "rows", None
    if meta.get(b"visloss_sha256") != data_sha256(table).encode():
        return "checksum", None
    return "ok", table


def cell_status(out: Path, cell: Cell) -> str:
    """``"ok"``, or which of :data:`PROBLEMS` the cell's file has."""
    return _read_checked(cell_path(out, cell), cell.key, len(cell.seeds))[0]


def cell_is_complete(out: Path, cell: Cell) -> bool:
    """True if the cell's file exists, reads back whole, carries its key and row count, and its checksum holds."""
    return cell_status(out, cell) == "ok"


def table(out: Path, cells: list[Cell] | None = None):
    """The tidy table (one row per run, in a stable order) of the given cells that verify, or of every
    cell file in ``out/cells`` whose own key, row count and checksum hold."""
    import pandas as pd
    import pyarrow.parquet as pq

    if cells is not None:
        wanted = [(cell_path(out, c), c.key, len(c.seeds)) for c in cells]
    else:
        wanted = []
        for path in sorted((Path(out) / "cells").glob("*.parquet")):
            try:
                meta = pq.read_schema(path).metadata or {}
                wanted.append((path, meta.get(b"visloss_cell", b"").decode(), int(meta.get(b"visloss_rows", b"-1"))))
            except Exception:
                continue
    frames = [t.to_pandas() for status, t in (_read_checked(*w) for w in wanted) if status == "ok"]
    if not frames:
        return pd.DataFrame()
    df = pd.concat(frames)  # the index is dropped below; a sort on several columns is always stable
    return df.sort_values(["estimator", "cell", "seed"]).reset_index(drop=True)


def cut_short(df) -> int:
    """How many runs of the table stopped at their ``max_steps`` without reaching the goal."""
    if "max_steps" not in df:
        return 0
    return int(((~df["success"].astype(bool)) & (df["steps"] >= df["max_steps"])).sum())
