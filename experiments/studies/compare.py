"""``visloss compare``: every estimator under total image loss, side by side, in each scenario.

For each scenario x estimator, one closed-loop run (same seed for all
estimators of a scenario, so they meet the same noise draws until their
commands differ). Writes into ``--out``:

- ``summary.csv`` and ``summary.json`` (a list of rows, keys below);
- ``runs/<scenario>/<estimator>/log.npz`` (+ ``log.json``, ``metrics.json``);
- ``errors_<scenario>``, ``trajectories_<scenario>`` and ``bars`` figures (PNG; PDF too with ``--pdf``);
- ``manifest.json``: command line, every scenario as given, seeds, estimator
  properties, package versions, git commit and whether the tree was dirty.
  ``visloss compare --replay manifest.json`` reruns exactly that.

Row keys: ``scenario``, ``estimator``, ``max_s_error_px``, ``rms_s_error_px``,
``final_s_error_px`` (``||s - s~||`` over the loss windows: the largest, the
RMS over all lost steps, and the value at the last lost step), ``max_z_error_m``,
``rms_z_error_m`` (``||z - z~||``), ``drift_px_per_s`` (least-squares slope of
``||s - s~||`` against the time since the start of its loss window, pooled over
windows), ``us_per_step`` (estimator time per step, after one
untimed call that pays any compilation), ``success``,
``final_feature_error_px``, ``min_clearance_m``, ``collided``, ``omega_flips``,
``varpi_flips``, ``omega_total_variation`` (the smoothness of the applied commands,
:mod:`experiments.sim.metrics`), plus ``steps``,
``loss_steps`` and ``aborted``. Every value but ``us_per_step`` is
bit-identical between reruns with the same seed.
"""

from __future__ import annotations

import csv
import math
import shutil
import sys
from pathlib import Path

import estimators as _estimators
from experiments import provenance
from experiments.sim import closed_loop
from experiments.sim import overrides, scenario as scenarios
from experiments.sim.metrics import pooled_stats, run_metrics
from experiments.sim.runlog import RunLog
from experiments.studies import options, runner
from experiments.studies.runner import pool_size

DEFAULT_SCENARIOS = ("paper-sim", "exp-like")
QUICK_MAX_STEPS = 600
#: The file beside each stored run that says what it was run with (:func:`fingerprint`).
FINGERPRINT = "run.json"
#: The files of a stored run whose SHA-256 its fingerprint file keeps (checked before any reuse).
STORED_FILES = ("log.npz", "log.json", "metrics.json")
ROW_KEYS = ("scenario", "estimator", "max_s_error_px", "rms_s_error_px", "final_s_error_px", "max_z_error_m",
            "rms_z_error_m", "drift_px_per_s", "us_per_step", "success", "final_feature_error_px", "min_clearance_m",
            "collided", "omega_flips", "varpi_flips", "omega_total_variation", "steps", "loss_steps", "aborted")


def default_estimators() -> list[str]:
    """Every registered estimator, ``hold-last`` included (it is registered like the others)."""
    names = _estimators.names()
    return names if "hold-last" in names else names + ["hold-last"]


def row(log: RunLog, sc: scenarios.Scenario) -> dict:
    """One summary row from a run (module docstring): the pooled loss errors and the run's outcome."""
    m = run_metrics(log, sc)
    out = {"scenario": sc.run.name, "estimator": log.estimator, **pooled_stats(log, sc.robot.pixels_per_unit),
           "us_per_step": float(log.timing["estimator_us_per_step"])}
    out.update({k: m[k] for k in ("success", "final_feature_error_px", "min_clearance_m", "collided", "omega_flips",
                                  "varpi_flips", "omega_total_variation", "steps", "aborted")})
    return {k: out[k] for k in ROW_KEYS}


