"""The ``visloss`` command line: every command's arguments, and the ``run``, ``scenarios``, ``estimators``
and ``study`` commands themselves (the others live in :mod:`experiments.studies`, imported when used:
JAX, Dask and CasADi are slow to import)."""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import traceback
from pathlib import Path

from experiments import provenance

#: command -> module whose ``main(args)`` runs it
COMMANDS = {
    "validate": "experiments.studies.validate",
    "bench": "experiments.studies.bench",
    "sweep": "experiments.studies.sweep",
    "sensitivity": "experiments.studies.sensitivity",
    "compare": "experiments.studies.compare",
    "export": "experiments.logs.export",
    "replay": "experiments.logs.replay",
}
STUDIES = ("ts", "duration", "sources", "depth", "switching", "ablation")


def _one_line_warnings() -> None:
    """Write visloss's own warnings (``ScenarioWarning``, ``PluginWarning``, ...) as the errors are written: one line,
    ``visloss: warning: ...``, without Python's ``file:line: Category:`` prefix and the source line it quotes.

    ``formatwarning``, not ``showwarning``: a caller that records warnings (``pytest.warns``,
    ``catch_warnings(record=True)``) still records them. Other packages' warnings keep Python's format.
    """
    import warnings

    python_format = warnings.formatwarning
    if getattr(python_format, "visloss", False):
        return  # installed by an earlier main() in this process

    def one_line(message, category, filename, lineno, line=None):
        if category.__module__.split(".")[0] in ("estimators", "control", "robot", "experiments"):
            return f"visloss: warning: {str(message).splitlines()[0] if str(message) else category.__name__}\n"
        return python_format(message, category, filename, lineno, line)

    one_line.visloss = True
    warnings.formatwarning = one_line


def count(text: str) -> int:
    """An argparse type: an integer >= 0 (a seed, a number of cases)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer >= 0, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be an integer >= 0, got {value}")
    return value


def positive(text: str) -> int:
    """An argparse type: an integer >= 1 (a batch size, a number of workers)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {value}")
    return value


def _validate(sub) -> None:
    p = sub.add_parser("validate", help="every estimator against solve_ivp and the geometric ground truth")
    p.add_argument("--cases", type=positive, default=None, help="number of seeded random cases (default 200, 10 with --quick)")
    p.add_argument("--seed", type=count, default=0, help="seed of the random cases (default 0)")
    p.add_argument("--out", default="results/validate", help="folder for validate.json/csv and figures")
    p.add_argument("--estimators", nargs="+", help="names to validate (default: all registered)")
    p.add_argument("--quick", action="store_true", help="10 random cases unless --cases says otherwise, for a smoke test")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _bench(sub) -> None:
    p = sub.add_parser("bench", help="time per propagate, single and batched, next to solve_ivp")
    p.add_argument("--batch", type=positive, default=100_000, help="batch size B (default 1e5)")
    p.add_argument("--seed", type=count, default=0)
    p.add_argument("--estimators", nargs="+", help="names to time (default: all registered)")
    p.add_argument("--quick", action="store_true", help="B = 2000 (or a short sweep), for a smoke test")
    p.add_argument("--sweep", action="store_true", help="exact vs exact-jax point-steps/s for B = 1 .. 1e6")
    p.add_argument("--slow-batch", type=positive, default=2000,
                   help="batch for estimators declaring batched = False (they loop in Python; default 2000)")
    p.add_argument("--no-loop", action="store_true",
                   help="skip the closed-loop section (whole paper-sim processes against 1000 DOP853 periods, ~15 s)")


def _set_option(p) -> None:
    p.add_argument("--set", action="append", metavar="KEY=VALUE", default=None,
                   help="override a scenario field by dotted path, as in sweep grids (repeatable), "
                        "e.g. --set control.avoid_collisions=false --set camera.feature_noise_px=0.5")


