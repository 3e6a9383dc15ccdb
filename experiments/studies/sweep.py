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

A *cell* is one parameter set x one estimator x one batch of seeds
(:mod:`experiments.studies.sweep_cells`). Each finished cell is written by the
client, atomically, as ``cells/<key>.parquet`` with its key, row count and a
SHA-256 of its data. Rerunning the same command resumes: cells on disk are
verified (readable, the right key and row count, the checksum) and skipped; a
missing, partial, altered or corrupt file is recomputed, and the command says
which. Dask retries the tasks of a worker that dies; a killed client loses
only the cells in flight.

``sweep report`` verifies every cell of the specification the same way and
refuses to aggregate when one is missing or fails (naming them); with
``allow_partial`` it aggregates the cells that verify into ``partial/``, so a
complete ``table.csv`` is never replaced by a partial one.
"""

from __future__ import annotations

import argparse
import copy
import itertools
import json
import math
import shutil
from contextlib import closing
from dataclasses import dataclass, field
from pathlib import Path
import numpy as np

from experiments import provenance
from experiments.sim import overrides, scenario as scenarios
from experiments.sim.toml_values import plain_name
from experiments.studies import options, runner
from experiments.studies.sweep_cells import (PROBLEMS, Cell, cell_is_complete, cell_status, cut_short, data_sha256, table,
                                             write_cell)
from experiments.studies.sweep_specs import SPEC_DIR, SweepError, describe_spec, load_spec, shipped_specs, spec_path, with_seeds

__all__ = ["Cell", "PROBLEMS", "SweepError", "SweepStats", "cell_is_complete", "cell_status", "cut_short", "data_sha256", "SPEC_DIR", "describe_spec", "load_spec",
           "Target", "add_arguments", "main", "plan", "report", "run_cell", "run_sweep", "set_path", "shipped_specs", "spec_path", "table", "with_seeds", "write_cell"]
SPEC_FIELDS = {"name": str, "scenario": str, "estimators": list, "seeds": int, "seed_base": int,
               "runs_per_task": int, "max_steps": int, "grid": dict, "cells": list}
METRICS = ("max_s_error_px", "rms_s_error_px", "final_s_error_px", "max_z_error_m", "rms_z_error_m", "drift_px_per_s",
           "us_per_step", "success", "final_feature_error_px", "min_clearance_m", "collided", "steps", "loss_steps",
           "aborted")
TIMING_COLUMNS = ("us_per_step",)  # the only columns that differ between reruns


def set_path(doc: dict, path: str, value) -> None:
    """Set ``doc[a][b][...] = value`` for ``path = "a.b..."`` (:func:`experiments.sim.overrides.set_path`)."""
    overrides.set_path(doc, path, value, error=SweepError)


def plan(spec: dict, base: dict | None = None) -> list[Cell]:
    """Every cell of a specification, each scenario checked; errors name the field. ``base``: the scenario's
    TOML document as a sweep ran it (its ``scenario.json``), instead of the file ``spec["scenario"]`` names now."""
    _check_fields(spec)
    per_task = spec.get("runs_per_task", 1)
    base = scenarios.load(spec["scenario"]).source if base is None else base
    param_sets = _param_sets(spec)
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


def _check_fields(spec: dict) -> None:
    """The specification's own fields: known, of their types, in range."""
    for key, value in spec.items():
        if key not in SPEC_FIELDS:
            raise SweepError(f"unknown sweep field {key!r}; valid: {', '.join(SPEC_FIELDS)}")
        if not isinstance(value, SPEC_FIELDS[key]) or (SPEC_FIELDS[key] is int and isinstance(value, bool)):
            raise SweepError(f"sweep field {key!r} must be {SPEC_FIELDS[key].__name__}, got {value!r}")
    for key in ("name", "scenario", "estimators", "seeds"):
        if key not in spec:
            raise SweepError(f"sweep field {key!r} is missing")
    plain_name("name", spec["name"], SweepError)
    for key, least in (("seeds", 1), ("seed_base", 0), ("runs_per_task", 1)):
        if spec.get(key, least) < least:
            raise SweepError(f"{key} must be >= {least}, got {spec[key]!r}")
    if "grid" in spec and "cells" in spec:
        raise SweepError("give either [grid] or [[cells]], not both")
    import estimators as _estimators

    if not spec["estimators"] or len(set(map(str, spec["estimators"]))) != len(spec["estimators"]):
        raise SweepError(f"estimators must name one estimator or more, each once, got {spec['estimators']!r}")
    for name in spec["estimators"]:
        try:
            _estimators.get(name)
        except ValueError as exc:
            raise SweepError(f"estimators: {exc}") from None