def build_scenarios(sources: list[dict], quick: bool = False, seed: int | None = None,
                    measurement: str | None = None) -> list[scenarios.Scenario]:
    """Every scenario as the comparison runs it (``--quick``, ``--seed``, ``--measurement`` applied), each
    checked before anything runs."""
    built = []
    for src in sources:
        src = dict(src)
        if quick:
            src["max_steps"] = min(int(src.get("max_steps", QUICK_MAX_STEPS)), QUICK_MAX_STEPS)
        if seed is not None:
            src["seed"] = seed
        if measurement is not None:
            src["measurement"] = measurement
        built.append(scenarios.from_dict(src))
    names = [sc.run.name for sc in built]
    twice = next((name for name in names if names.count(name) > 1), None)
    if twice is not None:
        raise scenarios.ScenarioError(f"two scenarios are named {twice!r}: their runs and figures would overwrite "
                                      "each other (give each file a name of its own)")
    return built


def fingerprint(sc: scenarios.Scenario, name: str) -> dict:
    """What a run's numbers depend on: the scenario as run (seed and steps included), the estimator and what it
    declares, and the code (version, commit and a hash of the package's source). A stored run is reused only
    when its fingerprint is this one."""
    return provenance.json_safe({"scenario": scenarios.to_config(sc), "seed": sc.run.seed, "estimator": name,
                                 "properties": dict(_estimators.spec(name).properties), "code": provenance.code_state()})


def error_row(sc: scenarios.Scenario, name: str, message: str) -> dict:
    """The row of a run that raised instead of finishing: no numbers, ``aborted`` says why."""
    out = dict.fromkeys(ROW_KEYS, math.nan)
    out.update(scenario=sc.run.name, estimator=name, success=False, collided=False, steps=0, loss_steps=0,
               aborted=f"error: {message}")
    return out


def stored_run(sc: scenarios.Scenario, name: str, folder: Path) -> RunLog | None:
    """The run stored in ``folder`` if its :func:`fingerprint` is this one's and its files are intact, else
    ``None`` (:func:`check_stored` says why)."""
    return check_stored(sc, name, folder)[0]


def check_stored(sc: scenarios.Scenario, name: str, folder: Path,
                 stamp: dict | None = None) -> tuple[RunLog | None, str | None]:
    """``(log, None)`` for a run that can be reused; ``(None, None)`` when nothing is stored or it is of another
    configuration or code (a silent rerun); ``(None, why)`` when a run of this fingerprint is stored but its
    files are missing, altered or damaged: every file of :data:`STORED_FILES` must match the SHA-256 that
    ``run.json`` keeps of it (:func:`experiments.studies.runner.check_files`), since a fingerprint alone
    would reuse a rewritten ``log.npz``."""
    try:
        stored = provenance.read_json(folder / FINGERPRINT)
    except FileNotFoundError:
        return None, None
    except (OSError, ValueError) as exc:
        return None, f"{FINGERPRINT} is unreadable ({type(exc).__name__})"
    files = stored.pop("files", None) if isinstance(stored, dict) else None
    if stored != (fingerprint(sc, name) if stamp is None else stamp):
        return None, None
    if not isinstance(files, dict) or set(files) != set(STORED_FILES):
        return None, f"{FINGERPRINT} keeps no checksum of the run's files"
    why = runner.check_files(folder, {file: files[file] for file in STORED_FILES})
    if why is not None:
        return None, why
    try:
        return RunLog.load(folder / "log.npz"), None
    except (OSError, ValueError) as exc:
        return None, str(exc).splitlines()[0]


def new_run(sc: scenarios.Scenario, name: str, folder: Path, stamp: dict | None = None) -> tuple[RunLog | None, dict]:
    """``(log, row)`` of a new run written to ``folder`` (in this process or a worker's). A run that raises an
    expected error (a ``ValueError``: a bad start, an overflow) gets an error row and no log. ``stamp``: its
    :func:`fingerprint`, as the process that will check it computed it (a worker's own could see other code)."""
    stamp = dict(fingerprint(sc, name) if stamp is None else stamp)
    (folder / FINGERPRINT).unlink(missing_ok=True)
    try:
        log = closed_loop.run(sc, name)
    except ValueError as exc:
        return None, error_row(sc, name, str(exc).splitlines()[0])
    closed_loop.save_run(log, sc, folder)
    stamp["files"] = runner.file_checksums(folder, STORED_FILES)
    provenance.write_json(folder / FINGERPRINT, stamp)  # last: a run is stored once this exists
    return log, row(log, sc)


