"""The ``visloss`` command line: one dispatch table (:data:`COMMANDS`) of the commands, each declared by its
module (``add_arguments(parser)`` and ``main(args)``), and the ``run``, ``study``, ``scenarios``, ``sweeps``,
``estimators`` and ``platforms`` commands themselves."""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import traceback
from dataclasses import dataclass
from pathlib import Path

from experiments import provenance
from experiments.studies import options
from experiments.studies.options import count, positive

__all__ = ["COMMANDS", "Command", "STUDIES", "build_parser", "count", "dispatch", "main", "positive", "run_summary"]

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


@dataclass(frozen=True)
class Command:
    """One ``visloss`` command: its help line, and the module (imported only when the command is used: JAX,
    Dask and CasADi are slow to import) whose ``arguments(parser)`` declares its arguments and whose
    ``entry(args)`` runs it. ``arguments=None``: a command without arguments."""

    help: str
    module: str = "experiments.cli"
    arguments: str | None = "add_arguments"
    entry: str = "main"

    def declare(self, parser: argparse.ArgumentParser) -> None:
        if self.arguments is not None:
            getattr(importlib.import_module(self.module), self.arguments)(parser)

    def run(self, args: argparse.Namespace) -> int:
        return getattr(importlib.import_module(self.module), self.entry)(args)


#: The one dispatch table: command -> :class:`Command`, in the order ``visloss --help`` lists them.
COMMANDS = {
    "validate": Command("every estimator against solve_ivp and the geometric ground truth",
                        "experiments.studies.validate"),
    "bench": Command("time per propagate, single and batched, next to solve_ivp; the closed loop; sweep throughput",
                     "experiments.studies.bench"),
    "estimators": Command("list the registered estimators and their properties", arguments=None,
                          entry="estimators_command"),
    "run": Command("one closed-loop run of a scenario: log, metrics.json and figures", arguments="run_arguments",
                   entry="run_command"),
    "platforms": Command("list the registered platforms: inputs, configuration, closed forms by feature",
                         arguments=None, entry="platforms_command"),
    "scenarios": Command("list the built-in scenarios", arguments=None, entry="scenarios_command"),
    "sweeps": Command("list the shipped sweep specifications (`visloss sweep NAME` runs one)", arguments=None,
                      entry="sweeps_command"),
    "compare": Command("every estimator in every scenario: summary tables, logs, figures, manifest",
                       "experiments.studies.compare"),
    "sweep": Command("a Monte Carlo campaign on Dask (`visloss sweep SPEC.toml`, `visloss sweep report DIR`)",
                     "experiments.studies.sweep"),
    "sensitivity": Command("first-order ranking of the error sources of a scenario's loss (JAX)",
                           "experiments.studies.sensitivity"),
    "study": Command("a study: ts, duration, sources, depth (the reconstruction), switching (Sec. IV-B's claim) or "
                     "ablation (each mechanism off); data + figure", arguments="study_arguments", entry="study_command"),
    "export": Command("a run's log as a ROS 2 bag (sqlite3 or MCAP), a ROS 1 bag, CSV or Parquet",
                      "experiments.logs.export"),
    "replay": Command("every estimator on a recorded log, through masking windows where it saw the image",
                      "experiments.logs.replay"),
}


@dataclass(frozen=True)
class Study:
    """One ``visloss study NAME``: ``module.function(out, **keywords)``, ``takes`` naming which of ``names``
    (``--estimators``; a study without it runs its own), ``quick``, ``progress`` and ``show`` it accepts."""

    module: str
    function: str
    takes: tuple[str, ...]

    def run(self, out: Path, args: argparse.Namespace) -> dict:
        given = {"names": args.estimators, "quick": args.quick, "progress": not args.no_progress,
                 "show": not args.no_progress}
        return getattr(importlib.import_module(self.module), self.function)(out, **{k: given[k] for k in self.takes})


#: ``visloss study NAME`` -> :class:`Study`
STUDIES = {
    "ts": Study("experiments.studies.reconstruction", "ts_study", ("names", "quick", "progress")),
    "duration": Study("experiments.studies.reconstruction", "duration_study", ("names", "quick", "progress")),
    "sources": Study("experiments.studies.reconstruction", "sources_study", ("names", "quick", "progress")),
    "depth": Study("experiments.studies.depth", "depth_study", ("quick",)),
    "switching": Study("experiments.studies.switching", "switching_study", ("quick", "show")),
    "ablation": Study("experiments.studies.ablation", "ablation_study", ("quick", "show")),
}


