"""The throughput section of ``visloss bench`` (``visloss bench --throughput [--runs N]``): closed-loop runs per
second of ``visloss sweep`` with 1 and 2 workers, and the parallel efficiency.

Each measurement is a fresh sweep folder (nothing to resume) on a fresh LocalCluster; cluster start-up and
a warm-up run on each worker (its imports) are timed apart. Run it on an otherwise idle machine.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

from experiments import provenance
from experiments.studies import sweep


def spec(runs: int) -> dict:
    return {"name": "bench", "scenario": "paper-sim", "estimators": ["exact"], "seeds": runs, "runs_per_task": 2,
            "max_steps": 400}


def measure(workers: int, runs: int) -> dict:
    from dask.distributed import Client, LocalCluster

    with provenance.Timer() as startup:
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None)
        client = Client(cluster)
        # Warm every worker with one short run: its first task otherwise pays ~1 s of imports.
        warm = sweep.plan({**spec(1), "max_steps": 5})[0]
        for address in client.scheduler_info()["workers"]:
            client.submit(sweep.run_cell, warm.scenario, warm.estimator, warm.seeds, (), "warm", workers=[address],
                          pure=False).result()
    try:
        with tempfile.TemporaryDirectory() as tmp:
            stats = sweep.run_sweep(spec(runs), Path(tmp), client=client, progress=False)
    finally:
        client.close()
        cluster.close()
    return {"workers": workers, "runs": stats.runs, "seconds": stats.seconds, "runs_per_s": stats.runs_per_second,
            "startup_s": startup.seconds}


def run(runs: int = 48) -> list[dict]:
    """One measurement with 1 worker, one with 2."""
    return [measure(w, runs) for w in (1, 2)]


def report(rows: list[dict]) -> str:
    lines = [f"{r['workers']} worker(s): {r['runs']} runs in {r['seconds']:.2f} s = {r['runs_per_s']:.2f} runs/s "
             f"(cluster start-up and warm-up {r['startup_s']:.2f} s, not counted)" for r in rows]
    lines.append(f"speed-up with 2 workers: {rows[1]['runs_per_s'] / rows[0]['runs_per_s']:.2f}x")
    return "\n".join(lines)