def run_one(sc: scenarios.Scenario, name: str, folder: Path) -> tuple[RunLog | None, dict, bool]:
    """``(log, row, reused)``: the stored run if its fingerprint matches, else a new run written to ``folder``."""
    log = stored_run(sc, name, folder)
    if log is not None:
        return log, row(log, sc), True
    return (*new_run(sc, name, folder), False)


def set_aside_stale(out: Path, jobs) -> list[Path]:
    """Move the runs under ``out/runs`` that are not part of this comparison to ``out/stale/``."""
    keep = {(sc.run.name, name) for sc, name in jobs}
    moved = []
    for folder in sorted((out / "runs").glob("*/*")):
        if folder.is_dir() and (folder.parent.name, folder.name) not in keep:
            dest = out / "stale" / folder.parent.name / folder.name
            shutil.rmtree(dest, ignore_errors=True)
            dest.parent.mkdir(parents=True, exist_ok=True)
            folder.rename(dest)
            moved.append(dest)
    return moved


def _new_run_job(job: tuple) -> tuple:
    i, sc, name, folder, stamp = job
    return (i, *new_run(sc, name, folder, stamp))


def _new_runs_task(task: list[tuple]) -> list[tuple]:
    return [_new_run_job(job) for job in task]


def runs(jobs: list, out: Path, workers: int | None = None, pool: runner.ProcessPool | None = None,
         damaged: list | None = None):
    """Yield ``(index, log, row, reused)`` for every ``(scenario, estimator)`` job as it finishes: stored runs
    first (read here), then new runs, in this process or spread over :func:`pool_size` processes, one task per
    estimator (its imports and compilation paid once). Each run depends only on its scenario (seed included)
    and estimator, so where it runs does not change its numbers.

    ``pool``: the caller's :class:`~experiments.studies.runner.ProcessPool` (which it closes); by default one
    made and closed here. ``damaged`` (a list) receives ``(folder, why)`` of each stored run recomputed because
    its files failed their check (:func:`check_stored`)."""
    folders = [out / "runs" / sc.run.name / name for sc, name in jobs]
    stamps = [fingerprint(sc, name) for sc, name in jobs]
    found = runner.split_stored(range(len(jobs)), lambda i: check_stored(*jobs[i], folders[i], stamps[i]))
    if damaged is not None:
        damaged.extend((folders[i], why) for i, why in found.damaged)
    for i, log in found.reused:
        yield i, log, row(log, jobs[i][0]), True
    new = [(i, *jobs[i], folders[i], stamps[i]) for i in found.todo]
    tasks: dict[str, list] = {}
    for job in new:
        tasks.setdefault(job[2], []).append(job)
    # one estimator's runs in one task, unless that leaves fewer tasks than processes; the filters' tasks
    # first: carrying a covariance makes theirs the longest runs (measured: 2-4x exact's), and a long
    # task handed out last leaves the other processes idle at the end
    n = pool_size(workers, len(new))
    groups = list(tasks.values()) if len(tasks) >= n else [[job] for job in new]
    groups.sort(key=lambda group: not _estimators.capabilities(group[0][2]).provides_covariance)
    if n == 1:
        for _, result in runner.execute(_new_run_job, [(job,) for job in new]):
            yield *result, False
        return
    for _, results in runner.execute(_new_runs_task, [(group,) for group in groups], "pool", workers=n, pool=pool):
        for result in results:
            yield *result, False


