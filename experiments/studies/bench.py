"""Benchmark: time per ``propagate`` for every estimator at n = 9, single and batched.

Side by side in one run, with ``scipy.integrate.solve_ivp`` per period (the
tool a user would otherwise reach for) at rtol = atol = 1e-10, and each
method's accuracy against the geometric ground truth. Run it as
``visloss bench`` or ``python -m experiments.studies.bench``.

Timings are medians of repeated runs; on a shared machine treat them as
orders of magnitude and compare ratios within one run.
"""

from __future__ import annotations

import time

import numpy as np

import estimators
from experiments import provenance
from experiments.studies.cases import random_state, relative_error
from robot import geometric_flow
N_POINTS = 9
DT = 0.05


def run(batch: int = 100_000, seed: int = 0, names: list[str] | None = None) -> list[dict]:
    rng = np.random.default_rng(seed)
    psi = random_state(rng, N_POINTS)
    qdot, theta = np.array([0.3, 0.4, -0.2]), 0.3
    truth = geometric_flow(psi, qdot, theta, DT)
    P = np.array([random_state(rng, N_POINTS) for _ in range(batch)])
    Q = np.column_stack([rng.uniform(-0.5, 0.5, batch), rng.uniform(-1, 1, batch), rng.uniform(-1, 1, batch)])
    TH = rng.uniform(-1.2, 1.2, batch)

    # The registered "scipy" estimator is the solve_ivp rows below, named by method and tolerance.
    contenders = [(name, estimators.create(name)) for name in (names or estimators.names()) if name != "scipy"]
    contenders += [
        ("solve_ivp DOP853 1e-10", estimators.create("scipy", method="DOP853", rtol=1e-10, atol=1e-10)),
        ("solve_ivp RK45 1e-10", estimators.create("scipy", method="RK45", rtol=1e-10, atol=1e-10)),
    ]
    rows = []
    for label, est in contenders:
        single = provenance.median_time(lambda: est.propagate(psi, qdot, theta, DT), repeat=20)
        repeat = max(1, min(2000, int(0.05 / single)))
        single = provenance.median_time(lambda: est.propagate(psi, qdot, theta, DT), repeat=repeat)
        # Slow methods are timed on a smaller batch (stated in the table): per-sample cost is what matters.
        B = batch if single < 20e-6 else min(batch, 2000)
        batched = provenance.median_time(lambda: est.propagate(P[:B], Q[:B], TH[:B], DT), repeat=1, rounds=3) / B
        err = relative_error(est.propagate(psi, qdot, theta, DT), truth)
        rows.append({"estimator": label, "us_single": single * 1e6, "ns_per_sample": batched * 1e9, "B": B,
                     "point_steps_per_s": N_POINTS / batched, "error": err})
    return rows


def report(rows: list[dict]) -> str:
    base = next(r for r in rows if r["estimator"] == "exact")
    ivp = next(r for r in rows if r["estimator"].startswith("solve_ivp DOP853"))
    head = (f"{'estimator':<24} {'single us':>10} {'x exact':>8} {'batched ns/sample':>18} {'B':>7} "
            f"{'point-steps/s':>14} {'x exact':>8} {'error vs truth':>15}")
    lines = [f"n = {N_POINTS} points, dt = {DT} s", head, "-" * len(head)]
    for r in rows:
        lines.append(
            f"{r['estimator']:<24} {r['us_single']:>10.2f} {r['us_single'] / base['us_single']:>8.1f} "
            f"{r['ns_per_sample']:>18.1f} {r['B']:>7d} {r['point_steps_per_s']:>14.3g} "
            f"{r['ns_per_sample'] / base['ns_per_sample']:>8.1f} {r['error']:>15.2e}"
        )
    speedup = ivp["us_single"] / base["us_single"]
    lines += [
        "",
        "targets:",
        f"  exact one propagate <= 10 us:                 {base['us_single']:.2f} us",
        f"  exact batched >= 3e7 point-steps/s:            {base['point_steps_per_s']:.3g}",
        f"  exact >= 100x faster than solve_ivp 1e-10:     {speedup:.0f}x "
        f"(error {base['error']:.1e} vs {ivp['error']:.1e})",
    ]
    return "\n".join(lines)


def batch_sweep(sizes=(1, 10, 100, 1_000, 10_000, 100_000, 1_000_000), seed: int = 0) -> list[dict]:
    """Point-steps per second of ``exact`` (numpy) and ``exact-jax`` against the batch size.

    ``exact-jax`` is timed twice: through the estimator interface (numpy in and out,
    checks included) and as the bare jitted kernel on arrays already in JAX (what a
    JAX program would call). Its first call at each shape compiles: that time is
    reported apart from the steady state.
    """
    from estimators.exact_jax import batched_kernel, jax_modules

    jax, jnp = jax_modules()
    rng = np.random.default_rng(seed)
    exact, ejax = estimators.create("exact"), estimators.create("exact-jax")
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
        t0 = time.perf_counter()
        ejax.propagate(P, Q, TH, DT)
        first = time.perf_counter() - t0
        t_jx = provenance.median_time(lambda: ejax.propagate(P, Q, TH, DT), repeat, rounds)
        with jax.enable_x64(True):
            args = (jnp.asarray(P), jnp.asarray(Q), jnp.asarray(TH), jnp.full(B, DT), (g.Dx, g.Cx, g.Cy, exact.f))
            kernel = batched_kernel()
            jax.block_until_ready(kernel(*args))
            t_k = provenance.median_time(lambda: jax.block_until_ready(kernel(*args)), repeat, rounds)
        rows.append({"B": B, "numpy": B * N_POINTS / t_np, "jax_interface": B * N_POINTS / t_jx,
                     "jax_kernel": B * N_POINTS / t_k, "compile_s": max(first - t_jx, 0.0)})
    return rows


def sweep_report(rows: list[dict]) -> str:
    head = f"{'B':>9} {'exact numpy':>13} {'exact-jax':>13} {'jax kernel':>13} {'jax/numpy':>10} {'compile s':>10}"
    lines = ["point-steps per second, n = 9 (exact-jax: via the interface; kernel: jitted, arrays in JAX)", head, "-" * len(head)]
    for r in rows:
        lines.append(f"{r['B']:>9d} {r['numpy']:>13.3g} {r['jax_interface']:>13.3g} {r['jax_kernel']:>13.3g} "
                     f"{r['jax_interface'] / r['numpy']:>10.2f} {r['compile_s']:>10.3f}")
    return "\n".join(lines)


def main(args) -> int:
    """``visloss bench`` (arguments in :mod:`experiments.cli`)."""
    if args.sweep:
        sizes = (1, 100, 10_000) if args.quick else (1, 10, 100, 1_000, 10_000, 100_000, 1_000_000)
        print(sweep_report(batch_sweep(sizes, seed=args.seed)))
        return 0
    batch = 2000 if args.quick else args.batch
    print(report(run(batch=batch, seed=args.seed, names=args.estimators)))
    return 0
