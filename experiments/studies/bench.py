"""Benchmark: time per ``propagate`` for every estimator at n = 9, single and batched.

Side by side in one run, with ``scipy.integrate.solve_ivp`` per period (the
tool a user would otherwise reach for) at rtol = atol = 1e-10, and each
method's accuracy against the geometric ground truth. Run it as
``visloss bench``; its other sections (``--sweep``, ``--loop-only``, ``--throughput``) are flags of it.

Timings are medians of repeated runs; on a shared machine treat them as
orders of magnitude and compare ratios within one run.
"""

from __future__ import annotations

import functools
import math
import os
import platform

import numpy as np

import estimators
from experiments import provenance
from experiments.studies import options
from experiments.studies.cases import random_state, relative_error
from robot import geometric_flow
N_POINTS = 9
DT = 0.05


def machine() -> dict:
    """What the timings were taken on: CPU model, cores (all, and those this process may use), versions."""
    model = None
    try:
        with open("/proc/cpuinfo") as fh:
            model = next((line.split(":", 1)[1].strip() for line in fh if line.startswith("model name")), None)
    except OSError:
        pass
    return {"cpu": model or platform.processor() or platform.machine(), "cores": os.cpu_count(),
            "usable_cores": provenance.usable_cores(), **{n: provenance.package_version(n) for n in ("numpy", "jax", "numba")}}


def machine_line(m: dict) -> str:
    versions = ", ".join(f"{k} {m[k] or 'not installed'}" for k in ("numpy", "jax", "numba"))
    return f"machine: {m['cpu']}, {m['cores']} cores ({m['usable_cores']} usable); {versions}"


def batch_for(est, batch: int, slow_batch: int) -> int:
    """The batch an estimator is timed on: ``batch``, or ``min(batch, slow_batch)`` for one that declares
    ``batched = False`` (it loops over samples in Python: per-sample cost does not depend on B). Decided by
    the declared property, never by a timing, so the table's B is the batch that was timed."""
    return batch if est.batched else min(batch, slow_batch)


def run(batch: int = 100_000, seed: int = 0, names: list[str] | None = None, slow_batch: int = 2000,
        on_row=None) -> list[dict]:
    """One row per estimator (``exact`` first: the others' ratios are to it), then the two ``solve_ivp``
    references; ``on_row(row)`` is called as each is measured, so a long bench shows its rows as they come."""
    rng = np.random.default_rng(seed)
    psi = random_state(rng, N_POINTS)
    qdot, theta = np.array([0.3, 0.4, -0.2]), 0.3
    truth = geometric_flow(psi, qdot, theta, DT)
    P = np.array([random_state(rng, N_POINTS) for _ in range(batch)])
    Q = np.column_stack([rng.uniform(-0.5, 0.5, batch), rng.uniform(-1, 1, batch), rng.uniform(-1, 1, batch)])
    TH = rng.uniform(-1.2, 1.2, batch)

    # The registered "scipy" estimator is the solve_ivp rows below, named by method and tolerance.
    chosen = [name for name in (names or estimators.names()) if name != "scipy"]
    chosen.sort(key=lambda name: name != "exact")
    contenders = [(name, estimators.create(name)) for name in chosen]
    contenders += [
        ("solve_ivp DOP853 1e-10", estimators.create("scipy", method="DOP853", rtol=1e-10, atol=1e-10)),
        ("solve_ivp RK45 1e-10", estimators.create("scipy", method="RK45", rtol=1e-10, atol=1e-10)),
    ]
    rows = []
    for label, est in contenders:
        B = batch_for(est, batch, slow_batch)
        # The single step first, before a batch has started a thread pool (numba's OpenMP, XLA's)
        # whose workers could share the cores with the timed thread.
        est.propagate(psi, qdot, theta, DT)  # a compiled single path loads on its first call
        single = provenance.median_time(lambda: est.propagate(psi, qdot, theta, DT), repeat=20)
        repeat = max(1, min(2000, int(0.05 / single)))
        single = provenance.median_time(lambda: est.propagate(psi, qdot, theta, DT), repeat=repeat)
        warm = B if est.batched else 1  # XLA compiles per shape
        est.propagate(P[:warm], Q[:warm], TH[:warm], DT)  # compilation (XLA, numba's cache) is not timed
        times = [provenance.median_time(lambda: est.propagate(P[:B], Q[:B], TH[:B], DT), repeat=1, rounds=1)
                 for _ in range(5 if B >= 10_000 else 3)]
        batched, fastest = float(np.median(times)) / B, min(times) / B
        err = relative_error(est.propagate(psi, qdot, theta, DT), truth)
        rows.append({"estimator": label, "us_single": single * 1e6, "ns_per_sample": batched * 1e9,
                     "ns_per_sample_min": fastest * 1e9, "B": B, "point_steps_per_s": N_POINTS / batched,
                     "error": err})
        if on_row is not None:
            on_row(rows[-1])
    return rows