def run_compare(scenario_sources: list[dict], names: list[str], out: Path, quick: bool = False,
                seed: int | None = None, progress: bool = True, argv: list[str] | None = None,
                measurement: str | None = None, workers: int | None = None,
                figure_formats: tuple[str, ...] = ("png",)) -> list[dict]:
    """Run every scenario (given as parsed TOML dicts) with every estimator; write everything into ``out``.

    A rerun into the same ``out`` reuses every stored run whose :func:`fingerprint` matches and sets aside
    (``out/stale/``) those that are not part of this comparison. New runs go to :func:`pool_size` processes
    (``workers``; 1: all in this process), with the same numbers as in one. Interrupted (Ctrl-C), it writes
    the rows it has, then lets the interruption through. Figures in ``figure_formats`` (``"png"``, ``"pdf"``).
    """
    out = Path(out)
    built = build_scenarios(scenario_sources, quick, seed, measurement)
    for name in names:
        _estimators.get(name)  # unknown names fail here, listing the valid ones
    out.mkdir(parents=True, exist_ok=True)
    jobs = [(sc, name) for sc in built for name in names]
    stale = set_aside_stale(out, jobs)
    manifest = provenance.manifest(
        argv if argv is not None else sys.argv, quick=quick,
        estimators={n: dict(_estimators.spec(n).properties) for n in names},
        scenarios=[sc.source | {"seed": sc.run.seed, "max_steps": sc.run.max_steps} for sc in built])
    done: dict[int, tuple] = {}
    damaged: list[tuple[Path, str]] = []
    bar = runner.progress_bar(len(jobs), "compare", "run", progress)
    with runner.ProcessPool() as workers_pool:
        try:
            for i, log, r, was_reused in runs(jobs, out, workers, workers_pool, damaged):
                done[i] = (log, r, was_reused)
                if bar is not None:
                    bar.update(1)
        except KeyboardInterrupt:
            write_summary([done[i][1] for i in sorted(done)], out)
            provenance.write_json(out / "manifest.json", {**manifest, "interrupted_after_runs": len(done)})
            raise
        finally:
            if bar is not None:
                bar.close()
        rows = [done[i][1] for i in range(len(jobs))]
        write_summary(rows, out)
        reused = sum(done[i][2] for i in done)
        provenance.write_json(out / "manifest.json", {
            **manifest, "reused_runs": reused, "set_aside": [str(p) for p in stale],
            "recomputed": [{"run": str(folder), "why": why} for folder, why in damaged]})
        from experiments.plots.runs import comparison_figures

        logs = {(sc.run.name, name): done[i][0] for i, (sc, name) in enumerate(jobs) if done[i][0] is not None}
        # the figures are independent: the pool that ran the runs, if any, draws them side by side
        comparison_figures(logs, built, rows, out, formats=figure_formats, map=workers_pool.map)
    return rows


def write_summary(rows: list[dict], out: Path) -> None:
    """``summary.json`` (strict JSON: a non-finite value is ``null``) and ``summary.csv`` (the csv module
    writes a float as its shortest round-trip ``repr``, ``None`` as an empty field, ``nan``/``inf`` as text)."""
    provenance.write_json(out / "summary.json", rows)
    with open(out / "summary.csv", "w", newline="") as fh:  # the csv module writes its own line ends
        writer = csv.DictWriter(fh, fieldnames=list(ROW_KEYS))
        writer.writeheader()
        writer.writerows(rows)


def ended(r: dict, max_steps: int | None = None) -> str:
    """Why a run ended, in words: ``success``, ``collided``, ``aborted (...)``, the error of a run that raised,
    ``cut at N steps`` (it reached ``max_steps`` first: an unfinished run, not a failed one) or ``stopped off
    the goal`` (it believed the task done while the true features were off ``s*``)."""
    if r["aborted"]:
        return r["aborted"] if str(r["aborted"]).startswith("error:") else f"aborted ({r['aborted']})"
    if r["collided"]:
        return "collided"
    if r["success"]:
        return "success"
    if max_steps is not None and r["steps"] >= max_steps:
        return f"cut at {r['steps']} steps"
    return "stopped off the goal"


