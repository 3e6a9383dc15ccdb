"""``visloss run SCENARIO --estimator NAME --out DIR``: one closed-loop run, written to disk."""

from __future__ import annotations

from pathlib import Path

from experiments import closed_loop, scenario as scenarios


def summary(m: dict) -> str:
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


def main(args) -> int:
    sc = scenarios.load(args.scenario)
    if args.measurement:
        sc = scenarios.with_fields(sc, measurement=args.measurement)
    out = Path(args.out or f"results/run-{sc.name}-{args.estimator}")
    log = closed_loop.run(sc, args.estimator, seed=args.seed, progress=True)
    m = closed_loop.save_run(log, sc, out)
    if not args.no_figures:
        from experiments.figures import run_figures

        run_figures(log, sc, out)
    if args.frames or args.gif:
        from experiments import frames

        if args.frames:
            frames.frames_figure(sc, log, None, out / "frames")
        if args.gif:
            frames.animate(sc, log, out / "run.gif")
    print(summary(m))
    print(f"wrote {out}/")
    return 0