def report_head(batch: int) -> list[str]:
    """The lines above the table: the machine, what is timed, the column heads."""
    head = (f"{'estimator':<24} {'single us':>10} {'x exact':>8} {'batched ns/sample':>18} {'min':>7} {'B':>7} "
            f"{'point-steps/s':>14} {'x exact':>8} {'error vs truth':>15}")
    return [machine_line(machine()),
            f"n = {N_POINTS} points, dt = {DT} s; batched: median (and min) of timed calls on exactly B samples "
            f"(B = {batch}; estimators declaring batched = False loop in Python and are timed on the B shown)",
            head, "-" * len(head)]


def report_line(r: dict, base: dict | None) -> str:
    """One row of the table; ``base`` is exact's row (its ratios are 1; without it, none are shown)."""
    single = f"{r['us_single'] / base['us_single']:>8.1f}" if base else f"{'':>8}"
    batched = f"{r['ns_per_sample'] / base['ns_per_sample']:>8.2f}" if base else f"{'':>8}"
    return (f"{r['estimator']:<24} {r['us_single']:>10.2f} {single} {r['ns_per_sample']:>18.1f} "
            f"{r['ns_per_sample_min']:>7.1f} {r['B']:>7d} {r['point_steps_per_s']:>14.3g} {batched} {r['error']:>15.2e}")


def report_targets(rows: list[dict]) -> list[str]:
    """The lines under the table: each target of the speed issue against what was measured."""
    base = next(r for r in rows if r["estimator"] == "exact")
    ivp = next(r for r in rows if r["estimator"].startswith("solve_ivp DOP853"))
    speedup = ivp["us_single"] / base["us_single"]
    lines = [
        "",
        "(x exact: time / exact's time, single and batched: below 1 is faster)",
        "targets:",
        f"  exact one propagate <= 4 us:                  {base['us_single']:.2f} us (Python floats)",
        f"  exact batched >= 3e7 point-steps/s:            {base['point_steps_per_s']:.3g}",
        f"  exact >= 100x faster than solve_ivp 1e-10:     {speedup:.0f}x "
        f"(error {base['error']:.1e} vs {ivp['error']:.1e})",
    ]
    fast = next((r for r in rows if r["estimator"] == "exact-numba"), None)
    if fast is not None:
        lines.append(f"  exact-numba one propagate <= 4 us:            {fast['us_single']:.2f} us (compiled), "
                     f"{ivp['us_single'] / fast['us_single']:.0f}x solve_ivp DOP853")
        lines.append(f"  exact-numba batched >= 1e8 and >= 3x exact:    {fast['point_steps_per_s']:.3g} point-steps/s, "
                     f"{base['ns_per_sample'] / fast['ns_per_sample']:.2f}x (B = {fast['B']})")
    return lines


def report(rows: list[dict], batch: int | None = None) -> str:
    base = next(r for r in rows if r["estimator"] == "exact")
    batch = batch or max(r["B"] for r in rows)
    return "\n".join([*report_head(batch), *(report_line(r, base) for r in rows), *report_targets(rows)])