def _param_sets(spec: dict) -> list[tuple]:
    """The overrides of each cell (``[grid]``'s product or ``[[cells]]``), each set one row of the tables."""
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
    where = "grid" if "grid" in spec else "cells"
    rows: dict = {}
    for params in param_sets:
        for path, _ in params:
            if path == "seed":  # run_cell runs every cell with the sweep's own seeds
                raise SweepError(f"{where}: seed is the sweep's own (seeds, seed_base); a seed in {where} would be ignored")
            if path == "max_steps" and "max_steps" in spec:
                raise SweepError(f"{where}: max_steps is also the spec's (max_steps = {spec['max_steps']!r}), which "
                                 f"would override it; give it in one place")
        # the tables name a cell by its parameters' entries (a vector by its norm): two cells on one row would merge
        row = frozenset((path, _scalar(value)) for path, value in params)
        if row in rows:
            raise SweepError(f"{where}: two cells would be one row of the tables ({_describe(rows[row])} and "
                             f"{_describe(params)}; vectors are entered by their norm): give each value once")
        rows[row] = params
    return param_sets


def _describe(params) -> str:
    return ", ".join(f"{k} = {v!r}" for k, v in params) or "no override"


def run_cell(scenario_doc: dict, estimator: str, seeds: tuple[int, ...], overrides: tuple, key: str) -> list[dict]:
    """The runs of one cell (a Dask task): one tidy row per seed."""
    from experiments.sim import closed_loop
    from experiments.studies.compare import row

    sc = scenarios.from_dict(scenario_doc)
    rows = []
    for seed in seeds:
        log = closed_loop.run(sc, estimator, seed=seed)
        r = row(log, sc)
        out = {"cell": key, "scenario": sc.run.name, "estimator": estimator, "seed": int(seed)}
        for path, value in overrides:
            out[path] = _scalar(value)
        out.update({k: r[k] for k in METRICS})
        out["loss_duration_s"] = float(r["loss_steps"] * sc.run.sample_period)
        out["max_steps"] = int(sc.run.max_steps)  # a run that is not a success may just have been cut short
        rows.append(out)
    return rows


def _scalar(value) -> float | str:
    """A parameter value as a table entry: numbers as they are, vectors by their norm (for plotting)."""
    if isinstance(value, int) and not isinstance(value, bool):
        return value  # a step count stays an integer in the tables (50, not 50.0)
    if isinstance(value, float):
        return value
    if isinstance(value, list) and all(isinstance(v, (int, float)) for v in value):
        return float(np.linalg.norm(value))
    return json.dumps(value)


@dataclass
class SweepStats:
    cells: int
    skipped: int
    computed: int
    runs: int
    seconds: float
    repaired: tuple[tuple[str, str], ...] = field(default=())  # (cell key, status) of files found bad and recomputed

    @property
    def runs_per_second(self) -> float:
        return self.runs / self.seconds if self.seconds > 0 else math.nan


def run_sweep(spec: dict, out: Path, scheduler: str | None = None, workers: int | None = None,
              progress: bool = True, max_cells: int | None = None, client=None) -> SweepStats:
    """Run (or resume) a sweep into ``out``: the cells not on disk, or failing their check, as tasks of
    :func:`experiments.studies.runner.execute` on Dask (``client``, else one of ``scheduler``, else a
    LocalCluster of ``workers``). ``max_cells`` stops after that many new cells (for tests)."""
    out = Path(out)
    cells = plan(spec)  # everything is checked before anything runs
    out.mkdir(parents=True, exist_ok=True)
    if (out / "spec.json").is_file() and provenance.read_json(out / "spec.json", strict=False) != json.loads(provenance.dumps(spec)):
        _remove_report(out)  # another specification's tables and figures; the cells are kept by their content
    provenance.write_json(out / "spec.json", spec, sort_keys=True)
    # the scenario as run: the report reads it back, whatever has become of the file since
    provenance.write_json(out / "scenario.json", scenarios.load(spec["scenario"]).source, sort_keys=True)
    found = runner.split_stored(cells, lambda c: _stored_cell(out, c))
    todo = [cells[i] for i in found.todo]
    repaired = tuple((cells[i].key, status) for i, status in found.damaged)
    skipped = len(cells) - len(todo)
    if max_cells is not None:
        todo = todo[:max_cells]
    _write_manifest(out, spec, cells)
    computed = runs = 0
    with provenance.Timer() as took:
        if todo:
            bar = runner.progress_bar(len(todo), "sweep", "cell", progress)
            tasks = [(c.scenario, c.estimator, c.seeds, c.overrides, c.key) for c in todo]
            keys = [f"cell-{c.key}" for c in todo]  # "Compute Failed  Key: cell-<key>" in a worker's log names the cell
            with closing(runner.execute(run_cell, tasks, "dask", workers=workers, client=client, scheduler=scheduler,
                                        keys=keys)) as finished:  # closed on an error: its own cluster too
                for i, rows in finished:
                    write_cell(out, todo[i], rows)
                    computed += 1
                    runs += len(rows)
                    if bar is not None:
                        bar.update()
            if bar is not None:
                bar.close()
    stats = SweepStats(len(cells), skipped, computed, runs, took.seconds, repaired)
    if all(cell_is_complete(out, c) for c in cells):
        table(out, cells).to_csv(out / "table.csv", index=False)
    return stats


