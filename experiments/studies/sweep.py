"""Monte Carlo campaigns on Dask: ``visloss sweep SPEC.toml`` and ``visloss sweep report DIR``.

A sweep specification (TOML) names a base scenario, the estimators, parameter
overrides (a ``[grid]`` of lists, combined as a Cartesian product, or an
explicit ``[[cells]]`` list) and a number of seeds::

    name = "noise-and-duration"
    scenario = "paper-sim"          # built-in name or TOML path
    estimators = ["exact", "euler"]
    seeds = 4                       # seeds seed_base .. seed_base + seeds - 1
    seed_base = 0
    runs_per_task = 2               # seeds per cell: one Dask task runs one cell
    max_steps = 600                 # optional, for every run

    [grid]
    "camera.feature_noise_px" = [0.0, 1.0]
    "failures.0.length_steps" = [100, 200]

Override keys are dotted paths into the scenario file (``"encoders.drift"``,
``"sample_period_jitter"``, ``"failures.0.length_steps"``). Every cell is
built and checked (:func:`experiments.sim.scenario.from_dict`) before anything runs.

A *cell* is one parameter set x one estimator x one batch of seeds. Each
finished cell is written by the client, atomically (temporary file, then
rename), as ``cells/<hash>.parquet``, the hash being a stable digest of the
cell's full specification (the scenario as run, the estimator, the seeds).
Rerunning the same command resumes: cells on disk are verified (readable,
the right hash and row count) and skipped; a partial or corrupt file is
recomputed. Dask retries the tasks of a worker that dies; a killed client
loses only the cells in flight.
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import math
import os
import time
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from experiments import provenance
from experiments.sim import scenario as scenarios
SPEC_FIELDS = {"name": str, "scenario": str, "estimators": list, "seeds": int, "seed_base": int,
               "runs_per_task": int, "max_steps": int, "grid": dict, "cells": list}
METRICS = ("max_s_error_px", "rms_s_error_px", "final_s_error_px", "max_z_error_m", "rms_z_error_m", "drift_px_per_s",
           "us_per_step", "success", "final_feature_error_px", "min_clearance_m", "collided", "steps", "loss_steps",
           "aborted")
TIMING_COLUMNS = ("us_per_step",)  # the only columns that differ between reruns


class SweepError(ValueError):
    """A sweep specification field is missing, unknown or wrong."""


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


def set_path(doc: dict, path: str, value) -> None:
    """Set ``doc[a][b][...] = value`` for ``path = "a.b..."`` (integers index arrays of tables)."""
    parts = path.split(".")
    node = doc
    for i, part in enumerate(parts[:-1]):
        if isinstance(node, list):
            if not part.isdigit() or int(part) >= len(node):
                raise SweepError(f"override {path!r}: {'.'.join(parts[:i + 1])} is not an index of that array")
            node = node[int(part)]
        else:
            node = node.setdefault(part, {})
        if not isinstance(node, (dict, list)):
            raise SweepError(f"override {path!r}: {'.'.join(parts[:i + 1])} is not a table")
    last = parts[-1]
    if isinstance(node, list):
        if not last.isdigit() or int(last) >= len(node):
            raise SweepError(f"override {path!r}: {last!r} is not an index of that array")
        node[int(last)] = value
    else:
        node[last] = value


def load_spec(path: Path) -> dict:
    try:
        return tomllib.loads(Path(path).read_text())
    except FileNotFoundError:
        raise SweepError(f"sweep specification not found: {path}") from None
    except tomllib.TOMLDecodeError as exc:
        raise SweepError(f"{path}: not valid TOML: {exc}") from None


def plan(spec: dict) -> list[Cell]:
    """Every cell of a specification, each scenario checked; errors name the field."""
    for key, value in spec.items():
        if key not in SPEC_FIELDS:
            raise SweepError(f"unknown sweep field {key!r}; valid: {', '.join(SPEC_FIELDS)}")
        if not isinstance(value, SPEC_FIELDS[key]) or (SPEC_FIELDS[key] is int and isinstance(value, bool)):
            raise SweepError(f"sweep field {key!r} must be {SPEC_FIELDS[key].__name__}, got {value!r}")
    for key in ("name", "scenario", "estimators", "seeds"):
        if key not in spec:
            raise SweepError(f"sweep field {key!r} is missing")
    if spec["seeds"] < 1:
        raise SweepError(f"seeds must be >= 1, got {spec['seeds']!r}")
    per_task = spec.get("runs_per_task", 1)
    if per_task < 1:
        raise SweepError(f"runs_per_task must be >= 1, got {per_task!r}")
    if "grid" in spec and "cells" in spec:
        raise SweepError("give either [grid] or [[cells]], not both")
    import estimators as _estimators

    for name in spec["estimators"]:
        try:
            _estimators.get(name)
        except ValueError as exc:
            raise SweepError(f"estimators: {exc}") from None
    base = scenarios.load(spec["scenario"]).source
    if "grid" in spec:
        for k, v in spec["grid"].items():
            if not isinstance(v, list) or not v:
                raise SweepError(f"grid.{k} must be a non-empty list of values, got {v!r}")
        keys = list(spec["grid"])
        param_sets = [tuple(zip(keys, combo)) for combo in itertools.product(*(spec["grid"][k] for k in keys))]
    elif "cells" in spec:
        param_sets = []
        for i, c in enumerate(spec["cells"]):
            if not isinstance(c, dict):
                raise SweepError(f"cells[{i}] must be a table of overrides, got {c!r}")
            param_sets.append(tuple(c.items()))
    else:
        param_sets = [()]
    seeds = [spec.get("seed_base", 0) + i for i in range(spec["seeds"])]
    batches = [tuple(seeds[i : i + per_task]) for i in range(0, len(seeds), per_task)]
    cells = []
    for params in param_sets:
        doc = copy.deepcopy(base)
        for path, value in params:
            set_path(doc, path, value)
        if "max_steps" in spec:
            doc["max_steps"] = spec["max_steps"]
        try:
            scenarios.from_dict(doc)
        except scenarios.ScenarioError as exc:
            where = ", ".join(f"{k} = {v!r}" for k, v in params) or "the base scenario"
            raise SweepError(f"with {where}: {exc}") from None
        for name in spec["estimators"]:
            for batch in batches:
                cells.append(Cell(tuple(params), name, batch, doc))
    return cells


def run_cell(scenario_doc: dict, estimator: str, seeds: tuple[int, ...], overrides: tuple, key: str) -> list[dict]:
    """The runs of one cell (a Dask task): one tidy row per seed."""
    from experiments.sim import closed_loop
    from experiments.studies.compare import row

    sc = scenarios.from_dict(scenario_doc)
    rows = []
    for seed in seeds:
        log = closed_loop.run(sc, estimator, seed=seed)
        r = row(log, sc)
        out = {"cell": key, "scenario": sc.name, "estimator": estimator, "seed": int(seed)}
        for path, value in overrides:
            out[path] = _scalar(value)
        out.update({k: r[k] for k in METRICS})
        out["loss_duration_s"] = float(r["loss_steps"] * sc.sample_period)
        rows.append(out)
    return rows


def _scalar(value) -> float | str:
    """A parameter value as a table entry: numbers as they are, vectors by their norm (for plotting)."""
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return float(value)
    if isinstance(value, list) and all(isinstance(v, (int, float)) for v in value):
        return float(np.linalg.norm(value))
    return json.dumps(value)


def _cell_path(out: Path, cell: Cell) -> Path:
    return out / "cells" / f"{cell.key}.parquet"


def write_cell(out: Path, cell: Cell, rows: list[dict]) -> Path:
    """Atomically write one cell: a temporary file in the same folder, then ``os.replace``."""
    import pandas as pd
    import pyarrow as pa
    import pyarrow.parquet as pq

    path = _cell_path(out, cell)
    path.parent.mkdir(parents=True, exist_ok=True)
    table = pa.Table.from_pandas(pd.DataFrame(rows), preserve_index=False)
    table = table.replace_schema_metadata({**(table.schema.metadata or {}), b"visloss_cell": cell.key.encode(),
                                           b"visloss_rows": str(len(rows)).encode()})
    tmp = path.with_suffix(f".tmp-{os.getpid()}")
    pq.write_table(table, tmp)
    os.replace(tmp, path)
    return path


def cell_is_complete(out: Path, cell: Cell) -> bool:
    """True if the cell's file exists, reads back whole, and carries its hash and row count."""
    import pyarrow.parquet as pq

    path = _cell_path(out, cell)
    if not path.exists():
        return False
    try:
        table = pq.read_table(path)
    except Exception:
        return False
    meta = table.schema.metadata or {}
    return meta.get(b"visloss_cell") == cell.key.encode() and table.num_rows == len(cell.seeds) == int(meta.get(b"visloss_rows", b"-1"))