def _run(sub) -> None:
    p = sub.add_parser("run", help="one closed-loop run of a scenario: log, metrics.json and figures")
    p.add_argument("scenario", help="a built-in scenario name (see `visloss scenarios`) or a TOML file")
    p.add_argument("--estimator", default="exact", help="registered estimator name (default exact)")
    p.add_argument("--out", default=None, help="output folder (default results/run-<scenario>-<estimator>)")
    p.add_argument("--seed", type=count, default=None, help="override the scenario's seed")
    p.add_argument("--measurement", choices=["geometric", "image"], default=None,
                   help="exact projections, or rendered images through the pipeline of Fig. 5 (default: the scenario's)")
    _set_option(p)
    p.add_argument("--no-figures", action="store_true", help="skip the figures")
    p.add_argument("--frames", action="store_true", help="also draw rendered frames with the detections (frames.png/pdf)")
    p.add_argument("--gif", action="store_true", help="also write an animated GIF of the rendered run (run.gif)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _compare(sub) -> None:
    p = sub.add_parser("compare", help="every estimator in every scenario: summary tables, logs, figures, manifest")
    p.add_argument("--out", default="results/compare", help="results folder (default results/compare)")
    p.add_argument("--scenario", action="append", metavar="NAME_OR_PATH",
                   help="a built-in scenario or a TOML file; repeat for several (default: paper-sim and exp-like)")
    p.add_argument("--estimators", nargs="+", help="names to compare (default: every registered estimator)")
    p.add_argument("--seed", type=count, default=None, help="override every scenario's seed")
    p.add_argument("--quick", action="store_true", help="at most 600 steps per run (what CI runs)")
    p.add_argument("--measurement", choices=["geometric", "image"], default=None,
                   help="override every scenario's measurement (image: rendered frames through the pipeline)")
    _set_option(p)
    p.add_argument("--workers", type=positive, default=None,
                   help="processes for the new runs (default: one per core, at least two runs each; 1: all in this process)")
    p.add_argument("--pdf", action="store_true", help="also write the figures as PDF (default: PNG only)")
    p.add_argument("--replay", metavar="MANIFEST", help="rerun exactly what a manifest.json describes")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _sweep(sub) -> None:
    p = sub.add_parser("sweep", help="a Monte Carlo campaign on Dask (`visloss sweep SPEC.toml`, `visloss sweep report DIR`)")
    p.add_argument("args", nargs="+", metavar="SPEC.toml | NAME | report DIR",
                   help="a specification file, the name of a shipped one (`visloss sweeps`), or report DIR")
    p.add_argument("--out", default=None, help="sweep folder (default results/sweep-<name>)")
    p.add_argument("--scheduler", default=None, help="address of an existing Dask scheduler (default: a LocalCluster)")
    p.add_argument("--workers", type=positive, default=None, help="LocalCluster workers (default: one per core)")
    p.add_argument("--seeds", type=positive, default=None,
                   help="run this many seeds instead of the specification's (e.g. --seeds 4 for a first try)")
    p.add_argument("--allow-partial", action="store_true",
                   help="report: aggregate the cells that verify into DIR/partial/ even if some are missing or fail")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _sensitivity_and_study(sub) -> None:
    p = sub.add_parser("sensitivity", help="first-order ranking of the error sources of a scenario's loss (JAX)")
    p.add_argument("--scenario", default="exp-like", help="built-in name or TOML file (default exp-like)")
    p.add_argument("--out", default=None, help="output folder (default results/sensitivity-<scenario>)")
    p.add_argument("--quick", action="store_true", help="a 100-step window instead of 300")

    p = sub.add_parser("study", help="a study: ts, duration, sources, depth (the reconstruction), switching (Sec. IV-B's claim) or "
                            "ablation (each mechanism off); data + figure")
    p.add_argument("study", choices=STUDIES)
    p.add_argument("--out", default=None, help="output folder (default results/study-<name>)")
    p.add_argument("--estimators", nargs="+", help="names to study in ts, duration and sources (default: every registered "
                                                   "estimator; the other studies run their own)")
    p.add_argument("--quick", action="store_true", help="a reduced size (what CI runs)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _logs(sub) -> None:
    p = sub.add_parser("export", help="a run's log as a ROS 2 bag (sqlite3 or MCAP), a ROS 1 bag, CSV or Parquet")
    p.add_argument("run_dir", metavar="RUN_DIR", help="a folder with log.npz and log.json (from `visloss run` or compare's runs/)")
    # dest out_file: dispatch's check of a results folder (args.out) does not fit a log file; export checks it
    p.add_argument("--out", dest="out_file", metavar="OUT", required=True,
                   help="the bag (a folder for ROS 2), .bag, .csv or .parquet file to write (never overwritten)")
    p.add_argument("--format", choices=["ros2", "mcap", "ros1", "csv", "parquet"], default="ros2",
                   help="ros2 (sqlite3 storage), mcap (ROS 2, MCAP storage), ros1, csv or parquet (default ros2)")
    p.add_argument("--images", action="store_true", help="the camera's frames too (PNG CompressedImage; a marker's run)")

    p = sub.add_parser("replay", help="every estimator on a recorded log, through masking windows where it saw the image")
    p.add_argument("log", metavar="LOG", help="a ROS 1 or ROS 2 bag (sqlite3 or MCAP), or a .csv/.parquet log")
    p.add_argument("--config", default=None, help="TOML of topics, geometry and depth source (default: LOG.visloss.toml "
                                                  "if there is one, else the defaults of `visloss export`)")
    p.add_argument("--estimators", nargs="+", help="names to replay (default: every registered estimator)")
    p.add_argument("--out", default=None, help="results folder (default results/replay-<log name>)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="visloss", description="Visual features under total image loss (Folio & Cadenat, IROS 2008).")
    parser.add_argument("--debug", action="store_true",
                        help="show the Python traceback of an error (also VISLOSS_DEBUG=1)")
    sub = parser.add_subparsers(dest="command", required=True)
    _validate(sub)
    _bench(sub)
    sub.add_parser("estimators", help="list the registered estimators and their properties")
    _run(sub)
    sub.add_parser("scenarios", help="list the built-in scenarios")
    sub.add_parser("sweeps", help="list the shipped sweep specifications (`visloss sweep NAME` runs one)")
    _compare(sub)
    _sweep(sub)
    _sensitivity_and_study(sub)
    _logs(sub)
    return parser


def run_summary(m: dict) -> str:
    """The lines ``visloss run`` prints from a run's ``metrics.json``."""
    lines = [
        f"{m['scenario']} with {m['estimator']} (seed {m['seed']}): "
        f"{'success' if m['success'] else 'FAILED'} in {m['steps']} steps, "
        f"final feature error {m['final_feature_error_px']:.3f} px, "
        f"min clearance {m['min_clearance_m']:.3f} m{' (COLLIDED)' if m['collided'] else ''}",
    ]
    for w in m["loss_windows"]:
        lines.append(
            f"  loss at step {w['start_step']} for {w['length_steps']} steps: "
            f"||s - s~|| max {w['max_s_error_px']:.3g} px, rms {w['rms_s_error_px']:.3g} px; "
            f"||z - z~|| max {w['max_z_error_m']:.3g} m"
        )
    t = m["timing"]
    lines.append(
        f"  per step: simulator {t['simulator_us_per_step']:.0f} us, controller {t['controller_us_per_step']:.0f} us, "
        f"estimator {t['estimator_us_per_step']:.0f} us"
    )
    return "\n".join(lines)


def run_command(args) -> int:
    """``visloss run SCENARIO --estimator NAME --out DIR``: one closed-loop run, written to disk."""
    import estimators
    from experiments.sim import closed_loop, overrides, scenario as scenarios

    sc = overrides.apply(scenarios.load(args.scenario).source, args.set)
    estimators.get(args.estimator)  # an unknown name fails here, listing the valid ones
    if args.measurement:
        sc = scenarios.with_fields(sc, measurement=args.measurement)
    out = provenance.check_output_folder(Path(args.out or f"results/run-{sc.run.name}-{args.estimator}"))
    log = closed_loop.run(sc, args.estimator, seed=args.seed, progress=not args.no_progress)
    m = closed_loop.save_run(log, sc, out)
    if not args.no_figures:
        from experiments.plots.runs import run_figures

        run_figures(log, sc, out)
    if args.frames or args.gif:
        from experiments.plots import frames

        if args.frames:
            frames.frames_figure(sc, log, None, out / "frames")
        if args.gif:
            frames.animate(sc, log, out / "run.gif")
    print(run_summary(m))
    print(f"wrote {out}/")
    return 0


def study_command(args) -> int:
    """``visloss study NAME``: run one study, print its rows, say where it wrote."""
    if args.estimators and args.study in ("depth", "switching", "ablation"):
        raise ValueError(f"study {args.study} runs its own estimators (the docs' table of studies): --estimators is "
                         "for the ts, duration and sources studies")
    out = provenance.check_output_folder(Path(args.out or f"results/study-{args.study}"))
    if args.study == "depth":
        from experiments.studies.depth import depth_study

        data = depth_study(out, quick=args.quick)
    elif args.study in ("switching", "ablation"):
        study = importlib.import_module(f"experiments.studies.{args.study}")
        data = getattr(study, f"{args.study}_study")(out, quick=args.quick, show=not args.no_progress)
    else:
        from experiments.studies import reconstruction

        run = {"ts": reconstruction.ts_study, "duration": reconstruction.duration_study,
               "sources": reconstruction.sources_study}[args.study]
        data = run(out, names=args.estimators, quick=args.quick, progress=not args.no_progress)
    rows = data["rows"]
    print("  ".join(f"{k:>16}" for k in rows[0]))
    for r in rows:
        print("  ".join(f"{v:>16.4g}" if isinstance(v, float) else f"{v!s:>16}" for v in r.values()))
    if "slopes" in data:
        print("fitted slopes:", ", ".join(f"{k} {v:.2f}" if v is not None else f"{k} round-off" for k, v in data["slopes"].items()))
    print(f"wrote {out}/")
    return 0


def scenarios_command(args) -> int:
    from experiments.sim import scenario

    if not scenario.available():
        raise ValueError(f"no built-in scenario found in {scenario.SCENARIO_DIR} (is the package installed whole?)")
    for name in scenario.available():
        print(f"{name:<12} {scenario.SCENARIO_DIR / (name + '.toml')}")
    return 0


def sweeps_command(args) -> int:
    from experiments.studies.sweep import SPEC_DIR, describe_spec, shipped_specs

    if not shipped_specs():
        raise ValueError(f"no shipped sweep specification found in {SPEC_DIR} (is the package installed whole?)")
    for name in shipped_specs():
        print(describe_spec(name))
    print("run one with `visloss sweep NAME` (add --seeds 4 for a first try); its file is in", SPEC_DIR)
    return 0


def estimators_command(args) -> int:
    import estimators
    from estimators.base import order_label

    for name in estimators.names():
        props = estimators.declared_properties(name)  # no backend imported: the list comes at once
        caps = estimators.Capabilities.of(props)
        flags = [k for k in ("batched", "differentiable", "provides_covariance", "learns_depth") if getattr(caps, k)]
        print(f"{name:<10} order={order_label(props):<9} {' '.join(flags)}")
    return 0


LOCAL = {"run": run_command, "study": study_command, "scenarios": scenarios_command, "estimators": estimators_command,
         "sweeps": sweeps_command}


def dispatch(args) -> int:
    names = getattr(args, "estimators", None) or []
    twice = next((n for n in names if names.count(n) > 1), None)
    if twice is not None:  # one name twice would give two rows (or two runs) of one estimator
        raise ValueError(f"--estimators names {twice!r} twice")
    if getattr(args, "out", None) is not None:
        provenance.check_output_folder(Path(args.out))  # before any work
    if args.command in LOCAL:
        return LOCAL[args.command](args)
    return importlib.import_module(COMMANDS[args.command]).main(args)


def main(argv: list[str] | None = None) -> int:
    """The one error boundary: an expected failure (a bad scenario, spec, option or estimator name, an
    unusable ``--out``, a missing file) ends in one line on stderr and exit code 2; Ctrl-C in one line and
    130. ``--debug`` (or ``VISLOSS_DEBUG=1``) shows the traceback instead."""
    _one_line_warnings()
    args = build_parser().parse_args(argv)
    debug = args.debug or os.environ.get("VISLOSS_DEBUG", "") not in ("", "0")
    try:
        return dispatch(args)
    except KeyboardInterrupt:
        if debug:
            traceback.print_exc()
        print("visloss: interrupted", file=sys.stderr)
        return 130
    except (ValueError, OSError) as exc:
        if debug:
            raise
        message = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        print(f"visloss: error: {message}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