def batch_sweep(sizes=(1, 10, 100, 1_000, 10_000, 100_000, 1_000_000), seed: int = 0, on_row=None) -> list[dict]:
    """Point-steps per second of ``exact`` (numpy), ``exact-numba`` (where installed) and ``exact-jax``
    against the batch size.

    ``exact-jax`` is timed twice: through the estimator interface (numpy in and out,
    checks included) and as the bare jitted kernel on arrays already in JAX (what a
    JAX program would call). Its first call at each shape compiles: that time is
    reported apart from the steady state.
    """
    from estimators.exact_jax import batched_kernel, jax_modules

    jax, jnp = jax_modules()
    rng = np.random.default_rng(seed)
    exact, ejax = estimators.create("exact"), estimators.create("exact-jax")
    fast = estimators.create("exact-numba") if "exact-numba" in estimators.names() else None
    g = exact.geometry
    rows = []
    for B in sizes:
        P = np.array([random_state(rng, N_POINTS) for _ in range(min(B, 1000))])
        P = np.resize(P, (B, 3 * N_POINTS))
        Q = np.column_stack([rng.uniform(-0.5, 0.5, B), rng.uniform(-1, 1, B), rng.uniform(-1, 1, B)])
        TH = rng.uniform(-1.2, 1.2, B)
        rounds = 3 if B >= 100_000 else 5
        repeat = max(1, 20_000 // B)
        t_np = provenance.median_time(lambda: exact.propagate(P, Q, TH, DT), repeat, rounds)
        if fast is not None:
            fast.propagate(P, Q, TH, DT)  # its first call in this process loads the compiled loop
            t_nb = provenance.median_time(lambda: fast.propagate(P, Q, TH, DT), repeat, rounds)
        with provenance.Timer() as took:
            ejax.propagate(P, Q, TH, DT)
        first = took.seconds
        t_jx = provenance.median_time(lambda: ejax.propagate(P, Q, TH, DT), repeat, rounds)
        with jax.enable_x64(True):
            args = (jnp.asarray(P), jnp.asarray(Q), jnp.asarray(TH), jnp.full(B, DT), (g.Dx, g.Cx, g.Cy, exact.f))
            kernel = batched_kernel()
            jax.block_until_ready(kernel(*args))
            t_k = provenance.median_time(lambda: jax.block_until_ready(kernel(*args)), repeat, rounds)
        rows.append({"B": B, "numpy": B * N_POINTS / t_np, "numba": B * N_POINTS / t_nb if fast else math.nan,
                     "jax_interface": B * N_POINTS / t_jx,
                     "jax_kernel": B * N_POINTS / t_k, "compile_s": max(first - t_jx, 0.0)})
        if on_row is not None:
            on_row(rows[-1])
    return rows


def sweep_head() -> list[str]:
    head = (f"{'B':>9} {'exact numpy':>13} {'exact-numba':>13} {'exact-jax':>13} {'jax kernel':>13} {'numba/numpy':>12} "
            f"{'jax/numpy':>10} {'compile s':>10}")
    return [machine_line(machine()),
            "point-steps per second, n = 9 (exact-numba, exact-jax: via the interface; kernel: jitted, arrays in JAX)",
            head, "-" * len(head)]


def sweep_line(r: dict) -> str:
    return (f"{r['B']:>9d} {r['numpy']:>13.3g} {r['numba']:>13.3g} {r['jax_interface']:>13.3g} "
            f"{r['jax_kernel']:>13.3g} {r['numba'] / r['numpy']:>12.2f} {r['jax_interface'] / r['numpy']:>10.2f} "
            f"{r['compile_s']:>10.3f}")


def sweep_report(rows: list[dict]) -> str:
    return "\n".join([*sweep_head(), *map(sweep_line, rows)])


def add_arguments(p) -> None:
    """``visloss bench``'s arguments: the propagate table (and the closed loop) by default, or one section."""
    p.add_argument("--batch", type=options.positive, default=100_000, help="batch size B (default 1e5)")
    p.add_argument("--seed", type=options.count, default=0)
    p.add_argument("--estimators", nargs="+", help="names to time (default: all registered)")
    p.add_argument("--quick", action="store_true", help="B = 2000 (or a short sweep), for a smoke test")
    p.add_argument("--slow-batch", type=options.positive, default=2000,
                   help="batch for estimators declaring batched = False (they loop in Python; default 2000)")
    p.add_argument("--no-loop", action="store_true",
                   help="skip the closed-loop section (whole paper-sim processes against 1000 DOP853 periods, ~15 s)")
    section = p.add_mutually_exclusive_group()  # each a section of its own, instead of the propagate table
    section.add_argument("--sweep", action="store_true", help="exact vs exact-jax point-steps/s for B = 1 .. 1e6")
    section.add_argument("--loop-only", action="store_true",
                         help="only the closed-loop section (experiments.studies.bench_loop), with --process-rounds")
    section.add_argument("--throughput", action="store_true",
                         help="only closed-loop runs per second of `visloss sweep` with 1 and 2 Dask workers, with --runs")
    p.add_argument("--process-rounds", type=options.positive, default=5,
                   help="closed-loop processes the closed-loop section times (default 5)")
    p.add_argument("--runs", type=options.positive, default=48,
                   help="runs of each --throughput measurement (default 48)")


def main(args) -> int:
    """``visloss bench``: one section (``--sweep``, ``--loop-only``, ``--throughput``) or the propagate table
    followed by the closed loop (not with ``--quick`` or ``--no-loop``), each row printed as it is measured."""
    show = functools.partial(print, flush=True)
    if args.sweep:
        sizes = (1, 100, 10_000) if args.quick else (1, 10, 100, 1_000, 10_000, 100_000, 1_000_000)
        for line in sweep_head():
            show(line)
        batch_sweep(sizes, seed=args.seed, on_row=lambda r: show(sweep_line(r)))
        return 0
    if args.loop_only or args.throughput:
        from experiments.studies import bench_loop, bench_sweep

        show(bench_loop.report(bench_loop.run(args.process_rounds)) if args.loop_only
             else bench_sweep.report(bench_sweep.run(args.runs)))
        return 0
    batch = 2000 if args.quick else args.batch
    names = args.estimators
    if names and "exact" not in names:
        names = ["exact", *names]  # every ratio is to exact's row
    for line in report_head(batch):
        show(line)
    measured: list[dict] = []  # exact's row comes first: the base of every ratio

    def on_row(r: dict) -> None:
        measured.append(r)
        show(report_line(r, measured[0]))

    rows = run(batch=batch, seed=args.seed, names=names, slow_batch=args.slow_batch, on_row=on_row)
    for line in report_targets(rows):
        show(line)
    if not (args.quick or args.no_loop):
        from experiments.studies import bench_loop

        show("\nclosed loop: whole `visloss run paper-sim --estimator exact --no-figures` processes, "
             "against one-period DOP853 integrations timed around them (about a minute)")
        show(bench_loop.report(bench_loop.run(args.process_rounds)))
    return 0
