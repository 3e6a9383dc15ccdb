"""``visloss validate``: every estimator against two independent references.

References: ``scipy.integrate.solve_ivp`` (DOP853, rtol = atol = 1e-12) on
eq. (4)-(5), and the geometric ground truth of :func:`robot.geometric_flow`
(exact robot motion and re-projection, which never uses eq. (4)). For each
estimator: the largest relative error over seeded random and singular
cases, the convergence order fitted from error vs substeps, and the time
per ``propagate``. Exits non-zero if ``exact`` is off by more than 1e-9.
"""

from __future__ import annotations

from dataclasses import dataclass, asdict
from pathlib import Path

import numpy as np

import estimators
from experiments import provenance
from experiments.studies import options
from experiments.studies.cases import Case, random_cases, random_state, relative_error, singular_cases
from robot import geometric_flow
EXACT_TOLERANCE = 1e-9
_ORDER_REFINEMENTS = (1, 2, 4, 8, 16)


@dataclass
class ValidationRow:
    estimator: str
    max_error_vs_solve_ivp: float
    max_error_vs_geometric: float
    worst_case: str
    singular_max_error: float
    fitted_order: float | None
    declared_order: str
    us_per_step: float


def fitted_order(name: str, seed: int = 0) -> tuple[float | None, list[tuple[int, float]]]:
    """Slope of log(error) vs log(step), substeps = default x (1..16) on a long period, for schemes that have them.

    The period (0.5 s at up to 1 rad/s) is long enough that a 16-step RK4
    still sits above round-off; points at round-off (< 1e-13) are left out.
    """
    probe = estimators.create(name)
    if not hasattr(probe, "substeps"):
        return None, []
    rng = np.random.default_rng(seed)
    psi, qdot, theta, dt = random_state(rng, 9), np.array([0.5, 0.8, -0.6]), 0.4, 0.5
    truth = geometric_flow(psi, qdot, theta, dt)
    points = []
    for m in (probe.substeps * k for k in _ORDER_REFINEMENTS):
        err = relative_error(estimators.create(name, substeps=m).propagate(psi, qdot, theta, dt), truth)
        points.append((m, err))
    usable = [(m, e) for m, e in points if e > 1e-13]
    if len(usable) < 2:
        return None, points
    slope = np.polyfit(np.log([1.0 / m for m, _ in usable]), np.log([e for _, e in usable]), 1)[0]
    return float(slope), points


def time_per_step(est, case: Case, repeat: int = 200) -> float:
    """Median microseconds per one-sample ``propagate`` (5 batches of ``repeat`` calls)."""
    return 1e6 * provenance.median_time(lambda: est.propagate(case.psi, case.qdot, case.theta, case.dt), repeat)


def validate(names: list[str], count: int, seed: int, progress: bool = True) -> tuple[list[ValidationRow], dict]:
    cases = random_cases(seed, count) + singular_cases(seed + 1)
    reference = estimators.create("scipy", rtol=1e-12, atol=1e-12)
    ref_ivp = [reference.propagate(c.psi, c.qdot, c.theta, c.dt) for c in cases]
    ref_geo = [geometric_flow(c.psi, c.qdot, c.theta, c.dt) for c in cases]
    rows, orders = [], {}
    iterator = names
    if progress:
        from tqdm import tqdm

        iterator = tqdm(names, desc="validate", unit="estimator", leave=False)
    for name in iterator:
        est = estimators.create(name)
        e_ivp, e_geo, e_sing, worst, worst_err = 0.0, 0.0, 0.0, "", -1.0
        for case, r_ivp, r_geo in zip(cases, ref_ivp, ref_geo):
            out = est.propagate(case.psi, case.qdot, case.theta, case.dt)
            a, b = relative_error(out, r_ivp), relative_error(out, r_geo)
            e_ivp, e_geo = max(e_ivp, a), max(e_geo, b)
            if not case.label.startswith("random"):
                e_sing = max(e_sing, a, b)
            if max(a, b) > worst_err:
                worst, worst_err = case.label, max(a, b)
        order, points = fitted_order(name)
        orders[name] = points
        repeat = 20 if name in ("scipy", "casadi") else 200
        rows.append(
            ValidationRow(name, e_ivp, e_geo, worst, e_sing, order, est.order_label(), time_per_step(est, cases[0], repeat))
        )
    return rows, orders


def format_table(rows: list[ValidationRow]) -> str:
    head = f"{'estimator':<10} {'vs solve_ivp':>13} {'vs geometric':>13} {'singular':>10} {'order':>7} {'declared':>8} {'us/step':>9}  worst case"
    lines = [head, "-" * len(head)]
    for r in rows:
        order = "-" if r.fitted_order is None else f"{r.fitted_order:.2f}"
        declared = r.declared_order
        lines.append(
            f"{r.estimator:<10} {r.max_error_vs_solve_ivp:>13.2e} {r.max_error_vs_geometric:>13.2e} "
            f"{r.singular_max_error:>10.2e} {order:>7} {declared:>8} {r.us_per_step:>9.1f}  {r.worst_case}"
        )
    return "\n".join(lines)


def write_results(rows: list[ValidationRow], orders: dict, out: Path, config: dict) -> list[Path]:
    from experiments.plots.studies import validate_figures
    from experiments.plots.style import save_figure

    out.mkdir(parents=True, exist_ok=True)
    paths = [out / "validate.json", out / "validate.csv"]
    provenance.write_json(paths[0], {"config": config, "rows": [asdict(r) for r in rows], "convergence": orders})
    keys = list(asdict(rows[0]))
    lines = [",".join(keys)] + [",".join(str(asdict(r)[k]) for k in keys) for r in rows]
    paths[1].write_text("\n".join(lines) + "\n")

    for stem, fig in validate_figures(orders).items():
        paths += save_figure(fig, out, stem)
    return paths


def add_arguments(p) -> None:
    """``visloss validate``'s arguments."""
    p.add_argument("--cases", type=options.positive, default=None,
                   help="number of seeded random cases (default 200, 10 with --quick)")
    p.add_argument("--seed", type=options.count, default=0, help="seed of the random cases (default 0)")
    p.add_argument("--out", default="results/validate", help="folder for validate.json/csv and figures")
    p.add_argument("--estimators", nargs="+", help="names to validate (default: all registered)")
    p.add_argument("--quick", action="store_true", help="10 random cases unless --cases says otherwise, for a smoke test")
    options.add_no_progress(p)


def main(args) -> int:
    names = args.estimators or estimators.names()
    count = args.cases if args.cases is not None else (10 if args.quick else 200)
    rows, orders = validate(names, count, args.seed, progress=not args.no_progress)
    print(format_table(rows))
    config = {"cases": count, "seed": args.seed, "estimators": names, "tolerance_exact": EXACT_TOLERANCE}
    paths = write_results(rows, orders, Path(args.out), config)
    print(f"\nwrote {', '.join(str(p) for p in paths)}")
    exact = [r for r in rows if r.estimator == "exact"]
    if exact:
        err = max(exact[0].max_error_vs_solve_ivp, exact[0].max_error_vs_geometric)
        if err > EXACT_TOLERANCE:
            print(f"FAIL: exact is off by {err:.3e} > {EXACT_TOLERANCE:.0e}")
            return 1
        print(f"OK: exact within {err:.2e} of both references (tolerance {EXACT_TOLERANCE:.0e})")
    return 0