def run_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", help="a built-in scenario name (see `visloss scenarios`) or a TOML file")
    p.add_argument("--estimator", default="exact", help="registered estimator name (default exact)")
    p.add_argument("--out", default=None, help="output folder (default results/run-<scenario>-<estimator>)")
    p.add_argument("--seed", type=options.count, default=None, help="override the scenario's seed")
    p.add_argument("--measurement", choices=["geometric", "image"], default=None,
                   help="exact projections, or rendered images through the pipeline of Fig. 5 (default: the scenario's)")
    options.add_set(p)
    p.add_argument("--no-figures", action="store_true", help="skip the figures")
    p.add_argument("--frames", action="store_true", help="also draw rendered frames with the detections (frames.png/pdf)")
    p.add_argument("--gif", action="store_true", help="also write an animated GIF of the rendered run (run.gif)")
    options.add_no_progress(p)


def study_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("study", choices=list(STUDIES))
    p.add_argument("--out", default=None, help="output folder (default results/study-<name>)")
    p.add_argument("--estimators", nargs="+", help="names to study in ts, duration and sources (default: every registered "
                                                   "estimator; the other studies run their own)")
    p.add_argument("--quick", action="store_true", help="a reduced size (what CI runs)")
    options.add_no_progress(p)


def _chosen(argv: list[str]) -> str | None:
    """The command ``argv`` names (its first word that is not an option), if it is one."""
    word = next((w for w in argv if not w.startswith("-")), None)
    return word if word in COMMANDS else None


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    """The parser of every command (``argv`` given: only the arguments of the command it names are declared,
    so only that command's module is imported)."""
    parser = argparse.ArgumentParser(prog="visloss", description="Visual features under total image loss (Folio & Cadenat, IROS 2008).")
    parser.add_argument("--debug", action="store_true",
                        help="show the Python traceback of an error (also VISLOSS_DEBUG=1)")
    sub = parser.add_subparsers(dest="command", required=True)
    chosen = None if argv is None else _chosen(argv)
    for name, command in COMMANDS.items():
        p = sub.add_parser(name, help=command.help)
        if chosen is None or chosen == name:
            command.declare(p)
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
    study = STUDIES[args.study]
    if args.estimators and "names" not in study.takes:
        raise ValueError(f"study {args.study} runs its own estimators (the docs' table of studies): --estimators is "
                         "for the ts, duration and sources studies")
    out = provenance.check_output_folder(Path(args.out or f"results/study-{args.study}"))
    data = study.run(out, args)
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


def platforms_command(args) -> int:
    """``visloss platforms``: each registered platform's inputs (with units), configuration and, for each feature,
    its closed form (``eq6``, ``rigid``) or ``none`` (a Runge-Kutta scheme or ``scipy`` is then the reference);
    read from the classes, so the arm is listed without the Robotics Toolbox."""
    from estimators.platform_flows import closed_form_kind, has_closed_form
    from robot import features, platforms

    for name in platforms.names():
        info, factory = platforms.describe(name), platforms.get(name)
        forms = []
        for feature, kind in features.FEATURES.items():
            form = closed_form_kind(factory, kind) if isinstance(factory, type) else (
                "yes" if has_closed_form(factory, feature) else None)
            forms.append(f"{feature}={form or 'none'}")
        print(f"{name:<12} inputs: {', '.join(info['inputs'])}")
        print(f"{'':<12} configuration: {', '.join(info['configuration']) or '(none)'}")
        print(f"{'':<12} closed form: {' '.join(forms)}")
    print("build one's estimator with estimators.create('rk4', platform=NAME, features='points')")
    return 0


def dispatch(args: argparse.Namespace) -> int:
    """The checks every command shares, before any work (the options present are the command's own), then
    the command's entry."""
    given = vars(args)
    names = given.get("estimators") or []
    twice = next((n for n in names if names.count(n) > 1), None)
    if twice is not None:  # one name twice would give two rows (or two runs) of one estimator
        raise ValueError(f"--estimators names {twice!r} twice")
    if given.get("out") is not None:
        provenance.check_output_folder(Path(args.out))
    return COMMANDS[args.command].run(args)


def main(argv: list[str] | None = None) -> int:
    """The one error boundary: an expected failure (a bad scenario, spec, option or estimator name, an
    unusable ``--out``, a missing file) ends in one line on stderr and exit code 2; Ctrl-C in one line and
    130. ``--debug`` (or ``VISLOSS_DEBUG=1``) shows the traceback instead."""
    _one_line_warnings()
    argv = sys.argv[1:] if argv is None else list(argv)
    args = build_parser(argv).parse_args(argv)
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