def format_table(rows: list[dict], max_steps: dict[str, int] | None = None) -> str:
    """The console table; ``max_steps`` (scenario name -> its cap) lets the last column tell a run cut short."""
    caps = max_steps or {}
    head = (f"{'scenario':<10} {'estimator':<10} {'max s px':>10} {'rms s px':>10} {'final s px':>10} {'max z m':>9} "
            f"{'drift px/s':>10} {'us/step':>8} {'success':>7} {'final px':>9} {'clear m':>7} {'steps':>5}  ended")
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(
            f"{r['scenario']:<10} {r['estimator']:<10} {r['max_s_error_px']:>10.3g} {r['rms_s_error_px']:>10.3g} "
            f"{r['final_s_error_px']:>10.3g} {r['max_z_error_m']:>9.2g} {r['drift_px_per_s']:>10.3g} "
            f"{r['us_per_step']:>8.0f} {str(r['success']):>7} {r['final_feature_error_px']:>9.3g} {r['min_clearance_m']:>7.3f} "
            f"{r['steps']:>5}  {ended(r, caps.get(r['scenario']))}"
        )
    return "\n".join(lines)


def cut_note(rows: list[dict], max_steps: dict[str, int], quick: bool) -> str | None:
    """The line under the table when runs were cut at ``max_steps`` (``--quick`` caps every run)."""
    cut = [r for r in rows if ended(r, max_steps.get(r["scenario"])).startswith("cut at")]
    if not cut:
        return None
    why = f"--quick caps every run at {QUICK_MAX_STEPS} steps" if quick else "the scenarios' max_steps"
    return (f"note: {len(cut)} of {len(rows)} runs were cut at max_steps before reaching the goal ({why}): their "
            "success is False and their final errors are those of unfinished runs")


def add_arguments(p) -> None:
    """``visloss compare``'s arguments."""
    p.add_argument("--out", default="results/compare", help="results folder (default results/compare)")
    p.add_argument("--scenario", action="append", metavar="NAME_OR_PATH",
                   help="a built-in scenario or a TOML file; repeat for several (default: paper-sim and exp-like)")
    p.add_argument("--estimators", nargs="+", help="names to compare (default: every registered estimator)")
    p.add_argument("--seed", type=options.count, default=None, help="override every scenario's seed")
    p.add_argument("--quick", action="store_true", help=f"at most {QUICK_MAX_STEPS} steps per run (what CI runs)")
    p.add_argument("--measurement", choices=["geometric", "image"], default=None,
                   help="override every scenario's measurement (image: rendered frames through the pipeline)")
    options.add_set(p)
    p.add_argument("--workers", type=options.positive, default=None,
                   help="processes for the new runs (default: one per core, at least two runs each; 1: all in this process)")
    p.add_argument("--pdf", action="store_true", help="also write the figures as PDF (default: PNG only)")
    p.add_argument("--replay", metavar="MANIFEST", help="rerun exactly what a manifest.json describes")
    options.add_no_progress(p)


def main(args) -> int:
    if args.replay:
        manifest = provenance.read_json(args.replay, strict=False)  # manifests of older versions too
        sources, names, quick = manifest["scenarios"], list(manifest["estimators"]), False
    else:
        paths = args.scenario or list(DEFAULT_SCENARIOS)
        sources = [overrides.apply(scenarios.load(p).source, args.set).source for p in paths]
        names, quick = args.estimators or default_estimators(), args.quick
    out = Path(args.out)
    rows = run_compare(sources, names, out, quick=quick, seed=args.seed, progress=not args.no_progress,
                       argv=["visloss", *sys.argv[1:]], measurement=None if args.replay else args.measurement,
                       workers=args.workers, figure_formats=("png", "pdf") if args.pdf else ("png",))
    stored = provenance.read_json(out / "manifest.json") if (out / "manifest.json").is_file() else {}
    caps = {sc["name"]: sc["max_steps"] for sc in stored.get("scenarios", ()) if "name" in sc and "max_steps" in sc}
    print(format_table(rows, caps))
    note = cut_note(rows, caps, quick)
    if note:
        print(note)
    if stored.get("reused_runs"):
        print(f"\nreused {stored['reused_runs']} of {len(rows)} runs stored in {out}/runs (same configuration and code)")
    for path in stored.get("set_aside", ()):
        print(f"set aside {path}: not part of this comparison")
    for entry in stored.get("recomputed", ()):
        print(f"recomputed {entry['run']}: {entry['why']}")
    print(f"\nwrote {out}/ (summary.csv, summary.json, manifest.json, runs/, figures)")
    return 0
