"""Sweep specifications as files: a path or a shipped name (``visloss sweeps``), read and shrunk for a first try.

The shipped specifications travel with the package in ``experiments/sweeps/``; ``visloss sweep NAME``
runs one, and ``--seeds N`` runs it with ``N`` seeds (its cells' keys are those of the full campaign's
first seeds, so a full run into the same folder reuses them).
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

#: The shipped specifications (``visloss sweeps``; ``visloss sweep NAME`` runs one).
SPEC_DIR = Path(__file__).resolve().parent.parent / "sweeps"


class SweepError(ValueError):
    """A sweep specification field is missing, unknown or wrong."""


def load_spec(path: Path | str) -> dict:
    """A sweep specification: a TOML file by path, or a shipped one by name (:func:`shipped_specs`)."""
    path = spec_path(path)
    try:
        return tomllib.loads(path.read_text())
    except FileNotFoundError:
        shipped = ", ".join(shipped_specs()) or "none"
        raise SweepError(f"sweep specification not found: {path} (shipped specifications: {shipped}; "
                         "`visloss sweeps` lists them)") from None
    except tomllib.TOMLDecodeError as exc:
        raise SweepError(f"{path}: not valid TOML: {exc}") from None


def shipped_specs() -> list[str]:
    """Names of the sweep specifications that travel with the package (``experiments/sweeps/*.toml``)."""
    return sorted(p.stem for p in SPEC_DIR.glob("*.toml"))


def spec_path(name_or_path: Path | str) -> Path:
    """The file of a specification: a path as given, or a shipped name without a suffix."""
    path = Path(name_or_path)
    if not path.suffix and not path.exists() and (SPEC_DIR / f"{path}.toml").is_file():
        return SPEC_DIR / f"{path}.toml"
    return path


def describe_spec(name: str) -> str:
    """One line of ``visloss sweeps``: the name, the runs it makes and the first comment line of its file."""
    path = SPEC_DIR / f"{name}.toml"
    text = path.read_text()
    comment = next((line.lstrip("# ").strip() for line in text.splitlines() if line.startswith("#")), "")
    spec = tomllib.loads(text)
    cells = math.prod(len(v) for v in spec.get("grid", {}).values()) if "grid" in spec else len(spec.get("cells", [{}]))
    runs = cells * len(spec.get("estimators", ())) * int(spec.get("seeds", 0))
    return f"{name:<18} {runs:>6} runs  {comment}"


def with_seeds(spec: dict, seeds: int | None) -> dict:
    """``spec`` with ``seeds`` seeds (``--seeds N``: a smaller first try of a shipped campaign)."""
    if seeds is None:
        return spec
    return {**spec, "seeds": seeds, "runs_per_task": min(int(spec.get("runs_per_task", 1)), seeds)}
