"""Factories by name, as the registries of estimators and platforms keep them: a ``"module:attr"`` string or an
entry point is loaded on first use, and an entry-point group is read without letting a broken distribution
break the package."""

from __future__ import annotations

import importlib
import warnings
from importlib.metadata import EntryPoint, entry_points
from typing import Any, Callable


def load_factory(target: Any) -> Callable[..., Any]:
    """The factory behind ``target``: a ``"module:attr"`` string imported, an entry point loaded, else itself."""
    if isinstance(target, str):
        module, _, attr = target.partition(":")
        return getattr(importlib.import_module(module), attr)
    if hasattr(target, "load"):  # an entry point
        return target.load()
    return target


def read_group(group: str, category: type[Warning]) -> list[EntryPoint]:
    """The entry points of ``group``; a corrupt distribution's metadata warns (``category``) and reads as none."""
    try:
        return list(entry_points(group=group))
    except Exception as exc:
        warnings.warn(f"could not read entry points {group!r}: {exc}", category, stacklevel=4)
        return []