@dataclass
class SweepStats:
    cells: int
    skipped: int
    computed: int
    runs: int
    seconds: float

    @property
    def runs_per_second(self) -> float:
        return self.runs / self.seconds if self.seconds > 0 else math.nan


def run_sweep(spec: dict, out: Path, scheduler: str | None = None, workers: int | None = None,
              progress: bool = True, max_cells: int | None = None, client=None) -> SweepStats:
    """Run (or resume) a sweep into ``out``. ``max_cells`` stops after that many new cells (for tests)."""
    from dask.distributed import Client, LocalCluster, as_completed

    out = Path(out)
    cells = plan(spec)  # everything is checked before anything runs
    out.mkdir(parents=True, exist_ok=True)
    provenance.write_json(out / "spec.json", spec, sort_keys=True)
    todo = [c for c in cells if not cell_is_complete(out, c)]
    skipped = len(cells) - len(todo)
    if max_cells is not None:
        todo = todo[:max_cells]
    _write_manifest(out, spec, cells)
    t0 = time.perf_counter()
    own_cluster = own_client = None
    if client is None and todo:
        if scheduler:
            client = own_client = Client(scheduler)
        else:
            own_cluster = LocalCluster(n_workers=workers or os.cpu_count() or 1, threads_per_worker=1,
                                       processes=True, dashboard_address=None)
            client = own_client = Client(own_cluster)
    computed = runs = 0
    try:
        if todo:
            futures = [client.submit(run_cell, c.scenario, c.estimator, c.seeds, c.overrides, c.key, key=f"cell-{c.key}",
                                     retries=3) for c in todo]
            by_key = {f.key: c for f, c in zip(futures, todo)}
            bar = None
            if progress:
                from tqdm import tqdm

                bar = tqdm(total=len(futures), desc="sweep", unit="cell")
            for fut in as_completed(futures):
                rows = fut.result()
                write_cell(out, by_key[fut.key], rows)
                computed += 1
                runs += len(rows)
                if bar is not None:
                    bar.update()
            if bar is not None:
                bar.close()
    finally:
        if own_client is not None:  # a client made here, for a LocalCluster or a scheduler's address
            own_client.close()
        if own_cluster is not None:
            own_cluster.close()
    stats = SweepStats(len(cells), skipped, computed, runs, time.perf_counter() - t0)
    if all(cell_is_complete(out, c) for c in cells):
        table(out).to_csv(out / "table.csv", index=False)
    return stats


