"""The one runner of ``visloss compare`` and ``visloss sweep``: jobs run in this process, in a pool of spawned
processes or on Dask, and one integrity scheme for the results they store.

Integrity: a stored result is reused only when its check passes, and is otherwise recomputed; one that is
there but fails its check (missing files, an altered checksum) is named (:func:`split_stored`). The checks
are SHA-256 digests: of a run's files for compare (:func:`file_checksums`, :func:`check_files`), of a cell's
rows for sweep (:mod:`experiments.studies.sweep_cells`).

Execution (:func:`execute`): each job's result depends on the job alone, so where it runs does not change
its numbers. A pool's workers end themselves when the process that started them is gone, and Dask retries
the task of a worker that died.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator, Sequence

from experiments import provenance

#: Where :func:`execute` runs its tasks.
BACKENDS = ("inline", "pool", "dask")
#: How often Dask reruns a task whose worker died or raised, before the error reaches the caller.
DASK_RETRIES = 3


# --- integrity: reuse what verifies, recompute the rest ----------------------------------------------------

def file_checksums(folder: Path, files: Sequence[str]) -> dict[str, str]:
    """SHA-256 of each of ``files`` in ``folder`` (what a stored result keeps of itself)."""
    return {file: provenance.file_sha256(Path(folder) / file) for file in files}


def check_files(folder: Path, expected: dict[str, str]) -> str | None:
    """Why the files of ``folder`` cannot be trusted, or ``None`` when each file ``expected`` names matches
    the SHA-256 it keeps of it."""
    for file, kept in expected.items():
        try:
            digest = provenance.file_sha256(Path(folder) / file)
        except OSError:
            return f"{file} is missing"
        if digest != kept:
            return f"{file} does not match its checksum (altered or damaged)"
    return None


@dataclass
class Stored:
    """What :func:`split_stored` found: ``reused`` (index, stored value), ``todo`` (indices to compute) and,
    among those, ``damaged`` (index, why): stored but failing its check."""

    reused: list[tuple[int, Any]] = field(default_factory=list)
    todo: list[int] = field(default_factory=list)
    damaged: list[tuple[int, str]] = field(default_factory=list)


def split_stored(jobs: Sequence, check: Callable[[Any], tuple[Any, str | None]]) -> Stored:
    """Sort ``jobs`` by what is stored of them. ``check(job)`` gives ``(value, None)`` for a result that can
    be reused, ``(None, None)`` for nothing stored (or another configuration's: a silent rerun) and
    ``(None, why)`` for a stored result that fails its check (a rerun that is said)."""
    found = Stored()
    for i, job in enumerate(jobs):
        value, why = check(job)
        if value is None:
            found.todo.append(i)
            if why is not None:
                found.damaged.append((i, why))
        else:
            found.reused.append((i, value))
    return found


# --- execution ---------------------------------------------------------------------------------------------

def pool_size(workers: int | None, new_runs: int) -> int:
    """How many processes run ``new_runs`` jobs: ``workers`` if given (1: in this process), else one per core
    but at least two jobs per process (each pays ~1 s of imports), and 1 (in this process) below that."""
    if workers is not None:
        return max(1, min(workers, new_runs))
    n = min(provenance.usable_cores(), new_runs // 2)
    return n if n >= 2 else 1


def dask_workers(workers: int | None) -> int:
    """The workers of a LocalCluster made for a run: ``workers``, else one per core."""
    return workers or os.cpu_count() or 1


def progress_bar(total: int, desc: str, unit: str, enabled: bool = True):
    """A tqdm bar on stderr, or ``None`` when not ``enabled``."""
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit=unit)


def _worker_start(parent: int) -> None:
    """A pool worker's set-up: Ctrl-C is the parent's (it writes what it has and stops the pool), and the
    worker ends itself once ``parent`` is gone. A parent killed outright (SIGKILL, the OOM killer) cannot
    terminate its pool, and an orphan would finish its jobs on cores nobody asked for."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    threading.Thread(target=_end_with_parent, args=(parent,), name="visloss-watchdog", daemon=True).start()


def _end_with_parent(parent: int, every_s: float = 0.5) -> None:
    while os.getppid() == parent:
        time.sleep(every_s)
    os._exit(1)


class ProcessPool:
    """A pool of spawned processes, started on first use and shared by what a command runs in it. Leaving the
    block closes it, or terminates it if the block was interrupted (a job under way stops)."""

    def __init__(self):
        self.pool = None

    def start(self, n: int):
        if self.pool is None:
            self.pool = multiprocessing.get_context("spawn").Pool(n, initializer=_worker_start, initargs=(os.getpid(),))
        return self.pool

    def map(self, fn, items) -> list:
        """``fn`` over ``items`` in the pool if it was started, else here."""
        return self.pool.map(fn, items) if self.pool is not None else [fn(x) for x in items]

    def __enter__(self):
        return self

    def __exit__(self, kind, *_):
        if self.pool is not None:
            if kind is None:
                self.pool.close()
            self.pool.terminate()
            self.pool.join()


def _indexed(item: tuple) -> tuple[int, Any]:
    fn, i, args = item
    return i, fn(*args)


def execute(fn: Callable, tasks: Sequence[tuple], backend: str = "inline", *, workers: int | None = None,
            pool: ProcessPool | None = None, client=None, scheduler: str | None = None,
            keys: Sequence[str] | None = None) -> Iterator[tuple[int, Any]]:
    """Yield ``(index, fn(*tasks[index]))`` for every task as it finishes.

    ``backend``: ``"inline"`` (in order, in this process); ``"pool"`` (``workers`` spawned processes of
    ``pool``, or of a pool made and closed here); ``"dask"`` (``client``, left open; else a client of
    ``scheduler``, else of a LocalCluster of :func:`dask_workers` processes of one thread, both closed after;
    each task named by ``keys[index]`` and retried :data:`DASK_RETRIES` times).
    """
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
    if backend == "inline":
        for i, args in enumerate(tasks):
            yield i, fn(*args)
    elif backend == "pool":
        yield from _in_pool(fn, tasks, workers, pool)
    else:
        yield from _on_dask(fn, tasks, workers, client, scheduler, keys)


def _in_pool(fn, tasks, workers, pool):
    items = [(fn, i, args) for i, args in enumerate(tasks)]
    n = workers or pool_size(None, len(items))
    if pool is None:
        with ProcessPool() as own:
            yield from own.start(n).imap_unordered(_indexed, items)
        return
    yield from pool.start(n).imap_unordered(_indexed, items)


def _on_dask(fn, tasks, workers, client, scheduler, keys):
    from dask.distributed import Client, LocalCluster, as_completed

    own_cluster = own_client = None
    if client is None and tasks:
        if scheduler:
            client = own_client = Client(scheduler)
        else:
            own_cluster = LocalCluster(n_workers=dask_workers(workers), threads_per_worker=1, processes=True,
                                       dashboard_address=None)
            client = own_client = Client(own_cluster)
    try:
        futures = [client.submit(fn, *args, key=None if keys is None else keys[i], retries=DASK_RETRIES)
                   for i, args in enumerate(tasks)]
        index = {f.key: i for i, f in enumerate(futures)}
        for fut in as_completed(futures):
            yield index[fut.key], fut.result()
    finally:
        if own_client is not None:  # a client made here, for a LocalCluster or a scheduler's address
            own_client.close()
        if own_cluster is not None:
            own_cluster.close()