def _stored_cell(out: Path, cell: Cell) -> tuple[Cell | None, str | None]:
    """A cell as :func:`experiments.studies.runner.split_stored` checks it: reused when its file verifies,
    recomputed silently when there is none, recomputed and said when it fails its check."""
    status = cell_status(out, cell)
    return (cell, None) if status == "ok" else (None, None if status == "missing" else status)


def _remove_report(out: Path) -> None:
    """The tables and figures of an earlier specification in ``out`` (its cells stay: they are keyed by content)."""
    for path in [out / "table.csv", out / "aggregate.csv", *out.glob("sweep_*.png"), *out.glob("sweep_*.pdf")]:
        path.unlink(missing_ok=True)
    shutil.rmtree(out / "partial", ignore_errors=True)


def _write_manifest(out: Path, spec: dict, cells: list[Cell]) -> None:
    cells = [{"key": c.key, "estimator": c.estimator, "seeds": list(c.seeds), "overrides": [list(o) for o in c.overrides]}
             for c in cells]
    provenance.write_json(out / "manifest.json", provenance.manifest(spec=spec, cells=cells))


def _verified_cells(out: Path, spec: dict, allow_partial: bool) -> tuple[list[Cell], list[tuple[str, str]]]:
    """The cells of ``spec`` whose files verify, and ``(key, status)`` of the others; refuses a partial
    sweep unless ``allow_partial``."""
    stored = out / "scenario.json"
    cells = plan(spec, provenance.read_json(stored) if stored.is_file() else None)
    status = {c.key: cell_status(out, c) for c in cells}
    bad = [(k, s) for k, s in status.items() if s != "ok"]
    if len(bad) == len(cells):
        raise SweepError(f"no finished cells in {out}/cells" + ("" if stored.is_file() else
                         f" (a sweep written before scenario.json: is {spec['scenario']} still the file it ran?)"))
    if bad and not allow_partial:
        named = "; ".join(f"{k} ({PROBLEMS[s]})" for k, s in bad[:4]) + ("; ..." if len(bad) > 4 else "")
        raise SweepError(f"{len(bad)} of {len(cells)} cells in {out}/cells are missing or fail their check: {named}; "
                         f"rerun the sweep to recompute them, or give --allow-partial to report the others")
    return [c for c in cells if status[c.key] == "ok"], bad


def report(out: Path, allow_partial: bool = False) -> list[Path]:
    """Aggregated table (CSV) and figures: per estimator, error vs occlusion duration and vs each parameter.

    Every cell of the sweep's specification is verified first (:func:`_verified_cells`). A partial report
    (``allow_partial``, some cells missing or failing) is written to ``out/partial/``, never over ``out``'s
    tables.
    """
    out = Path(out)
    if not (out / "spec.json").is_file():
        raise SweepError(f"{out} is not a sweep folder (no spec.json: `visloss sweep SPEC.toml --out {out}` writes one)")
    spec = json.loads((out / "spec.json").read_text())
    cells, bad = _verified_cells(out, spec, allow_partial)
    df = table(out, cells)
    dest = out / "partial" if bad else out
    dest.mkdir(exist_ok=True)
    params = [p for p in (list(spec.get("grid", {})) or sorted({k for c in spec.get("cells", []) for k in c})) if p in df]
    agg = df.groupby(["estimator", *params], dropna=False).agg(
        runs=("seed", "size"),
        success_rate=("success", "mean"),
        median_rms_s_error_px=("rms_s_error_px", "median"),
        p5_rms_s_error_px=("rms_s_error_px", lambda x: float(np.nanpercentile(x, 5))),
        p95_rms_s_error_px=("rms_s_error_px", lambda x: float(np.nanpercentile(x, 95))),
        median_max_s_error_px=("max_s_error_px", "median"),
        median_loss_duration_s=("loss_duration_s", "median"),
    ).reset_index()
    paths = [dest / "aggregate.csv", dest / "table.csv"]
    agg.to_csv(paths[0], index=False)
    df.to_csv(paths[1], index=False)
    from experiments.plots.sweeps import sweep_figures

    return paths + sweep_figures(df, params, dest)