def _write_manifest(out: Path, spec: dict, cells: list[Cell]) -> None:
    cells = [{"key": c.key, "estimator": c.estimator, "seeds": list(c.seeds), "overrides": [list(o) for o in c.overrides]}
             for c in cells]
    provenance.write_json(out / "manifest.json", provenance.manifest(spec=spec, cells=cells))


def table(out: Path):
    """The tidy table of every complete cell on disk (one row per run), in a stable order."""
    import pandas as pd
    import pyarrow.parquet as pq

    frames = []
    for path in sorted((Path(out) / "cells").glob("*.parquet")):
        try:
            frames.append(pq.read_table(path).to_pandas())
        except Exception:
            continue
    if not frames:
        return pd.DataFrame()
    df = pd.concat(frames)  # the index is dropped below; a sort on several columns is always stable
    return df.sort_values(["estimator", "cell", "seed"]).reset_index(drop=True)


def report(out: Path) -> list[Path]:
    """Aggregated table (CSV) and figures: per estimator, error vs occlusion duration and vs each parameter."""
    from experiments.plots.style import pyplot, save_figure

    plt = pyplot()
    out = Path(out)
    spec = json.loads((out / "spec.json").read_text())
    df = table(out)
    if df.empty:
        raise SweepError(f"no finished cells in {out}/cells")
    params = [p for p in (list(spec.get("grid", {})) or sorted({k for c in spec.get("cells", []) for k in c})) if p in df]
    group = ["estimator", *params]
    agg = df.groupby(group, dropna=False).agg(
        runs=("seed", "size"),
        success_rate=("success", "mean"),
        median_rms_s_error_px=("rms_s_error_px", "median"),
        p5_rms_s_error_px=("rms_s_error_px", lambda x: float(np.nanpercentile(x, 5))),
        p95_rms_s_error_px=("rms_s_error_px", lambda x: float(np.nanpercentile(x, 95))),
        median_max_s_error_px=("max_s_error_px", "median"),
        median_loss_duration_s=("loss_duration_s", "median"),
    ).reset_index()
    paths = [out / "aggregate.csv", out / "table.csv"]
    agg.to_csv(paths[0], index=False)
    df.to_csv(paths[1], index=False)

    def save(fig, stem):
        paths.extend(save_figure(fig, out, stem))

    axes_x = [("loss_duration_s", "occlusion duration [s]")] + [(p, p) for p in params]  # plan() refuses that name
    for x, label in axes_x:
        fig, (ax, ax2) = plt.subplots(1, 2, figsize=(11, 4))
        for name, sub in df.groupby("estimator"):
            if x == "loss_duration_s":
                # occlusion duration is measured per run: bin it
                edges = np.unique(np.round(sub[x].to_numpy(), 6))
                keys = edges
                stats = [sub[np.isclose(sub[x], e)]["rms_s_error_px"] for e in keys]
                succ = [sub[np.isclose(sub[x], e)]["success"].mean() for e in keys]
            else:
                g = sub.groupby(x)
                keys = np.array(list(g.groups))
                stats = [g.get_group(k)["rms_s_error_px"] for k in keys]
                succ = [g.get_group(k)["success"].mean() for k in keys]
            med = [np.nanmedian(s) for s in stats]
            lo = [np.nanpercentile(s, 5) for s in stats]
            hi = [np.nanpercentile(s, 95) for s in stats]
            (line,) = ax.plot(keys, np.maximum(med, 1e-16), "o-", label=name)
            ax.fill_between(keys, np.maximum(lo, 1e-16), np.maximum(hi, 1e-16), color=line.get_color(), alpha=0.15)
            ax2.plot(keys, succ, "o-", label=name)
        ax.set_yscale("log")
        ax.set_xlabel(label)
        ax.set_ylabel("RMS ||s - s~|| in the loss [px] (median, 5-95 %)")
        ax2.set_xlabel(label)
        ax2.set_ylabel("success rate")
        ax2.set_ylim(-0.05, 1.05)
        for a in (ax, ax2):
            a.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
        save(fig, "sweep_" + x.replace(".", "_"))
    return paths


def main(args) -> int:
    words = args.args
    if words[0] == "report":
        if len(words) != 2:
            raise SweepError("usage: visloss sweep report DIR")
        paths = report(Path(words[1]))
        print("\n".join(str(p) for p in paths))
        return 0
    if len(words) != 1:
        raise SweepError("usage: visloss sweep SPEC.toml [--out DIR] [--scheduler ADDRESS] [--workers N]")
    spec = load_spec(Path(words[0]))
    out = Path(args.out or f"results/sweep-{spec.get('name', 'sweep')}")
    stats = run_sweep(spec, out, scheduler=args.scheduler, workers=args.workers, progress=not args.no_progress)
    print(f"{stats.cells} cells: {stats.skipped} already on disk, {stats.computed} computed ({stats.runs} runs) in "
          f"{stats.seconds:.1f} s = {stats.runs_per_second:.2f} runs/s")
    print(f"wrote {out}/ (cells/, table.csv, spec.json, manifest.json); `visloss sweep report {out}` draws it")
    return 0
