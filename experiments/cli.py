"""The ``visloss`` command line."""

from __future__ import annotations

import argparse
import importlib
import sys


def build_parser() -> argparse.ArgumentParser:
    from experiments import bench_estimators

    parser = argparse.ArgumentParser(prog="visloss", description="Visual features under total image loss (Folio & Cadenat, IROS 2008).")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("validate", help="every estimator against solve_ivp and the geometric ground truth")
    p.add_argument("--cases", type=int, default=200, help="number of seeded random cases (default 200)")
    p.add_argument("--seed", type=int, default=0, help="seed of the random cases (default 0)")
    p.add_argument("--out", default="results/validate", help="folder for validate.json/csv and figures")
    p.add_argument("--estimators", nargs="+", help="names to validate (default: all registered)")
    p.add_argument("--quick", action="store_true", help="10 random cases, for a smoke test")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")

    p = sub.add_parser("bench", help="time per propagate, single and batched, next to solve_ivp")
    bench_estimators.add_arguments(p)

    sub.add_parser("estimators", help="list the registered estimators and their properties")

    p = sub.add_parser("run", help="one closed-loop run of a scenario: log, metrics.json and figures")
    p.add_argument("scenario", help="a built-in scenario name (see `visloss scenarios`) or a TOML file")
    p.add_argument("--estimator", default="exact", help="registered estimator name (default exact)")
    p.add_argument("--out", default=None, help="output folder (default results/run-<scenario>-<estimator>)")
    p.add_argument("--seed", type=int, default=None, help="override the scenario's seed")
    p.add_argument("--measurement", choices=["geometric", "image"], default=None,
                   help="exact projections, or rendered images through the pipeline of Fig. 5 (default: the scenario's)")
    p.add_argument("--no-figures", action="store_true", help="skip the figures")
    p.add_argument("--frames", action="store_true", help="also draw rendered frames with the detections (frames.png/pdf)")
    p.add_argument("--gif", action="store_true", help="also write an animated GIF of the rendered run (run.gif)")

    sub.add_parser("scenarios", help="list the built-in scenarios")

    p = sub.add_parser("compare", help="every estimator in every scenario: summary tables, logs, figures, manifest")
    p.add_argument("--out", default="results/compare", help="results folder (default results/compare)")
    p.add_argument("--scenario", action="append", metavar="NAME_OR_PATH",
                   help="a built-in scenario or a TOML file; repeat for several (default: paper-sim and exp-like)")
    p.add_argument("--estimators", nargs="+", help="names to compare (default: every registered estimator)")
    p.add_argument("--seed", type=int, default=None, help="override every scenario's seed")
    p.add_argument("--quick", action="store_true", help=f"at most {600} steps per run (what CI runs)")
    p.add_argument("--measurement", choices=["geometric", "image"], default=None,
                   help="override every scenario's measurement (image: rendered frames through the pipeline)")
    p.add_argument("--replay", metavar="MANIFEST", help="rerun exactly what a manifest.json describes")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")

    p = sub.add_parser("sweep", help="a Monte Carlo campaign on Dask (`visloss sweep SPEC.toml`, `visloss sweep report DIR`)")
    p.add_argument("args", nargs="+", metavar="SPEC.toml | report DIR")
    p.add_argument("--out", default=None, help="sweep folder (default results/sweep-<name>)")
    p.add_argument("--scheduler", default=None, help="address of an existing Dask scheduler (default: a LocalCluster)")
    p.add_argument("--workers", type=int, default=None, help="LocalCluster workers (default: one per core)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")

    p = sub.add_parser("sensitivity", help="first-order ranking of the error sources of a scenario's loss (JAX)")
    p.add_argument("--scenario", default="exp-like", help="built-in name or TOML file (default exp-like)")
    p.add_argument("--out", default=None, help="output folder (default results/sensitivity-<scenario>)")
    p.add_argument("--quick", action="store_true", help="a 100-step window instead of 300")

    p = sub.add_parser("study", help="a study of the reconstruction: ts, duration, sources or depth (data + figure)")
    p.add_argument("study", choices=["ts", "duration", "sources", "depth"])
    p.add_argument("--out", default=None, help="output folder (default results/study-<name>)")
    p.add_argument("--estimators", nargs="+", help="names to study (default: every registered estimator)")
    p.add_argument("--quick", action="store_true", help="a reduced size (what CI runs)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return parser


#: command -> module whose ``main(args)`` runs it (imported only when used: JAX, Dask, CasADi are slow to import)
COMMANDS = {
    "validate": "experiments.validate",
    "bench": "experiments.bench_estimators",
    "sweep": "experiments.sweep",
    "sensitivity": "experiments.sensitivity",
    "study": "experiments.studies",
    "compare": "experiments.compare",
    "run": "experiments.run_cli",
}


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.command in COMMANDS:
        return importlib.import_module(COMMANDS[args.command]).main(args)
    if args.command == "scenarios":
        from experiments import scenario

        for name in scenario.available():
            print(f"{name:<12} {scenario.SCENARIO_DIR / (name + '.toml')}")
        return 0
    if args.command == "estimators":
        import estimators
        from estimators.base import order_label

        for name in estimators.names():
            props = estimators.spec(name).properties
            flags = [k for k in ("batched", "differentiable", "provides_covariance", "learns_depth") if props[k]]
            print(f"{name:<10} order={order_label(props):<9} {' '.join(flags)}")
        return 0
    return 2


if __name__ == "__main__":
    sys.exit(main())