@dataclass(frozen=True)
class Target:
    """What ``visloss sweep`` is asked: run (or resume) the specification ``path`` (a file or a shipped name),
    or, with ``report``, aggregate the sweep folder ``path``."""

    path: str
    report: bool = False
    #: set when the words fit neither form: :func:`main` says it in one line, as every other mistake
    misuse: str | None = None


class _TargetAction(argparse.Action):
    """``SPEC.toml | NAME`` or the sub-action ``report DIR``, parsed into a :class:`Target`; any other number of
    words is a usage error of the command line."""

    def __call__(self, parser, namespace, words, option_string=None):
        if words[0] == "report" and len(words) == 2:
            target = Target(words[1], report=True)
        elif words[0] != "report" and len(words) == 1:
            target = Target(words[0])
        else:
            target = Target(" ".join(words), misuse="usage: visloss sweep SPEC.toml|NAME [--seeds N] or visloss "
                                                    "sweep report DIR [--allow-partial]")
        setattr(namespace, self.dest, target)


def add_arguments(p: argparse.ArgumentParser) -> None:
    """``visloss sweep``'s arguments."""
    p.add_argument("target", nargs="+", action=_TargetAction, metavar="SPEC.toml | NAME | report DIR",
                   help="a specification file, the name of a shipped one (`visloss sweeps`), or report DIR")
    p.add_argument("--out", default=None, help="sweep folder (default results/sweep-<name>)")
    p.add_argument("--scheduler", default=None, help="address of an existing Dask scheduler (default: a LocalCluster)")
    p.add_argument("--workers", type=options.positive, default=None, help="LocalCluster workers (default: one per core)")
    p.add_argument("--seeds", type=options.positive, default=None,
                   help="run this many seeds instead of the specification's (e.g. --seeds 4 for a first try)")
    p.add_argument("--allow-partial", action="store_true",
                   help="report: aggregate the cells that verify into DIR/partial/ even if some are missing or fail")
    options.add_no_progress(p)


def main(args: argparse.Namespace) -> int:
    """``visloss sweep SPEC.toml|NAME`` or ``visloss sweep report DIR`` (:class:`Target`)."""
    if args.target.misuse:
        raise SweepError(f"sweep {args.target.path}: {args.target.misuse}")
    if args.target.report:
        return _report_main(Path(args.target.path), args.allow_partial)
    spec = with_seeds(load_spec(args.target.path), args.seeds)
    out = Path(args.out or f"results/sweep-{spec.get('name', 'sweep')}")
    stats = run_sweep(spec, out, scheduler=args.scheduler, workers=args.workers, progress=not args.no_progress)
    for key, status in stats.repaired:
        print(f"recomputed cell {key}: {PROBLEMS[status]}")
    print(f"{stats.cells} cells: {stats.skipped} already on disk, {stats.computed} computed ({stats.runs} runs) in "
          f"{stats.seconds:.1f} s = {stats.runs_per_second:.2f} runs/s")
    print(f"wrote {out}/ (cells/, table.csv, spec.json, manifest.json); `visloss sweep report {out}` draws it")
    return 0


def _report_main(folder: Path, allow_partial: bool) -> int:
    paths = report(folder, allow_partial=allow_partial)
    print("\n".join(str(p) for p in paths))
    if paths[0].parent.name == "partial":
        print(f"a partial report (some cells missing or failing their check): written to {paths[0].parent}/")
    import pandas as pd

    short = cut_short(pd.read_csv(paths[1]))
    if short:
        print(f"note: {short} runs stopped at max_steps before reaching the goal (success = False)")
    return 0
