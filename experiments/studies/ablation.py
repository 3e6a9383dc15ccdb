"""``visloss study ablation``: what each of the paper's mechanisms buys (Sec. IV-A).

The paper's module executes a task "with or without taking into account the
occlusion and/or collision phenomena". Both built-in scenarios are run with
the ``exact`` estimator four ways: the full controller; without collision
avoidance (``control.avoid_collisions = false``: ``mu_coll`` stays 0, eq. (14)
is pure visual servoing); without occlusion handling
(``control.handle_occlusions = false``: ``mu_occ`` stays 0 and a lost image
leaves the last measured features, no reconstruction by eq. (6)); and without
either. Writes ``ablation.json``, ``ablation.csv`` (one row per scenario x
variant) and ``ablation.png``/``.pdf`` (the paths, one panel per scenario).
"""

from __future__ import annotations

from pathlib import Path

from experiments.sim import closed_loop, overrides, scenario as scenarios
from experiments.sim.metrics import run_metrics
from experiments.studies._output import progress, write_study

#: name -> the ``--set`` overrides that make the variant
VARIANTS = {
    "full controller": [],
    "no collision avoidance": ["control.avoid_collisions=false"],
    "no occlusion handling": ["control.handle_occlusions=false"],
    "neither": ["control.avoid_collisions=false", "control.handle_occlusions=false"],
}
SCENARIOS = ("paper-sim", "exp-like")
KEYS = ("success", "collided", "aborted", "steps", "min_clearance_m", "final_feature_error_px")


def ablation_rows(names: tuple[str, ...], quick: bool, show: bool) -> tuple[list[dict], dict]:
    """One run per scenario x variant: the rows, and ``{scenario: (Scenario, {variant: log})}`` for the figure."""
    rows, runs = [], {}
    cases = [(s, v) for s in names for v in VARIANTS]
    for name, variant in progress(cases, "ablation", show):
        base = scenarios.load(name).source
        sc = overrides.apply(base, VARIANTS[variant] + ([f"max_steps={min(base['max_steps'], 600)}"] if quick else []))
        log = closed_loop.run(sc, "exact")
        m = run_metrics(log, sc)
        windows = m["loss_windows"]
        rows.append({"scenario": name, "variant": variant, **{k: m[k] for k in KEYS},
                     "max_s_error_px": max((w["max_s_error_px"] for w in windows), default=None)})
        runs.setdefault(name, (scenarios.from_dict(base), {}))[1][variant] = log
    return rows, runs


def ablation_study(out: Path, quick: bool = False, show: bool = True) -> dict:
    """Run the variants (quick: at most 600 steps a run) and write the study's files."""
    from experiments.plots.studies import ablation_figure

    rows, runs = ablation_rows(SCENARIOS, quick, show)
    data = {"rows": rows, "variants": VARIANTS, "estimator": "exact", "quick": quick}
    write_study(out, "ablation", data, rows, ablation_figure(runs, rows))
    return data
