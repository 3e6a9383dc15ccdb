"""Where a result comes from, written beside it: versions, git state, strict JSON, manifests, one timer.

Every command that writes results goes through this module, so every JSON
file the toolkit writes is strict JSON (RFC 8259): a non-finite float (an
infinite clearance when there is no obstacle, a NaN error when there is no
loss) is written as ``null``, never as ``Infinity`` or ``NaN``, and numpy
scalars and arrays become numbers and lists.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import math
import os
import platform
import subprocess
import sys
import tempfile
import time
from importlib import metadata
from pathlib import Path
from typing import Any, Callable

#: Distributions whose versions a manifest records.
PACKAGES = ("numpy", "scipy", "casadi", "filterpy", "jax", "matplotlib", "tqdm", "dask", "pandas", "visloss")


def git_state() -> dict:
    """Commit and dirtiness of the checkout the package runs from (``None`` outside git)."""
    root = Path(__file__).resolve().parent.parent
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True,
                                check=True).stdout.strip()
        dirty = bool(subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root,
                                    capture_output=True, text=True, check=True).stdout.strip())
        return {"commit": commit, "dirty": dirty}
    except (OSError, subprocess.CalledProcessError):
        return {"commit": None, "dirty": None}


@functools.lru_cache(maxsize=1)
def source_sha256() -> str:
    """SHA-256 of the package's Python source (the four packages' ``.py`` files, by path and content)."""
    root = Path(__file__).resolve().parent.parent
    digest = hashlib.sha256()
    for pkg in ("robot", "estimators", "control", "experiments"):
        for path in sorted((root / pkg).rglob("*.py")):
            digest.update(str(path.relative_to(root)).encode() + b"\0" + path.read_bytes() + b"\0")
    return digest.hexdigest()


def file_sha256(path: Path) -> str:
    """SHA-256 of a file's bytes (what a stored result's checksum is)."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def code_state() -> dict:
    """The code a result was computed with: visloss's version, the git commit and dirtiness, the source hash."""
    return {"visloss": package_version("visloss"), **git_state(), "source_sha256": source_sha256()}


def package_version(name: str) -> str | None:
    """The installed version of distribution ``name``, ``None`` if it is not installed."""
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return None


def usable_cores() -> int:
    """The cores this process may run on (its CPU affinity where the OS tells it, else all of them)."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def versions() -> dict:
    """Python, platform and the version of each of :data:`PACKAGES` (``None`` if not installed)."""
    return {"python": platform.python_version(), "platform": platform.platform(),
            **{name: package_version(name) for name in PACKAGES}}


def json_safe(obj: Any) -> Any:
    """``obj`` as plain JSON data: numpy scalars and arrays, tuples, paths and dataclasses converted,
    every non-finite float replaced by ``None``."""
    if isinstance(obj, float):  # numpy's float64 too
        return float(obj) if math.isfinite(obj) else None
    if obj is None or isinstance(obj, (str, bool, int)):
        return obj
    if isinstance(obj, dict):
        return {str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    if isinstance(obj, Path):
        return str(obj)
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return json_safe(dataclasses.asdict(obj))
    tolist = getattr(obj, "tolist", None)  # numpy arrays and scalars
    if callable(tolist):
        return json_safe(tolist())
    raise TypeError(f"not JSON serializable: {type(obj).__name__}")


def dumps(obj: Any, **kwargs) -> str:
    """Strict JSON text of ``obj``: :func:`json_safe` leaves no non-finite float to write."""
    return json.dumps(json_safe(obj), indent=2, **kwargs)


def write_json(path: Path, obj: Any, **kwargs) -> Path:
    """Write :func:`dumps` of ``obj`` to ``path`` (parents created); returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(dumps(obj, **kwargs))
    return path


def read_json(path: Path, strict: bool = True) -> Any:
    """The JSON data of ``path``; ``strict`` refuses the ``NaN``/``Infinity`` that no strict writer writes
    (files of older versions may hold them: read those with ``strict=False``)."""

    def refuse(name):
        raise ValueError(f"{path}: {name} is not JSON (non-finite values are written as null)")

    text = Path(path).read_text()
    return json.loads(text, parse_constant=refuse) if strict else json.loads(text)


def manifest(command: list[str] | None = None, **fields) -> dict:
    """What reproduces a result: the command line, ``fields`` (the inputs), versions and git state."""
    return {"command": list(command) if command is not None else ["visloss", *sys.argv[1:]], **fields,
            "versions": versions(), "git": git_state()}


def check_output_folder(out: Path, option: str = "--out") -> Path:
    """Check, before any work starts and without leaving anything, that results can be written to ``out``:
    it is a folder, or can be made as one, in a folder this process may write to.

    Permissions alone do not tell (root may "write" in ``/proc``), so a folder is made in the nearest existing
    one and removed at once. Raises ``ValueError`` naming ``option``.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"{option} {out}: exists and is not a folder")
    base = out.absolute()
    while not base.exists():
        base = base.parent
    if not base.is_dir():
        raise ValueError(f"{option} {out}: {base} is a file, not a folder")
    if not os.access(base, os.W_OK | os.X_OK):
        raise ValueError(f"{option} {out}: cannot write in {base}")
    try:
        os.rmdir(tempfile.mkdtemp(prefix=".visloss-probe-", dir=base))
    except OSError as exc:
        raise ValueError(f"{option} {out}: cannot create a folder in {base} ({exc.strerror})") from None
    return out


class Timer:
    """Wall seconds, the one clock every timing of the toolkit reads (:func:`round_times` and
    :func:`median_time` too): ``with Timer() as t: ...`` then ``t.seconds`` for a block, or ``t = Timer()``
    then ``t.elapsed`` for the seconds since it was made."""

    seconds: float = math.nan

    def __init__(self) -> None:
        self._start = time.perf_counter()

    @property
    def elapsed(self) -> float:
        return time.perf_counter() - self._start

    def __enter__(self) -> "Timer":
        self._start = time.perf_counter()
        return self

    def __exit__(self, *exc) -> None:
        self.seconds = self.elapsed


def round_times(fn: Callable[[], Any], repeat: int, rounds: int = 5) -> list[float]:
    """Seconds per call of ``fn`` in each of ``rounds`` rounds of ``repeat`` calls."""
    timings = []
    for _ in range(rounds):
        t = Timer()  # two clock reads a round, no more: the round is what is timed
        for _ in range(repeat):
            fn()
        timings.append(t.elapsed / repeat)
    return timings


def median_time(fn: Callable[[], Any], repeat: int, rounds: int = 5) -> float:
    """Median seconds per call of ``fn`` over ``rounds`` rounds of ``repeat`` calls."""
    timings = sorted(round_times(fn, repeat, rounds))
    mid = len(timings) // 2
    return timings[mid] if len(timings) % 2 else 0.5 * (timings[mid - 1] + timings[mid])
